"""Parameters of the teleoperation rig, immutable, in SI units, validated on construction.

:class:`PneumaticParams` holds Table 1 of the paper (converted to SI) plus the few quantities the paper
uses elsewhere (the force scaling ``K_fs`` of eq. 23) or leaves out (the valve command range). Users copy
it with changes through :meth:`PneumaticParams.replace` (or :func:`dataclasses.replace`); every field is
checked when an instance is built, so a bad value fails where it is made, never later as a NaN.

:class:`SMCGains` holds the sliding mode controller's gains (section 3 of the paper).

Numba kernels never see these objects: :meth:`PneumaticParams.as_array` packs them into one float64 array
whose layout is :data:`PARAM_LAYOUT` (the fields, then the derived quantities), the single place where the mapping
is made; the kernels' index constants ``P_<field>`` are generated from it (:mod:`pneutele_gym._indices`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = [
    "PneumaticParams", "SMCGains", "PlantRandomization", "PAPER_PARAMS", "PAPER_GAINS", "PARAM_RANGES", "GAIN_RANGES",
    "PARAM_LAYOUT", "DERIVED", "check_finite", "check_positive", "check_in_range", "check_int",
]


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ``ValueError``/``TypeError`` naming ``name``."""
    if type(value) is float and math.isfinite(value):  # the common case first (a reset checks many)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise naming ``name``."""
    v = check_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    return v


def check_in_range(name: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """Return ``value`` as a float if it is finite and in [lo, hi], else raise naming ``name`` and the range."""
    v = check_finite(name, value)
    if not lo <= v <= hi:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}]{u}, got {v!r}")
    return v


def check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """Return ``value`` as an int if it is an integer (not a bool) in [lo, hi], else raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an integer {rng}, got {v!r}")
    return v


def check_nonnegative(name: str, value: Any) -> float:
    """Return ``value`` as a float if it is finite and >= 0, else raise naming ``name``."""
    v = check_finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return v


#: Physical ranges of every :class:`PneumaticParams` field (inclusive bounds, SI units; docs/model.md explains
#: each). They hold Table 1 with one to three orders of magnitude of margin on each side, and refuse what no
#: pneumatic rig of this kind has (a 1 mg piston, a 1 us valve, a 1.5 m spool travel); a value outside raises a
#: ``ValueError`` naming the field, when the object is made. Fields whose combination decides the stiffness of
#: the equations (valve gain, dead volume, orifice width) are further checked by the integrator's substep choice
#: (:func:`pneutele_gym.physics.integrator.required_substeps`).
PARAM_RANGES: dict[str, tuple[float, float, str]] = {
    "V0": (1e-6, 1e-2, "m^3"),
    "A": (1e-5, 1e-1, "m^2"),
    "L": (1e-2, 5.0, "m"),
    "M": (1e-2, 1e3, "kg"),
    "C": (0.05, 1.0, ""),
    "b": (0.01, 0.99, ""),
    "alpha": (1.0, 1.67, ""),
    "gamma": (1.01, 1.67, ""),
    "R": (100.0, 5000.0, "J/(kg K)"),
    "T": (150.0, 600.0, "K"),
    "K_v": (1e-6, 2e-3, "m/V"),
    "tau": (1e-4, 1.0, "s"),
    "P_a": (1e4, 2e5, "Pa"),
    "P_s": (1.1e4, 2e6, "Pa"),
    "w": (1e-4, 0.25, "m^2/m"),
    "B": (1e-3, 1e4, "N s/m"),
    "F_c": (1e-3, 1e3, "N"),
    "F_s": (1e-3, 2e3, "N"),
    "v_sv": (1e-4, 1.0, "m/s"),
    "sigma_0": (1.0, 1e6, "N/m"),
    "sigma_1": (1e-3, 1e4, "N s/m"),
    "m_m": (1e-3, 100.0, "kg"),
    "b_m": (1e-3, 1e3, "N s/m"),
    "k_m": (1e-3, 1e5, "N/m"),
    "K_fs": (1e-6, 1.0, ""),
    "subsonic_exponent": (0.25, 4.0, ""),
    "u_max": (0.1, 100.0, "V"),
}


@dataclass(frozen=True)
class PneumaticParams:
    """Physical parameters of master, slave, valve and air (Table 1 of the paper, SI units).

    Field names follow the paper's symbols (docs/model.md maps each one). Table 1 gives some values in
    other units; here they are converted: ``A`` 10.6 cm^2 -> 1.06e-3 m^2, ``K_v`` 0.25 mm/V -> 2.5e-4 m/V,
    ``tau`` 4.2 ms -> 4.2e-3 s, ``w`` 22.6 mm^2/mm -> 22.6e-3 m.
    """

    V0: float = 1.64e-4  #: cylinder inactive (dead) volume of each chamber [m^3]
    A: float = 10.6e-4  #: piston annulus area [m^2]
    L: float = 0.5  #: actuator stroke [m]
    M: float = 1.91  #: mass of the moving parts (piston, rod, handle) [kg]
    C: float = 0.7  #: valve discharge coefficient [-]
    b: float = 0.2  #: valve critical pressure ratio (Sanville / ISO 6358 'b') [-]
    alpha: float = 1.2  #: pressure-volume work correction factor [-]
    gamma: float = 1.4  #: ratio of specific heats of air [-]
    R: float = 287.0  #: gas constant of air [J/(kg K)]
    T: float = 300.0  #: supply air temperature [K]
    K_v: float = 2.5e-4  #: spool position gain [m/V]
    tau: float = 4.2e-3  #: valve first-order time constant [s]
    P_a: float = 1.0e5  #: atmospheric pressure [Pa]
    P_s: float = 5.0e5  #: supply pressure (absolute) [Pa]
    w: float = 22.6e-3  #: orifice area gradient [m^2/m]
    B: float = 70.0  #: viscous friction coefficient [N s/m]
    F_c: float = 32.9  #: Coulomb friction [N]
    F_s: float = 38.5  #: static (breakaway) friction [N]
    v_sv: float = 0.02  #: Stribeck velocity [m/s]
    sigma_0: float = 4500.0  #: LuGre bristle stiffness [N/m]
    sigma_1: float = 93.13  #: LuGre bristle damping [N s/m]
    m_m: float = 0.4  #: inertia of haptic device and arm [kg]
    b_m: float = 5.0  #: viscous coefficient of haptic device and arm [N s/m]
    k_m: float = 1000.0  #: stiffness of haptic device and arm [N/m]
    K_fs: float = 0.01  #: force scaling slave -> master, F_m = K_fs F_ext (eq. 23) [-]
    subsonic_exponent: float = 2.0
    """Exponent n of the subsonic flow law sqrt(1 - ((Pd/Pu - b)/(1 - b))^n).

    2 is Sanville's ellipse (ISO 6358), which the paper cites and whose ``b`` Table 1 gives; the paper
    prints (gamma - 1)/gamma (docs/errata.md, E1). Any value > 0 keeps the flow continuous at Pd/Pu = b.
    """
    u_max: float = 5.0  #: half range of the valve command: 0..10 V with 5 V neutral -> u in [-5, 5] V

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f.name, getattr(self, f.name))
        if not self.b < 1.0:
            raise ValueError(f"b (critical pressure ratio) must be in (0, 1), got {self.b!r}")
        if not self.gamma > 1.0:
            raise ValueError(f"gamma (ratio of specific heats) must be > 1, got {self.gamma!r}")
        if not self.P_s > self.P_a:
            raise ValueError(f"P_s (supply, {self.P_s!r} Pa) must exceed P_a (atmosphere, {self.P_a!r} Pa)")
        if not self.P_a / self.P_s < 1.0:
            raise ValueError("P_a / P_s must be < 1")
        if not self.F_s >= self.F_c:
            raise ValueError(f"F_s (static friction, {self.F_s!r} N) must be >= F_c (Coulomb, {self.F_c!r} N)")
        for name, (lo, hi, unit) in PARAM_RANGES.items():
            check_in_range(name, getattr(self, name), lo, hi, unit)
        if not self.alpha <= self.gamma:
            raise ValueError(f"alpha ({self.alpha!r}) must be <= gamma ({self.gamma!r}): the polytropic correction "
                             "lies between isothermal (1) and adiabatic (gamma)")

    def replace(self, **changes: Any) -> PneumaticParams:
        """A copy with ``changes`` applied (validated like any new instance)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: {[f.name for f in fields(self)]}")
        return dataclasses.replace(self, **changes)

    @property
    def gamma_bar(self) -> float:
        """gamma_bar = sqrt(gamma/R (2/(gamma+1))^((gamma+1)/(gamma-1))) [sqrt(kg K / J)] (text above eq. 9)."""
        g = self.gamma
        return math.sqrt(g / self.R * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))

    @property
    def sqrt_T(self) -> float:
        """sqrt(T) [sqrt(K)] of the choked flow law (derived once here rather than in every flow evaluation)."""
        return math.sqrt(self.T)

    # The derived quantities below are products and reciprocals of fields that the right-hand side would otherwise
    # recompute (or divide by) in every evaluation; the kernels read them from the packed array.

    @property
    def choked_gain(self) -> float:
        """C gamma_bar / sqrt(T) [sqrt(kg K / J) / sqrt(K)]: the choked flux per unit upstream pressure (eq. 10)."""
        return self.C * self.gamma_bar / self.sqrt_T

    @property
    def subsonic_gain(self) -> float:
        """C gamma_bar / (sqrt(T) (1 - b)): the gain of the subsonic flux written without the pressure ratio
        (:func:`pneutele_gym.physics.valve.orifice_flux`)."""
        return self.choked_gain / (1.0 - self.b)

    @property
    def gamma_RT(self) -> float:
        """gamma R T [J/kg] of eqs. 5, 6."""
        return self.gamma * self.R * self.T

    @property
    def alpha_gamma_A(self) -> float:
        """alpha gamma A [m^2] of eqs. 5, 6."""
        return self.alpha * self.gamma * self.A

    @property
    def inv_M(self) -> float:
        """1 / M [1/kg] (eq. 2)."""
        return 1.0 / self.M

    @property
    def inv_m_m(self) -> float:
        """1 / m_m [1/kg] (eq. 1)."""
        return 1.0 / self.m_m

    @property
    def inv_tau(self) -> float:
        """1 / tau [1/s] (eq. 11)."""
        return 1.0 / self.tau

    @property
    def inv_v_sv(self) -> float:
        """1 / v_sv [s/m] (the Stribeck curve, eq. 4)."""
        return 1.0 / self.v_sv

    def as_array(self) -> np.ndarray:
        """Pack into the float64 array the compiled kernels read (layout: :data:`PARAM_LAYOUT`, indices ``P_*``).

        The fields, then the derived quantities (:data:`DERIVED`: ``gamma_bar``, ``sqrt_T`` and the constants of
        the right-hand side, ``choked_gain`` ... ``inv_v_sv``), computed here from the fields, so an array always
        agrees with the object it packs.
        """
        out = np.empty(len(_INDEX), dtype=np.float64)
        for name, idx in _INDEX.items():
            out[idx] = getattr(self, name)
        return out


#: The derived quantities packed after the fields (properties of :class:`PneumaticParams`), in array order.
DERIVED = ("gamma_bar", "sqrt_T", "choked_gain", "subsonic_gain", "gamma_RT", "alpha_gamma_A", "inv_M", "inv_m_m",
           "inv_tau", "inv_v_sv")
#: The layout of :meth:`PneumaticParams.as_array`: the fields, then :data:`DERIVED`. Its index constants ``P_<name>``
#: and its length ``N_PARAMS`` are generated from it into :mod:`pneutele_gym._indices` (``python -m
#: pneutele_gym.layout --write``).
PARAM_LAYOUT: tuple[str, ...] = tuple(f.name for f in fields(PneumaticParams)) + DERIVED
_INDEX = {name: i for i, name in enumerate(PARAM_LAYOUT)}


@dataclass(frozen=True)
class SMCGains:
    """Gains of the sliding mode controller (eqs. 12-21; values of section 3).

    ``delta`` is the bandwidth of the integral sliding surface (eq. 12) [rad/s], ``K_rb`` the robustness
    gain of eq. 20 [m/s^3] and ``a`` the slope of the tanh that replaces sign(S) (eq. 21) [s^2/m].
    ``phi`` > 0 [m/s^2] selects the boundary-layer law instead: sign(S) is replaced by sat(S / phi) (linear inside
    |S| < phi, +-1 outside) and ``a`` is not used; ``phi = 0`` (the default) is the paper's tanh(a S).
    """

    delta: float = 60.0
    K_rb: float = 3000.0
    a: float = 1.0e4
    phi: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "phi":
                check_nonnegative(f.name, self.phi)
            else:
                check_positive(f.name, getattr(self, f.name))
        for name, (lo, hi, unit) in GAIN_RANGES.items():
            check_in_range(name, getattr(self, name), lo, hi, unit)

    def replace(self, **changes: Any) -> SMCGains:
        """A copy with ``changes`` applied (validated)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown SMC gain(s) {sorted(unknown)}; known: delta, K_rb, a, phi")
        return dataclasses.replace(self, **changes)

    @property
    def boundary_layer(self) -> bool:
        """True for the boundary-layer law sat(S / phi), False for the paper's tanh(a S)."""
        return self.phi > 0.0

    def to_dict(self) -> dict[str, float]:
        """The gains as a plain mapping (YAML-friendly; ``SMCGains(**d)`` rebuilds them)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def as_array(self) -> np.ndarray:
        """[delta, K_rb, a, phi] for the kernels (``G_*`` indices of :mod:`pneutele_gym._indices`)."""
        return np.array([self.delta, self.K_rb, self.a, self.phi], dtype=np.float64)


#: Plant parameters each :class:`PlantRandomization` spread scales (one common factor per entry).
RANDOMIZED_FIELDS: dict[str, tuple[str, ...]] = {
    "mass": ("M",),
    "lugre": ("F_c", "F_s", "sigma_0", "sigma_1"),
    "viscous": ("B",),
    "discharge": ("C",),
    "valve_gain": ("K_v",),
    "valve_tau": ("tau",),
    "dead_volume": ("V0",),
    "supply_pressure": ("P_s",),
    "temperature": ("T",),
}


@dataclass(frozen=True)
class PlantRandomization:
    """Relative spreads of the plant's parameters, drawn anew for every episode (domain randomization).

    Each entry is a relative half-width s in [0, 0.5]: at every reset the plant's parameters of that entry are
    multiplied by one common factor 1 + s U, U uniform on [-1, 1], drawn from the environment's seeded
    ``np_random`` after the scenario's own draws (so a seed gives the same operator and environment with or
    without randomization). ``lugre`` scales F_c, F_s, sigma_0 and sigma_1 together (F_s >= F_c is kept);
    ``dead_volume`` scales V0 of both chambers; ``supply_pressure`` scales P_s (absolute). Entries that are 0 draw
    nothing, so all-zero spreads reproduce the unrandomized episodes bit for bit. The controller keeps its own
    model (``controller_params`` of the environment, by default the nominal ``params``).
    """

    mass: float = 0.0
    lugre: float = 0.0
    viscous: float = 0.0
    discharge: float = 0.0
    valve_gain: float = 0.0
    valve_tau: float = 0.0
    dead_volume: float = 0.0
    supply_pressure: float = 0.0
    temperature: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = check_nonnegative(f.name, getattr(self, f.name))
            if v > 0.5:
                raise ValueError(f"{f.name} spread must be in [0, 0.5] (a relative half-width), got {v!r}")

    @classmethod
    def from_mapping(cls, value: Any) -> PlantRandomization:
        """A :class:`PlantRandomization` from itself or a mapping of its fields (YAML configs)."""
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise TypeError(f"plant_randomization must be a PlantRandomization or a mapping, got "
                            f"{type(value).__name__}")
        known = [f.name for f in fields(cls)]
        unknown = set(value) - set(known)
        if unknown:
            raise ValueError(f"unknown plant_randomization entr(y/ies) {sorted(unknown)}; known: {known}")
        return cls(**value)

    @property
    def is_zero(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def sample(self, rng: np.random.Generator, params: PneumaticParams) -> PneumaticParams:
        """The plant of one episode: ``params`` with every nonzero spread's factor drawn from ``rng``."""
        changes: dict[str, float] = {}
        for f in fields(self):
            s = float(getattr(self, f.name))
            if s == 0.0:
                continue
            factor = 1.0 + s * float(rng.uniform(-1.0, 1.0))
            for name in RANDOMIZED_FIELDS[f.name]:
                changes[name] = getattr(params, name) * factor
        return params.replace(**changes) if changes else params


#: Allowed ranges of the SMC gains (docs/model.md): the paper's gains with four orders of magnitude each way.
#: The surface S = e_ddot + 2 delta e_dot + delta^2 e + ... (eq. 12) multiplies by delta^3: beyond 1e4 rad/s
#: (a bandwidth far above the 500 Hz sampling) its terms overflow in double precision for millimetre errors.
GAIN_RANGES: dict[str, tuple[float, float, str]] = {
    "delta": (1e-2, 1e4, "rad/s"),
    "K_rb": (1e-3, 1e8, "m/s^3"),
    "a": (1e-2, 1e9, "s^2/m"),
}

PAPER_PARAMS = PneumaticParams()
PAPER_GAINS = SMCGains()
