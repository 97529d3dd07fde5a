"""The spectrum engine: the one loop every Lyapunov driver runs (advance, accumulate, look, stop, build).

A driver (a flow, an iterated map, the sampled loop under a policy, a renormalised twin) supplies a
:class:`Stepper`, an object that advances its state and its tangent copies over a number of *units* (QR
intervals, iterations or samples) and adds the ``ln |R_ii|`` of that stretch to a ``logs`` array; the engine
owns everything else, once:

* the transient (units advanced, nothing accumulated; the wall budget checked);
* the chunks of the accumulation period (a base chunk, doubled whenever the :class:`SpectrumAccumulator` merges
  its records, so records stay of equal length), cut into *calls* of at most ``Stepper.max_call`` units so that
  the wall budget is checked inside a long chunk: a run whose horizon is 1e12 s stops within ``max_seconds``;
* the stopping rule (decided at a look, the horizon reached, a step ceiling, the wall budget) and its
  ``stop_reason``;
* the result (:meth:`SpectrumAccumulator.result`).

The options of one run, after each driver has validated its own arguments, are one :class:`RunPlan`.
Cutting a chunk into several calls does not change the exponents: every stepper carries its state, frame and
QR phase across calls, and the logs are added in the same order.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.accumulator import SpectrumAccumulator
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import STOP_DECIDED, STOP_MAX_SECONDS, STOP_MAX_STEPS, STOP_T_FINAL

FloatArray = npt.NDArray[np.float64]


class StepLimit(Exception):
    """Raised by a stepper when the next call would exceed its step ceiling (``stop_reason = "max_steps"``)."""


class Stepper(Protocol):
    """What a driver gives the engine: its state and tangent copies, advanced a number of units at a time."""

    #: the largest number of units one :meth:`advance` call may take (bounds the wall time between budget checks)
    max_call: int

    def advance(self, units: int, logs: FloatArray) -> float:
        """Advance ``units`` units, adding ``ln |R_ii|`` to ``logs``; return the stretch's trace contribution
        (integral of ``trace J`` or sum of ``ln |det DF|``; ``nan`` when not available). May raise
        :class:`StepLimit` (nothing advanced) or :class:`~.errors.NonFiniteError`."""
        ...

    def end_chunk(self, logs: FloatArray) -> float:
        """Close a record: a pending re-orthonormalisation (its logs added) and any trace kept aside."""
        ...

    def lognorm(self) -> float:
        """``ln ||x / scale||`` of the present state (the boundedness check)."""
        ...


@dataclass(frozen=True)
class RunPlan:
    """The shape of one run, in units of the stepper.

    Attributes:
        k: number of exponents.
        unit_time: duration of one unit (exponents' time unit: s, or one iteration).
        base_units: units of a base record (a whole number of QR intervals).
        total_units: the most units accumulated after the transient (``None``: no limit but the budgets).
        transient_units: units advanced before the accumulation.
        transient_call: units per transient call (the budget is checked between them).
        wall_budget: wall-clock seconds for the whole run (may be ``inf``), counted from ``wall0``.
        wall0: ``time.perf_counter()`` at the start of the clock (after compilation).
        exhausted: the stop reason when ``total_units`` are done.
    """

    k: int
    unit_time: float
    base_units: int
    total_units: int | None
    transient_units: int
    transient_call: int
    wall_budget: float
    wall0: float
    #: the stop reason when ``total_units`` are done (``"t_final"``, or ``"max_steps"`` for a step ceiling)
    exhausted: str = STOP_T_FINAL

    def over_budget(self) -> bool:
        return _time.perf_counter() - self.wall0 > self.wall_budget


def run_transient(stepper: Stepper, plan: RunPlan, budget_message: str) -> None:
    """Advance the transient (frame evolved, nothing accumulated); ValueError if the budget ends in it."""
    left = plan.transient_units
    junk = np.zeros(plan.k)
    while left > 0:
        m = min(left, plan.transient_call, stepper.max_call)
        stepper.advance(m, junk)
        left -= m
        if plan.over_budget():
            raise ValueError(budget_message)
    stepper.end_chunk(junk)


def _one_record(stepper: Stepper, plan: RunPlan, want: int) -> tuple[int, FloatArray, float, str | None]:
    """Advance one record of up to ``want`` units in bounded calls: (units done, logs, trace, stop or None)."""
    logs = np.zeros(plan.k)
    trace = 0.0
    done = 0
    stop: str | None = None
    while done < want:
        m = min(want - done, stepper.max_call)
        try:
            trace += stepper.advance(m, logs)
        except StepLimit:
            stop = STOP_MAX_STEPS
            break
        done += m
        if done < want and plan.over_budget():
            stop = STOP_MAX_SECONDS
            break
    if done:
        trace += stepper.end_chunk(logs)
    return done, logs, trace, stop


def accumulate(
    stepper: Stepper,
    plan: RunPlan,
    acc: SpectrumAccumulator,
    *,
    sequential: bool,
    callback: Callable[[], None] | None = None,
) -> str:
    """Feed records of ``stepper`` to ``acc`` until the verdict is decided (``sequential``), the horizon is
    reached, the step ceiling or the wall budget ends; returns the stop reason."""
    done_total = 0
    while True:
        want = plan.base_units * acc.chunk_factor
        if plan.total_units is not None:
            want = min(want, plan.total_units - done_total)
        done, logs, trace, stop = _one_record(stepper, plan, want)
        if done:
            done_total += done
            acc.add(logs, done * plan.unit_time, lognorm=stepper.lognorm(), trace=trace)
            if callback is not None:
                callback()
        if stop is not None:
            return stop
        if sequential and acc.should_look() and acc.look().decided:
            return STOP_DECIDED
        if plan.total_units is not None and done_total >= plan.total_units:
            return plan.exhausted
        if plan.over_budget():
            return STOP_MAX_SECONDS


@dataclass(frozen=True)
class RunEnd:
    """Where a run ended, for the result builder: the final state, its entries' names, and the final orthonormal
    tangent frame (n x k, QR column order) in coordinates where a state entry j is measured in units of
    ``scale[j]`` (with it a marginal result names its neutral directions, :mod:`~.neutral`)."""

    final_state: Any
    state_names: tuple[str, ...] | None = None
    frame: Any = None
    scale: Any = None


def finish(acc: SpectrumAccumulator, stop: str, end: RunEnd, *, settings: dict[str, Any], wall0: float,
           empty_message: str) -> LyapunovResult:
    """The result builder: the accumulator's :class:`LyapunovResult` (ValueError with ``empty_message`` if
    nothing was accumulated), ``wall0`` the run's start on ``time.perf_counter``."""
    if acc.n_chunks == 0:
        raise ValueError(empty_message)
    settings = dict(settings)
    settings.setdefault("wall_limited", stop == STOP_MAX_SECONDS)
    # A direction the dynamics leave exactly unchanged has a cumulative log-stretch of exactly 0 and a variogram of
    # exactly 0: the standard-error fit then divides by zero on its way to the correct answer 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        return acc.result(stop_reason=stop, final_state=end.final_state, settings=settings,
                          wall_time=_time.perf_counter() - wall0, state_names=end.state_names, frame=end.frame,
                          scale=end.scale)


def run(
    stepper: Stepper,
    plan: RunPlan,
    acc: SpectrumAccumulator,
    *,
    sequential: bool,
    transient_message: str,
    callback: Callable[[], None] | None = None,
) -> str:
    """Transient, then accumulation (:func:`run_transient`, :func:`accumulate`); returns the stop reason."""
    if plan.transient_units:
        run_transient(stepper, plan, transient_message)
    with np.errstate(divide="ignore", invalid="ignore"):
        return accumulate(stepper, plan, acc, sequential=sequential, callback=callback)


def calls_for_seconds(seconds_per_unit: float, target: float = 0.25, ceiling: int = 1 << 22) -> int:
    """Units per call so that one call takes about ``target`` seconds (at least 1)."""
    if not (math.isfinite(seconds_per_unit) and seconds_per_unit > 0):
        return ceiling
    return int(max(1, min(ceiling, target / seconds_per_unit)))
