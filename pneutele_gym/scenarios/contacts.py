"""What the slave touches: springs, a human's force, both, or a user's own force (F_ext of eq. 2).

Every slave environment has one interface: ``realize(rng, params, duration) -> EnvironmentForce``, the
force law evaluated in the kernels (see :mod:`pneutele_gym.physics.loads`):

    F_ext = H(t) - K (x_s - x_c)^+ - D xdot_s [x_s > x_c] - R(t) tanh(v / v_ref)  (+ fn(t))

with v the slave's velocity xdot_s for a resistive human, the master's xdot_m for an assistive one (who pushes
along the operator's intended motion, not along the slave's own). F_ext is positive in the +x_s direction; a spring
pushes back (negative) once compressed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pneutele_gym.params import PneumaticParams, check_finite, check_in_range, check_nonnegative, check_positive
from pneutele_gym.scenarios.profile import ZERO, Profile, check_band, constant, smooth_random

#: Allowed ranges (docs/model.md): a spring from a soft pad to a rigid wall, a human's push, a human's bandwidth.
SPRING_STIFFNESS_MAX = 1.0e7  #: [N/m]
SPRING_DAMPING_MAX = 1.0e5  #: [N s/m]
HUMAN_PEAK_MAX = 500.0  #: [N] (the cylinder itself pushes with at most A (P_s - P_a) = 424 N with Table 1)

TimeFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EnvironmentForce:
    """A realized slave environment (see the module docstring for the force law)."""

    K: float = 0.0
    x_c: float = 0.0
    D: float = 0.0
    one_sided: bool = True
    H: Profile = ZERO
    R: Profile = ZERO
    v_ref: float = 0.01
    fn: TimeFn | None = None
    r_on_master: bool = False  #: the velocity-dependent force R follows the master's velocity (assistive)


_NO_FORCE = EnvironmentForce()
_FORCE_DEFAULTS = dict(_NO_FORCE.__dict__)


def _force(**values: object) -> EnvironmentForce:
    """``EnvironmentForce(**values)`` (which checks nothing), its frozen fields set at once: a reset makes many."""
    out = object.__new__(EnvironmentForce)
    out.__dict__.update(_FORCE_DEFAULTS)
    out.__dict__.update(values)
    return out


class SlaveEnvironment:
    """Base class: subclasses implement :meth:`realize`."""

    name = "environment"

    def realize(self, rng: np.random.Generator, params: PneumaticParams, duration: float) -> EnvironmentForce:
        raise NotImplementedError

    def load_bounds(self) -> tuple[float, float, float]:
        """Largest (spring stiffness [N/m], contact damping [N s/m], peak / v_ref of a velocity-dependent force
        [N s/m]) this environment can realize: what the integrator's substep choice must resolve."""
        return 0.0, 0.0, 0.0

    def check_params(self, params: PneumaticParams) -> None:
        """Raise ``ValueError`` if this environment cannot act on a rig with ``params`` (e.g. outside its stroke)."""

    def spring(self) -> Spring | None:
        """The spring this environment holds (at most one), or None."""
        return None

    def preload(self, start: float) -> tuple[float, str]:
        """(largest compression [m] of this environment's spring at a start position ``start``, its description):
        the energy K d^2 / 2 it then holds can launch the piston (the integrator's substep choice must resolve that
        speed). (0, '') without a spring."""
        sp = self.spring()
        if sp is None:
            return 0.0, ""
        return sp.compression(start), repr(sp)

    def __add__(self, other: SlaveEnvironment) -> Combined:
        return Combined((self, other))


@dataclass(frozen=True)
class FreeSpace(SlaveEnvironment):
    """Nothing touches the slave: F_ext = 0."""

    name = "free"

    def realize(self, rng, params, duration):
        return _NO_FORCE  # immutable: shared


@dataclass(frozen=True)
class Spring(SlaveEnvironment):
    """A spring of ``stiffness`` [N/m] whose free end sits at ``contact`` [m].

    One-sided (the default): free space for x_s <= contact, F_ext = -stiffness (x_s - contact) -
    damping xdot_s beyond. ``one_sided=False`` gives the paper's linear spring of eq. 22 on both sides.
    """

    stiffness: float = 1200.0
    contact: float = 0.15
    damping: float = 0.0
    one_sided: bool = True
    name = "spring"

    def __post_init__(self) -> None:
        check_positive("stiffness", self.stiffness)
        check_in_range("stiffness", self.stiffness, 0.0, SPRING_STIFFNESS_MAX, "N/m")
        check_finite("contact", self.contact)
        check_nonnegative("contact", self.contact)
        check_nonnegative("damping", self.damping)
        check_in_range("damping", self.damping, 0.0, SPRING_DAMPING_MAX, "N s/m")
        if not isinstance(self.one_sided, (bool, np.bool_)):
            raise TypeError(f"one_sided must be a bool, got {type(self.one_sided).__name__} {self.one_sided!r}")

    def load_bounds(self):
        return float(self.stiffness), float(self.damping), 0.0

    def spring(self):
        return self

    def compression(self, x_s: float) -> float:
        """How far [m] the spring is compressed (one-sided) or stretched or compressed (two-sided) at x_s."""
        d = float(x_s) - float(self.contact)
        return abs(d) if not self.one_sided else max(d, 0.0)

    def check_params(self, params):
        if not 0.0 <= self.contact <= params.L:
            raise ValueError(f"Spring contact {self.contact!r} m is outside the stroke [0, {params.L}] m")

    def realize(self, rng, params, duration):
        return _force(K=float(self.stiffness), x_c=float(self.contact), D=float(self.damping),
                      one_sided=self.one_sided)


HUMAN_MODES = ("push", "resistive", "assistive")
#: [N s/m] the largest damping (positive or negative) a human's velocity-dependent force may add by default. A
#: human arm's mechanical impedance at the hand has a damping of order tens of N s/m in a relaxed posture and up to
#: a few hundred N s/m with the muscles co-contracted (docs/model.md, "The human at the slave").
HUMAN_MAX_DAMPING = 200.0
HUMAN_V_REF_MIN = 1e-4  #: [m/s] the smallest velocity scale of a human's velocity-dependent force


@dataclass(frozen=True)
class HumanForce(SlaveEnvironment):
    """A human pushing the slave's handle with a seeded random smooth force of peak ``peak`` [N].

    ``mode="push"``: F_ext = peak g(t), g a smooth random signal in [-1, 1] (band ``band`` Hz) that is
    resistive or assistive depending on the motion, as in the paper's Fig. 7 (70 N peak).
    ``mode="resistive"``: the force always opposes the slave's motion, magnitude R(t) = peak (1 + g(t))/2,
    F_ext = -R(t) tanh(xdot_s / v_ref). ``mode="assistive"``: a helper who pushes along the operator's intended
    motion, F_ext = +R(t) tanh(xdot_m / v_ref), with the master's velocity xdot_m (the operator's hand), not the
    slave's own, so the force is no negative damping of the slave.

    The switch's slope R / v_ref is a damping [N s/m] (positive for the resistive force, a feedback through the
    master for the assistive one). ``v_ref`` defaults to peak / ``max_damping``, so that slope never exceeds
    ``max_damping`` (:data:`HUMAN_MAX_DAMPING`, 200 N s/m: what a human arm's impedance can add); an explicit
    ``v_ref`` must respect it too.
    """

    peak: float = 70.0
    mode: str = "push"
    band: tuple[float, float] = (0.1, 1.0)
    v_ref: float | None = None  #: [m/s] velocity scale of the switch (default: peak / max_damping)
    max_damping: float = HUMAN_MAX_DAMPING  #: [N s/m] largest slope peak / v_ref of a resistive/assistive force
    name = "human-force"

    def __post_init__(self) -> None:
        check_positive("peak", self.peak)
        check_in_range("peak", self.peak, 0.0, HUMAN_PEAK_MAX, "N")
        if self.mode not in HUMAN_MODES:
            raise ValueError(f"mode must be one of {HUMAN_MODES}, got {self.mode!r}")
        check_band("band", self.band)
        check_positive("max_damping", self.max_damping)
        check_in_range("max_damping", self.max_damping, 0.0, SPRING_DAMPING_MAX, "N s/m")
        if self.v_ref is not None:
            v_ref = check_positive("v_ref", self.v_ref)
            check_in_range("v_ref", v_ref, HUMAN_V_REF_MIN, 1.0, "m/s")
            if self.mode != "push" and self.peak / v_ref > self.max_damping * (1.0 + 1e-12):
                raise ValueError(
                    f"v_ref = {v_ref!r} m/s gives a damping peak / v_ref = {self.peak / v_ref:.4g} N s/m, more than "
                    f"max_damping = {self.max_damping!r} N s/m (a human arm's); use v_ref >= "
                    f"{self.peak / self.max_damping:.4g} m/s or raise max_damping"
                )

    @property
    def velocity_scale(self) -> float:
        """The switch's velocity scale v_ref [m/s] in use: ``v_ref``, or peak / max_damping but no less than
        :data:`HUMAN_V_REF_MIN` (the least an explicit ``v_ref`` may be; a tiny peak then has a gentler slope
        than ``max_damping``, never a steeper one, and no v_ref rounds to 0)."""
        if self.v_ref is not None:
            return float(self.v_ref)
        return max(float(self.peak) / float(self.max_damping), HUMAN_V_REF_MIN)

    def load_bounds(self):
        return 0.0, 0.0, (0.0 if self.mode == "push" else float(self.peak) / self.velocity_scale)

    def realize(self, rng, params, duration):
        g = smooth_random(rng, duration, self.band)
        v_ref = self.velocity_scale
        if self.mode == "push":
            return _force(H=g.scaled(self.peak), v_ref=v_ref)
        mag = (constant(1.0) + g).scaled(0.5 * self.peak)
        if self.mode == "resistive":
            return _force(R=mag, v_ref=v_ref)
        return _force(R=mag.scaled(-1.0), v_ref=v_ref, r_on_master=True)


@dataclass(frozen=True)
class FunctionForce(SlaveEnvironment):
    """A user's own force at the slave: ``force_fn(t)`` [N], vectorized over a numpy array of times.

    Evaluated exactly at every RK4 stage time; its time derivative (for the SMC's dF_ext/dt) by central
    differences.
    """

    force_fn: TimeFn = field(default=lambda t: np.zeros_like(t))
    name = "function"

    def __post_init__(self) -> None:
        if not callable(self.force_fn):
            raise TypeError(f"force_fn must be callable, got {type(self.force_fn).__name__}")

    def realize(self, rng, params, duration):
        return EnvironmentForce(fn=self.force_fn)


@dataclass(frozen=True)
class Combined(SlaveEnvironment):
    """Several slave environments at once (forces add; at most one spring)."""

    parts: tuple[SlaveEnvironment, ...] = ()
    name = "combined"

    def __post_init__(self) -> None:
        for p in self.parts:
            if not isinstance(p, SlaveEnvironment):
                raise TypeError(f"Combined parts must be SlaveEnvironment objects, got {type(p).__name__}")
        flat: list[SlaveEnvironment] = []
        for p in self.parts:
            flat.extend(p._flat() if isinstance(p, Combined) else [p])
        if sum(isinstance(p, Spring) for p in flat) > 1:
            raise ValueError("Combined takes at most one Spring")
        object.__setattr__(self, "_flat_parts", tuple(flat))  # the parts are frozen: flattened once

    def load_bounds(self):
        k = d = r = 0.0
        for p in self._flat():
            pk, pd, pr = p.load_bounds()
            k, d, r = k + pk, d + pd, r + pr
        return k, d, r

    def check_params(self, params):
        for p in self._flat():
            p.check_params(params)

    def spring(self):
        for p in self._flat_tuple():
            if isinstance(p, Spring):
                return p
        return None

    def _flat(self) -> list[SlaveEnvironment]:
        return list(self._flat_tuple())

    def _flat_tuple(self) -> tuple[SlaveEnvironment, ...]:
        """The parts, nested Combined ones flattened (once: the parts are frozen)."""
        flat = self.__dict__.get("_flat_parts")
        if flat is None:  # e.g. unpickled from a version that did not keep it
            out: list[SlaveEnvironment] = []
            for p in self.parts:
                out.extend(p._flat_tuple() if isinstance(p, Combined) else (p,))
            flat = tuple(out)
            object.__setattr__(self, "_flat_parts", flat)
        return flat

    def realize(self, rng, params, duration):
        # the parts' forces summed in order (as EnvironmentForce fields, from those of EnvironmentForce())
        base = _NO_FORCE
        K, x_c, D, one_sided, H, R, v_ref_out = base.K, base.x_c, base.D, base.one_sided, base.H, base.R, base.v_ref
        fns: list[TimeFn] = []
        v_ref = None
        on_master: bool | None = None
        for p in self._flat_tuple():
            r = p.realize(rng, params, duration)
            if r.fn is not None:
                fns.append(r.fn)
            if not r.R.is_zero():
                if on_master is not None and (on_master != r.r_on_master or v_ref != r.v_ref):
                    raise ValueError("Combined takes resistive and assistive human forces only alike (all resistive "
                                     "or all assistive, with one v_ref)")
                v_ref = r.v_ref
                on_master = r.r_on_master
            if r.K > 0:
                x_c, one_sided = r.x_c, r.one_sided
            K, D, H, R = K + r.K, D + r.D, H + r.H, R + r.R
            if v_ref is not None:
                v_ref_out = v_ref
        fn: TimeFn | None = None
        if fns:

            def summed(t: np.ndarray) -> np.ndarray:
                return sum((f(t) for f in fns), start=np.zeros_like(t))

            fn = summed
        return _force(K=K, x_c=x_c, D=D, one_sided=one_sided, H=H, R=R, v_ref=v_ref_out, fn=fn,
                      r_on_master=bool(on_master))
