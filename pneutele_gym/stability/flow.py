"""Lyapunov spectrum of a continuous-time system dx/dt = f(x) (Benettin's algorithm with RK4 and QR).

The state and the tangent frame ``Q`` (n x k) are advanced together by the *same* classical RK4 stages: at
every stage the Jacobian is evaluated at that stage's state,

    k1 = f(x),               K1 = J(x) Q
    k2 = f(x + h/2 k1),      K2 = J(x + h/2 k1) (Q + h/2 K1)
    k3 = f(x + h/2 k2),      K3 = J(x + h/2 k2) (Q + h/2 K2)
    k4 = f(x + h k3),        K4 = J(x + h k3) (Q + h K3)
    x+ = x + h/6 (k1 + 2k2 + 2k3 + k4),   Q+ = Q + h/6 (K1 + 2K2 + 2K3 + K4),

so ``Q+`` is exactly the derivative of the RK4 map applied to ``Q`` (the tangent integration is the
linearisation of the state integration, never a Jacobian frozen over the step). Every ``qr_interval`` the
frame is re-orthonormalised by a Householder QR and ``ln R_ii`` are accumulated; exponent ``i`` is the
slope of the accumulated sum after an automatic warm-up (:mod:`.estimators`). The integral of
``trace J`` is accumulated with the same RK4 weights.

Two back ends: a numba kernel for compiled right-hand sides (a numba ``@njit`` function ``f(x) -> dx``, or a
:class:`~.backend.NumbaSystem` in the in-place form ``rhs(x, *args, out)``), and a numpy loop for any Python
callable. This module is the driver (options, transient, chunks, verdict); the pieces live beside it:
:mod:`.backend` (system type, choice of back end), :mod:`.options` (the options shared with iterated maps),
:mod:`.flow_kernel` (the compiled kernel), :mod:`.flow_numpy` (the numpy loop) and :mod:`.fixed_point` (the
closed-form tail on a fixed point).
"""

from __future__ import annotations

import time as _time
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability._common import (
    DEFAULT_MAX_SECONDS,
    MAX_STEPS_DEFAULT,
    NonFiniteError,
    chunk_sizes,
    log_norm,
    nonnegative_time,
    positive_time,
)
from pneutele_gym.stability.backend import STATUS, NumbaSystem, check_compiled, is_numba_function, resolve_backend
from pneutele_gym.stability.fixed_point import FixedPointTail
from pneutele_gym.stability.flow_kernel import FlowSteps, flow_chunk
from pneutele_gym.stability.flow_numpy import python_chunk
from pneutele_gym.stability.jacobians import CompiledSystem, fd_jacobian, fd_jacobian_inplace, fd_scratch
from pneutele_gym.stability.options import spectrum_options
from pneutele_gym.stability.result import (
    DEFAULT_RESOLUTION_FLOW,
    STOP_DECIDED,
    STOP_MAX_SECONDS,
    STOP_MAX_STEPS,
    STOP_T_FINAL,
    LyapunovResult,
    SpectrumAccumulator,
    roundoff_floor,
)

__all__ = ["NumbaSystem", "is_numba_function", "lyapunov_spectrum"]

FloatArray = npt.NDArray[np.float64]


def lyapunov_spectrum(
    f: Any,
    x0: Any,
    t_final: float | None = None,
    *,
    jacobian: Any = None,
    dt: float = 1e-2,
    k: int | None = None,
    qr_interval: float | None = None,
    t_transient: float = 0.0,
    q0: Any = None,
    scale: Any = None,
    fd_step: Any = None,
    fd_scheme: str = "central",
    fixed_point_tol: float | None = None,
    fixed_point_check: float | None = None,
    resolution: float | None = None,
    sequential: bool = True,
    max_seconds: float = DEFAULT_MAX_SECONDS,
    chunk_steps: int = 64,
    n_records: int = 2048,
    tol: float | None = None,
    n_batches: int | None = None,
    backend: str = "auto",
    max_steps: int = MAX_STEPS_DEFAULT,
    state_names: tuple[str, ...] | None = None,
) -> LyapunovResult:
    """Lyapunov spectrum of the flow ``dx/dt = f(x)`` by Benettin's method (RK4 + variational eq. + QR).

    The run integrates from ``t = 0``; the exponents are the rates after ``t_transient`` and an automatic
    warm-up (``res.warmup``, docs/stability.md) (during the
    transient the state and the tangent frame are evolved and re-orthonormalised, so that the frame aligns
    with the Oseledets directions, but nothing is accumulated). By default the run is *sequential*: it stops
    as soon as its verdict is decided at ``resolution`` (see :mod:`.result`), or when a budget ends:
    ``t_final`` (the longest horizon), ``max_seconds`` of wall time, or ``max_steps``; ``stop_reason`` says
    which. A run that ends on a budget before the verdict is decided is ``"inconclusive"``.

    Args:
        f: the right-hand side, ``f(x) -> dx/dt`` (float64 arrays of shape (n,)); a Python callable, a numba
            ``@njit`` function (fast back end), or a :class:`~.backend.NumbaSystem`. With ``jacobian="torch"``, a
            function of a torch tensor written with torch operations.
        x0: initial state, shape (n,).
        t_final: the longest end time of the run [s], > 0; ``None``: no limit but the budgets.
        jacobian: ``J(x) -> (n, n)`` supplied by the caller (analytic; numba or Python), ``"torch"`` for
            automatic differentiation, or ``None``/``"fd"`` for scaled finite differences.
        dt: RK4 step [s]; with ``t_final`` the step actually used divides ``t_final - t_transient`` into whole
            QR intervals.
        k: number of exponents (the largest ``k``); default all ``n``.
        qr_interval: time between re-orthonormalisations [s], rounded to a whole number of steps (default:
            every step). Keep ``(lambda_1 - lambda_k) * qr_interval`` below ~ 10 so the frame stays well
            conditioned.
        t_transient: time skipped at the start [s], ``0 <= t_transient < t_final``.
        q0: initial tangent frame (n x k); default a fixed-seed random orthonormal frame.
        scale: typical magnitude of each state entry, for finite differences and norms (default
            ``max(|x0|, 1)``); give it whenever entries differ by orders of magnitude.
        fd_step: relative finite-difference step, scalar or one per entry; entry ``j`` moves by
            ``fd_step_j * max(|x_j|, scale_j)`` (default ``eps^(1/3)`` central, ``sqrt(eps)`` forward).
        fd_scheme: ``"central"`` (2n evaluations per Jacobian) or ``"forward"`` (n, reusing the stage value).
        fixed_point_tol: if set, the state is tested every ``fixed_point_check`` seconds; once it moved by less
            than ``fixed_point_tol * scale_j`` in every entry since the last test, it is taken to sit on a fixed
            point: the Jacobian is evaluated there once and the tangent frame is carried on by the exact
            exponential of that Jacobian (QR every ~10 / spread of its real parts). This is the same
            variational equation with the state no longer moving; see docs/stability.md.
        fixed_point_check: time between fixed-point tests [s] (default 1000 QR intervals).
        resolution: the verdict's resolution [1/s] (default :data:`~.result.DEFAULT_RESOLUTION_FLOW`).
        sequential: stop as soon as the verdict is decided (default); False runs to ``t_final`` (or a budget)
            and takes a single look at the end.
        max_seconds: wall-clock budget [s] (default 60; ``math.inf`` for none).
        chunk_steps: RK4 steps in a base chunk (the unit of the standard error and of the budget checks);
            with a given ``t_final`` the chunk is shortened so that the run has at least 128 chunks.
        n_records: most chunks kept (>= 2, rounded up to even; adjacent chunks are merged beyond, so the
            running estimates ``times`` / ``running`` have between ``n_records / 2`` and ``n_records`` entries).
            A standard error needs at least 16 chunks: with fewer the verdict is "inconclusive".
        tol: old name of ``resolution`` (used when ``resolution`` is not given).
        n_batches: ignored (the standard error no longer uses fixed batches).
        backend: ``"auto"`` (numba when f is compiled), ``"numba"`` or ``"python"``.
        max_steps: ceiling on the number of RK4 steps (ValueError when ``t_final`` needs more; a run without
            ``t_final`` stops there with ``stop_reason = "max_steps"``).
        state_names: names of the state entries, used in error messages.

    Returns:
        A :class:`~pneutele_gym.stability.result.LyapunovResult` (exponents in 1/s, largest first).

    Raises:
        ValueError: wrong shapes (also of a compiled ``f``'s output), non-positive times, inconsistent options.
        NonFiniteError: the state or the Jacobian became non-finite (the message names time and state).
    """
    del n_batches
    wall0 = _time.perf_counter()
    T = None if t_final is None else positive_time(t_final, "t_final")
    h0 = positive_time(dt, "dt")
    ttr = nonnegative_time(t_transient, "t_transient")
    if T is not None and ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    if T is not None and h0 > T - ttr:
        raise ValueError(f"dt ({h0}) exceeds the accumulation time t_final - t_transient ({T - ttr})")
    opts = spectrum_options(x0=x0, k=k, n_records=n_records, chunk_steps=chunk_steps, max_steps=max_steps,
                            resolution=resolution, tol=tol, default_resolution=DEFAULT_RESOLUTION_FLOW,
                            max_seconds=max_seconds, sequential=sequential, fd_step=fd_step, fd_scheme=fd_scheme,
                            state_names=state_names, scale=scale, q0=q0)
    x, n, kk, sc, rel, q = opts.x, opts.n, opts.k, opts.scale, opts.rel_step, opts.q
    n_records, chunk_steps, max_steps = opts.n_records, opts.chunk_steps, opts.max_steps
    res_val, wall_budget = opts.resolution, opts.wall_budget
    fp_tol = None if fixed_point_tol is None else positive_time(fixed_point_tol, "fixed_point_tol")
    qi = h0 if qr_interval is None else positive_time(qr_interval, "qr_interval")
    steps_per_qr = max(1, int(round(qi / h0)))
    n_qr_acc: int | None
    if T is not None:
        n_acc_units = max(1, int(round((T - ttr) / (steps_per_qr * h0))))
        h = (T - ttr) / (n_acc_units * steps_per_qr)
        n_qr_acc = n_acc_units
    else:
        n_qr_acc = None
        h = h0
    qr_time = steps_per_qr * h
    n_qr_tr = int(round(ttr / qr_time))
    if n_qr_acc is not None:
        total_steps = (n_qr_acc + n_qr_tr) * steps_per_qr
        if total_steps > max_steps and fp_tol is None:
            raise ValueError(f"t_final / dt = {total_steps} steps exceeds max_steps = {max_steps}")
    base_units = max(1, -(-chunk_steps // steps_per_qr))
    if n_qr_acc is not None:
        base_units = max(1, min(base_units, n_qr_acc // 128))
    if fp_tol is not None:
        check_units = 1000 if fixed_point_check is None else max(
            1, int(round(positive_time(fixed_point_check, "fixed_point_check") / qr_time)))
    else:
        check_units = 0
    be, jlabel, fs, js = resolve_backend(f, jacobian, backend, sc, rel, fd_scheme)
    if be == "numba":
        check_compiled(fs, x)
    fx0 = np.asarray(fs(x))
    if fx0.shape != (n,):
        raise ValueError(f"f(x0) must return shape ({n},), got {fx0.shape}")
    if be == "python":
        j0 = np.asarray(js(x))
        if j0.shape != (n, n):
            raise ValueError(f"the Jacobian must return shape ({n}, {n}), got {j0.shape}")
    fd_mode = 0 if fd_scheme == "central" else 1
    system = CompiledSystem(fs.rhs, fs.args, fs.jac_args, sc, rel, fd_mode) if be == "numba" else None
    steps_done = 0

    def run(n_qr: int, logs: FloatArray, t_start: float) -> float:
        nonlocal x, q, steps_done
        if system is not None:
            bad = np.empty(n)
            st, step, tr = flow_chunk(system, js, x, q, FlowSteps(h, steps_per_qr, n_qr), logs, bad)
            bad_state: FloatArray | None = bad if st else None
        else:
            st, step, tr, x, q, bad_state = python_chunk(fs, js, x, q, h, steps_per_qr, n_qr, logs)
        steps_done += int(step)
        if st:
            assert bad_state is not None
            raise NonFiniteError(STATUS[int(st)], t_start + step * h, bad_state, state_names)
        return float(tr)

    def jac_at(xp: FloatArray) -> FloatArray:
        """The Jacobian at the fixed point: the run's own, but central if it is a difference quotient.

        A forward quotient at a kink (LuGre's |v| at v = 0) returns the one-sided derivative of whichever
        side the step points to; the central one returns the average of both sides (docs/stability.md).
        """
        if callable(js) and "finite differences" not in jlabel:
            return np.asarray(js(xp), dtype=np.float64)
        if be == "numba" and js is not None:
            jm = np.empty((n, n))
            js(xp, *fs.jac_args, jm)
            return jm
        if system is not None:
            jm = np.empty((n, n))
            fd_jacobian_inplace(system, xp, jm, fd_scratch(n))  # central: it reads no fd_mode
            return jm
        return fd_jacobian(fs, xp, sc, rel_step=rel, scheme="central")

    t_now = 0.0
    x_prev = x.copy()
    since_check = 0
    tail: FixedPointTail | None = None

    def advance(units: int, logs: FloatArray) -> float:
        """Advance ``units`` QR intervals (RK4, or the closed-form tail once on a fixed point)."""
        nonlocal t_now, x_prev, since_check, tail, q
        trace = 0.0
        left = units
        while left > 0:
            if tail is not None:
                q, tr = tail.advance(q, left, logs)
                trace += tr
                t_now += left * qr_time
                return trace
            m = left if check_units == 0 else min(left, check_units - since_check)
            if steps_done + m * steps_per_qr > max_steps:
                raise _StepCeiling
            trace += run(m, logs, t_now)
            t_now += m * qr_time
            left -= m
            if check_units:
                since_check += m
                if since_check >= check_units:
                    since_check = 0
                    moved = float(np.max(np.abs(x - x_prev) / sc))
                    x_prev = x.copy()
                    if fp_tol is not None and moved < fp_tol:
                        tail = FixedPointTail(jac_at(x), x, qr_time, state_names, t_now)
        return trace

    wall_limited = False
    for size in chunk_sizes(n_qr_tr, max(1, -(-n_qr_tr // base_units))) if n_qr_tr else []:
        try:
            advance(size, np.zeros(kk))
        except _StepCeiling:
            raise ValueError(f"the transient t_transient = {ttr} needs more than max_steps = {max_steps} steps"
                             ) from None
        if _time.perf_counter() - wall0 > wall_budget:
            raise ValueError(f"max_seconds = {max_seconds} ran out during the transient (t_transient = {ttr})")
    t_transient_used = t_now
    acc = SpectrumAccumulator(kk, resolution=res_val, sequential=sequential, kind="flow", units="1/s",
                              n_state=n, max_chunks=n_records, roundoff=roundoff_floor(n, qr_time))
    done_units = 0
    stop = STOP_T_FINAL
    while True:
        units = base_units * acc.chunk_factor
        if n_qr_acc is not None:
            units = min(units, n_qr_acc - done_units)
        logs = np.zeros(kk)
        try:
            trace = advance(units, logs)
        except _StepCeiling:
            stop = STOP_MAX_STEPS
            break
        done_units += units
        acc.add(logs, units * qr_time, log_norm(x, sc), trace)
        if sequential and acc.should_look() and acc.look().decided:
            stop = STOP_DECIDED
            break
        if n_qr_acc is not None and done_units >= n_qr_acc:
            stop = STOP_T_FINAL
            break
        if _time.perf_counter() - wall0 > wall_budget:
            stop = STOP_MAX_SECONDS
            wall_limited = True
            break
    if acc.n_chunks == 0:
        raise ValueError(f"max_steps = {max_steps} leaves no step to accumulate after the transient")
    settings: dict[str, Any] = {
        "dt": h,
        "t_final": t_now,
        "t_final_max": T,
        "t_transient": t_transient_used,
        "qr_interval": qr_time,
        "n_steps": steps_done,
        "jacobian": jlabel,
        "backend": be,
        "integrator": "classical RK4, tangent by the same stages",
        "fd_scheme": fd_scheme,
        "max_seconds": max_seconds,
        "wall_limited": wall_limited,
    }
    if tail is not None:
        settings.update(tail.info())
    return acc.result(stop_reason=stop, final_state=x, settings=settings, wall_time=_time.perf_counter() - wall0,
                      state_names=state_names, frame=q, scale=sc)


class _StepCeiling(Exception):
    """Internal: the next chunk would exceed ``max_steps``."""
