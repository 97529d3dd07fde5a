"""Lyapunov spectrum of a map x_{k+1} = F(x_k) (Benettin's algorithm with QR re-orthonormalisation).

The tangent frame is advanced with the Jacobian at the state the map is applied to,
``Q_{k+1} = DF(x_k) Q_k``, re-orthonormalised every ``qr_interval`` iterations; exponent ``i`` is the
accumulated ``ln R_ii`` per iteration, or per unit time if the map has a period ``dt``.
The analogue of the trace check is the mean of ``ln |det DF|``, which equals the sum of all exponents.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator
from pneutele_gym.stability.core.backend import STATUS, check_compiled, resolve_backend
from pneutele_gym.stability.core.checks import positive_int, positive_time
from pneutele_gym.stability.core.engine import RunEnd, RunPlan, finish
from pneutele_gym.stability.core.engine import run as engine_run
from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.frames import log_norm, qr_update
from pneutele_gym.stability.core.jacobians import CompiledSystem, FDScratch, fd_jacobian_inplace, gram_schmidt_inplace
from pneutele_gym.stability.core.options import (
    DEFAULT_MAX_SECONDS,
    MAX_STEPS_DEFAULT,
    SpectrumOptions,
    check_fd_scheme,
    request_of,
    spectrum_options,
)
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import DEFAULT_RESOLUTION_MAP, STOP_MAX_STEPS, STOP_T_FINAL, roundoff_floor

FloatArray = npt.NDArray[np.float64]


@njit(cache=False)  # takes functions as arguments: see NO_CACHE_NOTE in jacobians.py
def _map_chunk(system, jac, x, q, n_iter, qr_every, logs, bad):
    """``n_iter`` iterations in place (QR every ``qr_every``); returns (status, iteration, sum ln|det DF|).

    ``system`` is a :class:`~.jacobians.CompiledSystem` whose ``rhs`` is the map ``F(x, *rargs, out)``;
    ``jac`` its analytic Jacobian ``jac(x, *system.jargs, out)`` or ``None`` (central differences). ``x`` (n,)
    and the frame ``q`` (n, k) advance in place; ln R_ii are added to ``logs`` (k,); on a non-zero status
    ``bad`` (n,) holds the offending state.
    """
    n = x.shape[0]
    k = q.shape[1]
    fmap = system.rhs
    fargs = system.rargs
    jm = np.empty((n, n))
    xn = np.empty(n)
    qn2 = np.empty((n, k))
    work = FDScratch(np.empty(n), np.empty(n), np.empty(n))
    gs_work = np.empty(k)
    logdet = 0.0
    for it in range(n_iter):
        if jac is None:
            fd_jacobian_inplace(system, x, jm, work)
        else:
            jac(x, *system.jargs, jm)
        for i in range(n):
            for j in range(n):
                if not np.isfinite(jm[i, j]):
                    bad[:] = x
                    return 2, it, logdet
        fmap(x, *fargs, xn)
        for i in range(n):
            if not np.isfinite(xn[i]):
                bad[:] = x
                return 1, it, logdet
        sgn, ld = np.linalg.slogdet(jm)
        logdet += ld
        for i in range(n):
            for c in range(k):
                s = 0.0
                for j in range(n):
                    s += jm[i, j] * q[j, c]
                qn2[i, c] = s
        for i in range(n):
            x[i] = xn[i]
            for c in range(k):
                q[i, c] = qn2[i, c]
        if (it + 1) % qr_every == 0 or it == n_iter - 1:
            if not gram_schmidt_inplace(q, logs, gs_work):
                bad[:] = x
                return 3, it, logdet
    return 0, n_iter, logdet


def _python_map_chunk(
    fmap: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    q: FloatArray,
    n_iter: int,
    qr_every: int,
    logs: FloatArray,
) -> tuple[int, int, float, FloatArray, FloatArray]:
    n = x.size
    logdet = 0.0
    for it in range(n_iter):
        jm = np.asarray(jac(x), dtype=np.float64)
        if jm.shape != (n, n):
            raise ValueError(f"the Jacobian must have shape ({n}, {n}), got {jm.shape}")
        if not np.all(np.isfinite(jm)):
            return 2, it, logdet, x, q
        xn = np.asarray(fmap(x), dtype=np.float64)
        if xn.shape != (n,):
            raise ValueError(f"F(x) must return shape ({n},), got {xn.shape}")
        if not np.all(np.isfinite(xn)):
            return 1, it, logdet, x, q
        logdet += float(np.linalg.slogdet(jm)[1])
        q = jm @ q
        x = xn
        if (it + 1) % qr_every == 0 or it == n_iter - 1:
            try:
                q = qr_update(q, logs, allow_zero=True)
            except (FloatingPointError, np.linalg.LinAlgError):
                return 3, it, logdet, x, q
    return 0, n_iter, logdet, x, q



@dataclass(frozen=True)
class MapRequest:
    """The options of :func:`lyapunov_spectrum_map`, one field per keyword (the defaults are the front door's).

    Pass one as ``options=``, or give the same names as keywords, which are shorthand for the fields (applied
    over ``options`` when both are given). Fields without a note here mean what they mean for a flow
    (:class:`~pneutele_gym.stability.flows.flow.FlowRequest`).
    """

    #: time per iteration; exponents are then in 1/(unit of dt), else per iteration.
    dt: float | None = None
    #: number of exponents (largest first); default all.
    k: int | None = None
    #: iterations between re-orthonormalisations.
    qr_interval: int = 1
    #: iterations skipped first (frame evolved and orthonormalised, nothing accumulated).
    n_transient: int = 0
    q0: Any = None
    scale: Any = None
    fd_step: float | None = None
    fd_scheme: str = "central"
    #: the verdict's resolution in the exponents' units (default 0.01 per iteration, i.e. ``0.01 / dt`` with
    #: ``dt``).
    resolution: float | None = None
    sequential: bool = True
    max_seconds: float = DEFAULT_MAX_SECONDS
    #: iterations in a base chunk (rounded up to whole QR intervals; with a given ``n_steps`` shortened so that
    #: the run has at least 128 chunks).
    chunk_steps: int = 1024
    n_records: int = 2048
    tol: float | None = None
    n_batches: int | None = None
    backend: str = "auto"
    max_steps: int = MAX_STEPS_DEFAULT
    state_names: tuple[str, ...] | None = None

    def replace(self, **changes: Any) -> MapRequest:
        return dataclasses.replace(self, **changes)


def lyapunov_spectrum_map(F: Any, x0: Any, n_steps: int | None = None, *, jacobian: Any = None,
                          options: MapRequest | None = None, **keywords: Any) -> LyapunovResult:
    """Lyapunov spectrum of the map ``x_{k+1} = F(x_k)`` by Benettin's method with QR.

    Args:
        F: the map, ``F(x) -> x_next`` (float64 arrays of shape (n,)); a Python callable, a numba function
            or a :class:`~pneutele_gym.stability.core.backend.NumbaSystem` (in place, ``F(x, *args, out)``); with
            ``jacobian="torch"``, a function of a torch tensor.
        x0: initial state, shape (n,).
        n_steps: the most iterations accumulated (after the transient), >= 1; ``None``: no limit but the
            budgets. By default the run stops as soon as its verdict is decided (``sequential``).
        jacobian: ``DF(x) -> (n, n)`` (analytic), ``"torch"``, or ``None``/``"fd"`` (scaled differences).
        options: a :class:`MapRequest` (its defaults when ``None``).
        **keywords: shorthand for the fields of :class:`MapRequest` (``dt``, ``k``, ``n_transient``, ...).

    Returns:
        A :class:`~pneutele_gym.stability.core.record.LyapunovResult`.
    """
    req = request_of(MapRequest, options, keywords, "lyapunov_spectrum_map")
    start = _time.perf_counter()
    ns = None if n_steps is None else positive_int(n_steps, "n_steps")
    ntr = positive_int(req.n_transient, "n_transient", minimum=0)
    qre = positive_int(req.qr_interval, "qr_interval")
    period = 1.0 if req.dt is None else positive_time(req.dt, "dt")
    check_fd_scheme(req.fd_scheme)  # named before the state's checks, as it always was
    opts = spectrum_options(req, x0, DEFAULT_RESOLUTION_MAP / period)
    if ns is not None and ns + ntr > opts.max_steps:
        raise ValueError(f"n_steps + n_transient = {ns + ntr} exceeds max_steps = {opts.max_steps}")
    if ntr > opts.max_steps:
        raise ValueError(f"n_transient = {ntr} exceeds max_steps = {opts.max_steps}")
    stepper = _MapStepper(F, jacobian, req.backend, opts, req.fd_scheme, qre, period, req.state_names)
    stepper.warm()
    wall0 = _time.perf_counter()  # the budget starts once the kernel is compiled
    acc = SpectrumAccumulator(opts.k, resolution=opts.resolution, sequential=bool(req.sequential), kind="map",
                              units="1/step" if req.dt is None else "1/s", n_state=opts.n,
                              settings=AccumulatorSettings(max_chunks=opts.n_records,
                                                           roundoff=roundoff_floor(opts.n, qre * period)))
    stop = engine_run(stepper, _map_plan(opts, ns, ntr, qre, period, wall0), acc, sequential=bool(req.sequential),
                      transient_message=f"max_seconds = {req.max_seconds} ran out during the transient "
                                        f"(n_transient = {ntr})")
    settings: dict[str, Any] = {
        "dt": period if req.dt is not None else None, "n_steps": stepper.it_now - ntr, "n_steps_max": ns,
        "n_transient": ntr, "qr_interval": qre, "jacobian": stepper.jlabel, "backend": stepper.be,
        "max_seconds": req.max_seconds, "compile_s": wall0 - start,
        # the relative difference steps used (x max(|x|, scale)); None with an analytic Jacobian
        "fd_step": opts.rel_step.tolist() if stepper.jlabel.startswith("finite") else None,
    }
    return finish(acc, stop, RunEnd(stepper.x, req.state_names, stepper.q, stepper.sc), settings=settings,
                  wall0=start,
                  empty_message=f"max_steps = {opts.max_steps} leaves no iteration to accumulate after the transient")


def _map_plan(opts: SpectrumOptions, ns: int | None, ntr: int, qre: int, period: float, wall0: float) -> RunPlan:
    """The engine's plan of a map run: records of whole QR intervals, so that every record ends with a QR (the
    last one may be shorter)."""
    base = max(1, -(-opts.chunk_steps // qre))
    if ns is not None:
        base = max(1, min(base, -(-ns // qre) // 128))
    return RunPlan(k=opts.k, unit_time=period, base_units=base * qre,
                   total_units=ns if ns is not None else opts.max_steps - ntr, transient_units=ntr,
                   transient_call=base * qre, wall_budget=opts.wall_budget, wall0=wall0,
                   exhausted=STOP_T_FINAL if ns is not None else STOP_MAX_STEPS)


#: Iterations per engine call (the wall budget is checked between calls): compiled and Python maps.
MAX_CALL_NUMBA = 1 << 18
MAX_CALL_PYTHON = 1 << 12


class _MapStepper:
    """The engine's stepper of an iterated map: iterations as units, a QR every ``qr_interval`` of them (the phase
    carried across calls) and at the end of every record."""

    def __init__(self, F: Any, jacobian: Any, backend: str, opts: SpectrumOptions, fd_scheme: str, qre: int,
                 period: float, state_names: tuple[str, ...] | None) -> None:
        self.x, self.q, self.n, self.names = opts.x, opts.q, opts.n, state_names
        self.qre, self.period = qre, period
        # the compiled map kernel computes central differences only: other schemes run on the numpy loop
        be, jlabel, fs, js = resolve_backend(F, jacobian, backend, opts.scale, opts.rel_step, fd_scheme, name="F",
                                             kernel_schemes=("central",))
        self.be, self.jlabel, self.fs, self.js = be, jlabel, fs, js
        self.system = fs if be == "numba" else None
        if self.system is not None:
            check_compiled(self.system, self.x, name="F")
            self.compiled = CompiledSystem(self.system.rhs, self.system.args, self.system.jac_args, opts.scale,
                                           opts.rel_step, 0)
        x1 = np.asarray(fs(self.x))
        if x1.shape != (self.n,):
            raise ValueError(f"F(x0) must return shape ({self.n},), got {x1.shape}")
        per = MAX_CALL_NUMBA if self.system is not None else MAX_CALL_PYTHON
        self.max_call = max(1, per // qre) * qre
        self.sc = opts.scale
        self.it_now = 0

    def warm(self) -> None:
        """Compile the kernel (zero iterations on copies), so a wall budget started after it excludes that."""
        if self.system is not None:
            _map_chunk(self.compiled, self.system.jacobian, self.x.copy(), self.q.copy(), 0, self.qre,
                       np.zeros(self.q.shape[1]), np.empty(self.n))

    def advance(self, n_iter: int, logs: FloatArray) -> float:
        """``n_iter`` iterations, a QR every ``qr_interval`` and at the end (``max_call`` is a multiple of the QR
        interval, so cutting a record into calls leaves every QR where it was)."""
        if self.system is not None:
            bad = np.empty(self.n)
            st, it, ld = _map_chunk(self.compiled, self.system.jacobian, self.x, self.q, n_iter, self.qre, logs, bad)
            bad_state = bad
        else:
            st, it, ld, self.x, self.q = _python_map_chunk(self.fs, self.js, self.x, self.q, n_iter, self.qre, logs)
            bad_state = self.x
        if st:
            raise NonFiniteError(STATUS[int(st)], (self.it_now + it) * self.period, bad_state, self.names)
        self.it_now += n_iter
        return float(ld)

    def end_chunk(self, logs: FloatArray) -> float:
        return 0.0

    def lognorm(self) -> float:
        return log_norm(self.x, self.sc)
