"""Scripted operators: the hand force F_h at the master (eq. 1).

Every operator has one interface: ``realize(rng, params, duration) -> OperatorForce``, which draws
whatever is random (with the environment's seeded generator) and returns the force law

    F_h(t) = A(t) - k_h x_m - b_h xdot_m  (+ fn(t) for user functions)

plus the intended hand position x_d(t) when the operator has one (for plots and metrics).

Motion operators (:class:`PeriodicMotion`, :class:`RandomMotion`, :class:`StepSequence`) model a hand that
moves its equilibrium position x_d(t) through the arm's own impedance (m_m, b_m, k_m of eq. 1), so that in
free space x_m = x_d; a grip impedance (k_h, b_h, default 0) can stiffen it. The rendered force
F_m = K_fs F_ext (eq. 23) then pushes the master off x_d, exactly as eq. 1 says.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pneutele_gym.params import (
    PneumaticParams,
    check_finite,
    check_in_range,
    check_int,
    check_nonnegative,
    check_positive,
)
from pneutele_gym.scenarios.profile import Profile, check_band, constant, smooth_random

TimeFn = Callable[[np.ndarray], np.ndarray]
#: Allowed magnitudes (docs/model.md): a hand's push at the master [N] (as a human's at the slave,
#: ``contacts.HUMAN_PEAK_MAX``), and a hand motion's amplitude [m]: x_d spans up to 2 |amplitude|, at most the
#: longest allowed stroke (5 m). Where the motion goes is checked against the rig's stroke when the environment is
#: made (:meth:`Operator.check_params`).
OPERATOR_FORCE_MAX = 500.0
MOTION_AMPLITUDE_MAX = 2.5
_NO_STEPS = np.zeros((0, 2))
_NO_STEPS.flags.writeable = False


@dataclass(frozen=True)
class OperatorForce:
    """A realized operator: F_h(t, x_m, v_m) = A(t) - k_h x_m - b_h v_m + fn(t)."""

    A: Profile
    k_h: float = 0.0
    b_h: float = 0.0
    fn: TimeFn | None = None
    x_d: Profile | None = None  #: intended hand position [m], if the operator has one


class Operator:
    """Base class: subclasses implement :meth:`realize`."""

    name = "operator"

    def realize(self, rng: np.random.Generator, params: PneumaticParams, duration: float) -> OperatorForce:
        raise NotImplementedError

    def start_position(self) -> float | None:
        """Where the master starts [m] (at rest), or None to start where the scenario says."""
        return None

    def grip(self) -> tuple[float, float]:
        """The grip impedance (k_h [N/m], b_h [N s/m]) that the operator adds to the master arm."""
        return float(getattr(self, "grip_stiffness", 0.0)), float(getattr(self, "grip_damping", 0.0))

    def intended_range(self) -> tuple[float, float] | None:
        """(lowest, highest) intended hand position [m] over any episode, or None for an operator without an
        intended position (a force)."""
        return None

    def check_params(self, params: PneumaticParams) -> None:
        """Raise ``ValueError`` naming the argument if the intended hand motion leaves [-L, 2 L]: the master range
        in which the tracking error stays inside its observation bound (|e| <= 2 L) wherever the slave is."""
        rng = self.intended_range()
        if rng is None:
            return
        lo, hi = rng
        L = params.L
        if not (-L <= lo and hi <= 2.0 * L):
            raise ValueError(f"{self!r}: the intended hand position spans [{lo:.4g}, {hi:.4g}] m, outside "
                             f"[-L, 2 L] = [{-L:g}, {2 * L:g}] m, the master range this rig's observation covers")


@njit(cache=True)
def _motion_rows(h, k, b, m):  # pragma: no cover (compiled)
    """The harmonic rows of m xdd + b xd + k x for the harmonic rows ``h`` of x (x = a sin + c cos per row)."""
    out = np.empty_like(h)
    for i in range(h.shape[0]):
        a = h[i, 0]
        c = h[i, 1]
        w = h[i, 2]
        out[i, 0] = (k - m * w * w) * a - b * w * c
        out[i, 1] = (k - m * w * w) * c + b * w * a
        out[i, 2] = w
    return out


def _motion_force(x_d: Profile, params: PneumaticParams, k_h: float, b_h: float) -> OperatorForce:
    """The force that makes the free master (plus grip impedance) follow x_d exactly."""
    k = params.k_m + k_h
    b = params.b_m + b_h
    m = params.m_m
    rows = _motion_rows(x_d.harmonics, float(k), float(b), float(m))
    steps = x_d.steps
    if len(steps):
        steps = steps.copy()
        steps[:, 1] *= k
    A = Profile.from_arrays(k * x_d.c0, rows, steps)
    out = object.__new__(OperatorForce)  # OperatorForce(A=A, k_h=k_h, b_h=b_h, x_d=x_d), its fields set at once
    out.__dict__.update(A=A, k_h=k_h, b_h=b_h, fn=None, x_d=x_d)
    return out


@dataclass(frozen=True)
class ConstantForce(Operator):
    """A constant hand force from t = 0 (the paper's 1 N of Figs. 2, 3) [N]."""

    force: float = 1.0
    name = "constant-force"

    def __post_init__(self) -> None:
        check_in_range("force", self.force, -OPERATOR_FORCE_MAX, OPERATOR_FORCE_MAX, "N")

    def realize(self, rng, params, duration):
        return OperatorForce(A=Profile(c0=float(self.force)))


@dataclass(frozen=True)
class PeriodicMotion(Operator):
    """The hand moves sinusoidally from rest: x_d(t) = start + amplitude (1 - cos(2 pi f t)) [m]."""

    start: float = 0.10
    amplitude: float = 0.05
    frequency: float = 0.25  #: [Hz]
    grip_stiffness: float = 0.0  #: k_h [N/m]
    grip_damping: float = 0.0  #: b_h [N s/m]
    name = "periodic"

    def __post_init__(self) -> None:
        check_finite("start", self.start)
        check_in_range("amplitude", self.amplitude, -MOTION_AMPLITUDE_MAX, MOTION_AMPLITUDE_MAX, "m")
        check_positive("frequency", self.frequency)
        check_nonnegative("grip_stiffness", self.grip_stiffness)
        check_nonnegative("grip_damping", self.grip_damping)

    def start_position(self):
        return self.start

    def intended_range(self):
        ends = (self.start, self.start + 2.0 * self.amplitude)
        return min(ends), max(ends)

    def realize(self, rng, params, duration):
        w = 2.0 * np.pi * self.frequency
        x_d = Profile.from_arrays(float(self.start + self.amplitude), np.array([[0.0, -float(self.amplitude), w]]),
                                  _NO_STEPS)
        return _motion_force(x_d, params, self.grip_stiffness, self.grip_damping)


@dataclass(frozen=True)
class RandomMotion(Operator):
    """Random band-limited hand motion from rest at ``start``, max |x_d - start| = ``amplitude`` [m].

    x_d(t) = start + sum_k c_k (1 - cos(w_k t)), frequencies drawn in ``band`` [Hz], seeded by the env.
    """

    start: float = 0.20
    amplitude: float = 0.08
    band: tuple[float, float] = (0.05, 0.6)
    n_harmonics: int = 5
    grip_stiffness: float = 0.0
    grip_damping: float = 0.0
    name = "random-motion"

    def __post_init__(self) -> None:
        check_finite("start", self.start)
        check_positive("amplitude", self.amplitude)
        check_in_range("amplitude", self.amplitude, 0.0, MOTION_AMPLITUDE_MAX, "m")
        check_band("band", self.band)
        check_int("n_harmonics", self.n_harmonics, 1, 100)
        check_nonnegative("grip_stiffness", self.grip_stiffness)
        check_nonnegative("grip_damping", self.grip_damping)

    def start_position(self):
        return self.start

    def intended_range(self):
        return self.start - self.amplitude, self.start + self.amplitude

    def realize(self, rng, params, duration):
        n = int(self.n_harmonics)
        f = rng.uniform(self.band[0], self.band[1], n)
        c = rng.uniform(-1.0, 1.0, n) / f
        w = 2.0 * np.pi * f
        h = np.zeros((n, 3))
        h[:, 1] = -c
        h[:, 2] = w
        dev = Profile.from_arrays(float(np.sum(c)), h, _NO_STEPS)
        peak = dev.peak_abs(duration)
        if not (math.isfinite(peak) and peak > 1e-6 * self.amplitude):
            # the motion is normalised to its peak over the duration; a span in which it has barely moved (a
            # duration far below the band's periods) would blow it up by amplitude / peak
            raise ValueError(f"RandomMotion: duration {duration!r} s is too short for band {self.band} Hz (the motion "
                             f"reaches only {peak:.3g} m before it is normalised to amplitude {self.amplitude} m)")
        dev = dev.scaled(self.amplitude / peak)
        x_d = constant(self.start) + dev
        return _motion_force(x_d, params, self.grip_stiffness, self.grip_damping)


@dataclass(frozen=True)
class StepSequence(Operator):
    """The hand's equilibrium jumps to ``positions[i]`` at ``times[i]`` [s], starting at rest at ``start``."""

    start: float = 0.10
    positions: tuple[float, ...] = (0.15, 0.10, 0.20)
    times: tuple[float, ...] = (0.5, 3.0, 6.0)
    grip_stiffness: float = 0.0
    grip_damping: float = 0.0
    name = "steps"

    def __post_init__(self) -> None:
        check_finite("start", self.start)
        if len(self.positions) != len(self.times):
            raise ValueError(
                f"positions and times must have the same length, got {len(self.positions)} and {len(self.times)}"
            )
        if not (all(type(p) is float and math.isfinite(p) for p in self.positions)
                and all(type(t) is float and 0.0 <= t < math.inf for t in self.times)):
            for i, (p, t) in enumerate(zip(self.positions, self.times, strict=True)):  # name what is wrong
                check_finite(f"positions[{i}]", p)
                check_nonnegative(f"times[{i}]", t)
        if list(self.times) != sorted(self.times):
            raise ValueError(f"times must be increasing, got {self.times!r}")
        check_nonnegative("grip_stiffness", self.grip_stiffness)
        check_nonnegative("grip_damping", self.grip_damping)

    def start_position(self):
        return self.start

    def intended_range(self):
        levels = [float(self.start), *map(float, self.positions)]
        return min(levels), max(levels)

    def realize(self, rng, params, duration):
        levels = [self.start, *self.positions]
        steps = np.array([[t, levels[i + 1] - levels[i]] for i, t in enumerate(self.times)],
                         dtype=np.float64).reshape(-1, 2)
        x_d = Profile.from_arrays(float(self.start), np.zeros((0, 3)), steps)
        return _motion_force(x_d, params, self.grip_stiffness, self.grip_damping)


@dataclass(frozen=True)
class FunctionOperator(Operator):
    """A user's own hand force: ``force_fn(t)`` [N] (vectorized over a numpy array of times), plus an
    optional grip impedance. It is evaluated exactly at every RK4 stage time; its time derivative for the
    SMC is taken by central differences."""

    force_fn: TimeFn = field(default=lambda t: np.zeros_like(t))
    grip_stiffness: float = 0.0
    grip_damping: float = 0.0
    start: float | None = None
    name = "function"

    def __post_init__(self) -> None:
        if not callable(self.force_fn):
            raise TypeError(f"force_fn must be callable, got {type(self.force_fn).__name__}")
        check_nonnegative("grip_stiffness", self.grip_stiffness)
        check_nonnegative("grip_damping", self.grip_damping)
        if self.start is not None:
            check_finite("start", self.start)

    def start_position(self):
        return self.start

    def realize(self, rng, params, duration):
        return OperatorForce(A=Profile(), k_h=self.grip_stiffness, b_h=self.grip_damping, fn=self.force_fn)


OPERATORS: dict[str, type[Operator]] = {
    "constant-force": ConstantForce,
    "periodic": PeriodicMotion,
    "random-motion": RandomMotion,
    "steps": StepSequence,
}


def make_operator(spec: str | Operator) -> Operator:
    """An operator from a name in :data:`OPERATORS` (default settings) or an :class:`Operator` instance."""
    if isinstance(spec, Operator):
        return spec
    if isinstance(spec, str):
        if spec not in OPERATORS:
            raise ValueError(f"unknown operator {spec!r}; known: {sorted(OPERATORS)}")
        return OPERATORS[spec]()
    raise TypeError(f"operator must be a name or an Operator, got {type(spec).__name__}")


__all__ = [
    "Operator",
    "OperatorForce",
    "ConstantForce",
    "PeriodicMotion",
    "RandomMotion",
    "StepSequence",
    "FunctionOperator",
    "OPERATORS",
    "make_operator",
    "smooth_random",
]
