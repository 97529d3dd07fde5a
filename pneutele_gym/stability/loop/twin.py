"""Renormalised twin trajectories: an independent estimate of the sampled loop's largest Lyapunov exponent.

A twin starts a distance ``d0`` (in units of ``state_scales()``) from the nominal state and both are stepped
by the same closed loop. Every ``renorm_interval`` samples the separation ``d`` is measured, ``ln(d / d0)`` is
accumulated and the twin is put back at distance ``d0`` along the separation (Benettin's original method, no
Jacobian). After a transient, the accumulated ``ln(d / d0)`` per unit time estimates lambda_1; its interval
comes from the same variogram standard error as the spectra (:mod:`pneutele_gym.stability.core.estimators`).

When it agrees with the tangent method (``closed_loop_spectrum``): when ``d0`` is small enough that the
separation stays in the linear regime between renormalisations, and large enough that float32 observations
still resolve it. The policy sees float32 observations, whose rounding is ~6e-8 of an entry's magnitude: a
perturbation below ~1e-6 of a scale reaches the controller only as rounding noise, so neither a twin nor a
difference quotient can follow it (both then measure the rounding). Across a kink of the model (a pressure
reaching supply, an end stop) a twin follows the true non-smooth dynamics, where a difference quotient needs
the kink guard. Where the separation saturates (a strongly expanding loop, ``d0`` too large) the twin
underestimates lambda_1.
"""

from __future__ import annotations

import copy
import math
import time as _time
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator
from pneutele_gym.stability.core.engine import RunPlan
from pneutele_gym.stability.core.engine import run as engine_run
from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.options import request_of
from pneutele_gym.stability.loop.options import (
    TwinOptions,
    TwinRequest,
    flag,
    twin_options,
)
from pneutele_gym.stability.loop.twin_result import TwinResult

FloatArray = npt.NDArray[np.float64]

def _twin_counts(opts: TwinOptions, dt: float) -> tuple[int, int, int]:
    """``(transient samples, accumulated samples, renormalisations accumulated)``."""
    ren = opts.renorm_interval
    n_tr = -(-int(round(opts.t_transient / dt)) // ren) * ren
    n_acc = int(round(opts.t_final / dt)) - n_tr
    n_units = n_acc // ren
    if n_units < 16:
        raise ValueError(f"t_final - t_transient ({opts.t_final - opts.t_transient} s) holds fewer than 16 "
                         f"renormalisations of renorm_interval = {ren} samples")
    return n_tr, n_acc, n_units


class _TwinStepper:
    """The engine's stepper of a renormalised twin: the nominal state ``s`` and its twin, ``units`` samples at a
    time, ``ln(d / d0)`` added to ``logs`` at every renormalisation (the phase carried across calls)."""

    def __init__(self, base: Any, emap: Any, policy: Any, s: FloatArray, twin: FloatArray, scales: FloatArray,
                 opts: TwinOptions, k0: int, compiled: bool) -> None:
        from pneutele_gym.stability.loop import loop_kernel as lk
        from pneutele_gym.stability.loop.sampled_loop import LoopCopies, compiled_policy_code

        self.emap = emap
        self.policy = policy
        self.s, self.twin, self.scales = s, twin, scales
        self.d0, self.ren, self.det = opts.perturbation, opts.renorm_interval, opts.deterministic
        self.k = k0
        self.dt = float(emap.dt)
        self.names = getattr(base, "state_names", None)
        self.lost = 0
        self.phase = np.zeros(1, dtype=np.int64)
        self.compiled = compiled
        self.code = lk.POLICY_GIVEN
        if compiled:
            self.c = LoopCopies(base, 1)
            self.code = compiled_policy_code(policy)
        self.max_call = 2000 if compiled and self.code != lk.POLICY_GIVEN else 50

    def warm(self) -> None:
        """Compile (or load) the kernels on a throwaway copy, so a wall budget started after it excludes that."""
        trial = copy.deepcopy(self, {id(self.policy): self.policy})  # the policy is shared, never copied
        try:
            trial.advance(trial.ren, np.zeros(1))
        except (FloatingPointError, ValueError):
            pass

    def advance(self, units: int, logs: FloatArray) -> float:
        from pneutele_gym.stability.loop import loop_kernel as lk

        if self.compiled and self.code != lk.POLICY_GIVEN:
            status, done, _ = lk.run_twin(self.code, self.k, units, lk.TwinPair(self.s, self.twin, self.scales,
                                          self.d0, self.ren), lk.Tally(self.phase, logs, np.zeros(3, np.int64)),
                                          self.c.tan, self.c.batch)
            if status != lk.STATUS_OK:
                raise NonFiniteError("state", (self.k + int(done)) * self.dt, self.s, self.names)
        else:
            for i in range(units):
                self._one(self.k + i, logs)
        self.k += units
        return 0.0

    def _one(self, k: int, logs: FloatArray) -> None:
        from pneutele_gym.stability.loop import loop_kernel as lk
        from pneutele_gym.stability.loop.sampled_loop import single_action

        t = k * self.dt
        if self.compiled:  # both trajectories stepped by one compiled call, the policy called as a rollout calls it
            c = self.c
            c.S[0] = self.s
            c.S[1] = self.twin
            c.prepare(k, c.S)
            c.A[0] = single_action(self.policy, c.OBS[0].copy(), self.det)
            c.A[1] = single_action(self.policy, c.OBS[1].copy(), self.det)
            status, _ = c.step(k)
            if status != lk.STATUS_OK:
                raise NonFiniteError("state", t, self.s, self.names)
            x0, x1 = c.OUT[0], c.OUT[1]
        else:
            try:
                x1 = self.emap.step_from(self.twin, t, k)
                x0 = self.emap.step_from(self.s, t, k)
            except FloatingPointError as exc:
                raise NonFiniteError("state", t, self.s, self.names) from exc
        self.s[:] = x0
        self.twin[:] = x1
        self.phase[0] += 1
        if self.phase[0] >= self.ren:
            self.phase[0] = 0
            if not lk.renormalize_twin(self.s, self.twin, self.scales, self.d0, logs):
                raise NonFiniteError("tangent", t, self.s, self.names)

    def end_chunk(self, logs: FloatArray) -> float:
        if logs[0] == -math.inf:
            self.lost += 1
        return 0.0

    def lognorm(self) -> float:
        return 0.0


def twin_once(env: Any, policy: Any, opts: TwinOptions) -> TwinResult:
    """One twin run at the environment's own substep count (``resolve=False``)."""
    from pneutele_gym.stability.loop.closed_loop import EnvMap, _private_copy_for
    from pneutele_gym.stability.loop.sampled_loop import fast_path_reason

    start = _time.perf_counter()
    emap = EnvMap(env, policy, opts.deterministic)
    n_tr, n_acc, n_units = _twin_counts(opts, emap.dt)
    if opts.reset:
        env.reset(seed=opts.seed)
    base = emap.base
    s = np.asarray(base.get_state(), dtype=np.float64).copy()
    scales = np.asarray(base.state_scales(), dtype=np.float64).reshape(-1)
    v = np.random.default_rng(opts.direction_seed).standard_normal(s.size)
    twin = s + opts.perturbation * scales * v / np.linalg.norm(v)
    reason = fast_path_reason(base)
    if opts.backend == "compiled" and reason is not None:
        raise ValueError(f"backend='compiled' cannot run this environment: {reason}; use backend='environment'")
    compiled = reason is None and opts.backend != "environment"
    t_start = emap.time
    k0 = int(round(t_start / emap.dt))
    max_steps = getattr(base, "max_steps", None)
    if not compiled and isinstance(max_steps, int | np.integer) and k0 + n_tr + n_acc > max_steps:
        emap = EnvMap(_private_copy_for(base, k0 + n_tr + n_acc), policy, opts.deterministic)
    stepper = _TwinStepper(base, emap, policy, s, twin, scales, opts, k0, compiled)
    stepper.warm()
    wall0 = _time.perf_counter()  # the budget starts once the kernels are compiled (or loaded from the cache)
    upr = max(1, n_units // opts.n_records)
    n_rec = -(-n_units // upr)
    plan = RunPlan(k=1, unit_time=stepper.dt, base_units=upr * opts.renorm_interval,
                   total_units=n_units * opts.renorm_interval, transient_units=n_tr, transient_call=stepper.max_call,
                   wall_budget=opts.max_seconds, wall0=wall0)
    acc = SpectrumAccumulator(1, resolution=1.0, sequential=False, kind="map", units="1/s", n_state=s.size,
                              settings=AccumulatorSettings(max_chunks=max(2, n_rec + n_rec % 2), min_chunks=1))
    stop = engine_run(stepper, plan, acc, sequential=False, transient_message=(
        f"max_seconds = {opts.max_seconds} ran out during the transient (t_transient = {opts.t_transient})"))
    with np.errstate(divide="ignore", invalid="ignore"):
        res = acc.result(stop_reason=stop, final_state=s)
    settings = {
        "perturbation": opts.perturbation, "renorm_interval": opts.renorm_interval, "t_transient": n_tr * stepper.dt,
        "t_start": t_start, "t_final": stepper.k * stepper.dt, "dt": stepper.dt, "seed": opts.seed,
        "direction_seed": opts.direction_seed, "backend": "compiled" if compiled else "environment",
        "policy": type(policy).__name__, "scenario": getattr(getattr(base, "scenario", None), "name", None),
        "substeps": getattr(base, "substeps", None), "max_seconds": opts.max_seconds, "compile_s": wall0 - start,
    }
    lam = float(res.exponents[0])
    return TwinResult(exponent=lam, stderr=float(res.stderr[0]), ci95=res.ci95[0].copy(), horizon=res.horizon,
                      times=res.times, running=res.running[:, 0], lost=stepper.lost, settings=settings,
                      wall_time=_time.perf_counter() - start, stop_reason=stop)


def twin_divergence(env: Any, policy: Any, *, options: TwinRequest | None = None, **keywords: Any) -> TwinResult:
    """lambda_1 [1/s] of the sampled loop of ``env`` under ``policy`` from a renormalised twin trajectory.

    Like :func:`~pneutele_gym.stability.loop.closed_loop.closed_loop_spectrum`, by default the estimate is
    resolution-checked (:mod:`pneutele_gym.stability.loop.resolution`): the loop is rebuilt at the evaluator's
    substep count and at twice it over the same horizon, and the estimate stands when the two 95 % intervals
    overlap; else finer counts are tried within ``max_seconds`` and ``stop_reason`` is ``"resolution"``. The
    counts run are in ``resolutions``.

    Args:
        env: the environment (as for :func:`~pneutele_gym.stability.loop.closed_loop.closed_loop_spectrum`; the
            run may be longer than its episode).
        policy: anything with ``predict(obs, deterministic=True)``; called on one observation at a time, as in a
            rollout (both trajectories are then the policy's own).
        options: a :class:`~pneutele_gym.stability.loop.options.TwinRequest` (its defaults when ``None``).
        **keywords: shorthand for the fields of ``TwinRequest`` (``t_final``, ``perturbation``, ...).

    Raises:
        ValueError: bad arguments (named), checked before the run.
        NonFiniteError: the simulation left the physical range or the separation became non-finite.
    """
    from pneutele_gym.stability.loop.closed_loop import EnvMap

    req = request_of(TwinRequest, options, keywords, "twin_divergence")
    opts = twin_options(req)
    _twin_counts(opts, EnvMap(env, policy, opts.deterministic).dt)  # too short a horizon: refused now
    if not flag(req.resolve, "resolve"):
        return twin_once(env, policy, opts)
    from pneutele_gym.stability.loop.resolution import resolved_twin

    return resolved_twin(env, policy, opts, req.substeps, twin_once)
