"""The options of the sampled-loop front doors: their defaults, and the validated records of one run.

:func:`loop_options` checks a :class:`LoopRequest` (the keywords of
:func:`~.closed_loop.closed_loop_spectrum`) into a :class:`LoopOptions`, :func:`twin_options` a :class:`TwinRequest`
(those of :func:`~.twin.twin_divergence`) into a :class:`TwinOptions`, before anything runs (a bad value raises
ValueError naming the argument). The resolution check (:mod:`.resolution`) rebuilds a run from these records with
``replace``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.checks import budget_seconds, nonnegative_time, positive_int, positive_time
from pneutele_gym.stability.core.jacobians import CLOSED_LOOP_STEP_NOTE, MIN_CLOSED_LOOP_STEP, check_fd_steps

FloatArray = npt.NDArray[np.float64]

#: The compiled path's tangent methods (:mod:`~.sampled_loop`): differences along the frame's columns, or the full
#: Jacobian.
TANGENTS = ("directional", "jacobian")
#: Default finite-difference step relative to ``state_scales()``.
CLOSED_LOOP_FD_STEP = 1e-5
#: Default resolution of the sampled loop's verdict [1/s].
CLOSED_LOOP_RESOLUTION = 0.05
#: Default wall-clock budget of a sequential run [s].
CLOSED_LOOP_MAX_SECONDS = 60.0
#: Default shortest horizon [s] before a sequential run takes its first decision look. The sampled loops have slow
#: transients (the paper-step SMC loop's 100 s-window exponent falls from 0.6 to 0.3 1/s over its first 300 s) and
#: correlation times of seconds: looks at ~10 s called chaotic loops "marginal" with intervals that 1000 s runs
#: (and twins) exclude (docs/stability.md).
CLOSED_LOOP_MIN_HORIZON = 100.0
#: Default initial separation relative to ``state_scales()``.
TWIN_PERTURBATION = 1e-5
#: Default samples between renormalisations.
TWIN_RENORM = 5
#: Default wall-clock budget of a twin run [s] (each count of a resolution check shares it).
TWIN_MAX_SECONDS = 60.0



BACKENDS = ("auto", "compiled", "environment")


def flag(value: Any, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _resolution(resolution: Any, tol: Any) -> float:
    value = resolution if resolution is not None else tol
    name = "resolution" if resolution is not None else "tol"
    if value is None:
        return CLOSED_LOOP_RESOLUTION
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a positive number [1/s], got {value!r}")
    return positive_time(value, name)


def _budget(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"max_seconds must be a positive number of seconds (or math.inf), got {value!r}") from None
    if isinstance(value, bool) or math.isnan(v) or v <= 0:
        raise ValueError(f"max_seconds must be a positive number of seconds (or math.inf), got {value!r}")
    return v


@dataclass(frozen=True)
class LoopOptions:
    """The validated keywords of one sampled-loop run (see :func:`closed_loop_spectrum` for each)."""

    t_final: float | None
    t_transient: float
    k: int | None
    seed: int | None
    reset: bool
    resolution: float
    sequential: bool
    max_seconds: float
    min_horizon: float
    fd_step: Any
    fd_scheme: str
    qr_interval: int
    q0: Any
    n_records: int
    deterministic: bool
    callback: Callable[[float, FloatArray], None] | None
    backend: str
    tangent: str
    kink_guard: bool

    def replace(self, **changes: Any) -> LoopOptions:
        return dataclasses.replace(self, **changes)


def loop_options(req: LoopRequest) -> LoopOptions:
    """Validate a request of :func:`~.closed_loop.closed_loop_spectrum` before anything runs; ValueError names
    the argument."""
    seq = flag(req.sequential, "sequential")
    T = None if req.t_final is None else positive_time(req.t_final, "t_final")
    ttr = nonnegative_time(req.t_transient, "t_transient")
    if T is not None and ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    if T is None and not seq:
        raise ValueError("t_final is needed when sequential=False (a fixed-horizon run)")
    res_val = _resolution(req.resolution, req.tol)
    wall_budget = _budget(req.max_seconds)
    min_hor = nonnegative_time(req.min_horizon, "min_horizon")
    if T is None and math.isinf(wall_budget):
        raise ValueError("t_final=None and max_seconds=inf: nothing would end an undecided run; give one of them")
    if req.fd_scheme not in ("central", "forward"):
        raise ValueError(f"fd_scheme must be 'central' or 'forward', got {req.fd_scheme!r}")
    if req.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {req.backend!r}")
    if req.tangent not in TANGENTS:
        raise ValueError(f"tangent must be one of {TANGENTS}, got {req.tangent!r}")
    guard = flag(req.kink_guard, "kink_guard")
    if req.backend == "compiled" and req.fd_scheme != "forward":
        raise ValueError("fd_scheme='central' needs backend='environment' (the compiled backend takes forward "
                         "differences and re-takes those that straddle a kink)")
    if req.seed is not None and (isinstance(req.seed, bool) or not isinstance(req.seed, int | np.integer)):
        raise ValueError(f"seed must be an integer or None, got {req.seed!r}")
    if req.n_batches is not None:
        positive_int(req.n_batches, "n_batches")
    if req.callback is not None and not callable(req.callback):
        raise ValueError(f"callback must be callable or None, got {req.callback!r}")
    if req.k is not None:
        positive_int(req.k, "k")
    _check_scalar_fd_step(req.fd_step)
    return LoopOptions(T, ttr, req.k, None if req.seed is None else int(req.seed), flag(req.reset, "reset"),
                       res_val, seq, wall_budget, min_hor, req.fd_step,
                       str(req.fd_scheme), positive_int(req.qr_interval, "qr_interval"), req.q0,
                       positive_int(req.n_records, "n_records"), flag(req.deterministic, "deterministic"),
                       req.callback,
                       str(req.backend), str(req.tangent), guard)


def _check_scalar_fd_step(fd_step: Any) -> None:
    if np.ndim(fd_step):
        return
    try:
        fd_scalar = float(fd_step)
    except (TypeError, ValueError):
        raise ValueError(f"fd_step must be a positive number (or one per state entry), got {fd_step!r}") from None
    if not (math.isfinite(fd_scalar) and fd_scalar > 0):
        raise ValueError(f"fd_step must be a positive number (or one per state entry), got {fd_step!r}")
    check_fd_steps(fd_step, np.array([fd_scalar]), MIN_CLOSED_LOOP_STEP, CLOSED_LOOP_STEP_NOTE)


@dataclass(frozen=True)
class TwinOptions:
    """The validated keywords of one twin run (see :func:`twin_divergence` for each)."""

    t_final: float
    t_transient: float
    perturbation: float
    renorm_interval: int
    seed: int | None
    reset: bool
    direction_seed: int
    n_records: int
    deterministic: bool
    backend: str
    max_seconds: float

    def replace(self, **changes: Any) -> TwinOptions:
        return dataclasses.replace(self, **changes)


def twin_options(req: TwinRequest) -> TwinOptions:
    """Validate a request of :func:`~.twin.twin_divergence` before anything runs; ValueError names the argument."""
    T = positive_time(req.t_final, "t_final")
    ttr = nonnegative_time(req.t_transient, "t_transient")
    if ttr >= T:
        raise ValueError(f"t_transient ({ttr}) must be smaller than t_final ({T})")
    d0 = positive_time(req.perturbation, "perturbation")
    if d0 >= 1.0:
        raise ValueError(f"perturbation must be small compared with 1 (a fraction of state_scales()), got {d0!r}")
    if req.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {req.backend!r}")
    if req.seed is not None and (isinstance(req.seed, bool) or not isinstance(req.seed, int | np.integer)):
        raise ValueError(f"seed must be an integer or None, got {req.seed!r}")
    if isinstance(req.direction_seed, bool) or not isinstance(req.direction_seed, int | np.integer):
        raise ValueError(f"direction_seed must be an integer, got {req.direction_seed!r}")
    return TwinOptions(T, ttr, d0, positive_int(req.renorm_interval, "renorm_interval"),
                       None if req.seed is None else int(req.seed), bool(req.reset), int(req.direction_seed),
                       positive_int(req.n_records, "n_records", minimum=16), bool(req.deterministic),
                       str(req.backend),
                       budget_seconds(req.max_seconds))


@dataclass(frozen=True)
class LoopRequest:
    """The options of :func:`~.closed_loop.closed_loop_spectrum`, one field per keyword (the defaults are the front
    door's). Pass one as ``options=``, or give the same names as keywords, which are shorthand for the fields
    (applied over ``options`` when both are given)."""

    #: longest simulated time of the run [s] (from the reset, or from the present state if ``reset=False``),
    #: transient included; ``None``: no limit but ``max_seconds`` (sequential only).
    t_final: float | None = None
    #: simulated time skipped at the start [s] (frame evolved, nothing accumulated).
    t_transient: float = 0.0
    #: number of exponents (largest first); default all entries of ``get_state()``.
    k: int | None = None
    #: seed of the reset (``reset=True``).
    seed: int | None = 0
    #: reset the environment first; otherwise start from its present state and time.
    reset: bool = True
    #: the verdict's resolution [1/s] (default :data:`CLOSED_LOOP_RESOLUTION`); ``tol`` is its old name.
    resolution: float | None = None
    #: stop as soon as the verdict is decided (default).
    sequential: bool = True
    #: wall-clock budget [s] (default 60; ``math.inf`` for none), for all the counts together.
    max_seconds: float = CLOSED_LOOP_MAX_SECONDS
    #: a sequential run takes no decision look before this accumulation time [s] (default
    #: :data:`CLOSED_LOOP_MIN_HORIZON`; shorter looks were found overconfident on these loops). A ``t_final``
    #: below it leaves a single look at the end.
    min_horizon: float = CLOSED_LOOP_MIN_HORIZON
    #: finite-difference step relative to ``state_scales()``; entry j moves by ``fd_step_j * scale_j`` (one per
    #: entry allowed by the Jacobian tangents, a scalar for the directional one). Actions are float32: steps below
    #: 1e-5 (``jacobians.MIN_CLOSED_LOOP_STEP``) are refused, their quotients being mostly rounding;
    #: ``settings["fd_step"]`` reports the steps used.
    fd_step: Any = CLOSED_LOOP_FD_STEP
    #: ``"forward"`` (the default) or ``"central"`` (environment backend only, 2n + 1 steps).
    fd_scheme: str = "forward"
    #: samples between re-orthonormalisations.
    qr_interval: int = 1
    #: initial frame (n x k); in units of ``state_scales()`` for the directional tangent.
    q0: Any = None
    #: fixed-horizon runs: about this many records (chunks of the accumulation period).
    n_records: int = 200
    #: ignored (kept for old callers).
    n_batches: int | None = None
    #: old name of ``resolution``.
    tol: float | None = None
    #: passed to ``policy.predict``.
    deterministic: bool = True
    #: called after every record as ``callback(time, running_exponents)`` (e.g. a progress bar).
    callback: Callable[[float, FloatArray], None] | None = None
    #: ``"compiled"`` (the k + 1 copies of a sample stepped together by one compiled call,
    #: :mod:`pneutele_gym.stability.loop.sampled_loop`), ``"environment"`` (the reference: ``set_state`` and
    #: ``step`` of the environment, n + 1 Python-level steps per sample) or ``"auto"`` (compiled when it can run
    #: the environment: an ideal loop with a compiled scenario, forward differences).
    backend: str = "auto"
    #: compiled backend: ``"directional"`` (k + 1 steps per sample along the frame's columns) or ``"jacobian"``
    #: (the reference's n + 1 coordinate steps; same numbers as the environment backend).
    tangent: str = "directional"
    #: compiled backend: re-take a difference whose step straddles one of the model's non-differentiable points
    #: (backward, else central; counted in ``settings["kink_samples"]``).
    kink_guard: bool = True
    #: check the verdict at two substep counts (default); False: one run at the env's own count.
    resolve: bool = True
    #: the first count of the resolution check (default ``RESOLVED_SUBSTEPS``).
    substeps: int | None = None

    def replace(self, **changes: Any) -> LoopRequest:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class TwinRequest:
    """The options of :func:`~.twin.twin_divergence`, one field per keyword (the defaults are the front door's).
    Pass one as ``options=``, or give the same names as keywords (shorthand, applied over ``options``)."""

    #: simulated time [s], transient included.
    t_final: float = 100.0
    #: simulated time skipped first [s] (the twin evolves, nothing is accumulated).
    t_transient: float = 10.0
    #: initial and renormalised separation, relative to ``state_scales()`` (scaled norm).
    perturbation: float = TWIN_PERTURBATION
    #: samples between renormalisations.
    renorm_interval: int = TWIN_RENORM
    #: seed of the reset.
    seed: int | None = 0
    #: reset first (else start from the present state and time).
    reset: bool = True
    #: seed of the random initial direction of the twin.
    direction_seed: int = 0
    #: records of the accumulation period (for the running estimate and the standard error).
    n_records: int = 256
    #: passed to ``predict``.
    deterministic: bool = True
    #: ``"auto"``, ``"compiled"`` (both trajectories stepped by one compiled call per sample) or
    #: ``"environment"`` (``set_state`` / ``step`` of the environment).
    backend: str = "auto"
    #: wall-clock budget [s] of all the counts together, counted after compilation; a run that reaches it stops
    #: early with ``stop_reason = "max_seconds"``.
    max_seconds: float = TWIN_MAX_SECONDS
    #: check the estimate at two substep counts (default); False: one run at the env's own count.
    resolve: bool = True
    #: the first count of the resolution check (default ``RESOLVED_SUBSTEPS``).
    substeps: int | None = None

    def replace(self, **changes: Any) -> TwinRequest:
        return dataclasses.replace(self, **changes)
