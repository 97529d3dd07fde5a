"""The compiled RK4 + tangent kernel of :func:`~.flow.lyapunov_spectrum` (numba, for compiled right-hand sides).

The state and the tangent frame ``Q`` advance by the same classical RK4 stages, the Jacobian evaluated at
every stage state (see :mod:`.flow`); every ``steps_per_qr`` steps the frame is re-orthonormalised (modified
Gram-Schmidt) and ``ln R_ii`` are added up.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from pneutele_gym.stability.core.jacobians import (
    FDScratch,
    fd_jacobian_forward_inplace,
    fd_jacobian_inplace,
    gram_schmidt_inplace,
)


class FlowSteps(NamedTuple):
    """How far one call of :func:`flow_chunk` integrates."""

    h: float  #: RK4 step
    steps_per_qr: int  #: RK4 steps between re-orthonormalisations
    n_qr: int  #: QR intervals in this chunk


class StageScratch(NamedTuple):
    """Scratch of one RK4 stage: the Jacobian and the difference quotients' arrays."""

    jm: np.ndarray  #: (n, n) the Jacobian at the stage state
    fd: FDScratch  #: scratch of the difference quotients


@njit(cache=False)  # takes functions as arguments: see NO_CACHE_NOTE in jacobians.py
def rk4_stage(system, jac, xs, qs, kout, kq, work):
    """One RK4 stage: kout = f(xs), kq = J(xs) qs; returns (status, trace J). status 1: f, 2: J non-finite.

    ``system`` is a :class:`~.jacobians.CompiledSystem`, ``jac`` its analytic Jacobian ``jac(x, *system.jargs,
    out)`` or ``None``: J is then a scaled difference of ``system.rhs``, central (``system.fd_mode`` 0) or
    forward (1, reusing ``kout``). ``xs`` (n,) the stage state, ``qs`` (n, k) the stage frame; ``kout`` (n,)
    and ``kq`` (n, k) receive the stage's rates; ``work`` is a :class:`StageScratch`.
    """
    n = xs.shape[0]
    k = qs.shape[1]
    jm = work.jm
    system.rhs(xs, *system.rargs, kout)
    for i in range(n):
        if not np.isfinite(kout[i]):
            return 1, 0.0
    if jac is None:
        if system.fd_mode == 0:
            fd_jacobian_inplace(system, xs, jm, work.fd)
        else:
            fd_jacobian_forward_inplace(system, xs, kout, jm, work.fd)
    else:
        jac(xs, *system.jargs, jm)
    tr = 0.0
    for i in range(n):
        tr += jm[i, i]
        for j in range(n):
            if not np.isfinite(jm[i, j]):
                return 2, 0.0
    for i in range(n):
        for c in range(k):
            acc = 0.0
            for j in range(n):
                acc += jm[i, j] * qs[j, c]
            kq[i, c] = acc
    return 0, tr


@njit(cache=False)  # takes functions as arguments: see NO_CACHE_NOTE in jacobians.py
def flow_chunk(system, jac, x, q, steps, logs, bad):
    """Advance ``steps.n_qr`` QR intervals of ``steps.steps_per_qr`` RK4 steps of size ``steps.h`` in place.

    ``system`` is a :class:`~.jacobians.CompiledSystem` and ``jac`` its analytic Jacobian or ``None`` (see
    :func:`rk4_stage`); ``x`` (n,) the state and ``q`` (n, k) the tangent frame, advanced in place; ``steps`` a
    :class:`FlowSteps`; ln R_ii of every re-orthonormalisation are added to ``logs`` (k,).
    Returns (status, step index within the chunk, integral of trace J). status: 0 ok, 1 non-finite state,
    2 non-finite Jacobian, 3 collapsed tangent frame; ``bad`` (n,) then holds the offending (stage) state.
    """
    h = steps.h
    steps_per_qr = steps.steps_per_qr
    n_qr = steps.n_qr
    n = x.shape[0]
    k = q.shape[1]
    kx = np.empty((4, n))
    kq = np.empty((4, n, k))
    xs = np.empty(n)
    qs = np.empty((n, k))
    work = StageScratch(np.empty((n, n)), FDScratch(np.empty(n), np.empty(n), np.empty(n)))
    gs_work = np.empty(k)
    coef = (0.0, 0.5, 0.5, 1.0)
    weight = (1.0, 2.0, 2.0, 1.0)
    trace_int = 0.0
    step = 0
    for _ in range(n_qr):
        for _s in range(steps_per_qr):
            tr = 0.0
            for s in range(4):
                c = coef[s] * h
                if s == 0:
                    for i in range(n):
                        xs[i] = x[i]
                        for m in range(k):
                            qs[i, m] = q[i, m]
                else:
                    for i in range(n):
                        xs[i] = x[i] + c * kx[s - 1, i]
                        for m in range(k):
                            qs[i, m] = q[i, m] + c * kq[s - 1, i, m]
                st, ts = rk4_stage(system, jac, xs, qs, kx[s], kq[s], work)
                if st != 0:
                    bad[:] = xs
                    return st, step, trace_int
                tr += weight[s] * ts
            h6 = h / 6.0
            for i in range(n):
                x[i] += h6 * (kx[0, i] + 2.0 * kx[1, i] + 2.0 * kx[2, i] + kx[3, i])
                for m in range(k):
                    q[i, m] += h6 * (kq[0, i, m] + 2.0 * kq[1, i, m] + 2.0 * kq[2, i, m] + kq[3, i, m])
            trace_int += h6 * tr
            for i in range(n):
                if not np.isfinite(x[i]):
                    bad[:] = x
                    return 1, step, trace_int
            step += 1
        if not gram_schmidt_inplace(q, logs, gs_work):
            bad[:] = x
            return 3, step, trace_int
    return 0, step, trace_int
