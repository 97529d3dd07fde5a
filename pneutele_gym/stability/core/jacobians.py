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
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]
VecFn = Callable[[FloatArray], Any]

EPS = float(np.finfo(np.float64).eps)
REL_STEP_CENTRAL = EPS ** (1.0 / 3.0)
REL_STEP_FORWARD = EPS**0.5
#: The smallest relative step accepted on the float64 paths (flows and maps): a difference quotient's rounding error
#: is about eps / rel of the derivative, 0.22 % at 1e-13 (the smallest step :func:`select_fd_steps` tries); below
#: it the quotient is mostly rounding (at rel < eps the step rounds to nothing and the column to 0, then ``-inf``).
MIN_REL_STEP = 1e-13
EPS32 = float(np.finfo(np.float32).eps)
#: The smallest step (relative to ``state_scales()``) accepted for the environment's sampled closed loop, whose
#: actions are float32 (as every policy's and the observation's): see :data:`CLOSED_LOOP_STEP_NOTE`. It is the
#: default step (``loop.options.CLOSED_LOOP_FD_STEP``): larger steps are accepted, smaller ones refused.
MIN_CLOSED_LOOP_STEP = 1e-5
CLOSED_LOOP_STEP_NOTE = (
    "the loop's actions are float32, so a command moves in quanta of u_max eps32 / 2 = 3e-7 V, which move the spool "
    "by ~3e-6 of its state scale in a period: divided by the step, that rounding is as large as the derivative "
    "below ~1e-5 (paper-step under the SMC over 100 s: lambda_1 -0.022, -0.024, -0.027 1/s at steps 1e-4, 3e-5, "
    "1e-5; -0.15 'exponentially stable' at 3e-6, +2.8 'chaotic' at 1e-6, docs/robustness.md)"
)


def check_fd_steps(value: Any, rel: FloatArray, floor: float, why: str, name: str = "fd_step") -> FloatArray:
    """``rel`` (the relative steps parsed from ``value``) if every entry is >= ``floor``, else ``ValueError``
    naming ``name``, the offending entries, the floor and ``why`` (a step below the floor is refused, not
    silently raised: the caller chose it, and a quietly different step would change the answer)."""
    low = np.flatnonzero(~(rel >= floor))
    if low.size:
        entries = ", ".join(f"[{j}] = {rel[j]:.3g}" for j in low[:4].tolist()) + (" ..." if low.size > 4 else "")
        raise ValueError(f"{name} = {value!r} is below the smallest usable relative step {floor:g} ({entries}): "
                         f"{why}")
    return rel


def evaluate(f: VecFn, x: FloatArray) -> FloatArray:
    """``f(x)`` as a float64 array of its own, computed on a private copy of ``x``.

    A user's function may return its argument itself (``lambda x: x``), a view of it (``x[:]``) or update it in
    place and return it; a difference quotient that kept such a result and then moved the perturbed point would
    see its own ``f(x + h)`` change under it (the identity map then looked exponentially stable). Copying both
    ways costs two small copies per evaluation on the Python path, which calls a Python function anyway.
    """
    return np.array(f(np.array(x, dtype=np.float64)), dtype=np.float64)


def isolated(f: VecFn) -> Callable[[FloatArray], FloatArray]:
    """``f`` wrapped by :func:`evaluate`: its argument and its result never alias the caller's arrays."""

    def g(x: FloatArray) -> FloatArray:
        return evaluate(f, x)

    g.__wrapped__ = f  # type: ignore[attr-defined]
    return g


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
    with np.errstate(all="ignore"):  # non-finite entries are reported by the caller
        return _fd_columns(f, x, xx, h, jac, scheme, f0)


def _fd_columns(
    f: VecFn, x: FloatArray, xx: FloatArray, h: FloatArray, jac: FloatArray, scheme: str, f0: FloatArray | None
) -> FloatArray:
    n = x.shape[0]
    # every evaluation on a private copy, its result copied (:func:`evaluate`): f may alias or update its argument
    if scheme == "forward":
        base = evaluate(f, x) if f0 is None else np.array(f0, dtype=np.float64)
        for j in range(n):
            xx[j] = x[j] + h[j]
            jac[:, j] = (evaluate(f, xx) - base) / h[j]
            xx[j] = x[j]
        return jac
    for j in range(n):
        xx[j] = x[j] + h[j]
        fp = evaluate(f, xx)
        xx[j] = x[j] - h[j]
        fm = evaluate(f, xx)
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
    from torch.autograd.functional import jacobian as _jacobian

    def jfn(x: Any) -> Any:
        return _jacobian(f_torch, x)

    def f(x: FloatArray) -> FloatArray:
        with torch.no_grad():
            out = f_torch(torch.as_tensor(x, dtype=torch.float64))
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)

    def jac(x: FloatArray) -> FloatArray:
        out = jfn(torch.as_tensor(x, dtype=torch.float64))
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)

    return f, jac


#: Why the kernels that take a right-hand side as an argument are compiled without ``cache=True``: numba
#: types a function argument by the identity of its dispatcher object, which is new in every process, so a
#: cached entry never matches again and each run would add files to ``__pycache__`` that are never read
#: (two to four per kernel and run). These kernels are compiled once per process and right-hand side; the
#: kernels with plain array arguments (Gram-Schmidt, the reference systems) are cached and reused.
NO_CACHE_NOTE = "kernels taking functions as arguments are compiled per process, not cached"


class CompiledSystem(NamedTuple):
    """How a compiled kernel evaluates a system and its difference quotients (a record numba passes whole).

    The analytic Jacobian, when there is one, is not a field: numba cannot type a call through a field that
    may be ``None``, so the kernels take it as a separate argument (``jac``, with its extra arguments here).
    """

    rhs: Any  #: numba function ``rhs(x, *rargs, out)``: writes f(x) (or F(x) for a map) into ``out``
    rargs: tuple[Any, ...]  #: extra arguments of ``rhs``
    jargs: tuple[Any, ...]  #: extra arguments of the analytic Jacobian ``jac(x, *jargs, out)``
    scale: FloatArray  #: (n,) typical magnitude of each entry (difference steps)
    rel_step: FloatArray  #: (n,) relative difference step of each entry
    fd_mode: int  #: 0 central differences, 1 forward differences (flows only; maps use central)


class FDScratch(NamedTuple):
    """Scratch of the in-place difference quotients, three (n,) float64 arrays."""

    fp: FloatArray  #: f at the forward point
    fm: FloatArray  #: f at the backward point (central only)
    xx: FloatArray  #: the perturbed state


def fd_scratch(n: int) -> FDScratch:
    """Fresh :class:`FDScratch` for states of size ``n``."""
    return FDScratch(np.empty(n), np.empty(n), np.empty(n))


@njit(cache=False)  # takes functions as arguments: see NO_CACHE_NOTE
def fd_jacobian_inplace(system, x, jac, work):
    """Numba central scaled difference of ``system.rhs`` at ``x`` into ``jac`` (n x n).

    ``system`` is a :class:`CompiledSystem` (its ``rel_step`` is per entry), ``work`` an :class:`FDScratch`.
    """
    rhs = system.rhs
    rargs = system.rargs
    scale = system.scale
    rel_step = system.rel_step
    fp = work.fp
    fm = work.fm
    xx = work.xx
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


@njit(cache=False)  # takes functions as arguments: see NO_CACHE_NOTE
def fd_jacobian_forward_inplace(system, x, f0, jac, work):
    """Numba forward scaled difference (``f0 = system.rhs(x)`` given): n evaluations instead of 2 n.

    ``system`` is a :class:`CompiledSystem`, ``work`` an :class:`FDScratch` (``work.fm`` unused).
    """
    rhs = system.rhs
    rargs = system.rargs
    scale = system.scale
    rel_step = system.rel_step
    fp = work.fp
    xx = work.xx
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
    orthonormal to working precision unless the frame is numerically rank deficient. A column that is
    exactly zero (a singular map annihilated it) adds ``-inf`` and is replaced by a unit vector orthogonal
    to the previous ones. Returns False if the frame became non-finite. ``work`` is scratch of length k.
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
            if not np.isfinite(nrm):
                return False
            if nrm == 0.0:
                work[c] = -np.inf
                for m in range(n):  # a basis vector with a component outside the previous columns
                    for i in range(n):
                        q[i, c] = 1.0 if i == m else 0.0
                    for p in range(c):
                        s = q[m, p]
                        for i in range(n):
                            q[i, c] -= s * q[i, p]
                    nrm = 0.0
                    for i in range(n):
                        nrm += q[i, c] * q[i, c]
                    nrm = np.sqrt(nrm)
                    if nrm > 0.5:
                        break
                for i in range(n):
                    q[i, c] /= nrm
                continue
            work[c] += np.log(nrm)
            inv = 1.0 / nrm
            for i in range(n):
                q[i, c] *= inv
    for c in range(k):
        logs[c] += work[c]
    return True


def select_fd_steps(
    f: VecFn,
    x: FloatArray,
    scale: FloatArray,
    *,
    candidates: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Per-entry relative steps for central differences, chosen where the difference quotient is stable.

    For each entry ``j`` the column ``df/dx_j`` is computed with every relative step in ``candidates``
    (largest first); the step kept is the one whose column changes least (relative, in the scaled norm
    ``||diag(1/scale) df/dx_j||``) when the step is divided by the next candidate ratio. Too large a step
    shows up as a change of O(h^2 f'''), too small a step as round-off noise; the plateau in between is the
    usable range. This matters when a steep nonlinearity hides behind a large state: with the paper's
    tanh(a S), a = 1e4, a pressure step of 6e-6 * 3e5 Pa moves a S by ~10 and the quotient is 10x off.

    Args:
        f: vector function; x: point; scale: (n,) typical magnitudes (also the row scaling of the norm).
        candidates: decreasing relative steps to try (default 1e-3 ... 1e-13, one per decade).

    Returns:
        ``(rel_steps, change)``: the chosen relative step per entry and the relative change of its column
        at that step (a rough error estimate of the column).
    """
    cand = np.asarray(10.0 ** -np.arange(3, 14) if candidates is None else candidates, dtype=np.float64)
    if cand.ndim != 1 or cand.size < 2 or not np.all(cand > 0) or not np.all(np.diff(cand) < 0):
        raise ValueError("candidates must be a decreasing sequence of at least two positive steps")
    n = x.size
    rel = np.empty(n)
    change = np.empty(n)
    base = np.maximum(np.abs(x), scale)
    for j in range(n):
        cols = []
        for c in cand:
            hj = (x[j] + c * base[j]) - x[j]
            if hj == 0.0:
                cols.append(np.full(n, np.nan))
                continue
            xp = x.copy()
            xm = x.copy()
            xp[j] += hj
            xm[j] -= hj
            col = (evaluate(f, xp) - evaluate(f, xm)) / (2.0 * hj)
            cols.append(col * scale[j] / scale)
        best = (np.inf, 0)
        for m in range(len(cols) - 1):
            a, b = cols[m], cols[m + 1]
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
                continue
            nb = max(float(np.linalg.norm(b)), 1e-300)
            d = float(np.linalg.norm(a - b)) / nb
            if d < best[0]:
                best = (d, m + 1)
        rel[j] = cand[best[1]]
        change[j] = best[0]
    return rel, change
