"""Lyapunov spectrum of a map x_{k+1} = F(x_k) (Benettin's algorithm with QR re-orthonormalisation).

The tangent frame is advanced with the Jacobian at the state the map is applied to,
``Q_{k+1} = DF(x_k) Q_k``, re-orthonormalised every ``qr_interval`` iterations; exponent ``i`` is the
accumulated ``ln R_ii`` per iteration, or per unit time if the map has a period ``dt``.
The analogue of the trace check is the mean of ``ln |det DF|``, which equals the sum of all exponents.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from pneutele_gym.stability._common import (
    MAX_STEPS_DEFAULT,
    NonFiniteError,
    as_scale,
    as_state,
    chunk_sizes,
    initial_frame,
    log_norm,
    n_exponents,
    positive_int,
    positive_time,
    qr_update,
)
from pneutele_gym.stability.flow import NumbaSystem, _inplace_jac, _inplace_rhs, _per_entry, is_numba_function
from pneutele_gym.stability.jacobians import (
    REL_STEP_CENTRAL,
    REL_STEP_FORWARD,
    fd_jacobian_inplace,
    gram_schmidt_inplace,
    make_fd_jacobian,
    torch_functions,
)
from pneutele_gym.stability.result import LyapunovResult, assemble_result

FloatArray = npt.NDArray[np.float64]


@njit(cache=True)
def _map_chunk(fmap, fargs, jac, jargs, scale, rel_step, x, q, n_iter, qr_every, logs, bad):
    """``n_iter`` iterations in place (QR every ``qr_every``); returns (status, iteration, sum ln|det DF|)."""
    n = x.shape[0]
    k = q.shape[1]
    jm = np.empty((n, n))
    xn = np.empty(n)
    qn2 = np.empty((n, k))
    fp = np.empty(n)
    fm = np.empty(n)
    xx = np.empty(n)
    gs_work = np.empty(k)
    logdet = 0.0
    for it in range(n_iter):
        if jac is None:
            fd_jacobian_inplace(fmap, fargs, x, scale, rel_step, jm, fp, fm, xx)
        else:
            jac(x, *jargs, jm)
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


_STATUS = {1: "state", 2: "jacobian", 3: "tangent"}


def lyapunov_spectrum_map(
    F: Any,
    x0: Any,
    n_steps: int,
    *,
    jacobian: Any = None,
    dt: float | None = None,
    k: int | None = None,
    qr_interval: int = 1,
    n_transient: int = 0,
    q0: Any = None,
    scale: Any = None,
    fd_step: float | None = None,
    fd_scheme: str = "central",
    n_records: int = 200,
    n_batches: int = 20,
    tol: float | None = None,
    backend: str = "auto",
    max_steps: int = MAX_STEPS_DEFAULT,
    state_names: tuple[str, ...] | None = None,
) -> LyapunovResult:
    """Lyapunov spectrum of the map ``x_{k+1} = F(x_k)`` by Benettin's method with QR.

    Args:
        F: the map, ``F(x) -> x_next`` (float64 arrays of shape (n,)); a Python callable, a numba function
            or a :class:`~pneutele_gym.stability.flow.NumbaSystem` (in place, ``F(x, *args, out)``); with
            ``jacobian="torch"``, a function of a torch tensor.
        x0: initial state, shape (n,).
        n_steps: number of iterations accumulated (after the transient), >= 1.
        jacobian: ``DF(x) -> (n, n)`` (analytic), ``"torch"``, or ``None``/``"fd"`` (scaled differences).
        dt: time per iteration; exponents are then in 1/(unit of dt), else per iteration.
        k: number of exponents (largest first); default all.
        qr_interval: iterations between re-orthonormalisations.
        n_transient: iterations skipped first (frame evolved and orthonormalised, nothing accumulated).
        q0, scale, fd_step, fd_scheme, n_records, n_batches, tol, backend, max_steps, state_names: as in
            :func:`~pneutele_gym.stability.flow.lyapunov_spectrum`.

    Returns:
        A :class:`~pneutele_gym.stability.result.LyapunovResult`.
    """
    wall0 = _time.perf_counter()
    x = as_state(x0)
    n = x.size
    kk = n_exponents(k, n)
    ns = positive_int(n_steps, "n_steps")
    ntr = positive_int(n_transient, "n_transient", minimum=0)
    qre = positive_int(qr_interval, "qr_interval")
    n_records = positive_int(n_records, "n_records")
    n_batches = positive_int(n_batches, "n_batches", minimum=2)
    if ns + ntr > positive_int(max_steps, "max_steps"):
        raise ValueError(f"n_steps + n_transient = {ns + ntr} exceeds max_steps = {max_steps}")
    period = 1.0 if dt is None else positive_time(dt, "dt")
    units = "1/step" if dt is None else "1/s"
    if tol is not None and not (math.isfinite(float(tol)) and float(tol) >= 0):
        raise ValueError(f"tol must be non-negative and finite, got {tol!r}")
    if fd_scheme not in ("central", "forward"):
        raise ValueError(f"fd_scheme must be 'central' or 'forward', got {fd_scheme!r}")
    rel = _per_entry(fd_step, n, "fd_step", REL_STEP_CENTRAL if fd_scheme == "central" else REL_STEP_FORWARD)
    if backend not in ("auto", "numba", "python"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'python', got {backend!r}")
    if isinstance(jacobian, str) and jacobian not in ("fd", "torch"):
        raise ValueError(f"jacobian must be a callable, 'fd', 'torch' or None, got {jacobian!r}")
    if state_names is not None and len(state_names) != n:
        raise ValueError(f"state_names must have {n} entries, got {len(state_names)}")
    sc = as_scale(scale, x)
    q = initial_frame(n, kk, q0)

    system: NumbaSystem | None = None
    f_call: Callable[[FloatArray], FloatArray]
    j_call: Callable[[FloatArray], FloatArray]
    if jacobian == "torch":
        if backend == "numba" or isinstance(F, NumbaSystem) or is_numba_function(F):
            raise ValueError("jacobian='torch' needs F written with torch operations (python back end)")
        f_call, j_call = torch_functions(F)
        jlabel = "torch autodiff"
    else:
        if (isinstance(F, NumbaSystem) or is_numba_function(F)) and backend != "python":
            system = F if isinstance(F, NumbaSystem) else NumbaSystem(_inplace_rhs(F))
            if is_numba_function(jacobian):
                system = NumbaSystem(system.rhs, system.args, _inplace_jac(jacobian), ())
            elif jacobian == "fd":
                system = NumbaSystem(system.rhs, system.args, None, ())
            elif jacobian is not None:
                system = None
            if system is not None and system.jacobian is None and fd_scheme != "central":
                system = None
        if backend == "numba" and system is None:
            raise ValueError("backend='numba' needs a numba-compiled F, a numba or no Jacobian, central differences")
        f_call = F
        if callable(jacobian) and not isinstance(jacobian, str):
            j_call = jacobian
            jlabel = "analytic"
        elif isinstance(F, NumbaSystem) and F.jacobian is not None and jacobian is None:
            j_call = F.jac
            jlabel = "analytic (numba)"
        else:
            j_call = make_fd_jacobian(F, sc, rel_step=rel, scheme=fd_scheme)
            jlabel = f"finite differences ({fd_scheme}, scaled)"
        if system is not None:
            jlabel = "analytic (numba)" if system.jacobian is not None else "finite differences (central, scaled)"
    x1 = np.asarray(f_call(x))
    if x1.shape != (n,):
        raise ValueError(f"F(x0) must return shape ({n},), got {x1.shape}")

    def run(n_iter: int, logs: FloatArray, it0: int) -> float:
        nonlocal x, q
        if system is not None:
            bad = np.empty(n)
            st, it, ld = _map_chunk(system.rhs, system.args, system.jacobian, system.jac_args, sc, rel, x, q,
                                    n_iter, qre, logs, bad)
            bad_state = bad
        else:
            st, it, ld, x, q = _python_map_chunk(f_call, j_call, x, q, n_iter, qre, logs)
            bad_state = x
        if st:
            raise NonFiniteError(_STATUS[int(st)], (it0 + it) * period, bad_state, state_names)
        return float(ld)

    # chunks hold whole QR intervals so that every chunk ends with a QR
    it_now = 0
    if ntr:
        for size in chunk_sizes(-(-ntr // qre), n_records):
            m = min(size * qre, ntr - it_now)
            if m > 0:
                run(m, np.zeros(kk), it_now)
                it_now += m
    n_units = -(-ns // qre)
    sizes = [s * qre for s in chunk_sizes(n_units, n_records)]
    sizes[-1] -= sum(sizes) - ns
    sizes = [s for s in sizes if s > 0]
    chunk_logs = np.zeros((len(sizes), kk))
    chunk_times = np.empty(len(sizes))
    chunk_lognorm = np.empty(len(sizes))
    logdet = 0.0
    for ci, size in enumerate(sizes):
        logdet += run(size, chunk_logs[ci], it_now)
        it_now += size
        chunk_times[ci] = size * period
        chunk_lognorm[ci] = log_norm(x, sc)
    settings: dict[str, Any] = {
        "dt": period if dt is not None else None,
        "n_steps": ns,
        "n_transient": ntr,
        "qr_interval": qre,
        "jacobian": jlabel,
        "backend": "numba" if system is not None else "python",
    }
    return assemble_result(
        chunk_logs=chunk_logs,
        chunk_times=chunk_times,
        chunk_lognorm=chunk_lognorm,
        trace_integral=logdet,
        n_state=n,
        kind="map",
        units=units,
        final_state=x,
        tol=None if tol is None else float(tol),
        n_batches=n_batches,
        settings=settings,
        wall_time=_time.perf_counter() - wall0,
        state_names=state_names,
    )
