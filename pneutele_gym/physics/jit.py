"""How the compute kernels are compiled (:func:`compiled`, :func:`parallel_compiled`), and what compiling costs
(:func:`compile_seconds`, :func:`compile_count`, :func:`compile_notice`).

The physics helpers (right-hand side, valve, friction, loads) are small ``@njit(inline="always")`` functions,
inlined into the few compiled functions that evaluate a right-hand side, integrate a piece of a period, or run a
step or a batch of steps. Those allocate nothing, so they are compiled without numba's reference counting (its
private ``_nrt=False`` option): with it, every array handed to a helper costs an atomic increment and decrement of
the array's reference count, which was most of the cost of a right-hand side and would make the threads of the
vector kernel contend for the same counters. The numbers are the same either way; only the bookkeeping goes. The
small parts of one environment step are inlined too (``compiled(inline=True)``), into the kernels that step
copies; the large ones (an RK4 piece, the signals at a sample, the period) are compiled once and called, because an
inlined function is compiled again inside each of its callers (docs/performance.md, "Start-up").

A function compiled by :func:`compiled` is compiled once per signature of plain argument types, whoever calls it:
numba compiles a separate copy for every literal value a compiled caller passes (``f(x, True)``, ``g(a, 6)``),
which :func:`compiled` turns off.

They also use numba's ``numpy`` error model: a float division by zero gives inf or NaN, as in numpy, instead of
raising ZeroDivisionError, so no division checks its divisor first (1.6 % of a step's instructions). No kernel relies
on the exception; a non-finite value from one reaches the environments' guard against an unphysical state (a chamber
pressure at or below 0, or a reward that is not finite), which raises ``FloatingPointError`` naming the copy.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar, overload

from numba import njit, types
from numba.core import event as _event
from numba.core.registry import CPUDispatcher

F = TypeVar("F", bound=Callable[..., Any])

_NO_REFCOUNT: dict[str, Any] = {"_nrt": False, "error_model": "numpy"}


@overload
def compiled(fn: F, *, inline: bool = False) -> F: ...


@overload
def compiled(fn: None = None, *, inline: bool = False) -> Callable[[F], F]: ...


def compiled(fn: F | None = None, *, inline: bool = False) -> F | Callable[[F], F]:
    """Compile ``fn`` (cached, no reference counting); ``fn`` must not allocate arrays.

    Called from another compiled function, ``fn`` is compiled for the plain types of the arguments, never for
    their literal values (a constant ``True``, ``3`` or ``"x"`` at the call site is passed as a bool, an int, a
    string): numba would otherwise compile one specialisation per literal value, each a full copy of the
    function, besides the one for the plain type that Python callers get (:class:`_PlainTypes`).

    ``@compiled(inline=True)``: instead inline ``fn`` into every compiled function that calls it (numba's
    ``inline="always"``, at the level of numba's IR), for the small parts of one step that run once per copy and
    step. A call between compiled functions that are not inlined passes every array of its records by value (seven
    machine words per array, on the stack), which cost more than the work of the small ones; an inlined function
    is compiled again inside every caller, so large functions are not inlined (docs/performance.md, "Start-up").
    Called from Python, such a function is compiled as any other. Numba by itself does not notice an edit of an
    inlined function in the cached code of its callers; the package's cache stamp does
    (:mod:`pneutele_gym._kernel_cache`).
    """
    def wrap(f: F) -> F:
        if inline:
            return njit(cache=True, inline="always", **_NO_REFCOUNT)(f)
        return _plain_dispatcher(f, dict(_NO_REFCOUNT))

    return wrap if fn is None else wrap(fn)


def parallel_compiled(fn: F) -> F:
    """Like :func:`compiled`, with ``numba.prange`` loops run in parallel threads."""
    return _plain_dispatcher(fn, dict(_NO_REFCOUNT, parallel=True))


class _PlainTypes(CPUDispatcher):
    """A numba CPU dispatcher that types a call from compiled code with the arguments' plain types
    (``types.unliteral``), so that one compiled specialisation serves every caller of a signature."""

    def get_call_template(self, args: Any, kws: Any) -> Any:
        args = tuple(types.unliteral(a) for a in args)
        kws = {k: types.unliteral(v) for k, v in kws.items()}
        return super().get_call_template(args, kws)


def _plain_dispatcher(f: F, options: dict[str, Any]) -> F:
    """``njit(cache=True, **options)(f)`` as a :class:`_PlainTypes` dispatcher."""
    disp = _PlainTypes(py_func=f, locals={}, targetoptions=dict(options, nopython=True))
    disp.enable_caching()
    return disp  # type: ignore[return-value]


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


# ---------------------------------------------------------------------------------------------------------------
# Compile accounting and the one-line notice.
#
# numba reports every compilation (not a load from its cache) as a "numba:compile" event; a compilation that
# needs another function compiled nests that one's event inside its own. A listener installed when this module
# is imported keeps the seconds spent in outermost compilations (compile_seconds) and, when one of them has run
# for NOTICE_AFTER seconds, prints one line on stderr saying what compiles and that it happens once.

#: Seconds an outermost compilation runs before the notice is printed (environment variable
#: ``PNEUTELE_COMPILE_NOTICE_AFTER``; a negative value turns the notice off).
NOTICE_AFTER = float(os.environ.get("PNEUTELE_COMPILE_NOTICE_AFTER", "3"))


class _CompileClock(_event.Listener):
    """The listener behind :func:`compile_seconds`, :func:`compile_count` and the compile notice."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = threading.local()
        self.done = 0.0  # seconds of finished outermost compilations
        self.started: float | None = None  # start of the running outermost compilation
        self.count = 0  # compilations (every level)
        self.noticed: set[str] = set()
        self.timer: threading.Timer | None = None
        self.what: list[str] = []  # labels of the enclosing :func:`compile_notice` blocks

    def on_start(self, event: Any) -> None:
        d = getattr(self.depth, "n", 0)
        self.depth.n = d + 1
        with self.lock:
            self.count += 1
            if d == 0:
                self.started = time.perf_counter()
                if NOTICE_AFTER >= 0:
                    name = _qualname(event.data.get("dispatcher"))
                    self.timer = threading.Timer(NOTICE_AFTER, self._notice, (name,))
                    self.timer.daemon = True
                    self.timer.start()

    def on_end(self, event: Any) -> None:
        d = getattr(self.depth, "n", 1) - 1
        self.depth.n = d
        if d == 0:
            with self.lock:
                if self.started is not None:
                    self.done += time.perf_counter() - self.started
                self.started = None
                if self.timer is not None:
                    self.timer.cancel()
                    self.timer = None

    def _notice(self, name: str) -> None:
        with self.lock:
            key = self.what[-1] if self.what else ""  # one line per label, one for all unlabelled compilations
            if key in self.noticed or self.started is None:
                return
            self.noticed.add(key)
        what = key or f"numba kernels, starting with {name}"
        print(f"pneutele-gym: compiling {what} (once: later runs load them from numba's cache) ...",
              file=sys.stderr, flush=True)

    def seconds(self) -> float:
        with self.lock:
            running = 0.0 if self.started is None else time.perf_counter() - self.started
            return self.done + running


def _qualname(dispatcher: Any) -> str:
    fn = getattr(dispatcher, "py_func", None)
    if fn is None:
        return "compiled code"
    return f"{fn.__module__}.{fn.__qualname__}"


_CLOCK = _CompileClock()
_event.register("numba:compile", _CLOCK)


def compile_seconds() -> float:
    """Wall seconds this process has spent compiling with numba so far (outermost compilations only, so nested
    ones are not counted twice; loads from numba's cache are not compilations and are not counted).

    A wall-clock budget that should not count compilation subtracts the difference of two calls::

        c0, t0 = compile_seconds(), time.perf_counter()
        ...
        elapsed = time.perf_counter() - t0 - (compile_seconds() - c0)
    """
    return _CLOCK.seconds()


def compile_count() -> int:
    """How many functions numba has compiled in this process so far (one per function and signature; nested
    compilations counted each; loads from the cache not counted). Zero in a process whose cache was warm."""
    with _CLOCK.lock:
        return _CLOCK.count


@contextmanager
def compile_notice(what: str) -> Iterator[None]:
    """Within the block, the compile notice (printed on stderr when a compilation runs for more than
    :data:`NOTICE_AFTER` seconds: once per process for compilations outside such blocks) names ``what`` (e.g.
    ``"the stability evaluator's kernels"``) instead of the function, and is printed at most once per ``what``."""
    with _CLOCK.lock:
        _CLOCK.what.append(what)
    try:
        yield
    finally:
        with _CLOCK.lock:
            _CLOCK.what.pop()
