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

import dataclasses
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator
from pneutele_gym.stability.core.backend import STATUS, NumbaSystem, check_compiled, is_numba_function, resolve_backend
from pneutele_gym.stability.core.checks import nonnegative_time, positive_time
from pneutele_gym.stability.core.engine import RunEnd, RunPlan, StepLimit, finish
from pneutele_gym.stability.core.engine import run as engine_run
from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.frames import log_norm
from pneutele_gym.stability.core.jacobians import CompiledSystem, fd_jacobian, fd_jacobian_inplace, fd_scratch
from pneutele_gym.stability.core.options import (
    DEFAULT_MAX_SECONDS,
    MAX_STEPS_DEFAULT,
    SpectrumOptions,
    request_of,
    spectrum_options,
)
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import DEFAULT_RESOLUTION_FLOW, roundoff_floor
from pneutele_gym.stability.flows.fixed_point import FixedPointTail
from pneutele_gym.stability.flows.flow_kernel import FlowSteps, flow_chunk
from pneutele_gym.stability.flows.flow_numpy import python_chunk

__all__ = ["FlowRequest", "NumbaSystem", "is_numba_function", "lyapunov_spectrum"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FlowRequest:
    """The options of :func:`lyapunov_spectrum`, one field per keyword (the defaults are the front door's).

    Pass one as ``options=`` (``FlowRequest(dt=1e-3).replace(k=2)``), or give the same names as keywords, which
    are shorthand for the fields (applied over ``options`` when both are given).
    """

    #: RK4 step [s]; with ``t_final`` the step actually used divides ``t_final - t_transient`` into whole QR
    #: intervals.
    dt: float = 1e-2
    #: number of exponents (the largest ``k``); default all ``n``.
    k: int | None = None
    #: time between re-orthonormalisations [s], rounded to a whole number of steps (default: every step). Keep
    #: ``(lambda_1 - lambda_k) * qr_interval`` below ~ 10 so the frame stays well conditioned.
    qr_interval: float | None = None
    #: time skipped at the start [s], ``0 <= t_transient < t_final``.
    t_transient: float = 0.0
    #: initial tangent frame (n x k); default a fixed-seed random orthonormal frame.
    q0: Any = None
    #: typical magnitude of each state entry, for finite differences and norms (default ``max(|x0|, 1)``); give
    #: it whenever entries differ by orders of magnitude.
    scale: Any = None
    #: relative finite-difference step, scalar or one per entry; entry ``j`` moves by
    #: ``fd_step_j * max(|x_j|, scale_j)`` (default ``eps^(1/3)`` central, ``sqrt(eps)`` forward).
    fd_step: Any = None
    #: ``"central"`` (2n evaluations per Jacobian) or ``"forward"`` (n, reusing the stage value).
    fd_scheme: str = "central"
    #: if set, the state is tested every ``fixed_point_check`` seconds; once it moved by less than
    #: ``fixed_point_tol * scale_j`` in every entry since the last test, it is taken to sit on a fixed point: the
    #: Jacobian is evaluated there once and the tangent frame is carried on by the exact exponential of that
    #: Jacobian (QR every ~10 / spread of its real parts). This is the same variational equation with the state
    #: no longer moving; see docs/stability.md.
    fixed_point_tol: float | None = None
    #: time between fixed-point tests [s] (default 1000 QR intervals).
    fixed_point_check: float | None = None
    #: the verdict's resolution [1/s] (default :data:`~.verdict.DEFAULT_RESOLUTION_FLOW`).
    resolution: float | None = None
    #: stop as soon as the verdict is decided (default); False runs to ``t_final`` (or a budget) and takes a
    #: single look at the end.
    sequential: bool = True
    #: wall-clock budget [s] (default 60; ``math.inf`` for none).
    max_seconds: float = DEFAULT_MAX_SECONDS
    #: RK4 steps in a base chunk (the unit of the standard error and of the budget checks); with a given
    #: ``t_final`` the chunk is shortened so that the run has at least 128 chunks.
    chunk_steps: int = 64
    #: most chunks kept (>= 2, rounded up to even; adjacent chunks are merged beyond, so the running estimates
    #: ``times`` / ``running`` have between ``n_records / 2`` and ``n_records`` entries). A standard error needs
    #: at least 16 chunks: with fewer the verdict is "inconclusive".
    n_records: int = 2048
    #: old name of ``resolution`` (used when ``resolution`` is not given).
    tol: float | None = None
    #: ignored (the standard error no longer uses fixed batches).
    n_batches: int | None = None
    #: ``"auto"`` (numba when f is compiled), ``"numba"`` or ``"python"``.
    backend: str = "auto"
    #: ceiling on the number of RK4 steps (ValueError when ``t_final`` needs more; a run without ``t_final`` stops
    #: there with ``stop_reason = "max_steps"``).
    max_steps: int = MAX_STEPS_DEFAULT
    #: names of the state entries, used in error messages.
    state_names: tuple[str, ...] | None = None

    def replace(self, **changes: Any) -> FlowRequest:
        return dataclasses.replace(self, **changes)


def lyapunov_spectrum(f: Any, x0: Any, t_final: float | None = None, *, jacobian: Any = None,
                      options: FlowRequest | None = None, **keywords: Any) -> LyapunovResult:
    """Lyapunov spectrum of the flow ``dx/dt = f(x)`` by Benettin's method (RK4 + variational eq. + QR).

    The run integrates from ``t = 0``; the exponents are the rates after ``t_transient`` and an automatic
    warm-up (``res.warmup``, docs/stability.md) (during the transient the state and the tangent frame are
    evolved and re-orthonormalised, so that the frame aligns with the Oseledets directions, but nothing is
    accumulated). By default the run is *sequential*: it stops as soon as its verdict is decided at
    ``resolution`` (see :mod:`.verdict`), or when a budget ends: ``t_final`` (the longest horizon),
    ``max_seconds`` of wall time, or ``max_steps``; ``stop_reason`` says which. A run that ends on a budget
    before the verdict is decided is ``"inconclusive"``.

    Args:
        f: the right-hand side, ``f(x) -> dx/dt`` (float64 arrays of shape (n,)); a Python callable, a numba
            ``@njit`` function (fast back end), or a :class:`~.backend.NumbaSystem`. With ``jacobian="torch"``,
            a function of a torch tensor written with torch operations.
        x0: initial state, shape (n,).
        t_final: the longest end time of the run [s], > 0; ``None``: no limit but the budgets.
        jacobian: ``J(x) -> (n, n)`` supplied by the caller (analytic; numba or Python), ``"torch"`` for
            automatic differentiation, or ``None``/``"fd"`` for scaled finite differences.
        options: a :class:`FlowRequest` (its defaults when ``None``).
        **keywords: shorthand for the fields of :class:`FlowRequest` (``dt``, ``k``, ``t_transient``, ...).

    Returns:
        A :class:`~pneutele_gym.stability.core.record.LyapunovResult` (exponents in 1/s, largest first).

    Raises:
        ValueError: wrong shapes (also of a compiled ``f``'s output), non-positive times, inconsistent options.
        NonFiniteError: the state or the Jacobian became non-finite (the message names time and state).
    """
    req = request_of(FlowRequest, options, keywords, "lyapunov_spectrum")
    start = _time.perf_counter()
    T, h0, ttr = _flow_times(t_final, req)
    opts = spectrum_options(req, x0, DEFAULT_RESOLUTION_FLOW)
    fp_tol = None if req.fixed_point_tol is None else positive_time(req.fixed_point_tol, "fixed_point_tol")
    grid = _flow_grid(opts, T, h0, ttr, req.qr_interval, fp_tol, req.fixed_point_check)
    stepper = _FlowStepper(f, jacobian, req.backend, opts, grid, fp_tol, req.fd_scheme, req.state_names)
    stepper.warm()
    wall0 = _time.perf_counter()  # the budget starts once the kernel is compiled
    plan = RunPlan(k=opts.k, unit_time=grid.qr_time, base_units=grid.base_units, total_units=grid.n_qr_acc,
                   transient_units=grid.n_qr_tr, transient_call=grid.base_units, wall_budget=opts.wall_budget,
                   wall0=wall0)
    acc = SpectrumAccumulator(opts.k, resolution=opts.resolution, sequential=bool(req.sequential), kind="flow",
                              units="1/s", n_state=opts.n,
                              settings=AccumulatorSettings(max_chunks=opts.n_records,
                                                           roundoff=roundoff_floor(opts.n, grid.qr_time)))
    try:
        stop = engine_run(stepper, plan, acc, sequential=bool(req.sequential), transient_message=(
            f"max_seconds = {req.max_seconds} ran out during the transient (t_transient = {ttr})"))
    except StepLimit:
        raise ValueError(f"the transient t_transient = {ttr} needs more than max_steps = {opts.max_steps} steps"
                         ) from None
    settings = dict(stepper.settings(), t_final_max=T, fd_scheme=req.fd_scheme, max_seconds=req.max_seconds,
                    compile_s=wall0 - start)
    return finish(acc, stop, RunEnd(stepper.x, req.state_names, stepper.q, stepper.sc), settings=settings,
                  wall0=start,
                  empty_message=f"max_steps = {opts.max_steps} leaves no step to accumulate after the transient")


def _flow_times(t_final: Any, req: FlowRequest) -> tuple[float | None, float, float]:
    """The validated ``(t_final, dt, t_transient)`` of a flow run."""
    T = None if t_final is None else positive_time(t_final, "t_final")
    h0 = positive_time(req.dt, "dt")
    ttr = nonnegative_time(req.t_transient, "t_transient")
    if T is not None and ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    if T is not None and h0 > T - ttr:
        raise ValueError(f"dt ({h0}) exceeds the accumulation time t_final - t_transient ({T - ttr})")
    return T, h0, ttr


@dataclass(frozen=True)
class _FlowGrid:
    """The time grid of a flow run: RK4 step, QR interval, units of the transient, of the run and of a record."""

    h: float
    steps_per_qr: int
    qr_time: float
    n_qr_tr: int
    n_qr_acc: int | None
    base_units: int
    check_units: int


def _flow_grid(opts: SpectrumOptions, T: float | None, h0: float, ttr: float, qr_interval: Any,
               fp_tol: float | None, fixed_point_check: Any) -> _FlowGrid:
    qi = h0 if qr_interval is None else positive_time(qr_interval, "qr_interval")
    steps_per_qr = max(1, int(round(qi / h0)))
    n_qr_acc: int | None = None
    h = h0
    if T is not None:
        n_qr_acc = max(1, int(round((T - ttr) / (steps_per_qr * h0))))
        h = (T - ttr) / (n_qr_acc * steps_per_qr)
    qr_time = steps_per_qr * h
    n_qr_tr = int(round(ttr / qr_time))
    if n_qr_acc is not None:
        total_steps = (n_qr_acc + n_qr_tr) * steps_per_qr
        if total_steps > opts.max_steps and fp_tol is None:
            raise ValueError(f"t_final / dt = {total_steps} steps exceeds max_steps = {opts.max_steps}")
    base_units = max(1, -(-opts.chunk_steps // steps_per_qr))
    if n_qr_acc is not None:
        base_units = max(1, min(base_units, n_qr_acc // 128))
    check_units = 0
    if fp_tol is not None:
        check_units = 1000 if fixed_point_check is None else max(
            1, int(round(positive_time(fixed_point_check, "fixed_point_check") / qr_time)))
    return _FlowGrid(h, steps_per_qr, qr_time, n_qr_tr, n_qr_acc, base_units, check_units)


#: RK4 steps per engine call (the wall budget is checked between calls): compiled and Python right-hand sides.
MAX_CALL_STEPS_NUMBA = 1 << 17
MAX_CALL_STEPS_PYTHON = 1 << 10


class _FlowStepper:
    """The engine's stepper of a flow: RK4 with the tangent frame by the same stages, QR intervals as units, the
    closed-form tail once the state sits on a fixed point."""

    def __init__(self, f: Any, jacobian: Any, backend: str, opts: SpectrumOptions, grid: _FlowGrid,
                 fp_tol: float | None, fd_scheme: str, state_names: tuple[str, ...] | None) -> None:
        self.x, self.q, self.sc, self.n = opts.x, opts.q, opts.scale, opts.n
        self.grid, self.fp_tol, self.max_steps, self.names = grid, fp_tol, opts.max_steps, state_names
        be, jlabel, fs, js = resolve_backend(f, jacobian, backend, opts.scale, opts.rel_step, fd_scheme)
        if be == "numba":
            check_compiled(fs, self.x)
        fx0 = np.asarray(fs(self.x))
        if fx0.shape != (self.n,):
            raise ValueError(f"f(x0) must return shape ({self.n},), got {fx0.shape}")
        if be == "python":
            j0 = np.asarray(js(self.x))
            if j0.shape != (self.n, self.n):
                raise ValueError(f"the Jacobian must return shape ({self.n}, {self.n}), got {j0.shape}")
        self.be, self.jlabel, self.fs, self.js = be, jlabel, fs, js
        self.rel = opts.rel_step
        self.system = (CompiledSystem(fs.rhs, fs.args, fs.jac_args, opts.scale, opts.rel_step,
                                      0 if fd_scheme == "central" else 1) if be == "numba" else None)
        per = MAX_CALL_STEPS_NUMBA if self.system is not None else MAX_CALL_STEPS_PYTHON
        self.max_call = max(1, per // grid.steps_per_qr)
        self.steps_done = 0
        self.t_now = 0.0
        self.x_prev = self.x.copy()
        self.since_check = 0
        self.tail: FixedPointTail | None = None

    def warm(self) -> None:
        """Compile the kernel (zero QR intervals on copies), so a wall budget started after it excludes that."""
        if self.system is not None:
            g = self.grid
            flow_chunk(self.system, self.js, self.x.copy(), self.q.copy(), FlowSteps(g.h, g.steps_per_qr, 0),
                       np.zeros(self.q.shape[1]), np.empty(self.n))

    def _run(self, n_qr: int, logs: FloatArray) -> float:
        g = self.grid
        if self.system is not None:
            bad = np.empty(self.n)
            st, step, tr = flow_chunk(self.system, self.js, self.x, self.q, FlowSteps(g.h, g.steps_per_qr, n_qr),
                                      logs, bad)
            bad_state: FloatArray | None = bad if st else None
        else:
            st, step, tr, self.x, self.q, bad_state = python_chunk(self.fs, self.js, self.x, self.q, g.h,
                                                                   g.steps_per_qr, n_qr, logs)
        self.steps_done += int(step)
        if st:
            assert bad_state is not None
            raise NonFiniteError(STATUS[int(st)], self.t_now + step * g.h, bad_state, self.names)
        return float(tr)

    def _jac_at(self, xp: FloatArray) -> FloatArray:
        """The Jacobian at the fixed point: the run's own, but central if it is a difference quotient.

        A forward quotient at a kink (LuGre's |v| at v = 0) returns the one-sided derivative of whichever
        side the step points to; the central one returns the average of both sides (docs/stability.md).
        """
        n, js = self.n, self.js
        if callable(js) and "finite differences" not in self.jlabel:
            return np.asarray(js(xp), dtype=np.float64)
        jm = np.empty((n, n))
        if self.be == "numba" and js is not None:
            js(xp, *self.fs.jac_args, jm)
            return jm
        if self.system is not None:
            fd_jacobian_inplace(self.system, xp, jm, fd_scratch(n))  # central: it reads no fd_mode
            return jm
        return fd_jacobian(self.fs, xp, self.sc, rel_step=self.rel, scheme="central")

    def advance(self, units: int, logs: FloatArray) -> float:
        """Advance ``units`` QR intervals (RK4, or the closed-form tail once on a fixed point)."""
        g = self.grid
        trace = 0.0
        left = units
        while left > 0:
            if self.tail is not None:
                self.q, tr = self.tail.advance(self.q, left, logs)
                self.t_now += left * g.qr_time
                return trace + tr
            m = left if g.check_units == 0 else min(left, g.check_units - self.since_check)
            if self.steps_done + m * g.steps_per_qr > self.max_steps:
                raise StepLimit
            trace += self._run(m, logs)
            self.t_now += m * g.qr_time
            left -= m
            if g.check_units:
                self._check_fixed_point(m)
        return trace

    def _check_fixed_point(self, m: int) -> None:
        self.since_check += m
        if self.since_check < self.grid.check_units:
            return
        self.since_check = 0
        moved = float(np.max(np.abs(self.x - self.x_prev) / self.sc))
        self.x_prev = self.x.copy()
        if self.fp_tol is not None and moved < self.fp_tol:
            self.tail = FixedPointTail(self._jac_at(self.x), self.x, self.grid.qr_time, self.names, self.t_now)

    def end_chunk(self, logs: FloatArray) -> float:
        return 0.0

    def lognorm(self) -> float:
        return log_norm(self.x, self.sc)

    def settings(self) -> dict[str, Any]:
        """What the result records of the grid, the Jacobian, the back end and the fixed-point tail."""
        g = self.grid
        out: dict[str, Any] = {
            "dt": g.h, "t_final": self.t_now, "t_transient": g.n_qr_tr * g.qr_time, "qr_interval": g.qr_time,
            "n_steps": self.steps_done, "jacobian": self.jlabel, "backend": self.be,
            "integrator": "classical RK4, tangent by the same stages",
            # the relative difference steps used (x max(|x|, scale)); None with an analytic Jacobian
            "fd_step": self.rel.tolist() if self.jlabel.startswith("finite") else None,
        }
        if self.tail is not None:
            out.update(self.tail.info())
        return out
