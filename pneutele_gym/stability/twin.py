"""Renormalised twin trajectories: an independent estimate of the sampled loop's largest Lyapunov exponent.

A twin starts a distance ``d0`` (in units of ``state_scales()``) from the nominal state and both are stepped
by the same closed loop. Every ``renorm_interval`` samples the separation ``d`` is measured, ``ln(d / d0)`` is
accumulated and the twin is put back at distance ``d0`` along the separation (Benettin's original method, no
Jacobian). After a transient, the accumulated ``ln(d / d0)`` per unit time estimates lambda_1; its interval
comes from the same variogram standard error as the spectra (:mod:`pneutele_gym.stability.result`).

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

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability._common import NonFiniteError, nonnegative_time, positive_int, positive_time
from pneutele_gym.stability.result import Z95, variogram_stderr

FloatArray = npt.NDArray[np.float64]

#: Default initial separation relative to ``state_scales()``.
TWIN_PERTURBATION = 1e-5
#: Default samples between renormalisations.
TWIN_RENORM = 5


@dataclass(frozen=True)
class TwinResult:
    """Largest Lyapunov exponent from renormalised twin trajectories.

    Attributes:
        exponent: the estimate [1/s].
        stderr: its standard error [1/s] (variogram of the cumulative log-separation).
        ci95: its 95 % interval, shape (2,).
        horizon: accumulation time [s] (after the transient).
        times: (R,) elapsed accumulation time at each record; running: (R,) running estimates.
        lost: renormalisations at which the separation was lost in rounding (twin equal to the nominal state).
        settings: perturbation, renormalisation interval, transient, backend, seed, ...
        wall_time: seconds spent.
    """

    exponent: float
    stderr: float
    ci95: FloatArray
    horizon: float
    times: FloatArray
    running: FloatArray
    lost: int
    settings: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0

    def summary(self) -> str:
        return (f"twin divergence: lambda_1 = {self.exponent:.4g} +- {self.stderr:.2g} 1/s "
                f"(95 % [{self.ci95[0]:.4g}, {self.ci95[1]:.4g}]) over {self.horizon:.4g} s, perturbation "
                f"{self.settings.get('perturbation')} x state_scales(), renormalised every "
                f"{self.settings.get('renorm_interval')} samples, transient {self.settings.get('t_transient')} s")

    def to_dict(self) -> dict[str, Any]:
        return {"exponent": self.exponent, "stderr": self.stderr, "ci95": self.ci95.tolist(), "horizon": self.horizon,
                "lost": self.lost, "settings": dict(self.settings), "wall_time": self.wall_time}


def twin_divergence(
    env: Any, policy: Any,
    *, t_final: float = 100.0,
    t_transient: float = 10.0,
    perturbation: float = TWIN_PERTURBATION,
    renorm_interval: int = TWIN_RENORM,
    seed: int | None = 0,
    reset: bool = True,
    direction_seed: int = 0,
    n_records: int = 256,
    deterministic: bool = True,
    backend: str = "auto",
) -> TwinResult:
    """lambda_1 [1/s] of the sampled loop of ``env`` under ``policy`` from a renormalised twin trajectory.

    Args:
        env: the environment (as for :func:`~pneutele_gym.stability.closed_loop.closed_loop_spectrum`; the run
            may be longer than its episode).
        policy: anything with ``predict(obs, deterministic=True)``; called on one observation at a time, as in a
            rollout (both trajectories are then the policy's own).
        t_final: simulated time [s], transient included.
        t_transient: simulated time skipped first [s] (the twin evolves, nothing is accumulated).
        perturbation: initial and renormalised separation, relative to ``state_scales()`` (scaled norm).
        renorm_interval: samples between renormalisations.
        seed: seed of the reset; reset: reset first (else start from the present state and time).
        direction_seed: seed of the random initial direction of the twin.
        n_records: records of the accumulation period (for the running estimate and the standard error).
        deterministic: passed to ``predict``.
        backend: ``"auto"``, ``"compiled"`` (both trajectories stepped by one compiled call per sample) or
            ``"environment"`` (``set_state`` / ``step`` of the environment).

    Raises:
        ValueError: bad arguments (named), checked before the run.
        NonFiniteError: the simulation left the physical range or the separation became non-finite.
    """
    from pneutele_gym.stability.closed_loop import BACKENDS, EnvMap, _private_copy_for
    from pneutele_gym.stability.sampled_loop import LoopCopies, compiled_policy_code, fast_path_reason, single_action

    wall0 = _time.perf_counter()
    emap = EnvMap(env, policy, deterministic)
    T = positive_time(t_final, "t_final")
    ttr = nonnegative_time(t_transient, "t_transient")
    if ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    d0 = positive_time(perturbation, "perturbation")
    if d0 >= 1.0:
        raise ValueError(f"perturbation must be small compared with 1 (a fraction of state_scales()), got {d0!r}")
    ren = positive_int(renorm_interval, "renorm_interval")
    n_records = positive_int(n_records, "n_records", minimum=16)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
        raise ValueError(f"seed must be an integer or None, got {seed!r}")
    if isinstance(direction_seed, bool) or not isinstance(direction_seed, int | np.integer):
        raise ValueError(f"direction_seed must be an integer, got {direction_seed!r}")
    dt = emap.dt
    n_tr = -(-int(round(ttr / dt)) // ren) * ren
    n_acc = int(round(T / dt)) - n_tr
    n_units = n_acc // ren
    if n_units < 16:
        raise ValueError(f"t_final - t_transient ({T - ttr} s) holds fewer than 16 renormalisations of "
                         f"renorm_interval = {ren} samples")
    if reset:
        env.reset(seed=seed)
    base = emap.base
    s = np.asarray(base.get_state(), dtype=np.float64).copy()
    n = s.size
    scales = np.asarray(base.state_scales(), dtype=np.float64).reshape(-1)
    v = np.random.default_rng(int(direction_seed)).standard_normal(n)
    twin = s + d0 * scales * v / np.linalg.norm(v)
    reason = fast_path_reason(base)
    if backend == "compiled" and reason is not None:
        raise ValueError(f"backend='compiled' cannot run this environment: {reason}; use backend='environment'")
    use_compiled = reason is None and backend != "environment"
    t_start = emap.time
    k0 = int(round(t_start / dt))
    names = getattr(base, "state_names", None)

    if use_compiled:
        from pneutele_gym.stability import loop_kernel as lk

        c = LoopCopies(base, 1)
        code = compiled_policy_code(policy)
        phase = np.zeros(1, dtype=np.int64)
        no_counts = np.zeros(3, dtype=np.int64)  # run_twin counts no kinks
        S = c.S

        def advance(k: int, n_samples: int, logs: FloatArray) -> None:
            if code != lk.POLICY_GIVEN:
                status, done, bad = lk.run_twin(code, k, n_samples, lk.TwinPair(s, twin, scales, d0, ren),
                                                lk.Tally(phase, logs, no_counts), c.tan, c.batch)
                if status != lk.STATUS_OK:
                    raise NonFiniteError("state", (k + int(done)) * dt, s, names)
                return
            for i in range(n_samples):
                S[0] = s
                S[1] = twin
                c.prepare(k + i, S)
                c.A[0] = single_action(policy, c.OBS[0].copy(), deterministic)  # each as a rollout calls it
                c.A[1] = single_action(policy, c.OBS[1].copy(), deterministic)
                status, _ = c.step(k + i)
                if status != lk.STATUS_OK:
                    raise NonFiniteError("state", (k + i) * dt, s, names)
                s[:] = c.OUT[0]
                twin[:] = c.OUT[1]
                phase[0] += 1
                if phase[0] >= ren:
                    phase[0] = 0
                    if not lk.renormalize_twin(s, twin, scales, d0, logs):
                        raise NonFiniteError("tangent", (k + i) * dt, s, names)
    else:
        from pneutele_gym.stability import loop_kernel as lk

        max_steps = getattr(base, "max_steps", None)
        if isinstance(max_steps, int | np.integer) and k0 + n_tr + n_acc > max_steps:
            emap = EnvMap(_private_copy_for(base, k0 + n_tr + n_acc), policy, deterministic)
        phase_e = [0]

        def advance(k: int, n_samples: int, logs: FloatArray) -> None:
            for i in range(n_samples):
                t = (k + i) * dt
                try:
                    x1 = emap.step_from(twin, t, k + i)
                    x0 = emap.step_from(s, t, k + i)
                except FloatingPointError as exc:
                    raise NonFiniteError("state", t, s, names) from exc
                s[:] = x0
                twin[:] = x1
                phase_e[0] += 1
                if phase_e[0] >= ren:
                    phase_e[0] = 0
                    if not lk.renormalize_twin(s, twin, scales, d0, logs):
                        raise NonFiniteError("tangent", t, s, names)

    junk = np.zeros(1)
    advance(k0, n_tr, junk)
    units_per_record = max(1, n_units // n_records)
    logs_list: list[float] = []
    times_list: list[float] = []
    k = k0 + n_tr
    done = 0
    lost = 0
    while done < n_units:
        u = min(units_per_record, n_units - done)
        logs = np.zeros(1)
        advance(k, u * ren, logs)
        k += u * ren
        done += u
        if logs[0] == -math.inf:
            lost += 1
        logs_list.append(float(logs[0]))
        times_list.append(u * ren * dt)
    chunk_logs = np.array(logs_list)[:, None]
    chunk_times = np.array(times_list)
    finite = np.isfinite(chunk_logs)
    total = float(chunk_times.sum())
    lam = float(np.sum(np.where(finite, chunk_logs, 0.0)) / total) if finite.all() else -math.inf
    se_arr, _, _ = variogram_stderr(np.where(finite, chunk_logs, 0.0), chunk_times)
    se = float(se_arr[0])
    cum = np.cumsum(np.where(finite, chunk_logs, 0.0)[:, 0])
    times = np.cumsum(chunk_times)
    settings = {
        "perturbation": d0,
        "renorm_interval": ren,
        "t_transient": n_tr * dt,
        "t_start": t_start,
        "t_final": k * dt,
        "dt": dt, "seed": seed,
        "direction_seed": int(direction_seed),
        "backend": "compiled" if use_compiled else "environment",
        "policy": type(policy).__name__,
        "scenario": getattr(getattr(base, "scenario", None), "name", None),
    }
    return TwinResult(
        exponent=lam,
        stderr=se, ci95=np.array([lam - Z95 * se, lam + Z95 * se]),
        horizon=total,
        times=times, running=cum / times,
        lost=lost, settings=settings,
        wall_time=_time.perf_counter() - wall0,
    )
