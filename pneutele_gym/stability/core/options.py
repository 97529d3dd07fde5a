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


def spectrum_options(req: Any, x0: Any, default_resolution: float) -> SpectrumOptions:
    """Validate the options a flow's and a map's request share (``FlowRequest``, ``MapRequest``: ``k``,
    ``n_records``, ``chunk_steps``, ``max_steps``, ``resolution``/``tol``, ``max_seconds``, ``sequential``,
    ``fd_step``, ``fd_scheme``, ``state_names``, ``scale``, ``q0``) for the initial state ``x0``; ValueError
    names the first bad argument."""
    x = as_state(x0)
    n = x.size
    kk = n_exponents(req.k, n)
    records = positive_int(req.n_records, "n_records", minimum=2)
    records += records % 2
    chunk = positive_int(req.chunk_steps, "chunk_steps")
    ceiling = positive_int(req.max_steps, "max_steps")
    res_val = resolve_resolution(req.resolution, req.tol, default_resolution)
    wall = budget_seconds(req.max_seconds)
    if not isinstance(req.sequential, bool | np.bool_):
        raise ValueError(f"sequential must be True or False, got {req.sequential!r}")
    scheme = check_fd_scheme(req.fd_scheme)
    rel = per_entry(req.fd_step, n, "fd_step", REL_STEP_CENTRAL if scheme == "central" else REL_STEP_FORWARD)
    check_fd_steps(req.fd_step, rel, MIN_REL_STEP, "a difference quotient's rounding error is about eps / fd_step of "
                   "the derivative (0.22 % at the floor); below it the quotient is mostly rounding")
    if req.state_names is not None and len(req.state_names) != n:
        raise ValueError(f"state_names must have {n} entries, got {len(req.state_names)}")
    sc = as_scale(req.scale, x)
    q = initial_frame(n, kk, req.q0)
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

