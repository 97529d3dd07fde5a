"""Resolution-checked verdicts of the sampled loop: the same loop at two RK4 substep counts must agree.

The 2 ms map of the pneumatic loop is integrated by RK4 with ``substeps`` substeps per period, and a long-horizon
exponent of a chattering loop can depend on that count (docs/stability.md, "The integrator's resolution decides
this loop's verdict": on paper-step under the paper's SMC, 3 substeps give -0.072 "exponentially stable", 4-6
0.21-0.32 "chaotic", 12 to 60 zero within 0.035). So the evaluator does not take the environment's count: it
rebuilds the loop on the same initial state at its own count ``n`` (:data:`RESOLVED_SUBSTEPS`, the smallest count
of that study from which the exponent stays at zero within the verdict's resolution, and never fewer than the
environment's parameters need), then at ``2 n`` over the same horizon, and calls the verdict decided only when
both runs agree: the same verdict and overlapping 95 % intervals for every exponent. Otherwise it doubles the count
again while the wall budget lasts, and if the budget ends first the verdict is ``"inconclusive"`` with
``stop_reason = "resolution"`` (a first count that itself ended undecided keeps its own stop reason: there was
nothing to confirm). Every count run is recorded in ``res.resolutions``.

The first run at ``n`` takes the caller's stopping rule (sequential by default) with a third of the budget, since
the refined runs cost about twice as much per sample; each refined run repeats the first run's horizon exactly
(fixed horizon, one look).
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import STOP_RESOLUTION, VERDICT_INCONCLUSIVE

if TYPE_CHECKING:
    from pneutele_gym.stability.loop.options import LoopOptions, TwinOptions
    from pneutele_gym.stability.loop.twin_result import TwinResult

FloatArray = npt.NDArray[np.float64]

#: The evaluator's first substep count (docs/stability.md's substep study: from 12 substeps on the paper-step SMC
#: loop's lambda_1 stays within 0.035 1/s of zero, below the verdict's default resolution of 0.05 1/s).
RESOLVED_SUBSTEPS = 12
#: Each refinement multiplies the count by this.
REFINE_FACTOR = 2
#: The finest count tried (the environment's own ceiling).
MAX_RESOLVED_SUBSTEPS = 500
#: Share of the wall budget given to the first count (each refined run costs about twice the previous one).
FIRST_SHARE = 1.0 / 3.0


def can_resolve(base: Any) -> bool:
    """Whether ``base`` (an unwrapped environment) can be rebuilt at another substep count."""
    from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv

    return isinstance(base, PneumaticTeleopEnv)


def starting_count(base: Any, substeps: int | None) -> int:
    """The first count: ``substeps`` (default :data:`RESOLVED_SUBSTEPS`), raised to what the env's parameters need."""
    if substeps is None:
        start = RESOLVED_SUBSTEPS
    else:
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1 or None, got {substeps!r}")
        start = int(substeps)
    need = int(base.config.auto_substeps)  # the default count raised to what the stiffness needs
    return min(max(start, need), MAX_RESOLVED_SUBSTEPS)


def loop_at_substeps(base: Any, n: int) -> Any:
    """A copy of the reset, unwrapped environment ``base`` (same scenario realization, state, time and episode)
    whose integrator takes ``n`` RK4 substeps per control period; ``base`` itself is not changed."""
    return base.with_config(substeps=int(n))


def intervals_agree(a: LyapunovResult, b: LyapunovResult) -> bool:
    """Same verdict and, for every exponent, overlapping 95 % intervals (two ``-inf`` exponents agree)."""
    if a.verdict != b.verdict or a.exponents.shape != b.exponents.shape:
        return False
    for (lo_a, hi_a), (lo_b, hi_b), la, lb in zip(a.ci95, b.ci95, a.exponents, b.exponents, strict=True):
        if not (math.isfinite(la) and math.isfinite(lb)):
            if la != lb:
                return False
            continue
        if not (lo_a <= hi_b and lo_b <= hi_a):
            return False
    return True


def record(n: int, res: LyapunovResult) -> dict[str, Any]:
    """What ``res.resolutions`` keeps of one count's run."""
    return {"substeps": int(n), "exponents": res.exponents.tolist(), "ci95": res.ci95.tolist(),
            "verdict": res.verdict, "stop_reason": res.stop_reason, "horizon": res.horizon,
            "wall_time": res.wall_time}


def _prepare(env: Any, reset: bool, seed: int | None) -> Any:
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    if reset:
        env.reset(seed=seed)
    elif getattr(base, "_real", None) is None:
        raise ValueError("reset=False needs an environment that has been reset (call env.reset() first)")
    return base


def refine(first: tuple[int, Any], run_at: Callable[[int, float], Any], agree: Callable[[Any, Any], bool],
           budget: float) -> tuple[list[tuple[int, Any]], bool]:
    """Double the count from ``first`` = (count, result) until two successive counts agree, the finest count is
    reached, or what is left of ``budget`` (wall seconds of computation, compilation excluded) cannot pay for the
    next run; ``run_at(count, seconds_left)`` runs one
    count. Returns every (count, result) and whether the last two agreed."""
    runs = [first]
    while True:
        n_next = runs[-1][0] * REFINE_FACTOR
        # the budget counts computation, not compilation (each run records its own as settings["compile_s"])
        left = budget - sum(_compute_seconds(r) for _, r in runs)
        # the refined run costs about REFINE_FACTOR times the last one: do not start one that cannot end
        if n_next > MAX_RESOLVED_SUBSTEPS or left <= 0 or REFINE_FACTOR * _compute_seconds(runs[-1][1]) > left:
            return runs, False
        runs.append((n_next, run_at(n_next, left)))
        if agree(runs[-2][1], runs[-1][1]):
            return runs, True


def _compute_seconds(res: Any) -> float:
    return max(0.0, float(res.wall_time) - float(res.settings.get("compile_s", 0.0)))


def resolved_spectrum(env: Any, policy: Any, opts: LoopOptions, substeps: int | None,
                      spectrum_once: Callable[[Any, Any, LoopOptions], LyapunovResult]) -> LyapunovResult:
    """The resolution-checked run of :func:`~.closed_loop.closed_loop_spectrum` (see the module docstring);
    ``spectrum_once(env, policy, opts)`` is its single-count run."""
    start = _time.perf_counter()
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    if not can_resolve(base):
        res = spectrum_once(env, policy, opts)
        return dataclasses.replace(res, settings=dict(res.settings, resolution_check=NOT_APPLICABLE))
    # each refined run repeats the first run's horizon exactly, with one look
    runs, agreed = count_runs(env, policy, opts, substeps, spectrum_once, intervals_agree,
                              lambda o, total, left: o.replace(reset=False, t_final=total, sequential=False,
                                                               max_seconds=left, callback=None))
    return combine(runs, agreed, _time.perf_counter() - start)


def count_runs(env: Any, policy: Any, opts: Any, substeps: int | None, once: Callable[[Any, Any, Any], Any],
               agree: Callable[[Any, Any], bool], refined: Callable[[Any, float, float], Any]
               ) -> tuple[list[tuple[int, Any]], bool]:
    """The runs of a resolution check, for spectra and twins alike: ``once(env, policy, opts)`` on the loop rebuilt
    at the starting count with a share of the budget, then :func:`refine` with ``refined(opts, horizon, seconds
    left)`` as the options of each refined run (the first run's horizon repeated)."""
    n = starting_count(env.unwrapped if hasattr(env, "unwrapped") else env, substeps)
    base = _prepare(env, opts.reset, opts.seed)
    first = once(loop_at_substeps(base, n), policy,
                 opts.replace(reset=False, max_seconds=opts.max_seconds * FIRST_SHARE))
    total = first.settings["t_final"] - first.settings["t_start"]

    def run_at(count: int, left: float) -> Any:
        return once(loop_at_substeps(base, count), policy, refined(opts, total, left))

    return refine((n, first), run_at, agree, opts.max_seconds)


NOT_APPLICABLE = "not applicable: the environment has no substep count to refine"


def twin_intervals_agree(a: TwinResult, b: TwinResult) -> bool:
    """Overlapping 95 % intervals (two ``-inf`` estimates agree)."""
    if not (math.isfinite(a.exponent) and math.isfinite(b.exponent)):
        return a.exponent == b.exponent
    return bool(a.ci95[0] <= b.ci95[1] and b.ci95[0] <= a.ci95[1])


def resolved_twin(env: Any, policy: Any, opts: TwinOptions, substeps: int | None,
                  twin_once: Callable[[Any, Any, TwinOptions], TwinResult]) -> TwinResult:
    """The resolution-checked run of :func:`~.twin.twin_divergence`: counts ``n``, ``2 n``, ... over the same
    horizon until two successive estimates overlap or the budget ends (``stop_reason = "resolution"``);
    ``twin_once(env, policy, opts)`` is its single-count run."""
    start = _time.perf_counter()
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    if not can_resolve(base):
        res = twin_once(env, policy, opts)
        return dataclasses.replace(res, settings=dict(res.settings, resolution_check=NOT_APPLICABLE))
    runs, agreed = count_runs(env, policy, opts, substeps, twin_once, twin_intervals_agree,
                              lambda o, total, left: o.replace(reset=False, t_final=total, max_seconds=left))
    first = runs[0][1]
    counts = [c for c, _ in runs]
    last = runs[-1][1]
    recs = tuple({"substeps": c, "exponent": r.exponent, "ci95": r.ci95.tolist(), "stop_reason": r.stop_reason,
                  "horizon": r.horizon, "wall_time": r.wall_time} for c, r in runs)
    check = (f"agreed at {counts[-2]} and {counts[-1]} substeps" if agreed else
             f"not confirmed (counts run: {counts}): the budget ended before two counts agreed")
    return dataclasses.replace(last, stop_reason=first.stop_reason if agreed else STOP_RESOLUTION, resolutions=recs,
                               settings=dict(last.settings, substeps_run=counts, resolution_check=check),
                               wall_time=_time.perf_counter() - start)


def combine(runs: list[tuple[int, LyapunovResult]], agreed: bool, wall: float) -> LyapunovResult:
    """The finest run's numbers, the verdict only if the last two counts agreed, and every count's record."""
    n_last, last = runs[-1]
    first = runs[0][1]
    counts = [n for n, _ in runs]
    # the runs stepped rebuilt copies: the caller's environment stays where the reset (or the caller) left it
    settings = dict(last.settings, substeps_run=counts, environment_left_at_final_state=False, resolution_check=(
        f"agreed at {counts[-2]} and {counts[-1]} substeps" if agreed else
        f"not confirmed (counts run: {counts})"))
    if agreed:
        return dataclasses.replace(last, stop_reason=first.stop_reason, settings=settings, wall_time=wall,
                                   resolutions=tuple(record(n, r) for n, r in runs))
    if len(runs) == 1 and not first.decided:
        # nothing to confirm: the first count itself ended undecided, on its own budget or horizon
        why = (f"not decided at {counts[0]} substeps ({first.decision_reason}); the budget left could not pay for "
               f"the run at {counts[0] * REFINE_FACTOR}")
        return dataclasses.replace(last, decision_reason=why, settings=settings, wall_time=wall,
                                   resolutions=tuple(record(n, r) for n, r in runs))
    if len(runs) == 1:
        why = (f"resolution not checked: the budget ended before {counts[0] * REFINE_FACTOR} substeps could repeat "
               f"the run at {counts[0]}")
    else:
        why = (f"the verdict changes with the integrator's resolution: {runs[-2][1].verdict} at {counts[-2]} "
               f"substeps, {last.verdict} at {counts[-1]} (or their intervals do not overlap); the budget ended "
               "before a finer count could settle it")
    return dataclasses.replace(last, verdict=VERDICT_INCONCLUSIVE, stop_reason=STOP_RESOLUTION, decision_reason=why,
                               resolutions=tuple(record(n, r) for n, r in runs), settings=settings, wall_time=wall)


def reconcile_twin(res: LyapunovResult, twin: TwinResult) -> LyapunovResult:
    """The tangent result, ``"inconclusive"`` (saying so) when the twin's 95 % interval for lambda_1 and the
    tangent's do not overlap: two independent estimates of one exponent that exclude each other decide nothing.
    ``settings["twin_agrees"]`` is True, False, or None when either has no interval (nothing to compare)."""
    lo, hi = (float(v) for v in res.ci95[0])
    t_lo, t_hi = (float(v) for v in twin.ci95)
    overlap: bool | None
    if not (math.isfinite(twin.exponent) and math.isfinite(float(res.exponents[0]))):
        overlap = twin.exponent == float(res.exponents[0])
    elif any(math.isnan(v) for v in (lo, hi, t_lo, t_hi)):
        overlap = None  # one of them has no interval (too few records): nothing to compare
    else:
        overlap = t_lo <= hi and lo <= t_hi
    settings = dict(res.settings, twin=[twin.exponent, t_lo, t_hi], twin_agrees=overlap)
    if overlap is None or overlap:
        return dataclasses.replace(res, settings=settings)
    why = (f"tangent and twin disagree: lambda_1 {float(res.exponents[0]):.4g} [{lo:.4g}, {hi:.4g}] (tangent) vs "
           f"{twin.exponent:.4g} [{t_lo:.4g}, {t_hi:.4g}] (twin); the intervals do not overlap")
    return dataclasses.replace(res, verdict=VERDICT_INCONCLUSIVE, decision_reason=why, settings=settings)
