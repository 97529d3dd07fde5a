"""Jacobians three ways: supplied (analytic), automatic differentiation (torch), scaled finite differences.

Finite differences perturb state entry ``j`` by ``h_j = rel_step * max(|x_j|, scale_j)``, so that entries of
very different magnitude (pressures near 1e5 Pa next to positions near 1e-3 m) are each moved by a small
*relative* amount; ``scale_j`` is the typical magnitude of entry ``j`` and keeps the step sensible when the
entry passes through zero. The step is rounded so that ``x_j + h_j`` is exactly representable.

Central differences (the default, ``rel_step = eps^(1/3) ~ 6e-6``) have truncation error O(h^2) and cost
``2 n`` evaluations; forward differences (``rel_step = sqrt(eps) ~ 1.5e-8``) cost ``n + 1`` and are O(h).

Nonsmooth points (Appendix 2 of the paper): where the right-hand side is continuous but not differentiable
(LuGre's |v| at v = 0, the sonic/subsonic switch, a flow that changes formula with the spool sign) a
central difference that straddles the switch returns the mean of the two one-sided derivatives; this only
happens on steps within ``h_j`` of the switch and is consistent with the identity saltation of eq. B.2.
Where the right-hand side itself jumps, the quotient is of order jump / h and is not a derivative at all:
see docs/stability.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]
VecFn = Callable[[FloatArray], Any]

EPS = float(np.finfo(np.float64).eps)
REL_STEP_CENTRAL = EPS ** (1.0 / 3.0)
REL_STEP_FORWARD = EPS**0.5


def _steps(x: FloatArray, scale: FloatArray, rel_step: float | FloatArray) -> FloatArray:
    h = rel_step * np.maximum(np.abs(x), scale)
    return (x + h) - x  # exactly representable increments


def fd_jacobian(
    f: VecFn,
    x: FloatArray,
    scale: FloatArray,
    *,
    rel_step: float | FloatArray | None = None,
    scheme: str = "central",
    f0: FloatArray | None = None,
) -> FloatArray:
    """Scaled finite-difference Jacobian ``df/dx`` (n x n) of a vector function at ``x``.

    Args:
        f: function of a float64 vector returning a vector of the same length.
        x: point of evaluation, shape (n,).
        scale: (n,) typical magnitude of each entry (positive); the step of entry j is
            ``rel_step * max(|x_j|, scale_j)``.
        rel_step: relative step, a scalar or one per entry; default ``eps^(1/3)`` (central) or
            ``sqrt(eps)`` (forward).
        scheme: ``"central"`` or ``"forward"``.
        f0: ``f(x)`` if already known (forward scheme only).
    """
    if scheme not in ("central", "forward"):
        raise ValueError(f"scheme must be 'central' or 'forward', got {scheme!r}")
    n = x.shape[0]
    if rel_step is None:
        rel_step = REL_STEP_CENTRAL if scheme == "central" else REL_STEP_FORWARD
    h = _steps(x, scale, rel_step)
    jac = np.empty((n, n))
    xx = x.copy()
    if scheme == "forward":
        base = np.asarray(f(x), dtype=np.float64) if f0 is None else f0
        for j in range(n):
            xx[j] = x[j] + h[j]
            jac[:, j] = (np.asarray(f(xx), dtype=np.float64) - base) / h[j]
            xx[j] = x[j]
        return jac
    for j in range(n):
        xx[j] = x[j] + h[j]
        fp = np.asarray(f(xx), dtype=np.float64)
        xx[j] = x[j] - h[j]
        fm = np.asarray(f(xx), dtype=np.float64)
        xx[j] = x[j]
        jac[:, j] = (fp - fm) / (2.0 * h[j])
    return jac


def make_fd_jacobian(
    f: VecFn, scale: FloatArray, *, rel_step: float | FloatArray | None = None, scheme: str = "central"
) -> Callable[[FloatArray], FloatArray]:
    """A Jacobian function ``J(x)`` by scaled finite differences of ``f`` (see :func:`fd_jacobian`)."""
    sc = np.asarray(scale, dtype=np.float64).copy()

    def jac(x: FloatArray) -> FloatArray:
        return fd_jacobian(f, x, sc, rel_step=rel_step, scheme=scheme)

    return jac


def torch_functions(f_torch: Callable[[Any], Any]) -> tuple[Callable[[FloatArray], FloatArray],
                                                             Callable[[FloatArray], FloatArray]]:
    """Numpy wrappers ``(f, J)`` of a torch-differentiable function, J by reverse-mode autodiff.

    ``f_torch`` takes a float64 torch tensor of shape (n,) and returns one of shape (n,) built from torch
    operations (a torch model, a learned dynamics network, a policy composed with a torch plant).
    Evaluation runs on the CPU in float64.
    """
    import torch
    from torch.func import jacrev

    jfn = jacrev(f_torch)

    def f(x: FloatArray) -> FloatArray:
        with torch.no_grad():
            out = f_torch(torch.as_tensor(x, dtype=torch.float64))
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)

    def jac(x: FloatArray) -> FloatArray:
        out = jfn(torch.as_tensor(x, dtype=torch.float64))
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)

    return f, jac


@njit(cache=True)
def fd_jacobian_inplace(rhs, rargs, x, scale, rel_step, jac, fp, fm, xx):
    """Numba central scaled difference of an in-place ``rhs(x, *rargs, out)``; ``rel_step`` is per entry."""
    n = x.shape[0]
    for i in range(n):
        xx[i] = x[i]
    for j in range(n):
        hj = rel_step[j] * max(abs(x[j]), scale[j])
        hj = (x[j] + hj) - x[j]
        xx[j] = x[j] + hj
        rhs(xx, *rargs, fp)
        xx[j] = x[j] - hj
        rhs(xx, *rargs, fm)
        xx[j] = x[j]
        inv = 0.5 / hj
        for i in range(n):
            jac[i, j] = (fp[i] - fm[i]) * inv


@njit(cache=True)
def fd_jacobian_forward_inplace(rhs, rargs, x, f0, scale, rel_step, jac, fp, xx):
    """Numba forward scaled difference (``f0 = rhs(x)`` given): n evaluations instead of 2 n."""
    n = x.shape[0]
    for i in range(n):
        xx[i] = x[i]
    for j in range(n):
        hj = rel_step[j] * max(abs(x[j]), scale[j])
        hj = (x[j] + hj) - x[j]
        xx[j] = x[j] + hj
        rhs(xx, *rargs, fp)
        xx[j] = x[j]
        inv = 1.0 / hj
        for i in range(n):
            jac[i, j] = (fp[i] - f0[i]) * inv


@njit(cache=True)
def gram_schmidt_inplace(q, logs, work):
    """Re-orthonormalise the columns of ``q`` (n x k) in place; add ``ln R_ii`` to ``logs``.

    Modified Gram-Schmidt applied twice ("twice is enough", Giraud et al. 2005), which keeps the columns
    orthonormal to working precision unless the frame is numerically rank deficient. Returns False if a
    column collapsed (R_ii = 0 or non-finite). ``work`` is a scratch vector of length k.
    """
    n = q.shape[0]
    k = q.shape[1]
    for c in range(k):
        work[c] = 0.0
    for _pass in range(2):
        for c in range(k):
            for p in range(c):
                s = 0.0
                for i in range(n):
                    s += q[i, p] * q[i, c]
                for i in range(n):
                    q[i, c] -= s * q[i, p]
            nrm = 0.0
            for i in range(n):
                nrm += q[i, c] * q[i, c]
            nrm = np.sqrt(nrm)
            if not (nrm > 0.0) or not np.isfinite(nrm):
                return False
            work[c] += np.log(nrm)
            inv = 1.0 / nrm
            for i in range(n):
                q[i, c] *= inv
    for c in range(k):
        logs[c] += work[c]
    return True
