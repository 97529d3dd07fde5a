"""Lyapunov spectrum of the sampled closed loop: the environment under a policy, as a map at the control period.

One environment step with ``action = policy.predict(obs, deterministic=True)[0]`` maps the full state
``s_k = env.unwrapped.get_state()`` (plant and controller states) to ``s_{k+1}``. The map is time-varying (the
operator moves), so its Jacobian at ``s_k`` is taken by scaled finite differences *at the same time*: the
environment is put back to sample ``k`` and to ``s_k + h_j e_j`` by ``set_state`` before each perturbed step.
The policy is treated as a black box (SMC, a stable-baselines3 model, a residual on top of SMC, anything
with ``predict``); exponents are in 1/s (per-step values divided by the period ``dt``).

Requirements on ``env.unwrapped``: ``get_state()``, ``set_state(state)``, ``observe()``, ``state_scales()``,
``time`` and ``dt``; to return to sample ``k`` it uses ``set_time(t)`` when the environment has it, else the
sample counter ``_k`` of :class:`pneutele_gym.envs.PneumaticTeleopEnv`.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability._common import (
    NonFiniteError,
    chunk_sizes,
    initial_frame,
    log_norm,
    n_exponents,
    nonnegative_time,
    positive_int,
    positive_time,
    qr_update,
)
from pneutele_gym.stability.result import LyapunovResult, assemble_result

FloatArray = npt.NDArray[np.float64]

#: Default finite-difference step relative to ``state_scales()``.
CLOSED_LOOP_FD_STEP = 1e-5


class EnvMap:
    """The sampled closed loop of an environment and a policy as a (time-varying) map of the full state.

    Args:
        env: a Gymnasium environment (possibly wrapped) whose ``unwrapped`` has the state-access methods.
        policy: any object with ``predict(obs, deterministic=True) -> (action, state)``.
        deterministic: passed to ``predict``.
    """

    def __init__(self, env: Any, policy: Any, deterministic: bool = True) -> None:
        self.base = env.unwrapped if hasattr(env, "unwrapped") else env
        for name in ("get_state", "set_state", "observe", "state_scales", "step"):
            if not callable(getattr(self.base, name, None)):
                raise ValueError(f"the environment must provide {name}() (see pneutele_gym.stability.closed_loop)")
        if not callable(getattr(policy, "predict", None)):
            raise ValueError("policy must have a predict(obs, deterministic=...) method")
        self.policy = policy
        self.deterministic = bool(deterministic)
        self.dt = positive_time(getattr(self.base, "dt", None), "env.unwrapped.dt")
        self.n_env_steps = 0

    @property
    def time(self) -> float:
        """Present simulated time [s]."""
        return float(self.base.time)

    def _rewind(self, t: float, k: int | None) -> None:
        setter = getattr(self.base, "set_time", None)
        if callable(setter):
            setter(t)
        elif k is not None:
            self.base._k = k
        else:
            raise ValueError("the environment cannot be returned to a sample time (no set_time(), no _k)")

    def _sample_index(self) -> int | None:
        k = getattr(self.base, "_k", None)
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
            for j in range(n):
                xx[j] = x[j] + h[j]
                fp = self.step_from(xx, t, k)
                xx[j] = x[j]
                jac[:, j] = fp
            x_next = self.step_from(x, t, k)
            jac -= x_next[:, None]
            jac /= h[None, :]
        return x, x_next, jac


def _steps(x: FloatArray, scales: FloatArray, rel: FloatArray) -> FloatArray:
    h = rel * scales
    return (x + h) - x


def closed_loop_spectrum(
    env: Any,
    policy: Any,
    *,
    t_final: float = 10.0,
    t_transient: float = 0.0,
    k: int | None = None,
    seed: int | None = 0,
    reset: bool = True,
    fd_step: Any = CLOSED_LOOP_FD_STEP,
    fd_scheme: str = "forward",
    qr_interval: int = 1,
    q0: Any = None,
    n_records: int = 200,
    n_batches: int = 20,
    tol: float | None = None,
    deterministic: bool = True,
    callback: Callable[[float, FloatArray], None] | None = None,
) -> LyapunovResult:
    """Lyapunov spectrum [1/s] of the sampled closed loop of ``env`` under ``policy``.

    Args:
        env: e.g. ``gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct")``; its
            episode must be at least ``t_final`` long if it is reset here.
        policy: anything with ``predict(obs, deterministic=True)`` (``SMCPolicy``, an SB3 model, a residual).
        t_final: simulated time of the run [s] (from the reset, or from the present state if ``reset=False``).
        t_transient: simulated time skipped at the start [s] (frame evolved, nothing accumulated).
        k: number of exponents (largest first); default all entries of ``get_state()``.
        seed: seed of the reset (``reset=True``).
        reset: reset the environment first; otherwise start from its present state and time.
        fd_step: finite-difference step relative to ``state_scales()`` (scalar or one per entry); entry j
            moves by ``fd_step_j * scale_j``. Observations are float32, so steps far below ~1e-6 of a scale
            are lost in rounding.
        fd_scheme: ``"forward"`` (n + 1 environment steps per sample, the default) or ``"central"`` (2n + 1).
        qr_interval: samples between re-orthonormalisations.
        q0, n_records, n_batches, tol: as in :func:`~pneutele_gym.stability.flow.lyapunov_spectrum`.
        deterministic: passed to ``policy.predict``.
        callback: called after every record as ``callback(time, running_exponents)`` (e.g. a progress bar).

    Returns:
        A :class:`~pneutele_gym.stability.result.LyapunovResult`; ``settings`` records the scenario time
        span, the steps and the number of environment steps used. A direction the map annihilates (e.g.
        the last applied command when the policy does not observe it) has exponent ``-inf``.

    Raises:
        ValueError: bad arguments or an environment without the state-access methods.
        NonFiniteError: the state or the Jacobian became non-finite, or the simulation left the physical
            range (the environment's ``FloatingPointError``), with the time and state.
    """
    wall0 = _time.perf_counter()
    emap = EnvMap(env, policy, deterministic)
    T = positive_time(t_final, "t_final")
    ttr = nonnegative_time(t_transient, "t_transient")
    if ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    if fd_scheme not in ("central", "forward"):
        raise ValueError(f"fd_scheme must be 'central' or 'forward', got {fd_scheme!r}")
    qre = positive_int(qr_interval, "qr_interval")
    n_records = positive_int(n_records, "n_records")
    n_batches = positive_int(n_batches, "n_batches", minimum=2)
    if tol is not None:
        tol = nonnegative_time(tol, "tol")
    if reset:
        env.reset(seed=seed)
    dt = emap.dt
    n_total = int(round(T / dt))
    n_tr = int(round(ttr / dt))
    n_acc = n_total - n_tr
    if n_acc < 1:
        raise ValueError(f"t_final - t_transient ({T - ttr}) is shorter than one control period ({dt})")
    x = np.asarray(emap.base.get_state(), dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"get_state() must return a 1-D array, got shape {x.shape}")
    n = x.size
    kk = n_exponents(k, n)
    scales = np.asarray(emap.base.state_scales(), dtype=np.float64).reshape(-1)
    if scales.shape != (n,) or not np.all(np.isfinite(scales) & (scales > 0)):
        raise ValueError(f"state_scales() must return {n} positive numbers, got {scales}")
    if np.ndim(fd_step):
        rel = np.array(fd_step, dtype=np.float64).reshape(-1)
    else:
        rel = np.full(n, float(fd_step))
    if rel.shape != (n,) or not np.all(np.isfinite(rel) & (rel > 0)):
        raise ValueError(f"fd_step must be a positive number or {n} positive numbers, got {fd_step!r}")
    q = initial_frame(n, kk, q0)
    t_start = emap.time
    names = getattr(emap.base, "state_names", None)
    state_names = tuple(names) if isinstance(names, tuple | list) and len(names) == n else None

    def one(logs: FloatArray | None, i: int) -> float:
        nonlocal q
        t = emap.time
        xs = np.asarray(emap.base.get_state(), dtype=np.float64)
        try:
            _, x_next, jac = emap.advance(_steps(xs, scales, rel), fd_scheme)
        except FloatingPointError as exc:
            raise NonFiniteError("state", t, xs, state_names) from exc
        if not np.all(np.isfinite(x_next)):
            raise NonFiniteError("state", t + dt, x_next, state_names)
        if not np.all(np.isfinite(jac)):
            raise NonFiniteError("jacobian", t, xs, state_names)
        q = jac @ q
        if (i + 1) % qre == 0:
            q = qr_update(q, logs if logs is not None else np.zeros(kk), allow_zero=True)
        return float(np.linalg.slogdet(jac)[1])

    for i in range(n_tr):
        one(None, i)
    if n_tr and n_tr % qre:
        q = qr_update(q, np.zeros(kk), allow_zero=True)
    sizes = [s * qre for s in chunk_sizes(-(-n_acc // qre), n_records)]
    sizes[-1] -= sum(sizes) - n_acc
    sizes = [s for s in sizes if s > 0]
    chunk_logs = np.zeros((len(sizes), kk))
    chunk_times = np.array([s * dt for s in sizes])
    chunk_lognorm = np.empty(len(sizes))
    logdet = 0.0
    for ci, size in enumerate(sizes):
        for i in range(size):
            logdet += one(chunk_logs[ci], i)
        if size % qre:
            q = qr_update(q, chunk_logs[ci], allow_zero=True)
        chunk_lognorm[ci] = log_norm(np.asarray(emap.base.get_state(), dtype=np.float64), scales)
        if callback is not None:
            callback(emap.time, chunk_logs[: ci + 1].sum(axis=0) / chunk_times[: ci + 1].sum())
    settings: dict[str, Any] = {
        "dt": dt,
        "t_start": t_start,
        "t_final": emap.time,
        "t_transient": n_tr * dt,
        "n_steps": n_acc,
        "qr_interval": qre,
        "jacobian": f"finite differences ({fd_scheme}) of the environment step, steps {fd_step} x state_scales()",
        "backend": "environment",
        "env_steps": emap.n_env_steps,
        "scenario": getattr(getattr(emap.base, "scenario", None), "name", None),
        "policy": type(policy).__name__,
    }
    return assemble_result(
        chunk_logs=chunk_logs,
        chunk_times=chunk_times,
        chunk_lognorm=chunk_lognorm,
        trace_integral=logdet if math.isfinite(logdet) else -math.inf,
        n_state=n,
        kind="map",
        units="1/s",
        final_state=np.asarray(emap.base.get_state(), dtype=np.float64),
        tol=tol,
        n_batches=n_batches,
        settings=settings,
        wall_time=_time.perf_counter() - wall0,
        state_names=state_names,
    )
