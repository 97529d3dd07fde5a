"""How the compute kernels are compiled: :func:`compiled` and :func:`parallel_compiled`.

The physics helpers (right-hand side, valve, friction, loads) are ``@njit(inline="always")`` functions, inlined
into the few kernels that run a whole control period, a step or a batch of steps. Those kernels allocate
nothing, so they are compiled without numba's reference counting (its private ``_nrt=False`` option): with it,
every array handed to an inlined helper costs an atomic increment and decrement of the array's reference
count, which was most of the cost of a right-hand side and would make the threads of the vector kernel
contend for the same counters. The numbers are the same either way; only the bookkeeping goes. The parts of one
environment step are inlined too (``compiled(inline=True)``), into the kernels that step copies.

They also use numba's ``numpy`` error model: a float division by zero gives inf or NaN, as in numpy, instead of
raising ZeroDivisionError, so no division checks its divisor first (1.6 % of a step's instructions). No kernel relies
on the exception; a non-finite value from one reaches the environments' guard against an unphysical state (a chamber
pressure at or below 0, or a reward that is not finite), which raises ``FloatingPointError`` naming the copy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, overload

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

_NO_REFCOUNT: dict[str, Any] = {"_nrt": False, "error_model": "numpy"}


@overload
def compiled(fn: F, *, inline: bool = False) -> F: ...


@overload
def compiled(fn: None = None, *, inline: bool = False) -> Callable[[F], F]: ...


def compiled(fn: F | None = None, *, inline: bool = False) -> F | Callable[[F], F]:
    """Compile ``fn`` (cached, no reference counting); ``fn`` must not allocate arrays.

    ``@compiled(inline=True)``: also inline ``fn`` into every compiled function that calls it (numba's
    ``inline="always"``, at the level of numba's IR), for the parts of one step that run once per copy and step.
    A call between compiled functions that are not inlined passes every array of its records by value (seven
    machine words per array, on the stack), which cost more than the work of the small ones. Called from Python,
    such a function is compiled as any other. Numba does not notice an edit of an inlined function in the cached
    code of its callers: delete the caches after one.
    """
    options = dict(_NO_REFCOUNT, inline="always") if inline else _NO_REFCOUNT

    def wrap(f: F) -> F:
        return njit(cache=True, **options)(f)

    return wrap if fn is None else wrap(fn)


def parallel_compiled(fn: F) -> F:
    """Like :func:`compiled`, with ``numba.prange`` loops run in parallel threads."""
    return njit(cache=True, parallel=True, **_NO_REFCOUNT)(fn)


def compiled_entry(dispatcher: Any, *args: Any) -> Callable[..., Any]:
    """The compiled function of ``dispatcher`` (a :func:`compiled`) for the types of ``args``, compiled or loaded
    from the cache if needed, callable without numba's per-call type dispatch.

    numba works out the types of the arguments at every call; for a record (a named tuple of arrays) it does so
    in Python, which costs a few microseconds per call, more than the step of a small kernel. A caller that calls
    a kernel many times with records of fixed types (the environment's step) looks the compiled function up once
    with this and calls it directly. It must then pass arguments of exactly the types of ``args`` (same array
    dtypes, dimensions and layouts): nothing checks them again.
    """
    types = tuple(dispatcher.typeof_pyval(a) for a in args)
    if types not in dispatcher.overloads:
        dispatcher.compile(types)
    return dispatcher.overloads[types].entry_point
