"""The compiled back end's system type and the choice of back end, shared by flows and iterated maps.

A right-hand side (or map) is either a numba ``@njit`` function ``f(x) -> dx``, a :class:`NumbaSystem` in
the in-place form ``rhs(x, *args, out)``, or any Python callable. :func:`resolve_backend` decides which loop
runs it (the compiled kernel or the numpy loop) and with which Jacobian; :func:`check_compiled` runs a
compiled function once as Python with bounds checks before the kernel trusts it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit
from numba.core.registry import CPUDispatcher

from pneutele_gym.stability.core.jacobians import (
    REL_STEP_CENTRAL,
    CompiledSystem,
    fd_jacobian_inplace,
    fd_scratch,
    isolated,
    make_fd_jacobian,
    torch_functions,
)

FloatArray = npt.NDArray[np.float64]

#: What a non-zero kernel status means (the ``what`` of :class:`~.errors.NonFiniteError`).
STATUS = {1: "state", 2: "jacobian", 3: "tangent"}


@dataclass(frozen=True)
class NumbaSystem:
    """A compiled right-hand side in in-place form, for the numba back end.

    Attributes:
        rhs: numba ``@njit`` function ``rhs(x, *args, out)`` writing dx/dt into ``out`` (its return value is
            ignored).
        args: extra arguments of ``rhs`` (arrays, floats, ints, tuples of those).
        jacobian: optional numba function ``jacobian(x, *jac_args, jac)`` writing the n x n Jacobian into
            ``jac``; ``None`` means scaled central differences of ``rhs`` computed inside the kernel.
        jac_args: extra arguments of ``jacobian``.
    """

    rhs: Any
    args: tuple[Any, ...] = ()
    jacobian: Any = None
    jac_args: tuple[Any, ...] = ()

    def __call__(self, x: FloatArray) -> FloatArray:
        out = np.empty_like(np.asarray(x, dtype=np.float64))
        self.rhs(np.asarray(x, dtype=np.float64), *self.args, out)
        return out

    def jac(self, x: FloatArray) -> FloatArray:
        """The Jacobian at ``x`` (analytic if given, else central differences with unit scale)."""
        xx = np.asarray(x, dtype=np.float64)
        n = xx.size
        out = np.empty((n, n))
        if self.jacobian is None:
            system = CompiledSystem(self.rhs, self.args, self.jac_args, np.maximum(np.abs(xx), 1.0),
                                    np.full(n, REL_STEP_CENTRAL), 0)
            fd_jacobian_inplace(system, xx, out, fd_scratch(n))
        else:
            self.jacobian(xx, *self.jac_args, out)
        return out


def is_numba_function(obj: Any) -> bool:
    """Whether ``obj`` is a numba CPU dispatcher (an ``@njit`` function)."""
    return isinstance(obj, CPUDispatcher)


def is_compiled(f: Any) -> bool:
    """Whether ``f`` can run in the compiled kernel (a :class:`NumbaSystem` or a numba function)."""
    return isinstance(f, NumbaSystem) or is_numba_function(f)


@lru_cache(maxsize=64)
def inplace_rhs(g: Any) -> Any:
    """The in-place form ``rhs(x, out)`` of a compiled ``g(x) -> array`` (one wrapper per function)."""

    @njit
    def rhs(x, out):
        r = g(x)
        for i in range(out.shape[0]):
            out[i] = r[i]

    rhs._pneutele_inner = getattr(g, "py_func", None)  # type: ignore[attr-defined]  # checked in Python once
    return rhs


@lru_cache(maxsize=64)
def inplace_jac(g: Any) -> Any:
    """The in-place form ``jac(x, out)`` of a compiled ``g(x) -> (n, n) array``."""

    @njit
    def jac(x, out):
        r = g(x)
        for i in range(out.shape[0]):
            for j in range(out.shape[1]):
                out[i, j] = r[i, j]

    jac._pneutele_inner = getattr(g, "py_func", None)  # type: ignore[attr-defined]
    return jac


def resolve_backend(
    f: Any,
    jacobian: Any,
    backend: str,
    scale: FloatArray,
    fd_step: FloatArray,
    fd_scheme: str,
    *,
    name: str = "f",
    kernel_schemes: tuple[str, ...] = ("central", "forward"),
) -> tuple[str, str, Any, Any]:
    """Decide the back end and return (backend, Jacobian label, f-like, jac-like).

    For the numba back end the f-like is a :class:`NumbaSystem` and the jac-like its numba Jacobian (or
    ``None`` for differences inside the kernel); for the numpy back end both are plain callables.
    ``kernel_schemes`` are the difference schemes the compiled kernel computes itself (another scheme without
    an analytic Jacobian runs on the numpy loop); ``name`` is the function's name in error messages.
    """
    if backend not in ("auto", "numba", "python"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'python', got {backend!r}")
    if isinstance(jacobian, str) and jacobian not in ("fd", "torch"):
        raise ValueError(f"jacobian must be a callable, 'fd', 'torch' or None, got {jacobian!r}")
    if jacobian is not None and not isinstance(jacobian, str) and not callable(jacobian):
        raise ValueError(f"jacobian must be a callable, 'fd', 'torch' or None, got {jacobian!r}")
    if isinstance(jacobian, str) and jacobian == "torch":
        if is_compiled(f):
            raise ValueError(f"jacobian='torch' needs {name} written with torch operations, not a numba function")
        if backend == "numba":
            raise ValueError("jacobian='torch' runs on the python back end")
        f_np, j_np = torch_functions(f)
        return "python", "torch autodiff", f_np, j_np
    fd_label = f"finite differences ({fd_scheme}, scaled)"
    system: NumbaSystem | None = None
    if is_compiled(f) and backend != "python":
        system = f if isinstance(f, NumbaSystem) else NumbaSystem(inplace_rhs(f))
        if is_numba_function(jacobian):
            system = NumbaSystem(system.rhs, system.args, inplace_jac(jacobian), ())
        elif isinstance(jacobian, str) and jacobian == "fd":
            system = NumbaSystem(system.rhs, system.args, None, ())
        elif jacobian is not None:
            system = None  # a Python Jacobian: numpy loop
        if system is not None and system.jacobian is None and fd_scheme not in kernel_schemes:
            system = None  # the kernel does not compute this difference scheme
    if backend == "numba" and system is None:
        schemes = " or ".join(kernel_schemes)
        raise ValueError(f"backend='numba' needs a numba-compiled {name} and a numba Jacobian or none "
                         f"(differences: {schemes})")
    if system is not None:
        label = "analytic (numba)" if system.jacobian is not None else fd_label
        return "numba", label, system, system.jacobian
    f_call: Callable[[FloatArray], FloatArray] = isolated(f)  # f may return or update its argument: copies
    if callable(jacobian):
        return "python", "analytic", f_call, isolated(jacobian)
    if isinstance(f, NumbaSystem) and f.jacobian is not None and jacobian is None:
        return "python", "analytic (numba)", f_call, f.jac
    j_call = make_fd_jacobian(f_call, scale, rel_step=fd_step, scheme=fd_scheme)
    return "python", fd_label, f_call, j_call


def check_compiled(system: NumbaSystem, x: FloatArray, name: str = "f") -> None:
    """Run a compiled right-hand side (and Jacobian) once as plain Python at ``x``, with bounds checks.

    Compiled code does not check indices: a right-hand side that reads ``x[2]`` of a 2-entry state, or that
    returns fewer or more entries than the state has, would read or write out of bounds and go on with
    garbage. The Python version of the same function raises ``IndexError`` instead, and an output entry an
    in-place function did not write stays ``nan``. Raises ValueError naming the problem.
    """
    n = x.size
    for what, fn, args, shape in ((name, system.rhs, system.args, (n,)),
                                  ("the Jacobian", system.jacobian, system.jac_args, (n, n))):
        if fn is None:
            continue
        inner = getattr(fn, "_pneutele_inner", None)
        try:
            if inner is not None:
                r = np.asarray(inner(x.copy()), dtype=np.float64)
                if r.shape != shape:
                    raise ValueError(f"{what} must return shape {shape} for x0 of shape ({n},), got {r.shape}")
                continue
            py = getattr(fn, "py_func", None)
            if py is None:
                continue
            out = np.full(shape, np.nan)
            py(x.copy(), *args, out)
        except (IndexError, TypeError) as exc:
            raise ValueError(f"{what} does not fit x0 of shape ({n},): {exc}") from exc
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{what} left {int((~np.isfinite(out)).sum())} of {out.size} output entries "
                             f"unwritten or non-finite at x0 (wrong output length?)")
