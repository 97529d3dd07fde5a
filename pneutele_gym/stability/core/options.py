"""The options every spectrum run shares (flows and iterated maps), validated in one place.

Each driver validates its own time or iteration arguments and then calls :func:`spectrum_options` for the
rest: the state, the number of exponents, the record and chunk sizes, the step ceiling, the verdict's
resolution, the wall-clock budget, the finite-difference steps, the state's names and scales and the
initial tangent frame. A bad value raises ValueError naming the argument.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.checks import (
    as_scale,
    as_state,
    budget_seconds,
    n_exponents,
    positive_int,
    resolve_resolution,
)
from pneutele_gym.stability.core.frames import initial_frame
from pneutele_gym.stability.core.jacobians import MIN_REL_STEP, REL_STEP_CENTRAL, REL_STEP_FORWARD, check_fd_steps

FloatArray = npt.NDArray[np.float64]

#: Hard ceiling on integration steps / map iterations in one call (every loop is bounded).
MAX_STEPS_DEFAULT = 2_000_000_000
#: Default wall-clock budget of one sequential run [s].
DEFAULT_MAX_SECONDS = 60.0


@dataclass(frozen=True)
class SpectrumOptions:
    """Validated options of one run (see :func:`spectrum_options`)."""

    x: FloatArray  #: a finite float64 copy of the initial state
    k: int  #: number of exponents
    n_records: int  #: most chunks kept (even)
    chunk_steps: int
    max_steps: int
    resolution: float
    wall_budget: float  #: [s], may be inf
    rel_step: FloatArray  #: relative finite-difference step per entry
    scale: FloatArray  #: typical magnitude per entry
    q: FloatArray  #: initial orthonormal tangent frame (n x k)

    @property
    def n(self) -> int:
        return int(self.x.size)


def per_entry(value: Any, n: int, name: str, default: float) -> FloatArray:
    """A positive number or ``n`` positive numbers as an array of ``n`` (``default`` for ``None``)."""
    if value is None:
        return np.full(n, default)
    arr = np.array(value, dtype=np.float64).reshape(-1) if np.ndim(value) else np.full(n, float(value))
    if arr.shape != (n,) or not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be a positive number or {n} positive numbers, got {value!r}")
    return arr


def check_fd_scheme(fd_scheme: Any) -> str:
    if fd_scheme not in ("central", "forward"):
        raise ValueError(f"fd_scheme must be 'central' or 'forward', got {fd_scheme!r}")
    return str(fd_scheme)


def spectrum_options(
    *,
    x0: Any,
    k: Any,
    n_records: Any,
    chunk_steps: Any,
    max_steps: Any,
    resolution: Any,
    tol: Any,
    default_resolution: float,
    max_seconds: Any,
    sequential: Any,
    fd_step: Any,
    fd_scheme: Any,
    state_names: Any,
    scale: Any,
    q0: Any,
) -> SpectrumOptions:
    """Validate the shared options; ValueError names the first bad argument."""
    x = as_state(x0)
    n = x.size
    kk = n_exponents(k, n)
    records = positive_int(n_records, "n_records", minimum=2)
    records += records % 2
    chunk = positive_int(chunk_steps, "chunk_steps")
    ceiling = positive_int(max_steps, "max_steps")
    res_val = resolve_resolution(resolution, tol, default_resolution)
    wall = budget_seconds(max_seconds)
    if not isinstance(sequential, bool | np.bool_):
        raise ValueError(f"sequential must be True or False, got {sequential!r}")
    scheme = check_fd_scheme(fd_scheme)
    rel = per_entry(fd_step, n, "fd_step", REL_STEP_CENTRAL if scheme == "central" else REL_STEP_FORWARD)
    check_fd_steps(fd_step, rel, MIN_REL_STEP, "a difference quotient's rounding error is about eps / fd_step of "
                   "the derivative (0.22 % at the floor); below it the quotient is mostly rounding")
    if state_names is not None and len(state_names) != n:
        raise ValueError(f"state_names must have {n} entries, got {len(state_names)}")
    sc = as_scale(scale, x)
    q = initial_frame(n, kk, q0)
    return SpectrumOptions(x, kk, records, chunk, ceiling, res_val, wall, rel, sc, q)


def request_of(record: type[Any], options: Any, keywords: dict[str, Any], front_door: str) -> Any:
    """The request of one front-door call: ``options`` (default: ``record()``, the documented defaults) with the
    shorthand ``keywords`` applied over it. A keyword that is no field of ``record`` raises TypeError, as an
    unknown argument would."""
    names = {f.name for f in dataclasses.fields(record)}
    unknown = sorted(set(keywords) - names)
    if unknown:
        raise TypeError(f"{front_door}() got an unexpected keyword argument {unknown[0]!r}")
    if options is None:
        return record(**keywords)
    if not isinstance(options, record):
        raise TypeError(f"{front_door}(): options must be a {record.__name__}, got {type(options).__name__}")
    return dataclasses.replace(options, **keywords)


def field_values(request: Any, leave_out: tuple[str, ...] = ()) -> dict[str, Any]:
    """A request's fields by name (not copied), for a validator that takes them as keywords."""
    return {f.name: getattr(request, f.name) for f in dataclasses.fields(request) if f.name not in leave_out}
