"""Lyapunov spectrum of the sampled closed loop: the environment under a policy, as a map at the control period.

One environment step with ``action = policy.predict(obs, deterministic=True)[0]`` maps the full state
``s_k = env.unwrapped.get_state()`` (plant and controller states) to ``s_{k+1}``. The map is time-varying (the
operator moves), so it is differentiated by finite differences *at the same time*: the nominal state and perturbed
copies are stepped from sample ``k``. The policy is treated as a black box (SMC, a loaded policy, a residual on top
of SMC, anything with ``predict``); exponents are in 1/s (per-step values divided by the period ``dt``).

:func:`closed_loop_spectrum` runs sequentially by default (until its verdict is decided at a resolution, or a
budget ends) and has two backends: the compiled one (:mod:`pneutele_gym.stability.loop.sampled_loop`: the copies of a
sample stepped together by one compiled call, directional differences along the tangent frame, kinks re-taken)
and the reference one, :class:`EnvMap` here: ``set_state`` / ``set_time`` / ``step`` of the environment.

Requirements of the reference backend on ``env.unwrapped``: ``get_state()``, ``set_state(state)``,
``set_time(t)`` (to return to a sample), ``observe()``, ``state_scales()``, ``time`` and ``dt``.
"""

from __future__ import annotations

import copy
import math
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator
from pneutele_gym.stability.core.checks import n_exponents, positive_time
from pneutele_gym.stability.core.engine import RunEnd, RunPlan, finish
from pneutele_gym.stability.core.engine import run as engine_run
from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.frames import initial_frame, log_norm, qr_update
from pneutele_gym.stability.core.jacobians import CLOSED_LOOP_STEP_NOTE, MIN_CLOSED_LOOP_STEP, check_fd_steps
from pneutele_gym.stability.core.options import MAX_STEPS_DEFAULT, request_of
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import STOP_MAX_STEPS, STOP_T_FINAL
from pneutele_gym.stability.loop.options import (
    LoopOptions,
    LoopRequest,
    flag,
    loop_options,
)

FloatArray = npt.NDArray[np.float64]

#: Samples per record of a sequential run (0.2 s at 500 Hz; the accumulator doubles records as it goes).
SEQUENTIAL_CHUNK_SAMPLES = 100


class EnvMap:
    """The sampled closed loop of an environment and a policy as a (time-varying) map of the full state.

    Args:
        env: a Gymnasium environment (possibly wrapped) whose ``unwrapped`` has the state-access methods.
        policy: any object with ``predict(obs, deterministic=True) -> (action, state)``.
        deterministic: passed to ``predict``.
    """

    def __init__(self, env: Any, policy: Any, deterministic: bool = True) -> None:
        self.base = env.unwrapped if hasattr(env, "unwrapped") else env
        for name in ("get_state", "set_state", "set_time", "observe", "state_scales", "step"):
            if not callable(getattr(self.base, name, None)):
                raise ValueError(f"the environment must provide {name}() (see pneutele_gym.stability.loop.closed_loop)")
        if not callable(getattr(policy, "predict", None)):
            raise ValueError("policy must have a predict(obs, deterministic=...) method")
        self.policy = policy
        self.deterministic = bool(deterministic)
        self.dt = positive_time(getattr(self.base, "dt", None), "env.unwrapped.dt")
        self.n_env_steps = 0
        #: forward differences retaken backward because the forward step left a hard bound of the state
        self.n_bound_retries = 0

    @property
    def time(self) -> float:
        """Present simulated time [s]."""
        return float(self.base.time)

    def _rewind(self, t: float, k: int | None) -> None:
        self.base.set_time(t)

    def _sample_index(self) -> int | None:
        k = getattr(self.base, "sample", None)
        return int(k) if isinstance(k, int | np.integer) else None

    def step_from(self, state: FloatArray, t: float, k: int | None) -> FloatArray:
        """The map applied to ``state`` at time ``t`` (sample ``k``); the environment is left at ``t + dt``."""
        self._rewind(t, k)
        self.base.set_state(state)
        obs = self.base.observe()
        action = self.policy.predict(obs, deterministic=self.deterministic)[0]
        self.base.step(action)
        self.n_env_steps += 1
        return np.asarray(self.base.get_state(), dtype=np.float64)

    def advance(self, h: FloatArray, scheme: str) -> tuple[FloatArray, FloatArray, FloatArray]:
        """From the present state: (state, next state, Jacobian of the map) by differences with steps ``h``.

        The environment is left on the nominal trajectory at the next sample.
        """
        t = self.time
        k = self._sample_index()
        x = np.asarray(self.base.get_state(), dtype=np.float64)
        n = x.size
        jac = np.empty((n, n))
        xx = x.copy()
        if scheme == "central":
            for j in range(n):
                xx[j] = x[j] + h[j]
                fp = self.step_from(xx, t, k)
                xx[j] = x[j] - h[j]
                fm = self.step_from(xx, t, k)
                xx[j] = x[j]
                jac[:, j] = (fp - fm) / (2.0 * h[j])
            x_next = self.step_from(x, t, k)
        else:
            signed = h.copy()
            for j in range(n):
                xx[j] = x[j] + h[j]
                try:
                    fp = self.step_from(xx, t, k)
                except (FloatingPointError, ValueError):
                    # the forward step crossed a hard bound of the state (a saturated command, a stop): the
                    # environment refused it, so take the backward difference of this column instead
                    xx[j] = x[j] - h[j]
                    fp = self.step_from(xx, t, k)
                    signed[j] = -h[j]
                    self.n_bound_retries += 1
                xx[j] = x[j]
                jac[:, j] = fp
            x_next = self.step_from(x, t, k)
            jac -= x_next[:, None]
            jac /= signed[None, :]
        return x, x_next, jac


def _steps(x: FloatArray, scales: FloatArray, rel: FloatArray) -> FloatArray:
    h = rel * scales
    return (x + h) - x


class _EnvDriver:
    """The reference path: the tangent frame advanced by the environment's finite-difference Jacobian."""

    def __init__(self, emap: EnvMap, q: FloatArray, scales: FloatArray, rel: FloatArray, fd_scheme: str,
                 qr_interval: int, names: tuple[str, ...] | None) -> None:
        self.emap = emap
        self.q = q
        self.scales = scales
        self.rel = rel
        self.scheme = fd_scheme
        self.qre = qr_interval
        self.phase = 0
        self.logdet = 0.0
        self.names = names
        self.counts = None

    @property
    def time(self) -> float:
        return self.emap.time

    @property
    def s(self) -> FloatArray:
        return np.asarray(self.emap.base.get_state(), dtype=np.float64)

    @property
    def env_steps(self) -> int:
        return self.emap.n_env_steps

    def run(self, n_samples: int, logs: FloatArray) -> None:
        dt = self.emap.dt
        for _ in range(n_samples):
            t = self.emap.time
            xs = self.s
            try:
                _, x_next, jac = self.emap.advance(_steps(xs, self.scales, self.rel), self.scheme)
            except FloatingPointError as exc:
                raise NonFiniteError("state", t, xs, self.names) from exc
            if not np.all(np.isfinite(x_next)):
                raise NonFiniteError("state", t + dt, x_next, self.names)
            if not np.all(np.isfinite(jac)):
                raise NonFiniteError("jacobian", t, xs, self.names)
            self.q = jac @ self.q
            self.logdet += float(np.linalg.slogdet(jac)[1])
            self.phase += 1
            if self.phase >= self.qre:
                self.phase = 0
                self.q = qr_update(self.q, logs, allow_zero=True)

    def flush(self, logs: FloatArray) -> None:
        if self.phase:
            self.phase = 0
            self.q = qr_update(self.q, logs, allow_zero=True)


def _private_copy_for(base: Any, k_end: int) -> Any:
    """A copy of ``base`` (same scenario realization, state and time) whose episode reaches sample ``k_end``."""
    work = copy.deepcopy(base)
    work.max_steps = max(int(work.max_steps), int(k_end))
    work.episode_seconds = work.max_steps * float(work.dt)
    return work


def sample_counts(opts: LoopOptions, dt: float) -> tuple[int, int, int]:
    """``(transient samples, accumulated samples, total samples)`` of a run at control period ``dt``."""
    n_tr = int(round(opts.t_transient / dt))
    if opts.t_final is None:
        return n_tr, MAX_STEPS_DEFAULT, n_tr + MAX_STEPS_DEFAULT
    n_total = int(round(opts.t_final / dt))
    n_acc = n_total - n_tr
    if n_acc < 1:
        raise ValueError(f"t_final - t_transient ({opts.t_final - opts.t_transient}) is shorter than one control "
                         f"period ({dt})")
    return n_tr, n_acc, n_total


@dataclass
class _LoopSetup:
    """What a run reads from the reset environment: the state's size and scales, the steps, the frame."""

    n: int
    kk: int
    scales: FloatArray
    rel: FloatArray
    q: FloatArray
    use_compiled: bool
    state_names: tuple[str, ...] | None


def _loop_setup(base: Any, opts: LoopOptions) -> _LoopSetup:
    from pneutele_gym.stability.loop.sampled_loop import fast_path_reason

    x = np.asarray(base.get_state(), dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"get_state() must return a 1-D array, got shape {x.shape}")
    n = x.size
    kk = n_exponents(opts.k, n)
    scales = np.asarray(base.state_scales(), dtype=np.float64).reshape(-1)
    if scales.shape != (n,) or not np.all(np.isfinite(scales) & (scales > 0)):
        raise ValueError(f"state_scales() must return {n} positive numbers, got {scales}")
    fd_step = opts.fd_step
    try:
        rel = np.array(fd_step, dtype=np.float64).reshape(-1) if np.ndim(fd_step) else np.full(n, float(fd_step))
    except (TypeError, ValueError):
        raise ValueError(f"fd_step must be a positive number or {n} positive numbers, got {fd_step!r}") from None
    if rel.shape != (n,) or not np.all(np.isfinite(rel) & (rel > 0)):
        raise ValueError(f"fd_step must be a positive number or {n} positive numbers, got {fd_step!r}")
    check_fd_steps(fd_step, rel, MIN_CLOSED_LOOP_STEP, CLOSED_LOOP_STEP_NOTE)
    q = initial_frame(n, kk, opts.q0)
    reason = fast_path_reason(base)
    if opts.backend == "auto":
        use_compiled = reason is None and opts.fd_scheme == "forward"
    else:
        use_compiled = opts.backend == "compiled"
        if use_compiled and reason is not None:
            raise ValueError(f"backend='compiled' cannot run this environment: {reason}; use backend='environment'")
    if use_compiled and opts.tangent == "directional" and not np.all(rel == rel[0]):
        raise ValueError("fd_step must be a single number for the directional tangent (its steps lie along the "
                         "frame's columns); per-entry steps need tangent='jacobian' or backend='environment'")
    names = getattr(base, "state_names", None)
    state_names = tuple(names) if isinstance(names, tuple | list) and len(names) == n else None
    return _LoopSetup(n, kk, scales, rel, q, use_compiled, state_names)


class LoopStepper:
    """The engine's :class:`~.engine.Stepper` for the sampled loop: a compiled :class:`~.sampled_loop.
    TangentRunner` or the reference :class:`_EnvDriver`, advanced ``units`` samples at a time."""

    def __init__(self, driver: Any, full_jac: bool, n: int, k: int, scales: FloatArray, max_call: int) -> None:
        self.driver = driver
        self.full_jac = full_jac
        self.n = n
        self.k = k
        self.scales = scales
        self.max_call = max_call

    def advance(self, units: int, logs: FloatArray) -> float:
        self.driver.run(units, logs)
        return 0.0

    def end_chunk(self, logs: FloatArray) -> float:
        # the trace check: ln|det J| of the full Jacobian; for a full directional frame the sum of its logs (not an
        # independent check); none for a partial frame
        self.driver.flush(logs)
        trace = self.driver.logdet if self.full_jac else (float(np.sum(logs)) if self.k == self.n else math.nan)
        self.driver.logdet = 0.0
        return trace

    def lognorm(self) -> float:
        return log_norm(np.asarray(self.driver.s, dtype=np.float64), self.scales)


#: Samples per engine call (the wall budget is checked between calls): compiled policy, Python policy or reference.
MAX_CALL_KERNEL = 500
MAX_CALL_PYTHON = 50


def _loop_stepper(emap: EnvMap, policy: Any, opts: LoopOptions, su: _LoopSetup, n_total: int
                  ) -> tuple[LoopStepper, EnvMap, bool]:
    """The stepper of the run (compiled or reference), the map it steps and whether it steps the caller's env."""
    from pneutele_gym.stability.loop.sampled_loop import TangentRunner

    base = emap.base
    driver: Any
    left_env = True
    if su.use_compiled:
        # the directional frame lives in units of state_scales(), the Jacobian one in raw coordinates
        driver = TangentRunner(base, policy, su.kk, su.q, su.scales, float(su.rel[0]), opts)
        if opts.tangent == "jacobian" and not np.all(su.rel == su.rel[0]):
            driver.h = 1.0
            driver.scales = np.ascontiguousarray(su.rel * su.scales)
        driver.warm()
        fast = opts.tangent == "directional" and driver.code != 0
    else:
        max_steps = getattr(base, "max_steps", None)
        k_start = int(round(emap.time / emap.dt))
        if isinstance(max_steps, int | np.integer) and k_start + n_total > max_steps:
            # the run may outlast the episode: step a private copy whose episode is long enough
            n_tr = int(round(opts.t_transient / emap.dt))
            k_end = k_start + n_total if opts.t_final is not None else k_start + n_tr + int(round(1e6 / emap.dt))
            emap = EnvMap(_private_copy_for(base, k_end), policy, opts.deterministic)
            left_env = False
        driver = _EnvDriver(emap, su.q, su.scales, su.rel, opts.fd_scheme, opts.qr_interval, su.state_names)
        fast = False
    full_jac = not su.use_compiled or opts.tangent == "jacobian"
    step = LoopStepper(driver, full_jac, su.n, su.kk, su.scales, MAX_CALL_KERNEL if fast else MAX_CALL_PYTHON)
    return step, emap, left_env


def _base_chunk(opts: LoopOptions, n_acc: int) -> int:
    if opts.sequential or opts.t_final is None:
        base_chunk = SEQUENTIAL_CHUNK_SAMPLES
        if opts.t_final is not None:
            base_chunk = max(1, min(base_chunk, n_acc // 64))
    else:
        base_chunk = max(1, -(-n_acc // opts.n_records))
    return -(-base_chunk // opts.qr_interval) * opts.qr_interval


def spectrum_once(env: Any, policy: Any, opts: LoopOptions) -> LyapunovResult:
    """One run of the sampled loop at the environment's own substep count (``resolve=False``)."""
    start = _time.perf_counter()
    emap = EnvMap(env, policy, opts.deterministic)
    n_tr, n_acc, n_total = sample_counts(opts, emap.dt)
    if not opts.reset and getattr(emap.base, "_real", True) is None:
        raise ValueError("reset=False needs an environment that has been reset (call env.reset() first)")
    if opts.reset:
        env.reset(seed=opts.seed)
    base = emap.base
    su = _loop_setup(base, opts)
    t_start = emap.time
    stepper, emap, left_env = _loop_stepper(emap, policy, opts, su, n_total)
    wall0 = _time.perf_counter()  # the budget starts once the kernels are compiled (or loaded from the cache)
    plan = RunPlan(k=su.kk, unit_time=emap.dt, base_units=_base_chunk(opts, n_acc), total_units=n_acc,
                   transient_units=n_tr, transient_call=stepper.max_call, wall_budget=opts.max_seconds, wall0=wall0,
                   exhausted=STOP_T_FINAL if opts.t_final is not None else STOP_MAX_STEPS)
    acc = SpectrumAccumulator(su.kk, resolution=opts.resolution, sequential=opts.sequential, kind="map",
                              units="1/s", n_state=su.n, settings=AccumulatorSettings(min_horizon=opts.min_horizon))
    cb = opts.callback
    report = None if cb is None else (lambda: cb(stepper.driver.time, acc.estimate()[0]))
    stop = engine_run(stepper, plan, acc, sequential=opts.sequential, callback=report, transient_message=(
        f"max_seconds = {opts.max_seconds} ran out during the transient (t_transient = {opts.t_transient})"))
    final = np.array(stepper.driver.s, dtype=np.float64)
    if su.use_compiled:
        left_env = _leave_env(base, stepper.driver.time, final)
    settings = _loop_settings(base, policy, opts, su, stepper, acc, t_start, n_tr, left_env)
    settings["compile_s"] = wall0 - start
    # the final frame, for naming a marginal result's neutral directions: the compiled directional tangent keeps it
    # in units of state_scales(), the Jacobian tangents in the state's own units
    if su.use_compiled:
        frame = stepper.driver.Q
        frame_scale = None if opts.tangent == "directional" else su.scales
    else:
        frame, frame_scale = stepper.driver.q, su.scales
    return finish(acc, stop, RunEnd(final, su.state_names, frame, frame_scale), settings=settings, wall0=start,
                  empty_message="the run accumulated nothing")


def _leave_env(base: Any, t_end: float, final: FloatArray) -> bool:
    """Leave the environment on the nominal trajectory, as the reference path does, if its episode reaches."""
    k_end = int(round(t_end / float(base.dt)))
    max_steps = getattr(base, "max_steps", None)
    if isinstance(max_steps, int | np.integer) and k_end <= max_steps:
        base.set_time(t_end)
        base.set_state(final)
        return True
    return False


def _loop_settings(base: Any, policy: Any, opts: LoopOptions, su: _LoopSetup, stepper: LoopStepper,
                   acc: SpectrumAccumulator, t_start: float, n_tr: int, left_env: bool) -> dict[str, Any]:
    driver = stepper.driver
    dt = float(base.dt)
    settings: dict[str, Any] = {
        "dt": dt, "t_start": t_start, "t_final": driver.time, "t_transient": n_tr * dt,
        "n_steps": int(round(acc.horizon / dt)), "qr_interval": opts.qr_interval,
        "backend": "compiled" if su.use_compiled else "environment", "env_steps": driver.env_steps,
        # the integrator's resolution: a long-horizon verdict can depend on it (docs/stability.md)
        "substeps": getattr(base, "substeps", None),
        "scenario": getattr(getattr(base, "scenario", None), "name", None),
        "policy": type(policy).__name__, "max_seconds": opts.max_seconds, "min_horizon": opts.min_horizon,
        "t_final_requested": opts.t_final, "environment_left_at_final_state": left_env,
        "fd_step": su.rel.tolist(),  # the relative steps used (x state_scales())
    }
    if su.use_compiled:
        counts = driver.counts
        h = float(su.rel[0])
        settings["tangent"] = opts.tangent
        settings["jacobian"] = (f"forward differences of the compiled step along the frame's {su.kk} columns, step "
                                f"{h:g} x state_scales()" if opts.tangent == "directional" else
                                f"forward differences (n columns) of the compiled step, steps {opts.fd_step} x "
                                "state_scales()")
        settings["kink_guard"] = opts.kink_guard
        settings["kink_samples"] = int(counts[0])
        settings["kink_backward"] = int(counts[1])
        settings["kink_central"] = int(counts[2])
        settings["policy_compiled"] = driver.code != 0
    else:
        settings["jacobian"] = (f"finite differences ({opts.fd_scheme}) of the environment step, steps "
                                f"{opts.fd_step} x state_scales()")
        settings["bound_backward"] = int(driver.emap.n_bound_retries)  # forward steps refused at a hard bound
    return settings


def closed_loop_spectrum(env: Any, policy: Any, *, options: LoopRequest | None = None,
                         **keywords: Any) -> LyapunovResult:
    """Lyapunov spectrum [1/s] of the sampled closed loop of ``env`` under ``policy``, with a decided verdict.

    By default the run is *sequential*: it goes on until the verdict on the largest exponent is decided at
    ``resolution`` (``"exponentially stable"``, ``"marginal"``, ``"chaotic"``, ``"unstable"``; see
    :mod:`pneutele_gym.stability.core.verdict`), or until a budget ends: ``t_final`` (the longest horizon) or
    ``max_seconds`` of wall time (counted after the kernels are compiled or loaded, and checked every few hundred
    samples); the result says which (``stop_reason``) and is ``"inconclusive"`` when nothing was decided.
    ``sequential=False`` runs exactly to ``t_final`` and judges once.

    By default the verdict is *resolution-checked* (:mod:`pneutele_gym.stability.loop.resolution`): the loop is
    rebuilt on the same initial state at an evaluator-chosen RK4 substep count (``substeps``, default
    :data:`~pneutele_gym.stability.loop.resolution.RESOLVED_SUBSTEPS`, never fewer than the environment needs),
    not the environment's own, and again at twice that count over the same horizon; the verdict is decisive only
    when both agree (same verdict, overlapping 95 % intervals for every exponent), else finer counts are tried
    within ``max_seconds`` and the run ends ``"inconclusive"`` with ``stop_reason = "resolution"``. The counts and
    their exponents are in ``res.resolutions``. ``resolve=False`` (a study tool) runs once at the environment's
    own count.

    Args:
        env: e.g. ``gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct")``. The run may
            be longer than the environment's episode: the evaluator keeps its own clock (compiled backend) or
            steps a private copy of the environment whose episode is long enough (environment backend).
        policy: anything with ``predict(obs, deterministic=True)`` (``SMCPolicy``, a loaded policy, a residual);
            the compiled backend calls it on a batch of observations, shape (B, 15), and needs (B, 1) actions.
        options: a :class:`~pneutele_gym.stability.loop.options.LoopRequest` (its defaults when ``None``).
        **keywords: shorthand for the fields of ``LoopRequest`` (``t_final``, ``k``, ``resolution``, ...).

    Returns:
        A :class:`~pneutele_gym.stability.core.record.LyapunovResult` (exponents, ``ci95``, ``verdict``,
        ``stop_reason``, ``horizon``, ``resolutions``); ``settings`` records the scenario time span, the steps,
        the backend, the substeps, the kink counts and the number of environment steps used. A direction the
        map annihilates (e.g. the last applied command when the policy does not observe it) has exponent ``-inf``.

    Raises:
        ValueError: bad arguments (each message names the argument), checked before anything runs.
        NonFiniteError: the state or the Jacobian became non-finite, or the simulation left the physical
            range (the environment's ``FloatingPointError``), with the time and state.
    """
    req = request_of(LoopRequest, options, keywords, "closed_loop_spectrum")
    opts = loop_options(req)
    sample_counts(opts, EnvMap(env, policy, opts.deterministic).dt)  # a horizon shorter than a period: refused now
    if not flag(req.resolve, "resolve"):
        return spectrum_once(env, policy, opts)
    from pneutele_gym.stability.loop.resolution import resolved_spectrum

    return resolved_spectrum(env, policy, opts, req.substeps, spectrum_once)
