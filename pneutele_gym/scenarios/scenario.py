"""A scenario: who moves the master, what the slave touches, and where everything starts."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pneutele_gym._indices import NX, X_P1, X_P2, X_XM, X_XS
from pneutele_gym.params import PneumaticParams, check_finite, check_nonnegative, check_positive
from pneutele_gym.physics.loads import (
    S_B_H,
    S_D_ENV,
    S_HEADER,
    S_K_ENV,
    S_K_H,
    S_OFF_A,
    S_OFF_H,
    S_OFF_R,
    S_ONE_SIDED,
    S_R_MASTER,
    S_V_REF,
    S_X_C,
)
from pneutele_gym.scenarios.contacts import EnvironmentForce, SlaveEnvironment
from pneutele_gym.scenarios.operators import Operator, OperatorForce, TimeFn
from pneutele_gym.scenarios.profile import Profile


@dataclass(frozen=True)
class Scenario:
    """Operator at the master, environment at the slave, and the initial state.

    ``start`` is the initial position of slave and master [m] (both at rest, e = 0); None takes the
    operator's start position, or 0. ``pressure`` is the initial pressure of both chambers [Pa].
    """

    operator: Operator
    environment: SlaveEnvironment
    start: float | None = None
    pressure: float = 3.0e5
    name: str = "custom"

    def __post_init__(self) -> None:
        if not isinstance(self.operator, Operator):
            raise TypeError(f"operator must be an Operator, got {type(self.operator).__name__}")
        if not isinstance(self.environment, SlaveEnvironment):
            raise TypeError(f"environment must be a SlaveEnvironment, got {type(self.environment).__name__}")
        if self.start is not None:
            check_nonnegative("start", self.start)  # the stroke starts at 0; its end is checked against params.L
        check_finite("pressure", self.pressure)
        check_positive("pressure", self.pressure)

    def check_params(self, params: PneumaticParams) -> None:
        """Raise ``ValueError`` naming what does not fit a rig with ``params``: the start position outside the
        stroke, the pressure outside [P_a, P_s], a spring's contact outside the stroke (the environment calls this
        when it is made, so that a bad scenario fails at ``gym.make``, not at the first reset)."""
        x0 = self.initial_position()
        if not 0.0 <= x0 <= params.L:
            raise ValueError(f"scenario start position {x0!r} m is outside the stroke [0, {params.L}] m")
        if not params.P_a <= self.pressure <= params.P_s:
            raise ValueError(
                f"scenario pressure {self.pressure!r} Pa is outside [P_a, P_s] = [{params.P_a}, {params.P_s}] Pa"
            )
        self.environment.check_params(params)
        self.operator.check_params(params)

    def load_bounds(self) -> dict[str, float]:
        """The largest loads any draw of this scenario can put on the plant, as keyword arguments of
        :func:`pneutele_gym.physics.integrator.stiffness_rates` (for the substep choice)."""
        k, d, r = self.environment.load_bounds()
        k_h, b_h = self.operator.grip()
        return {"spring_stiffness": k, "spring_damping": d, "velocity_damper": r, "grip_stiffness": k_h,
                "grip_damping": b_h}

    def spring_preload(self, start: float | None = None) -> tuple[float, float, str]:
        """(stiffness [N/m], compression [m], description) of the spring at the start of an episode (from
        ``start``, default :meth:`initial_position`): the largest any draw of this scenario can start with (a
        preloaded spring's energy can launch the piston; the substep choice resolves that speed)."""
        x0 = self.initial_position() if start is None else float(start)
        d, what = self.environment.preload(x0)
        sp = self.environment.spring()
        return (0.0 if sp is None else float(sp.stiffness)), d, what

    def sample(self, rng: np.random.Generator) -> Scenario:
        """A fixed scenario samples itself (randomized families override this)."""
        return self

    def initial_position(self) -> float:
        if self.start is not None:
            return float(self.start)
        s = self.operator.start_position()
        return 0.0 if s is None else float(s)

    def realize(self, rng: np.random.Generator, params: PneumaticParams, duration: float) -> Realization:
        self.check_params(params)
        x0 = self.initial_position()
        op = self.operator.realize(rng, params, duration)
        env = self.environment.realize(rng, params, duration)
        state = np.zeros(NX)
        state[X_XS] = x0
        state[X_XM] = x0
        state[X_P1] = self.pressure
        state[X_P2] = self.pressure
        return Realization._of(self, op, env, pack(op, env), state)


@dataclass(frozen=True)
class Realization:
    """A scenario with its random draws made: the packed kernel array and the initial plant state."""

    scenario: Scenario
    operator: OperatorForce
    environment: EnvironmentForce
    packed: np.ndarray
    initial_state: np.ndarray
    fh_fn: TimeFn | None = field(init=False)
    fe_fn: TimeFn | None = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fh_fn", self.operator.fn)
        object.__setattr__(self, "fe_fn", self.environment.fn)

    @classmethod
    def _of(cls, scenario: Scenario, operator: OperatorForce, environment: EnvironmentForce, packed: np.ndarray,
            initial_state: np.ndarray) -> Realization:
        """``Realization(scenario, operator, environment, packed, initial_state)``, its frozen fields set at once
        (a reset makes one per copy)."""
        real = object.__new__(cls)
        real.__dict__.update(scenario=scenario, operator=operator, environment=environment, packed=packed,
                             initial_state=initial_state, fh_fn=operator.fn, fe_fn=environment.fn)
        return real

    @property
    def has_python_forces(self) -> bool:
        return self.fh_fn is not None or self.fe_fn is not None

    @property
    def has_intended_position(self) -> bool:
        """Whether the operator has an intended hand position x_d(t) (a motion operator does, a force operator
        does not)."""
        return self.operator.x_d is not None

    def intended_position(self, t: np.ndarray | float) -> np.ndarray:
        """The operator's intended hand position x_d(t) [m] at the time(s) ``t`` [s] (finite).

        Raises ``ValueError`` for an operator without one (a force operator, see :attr:`has_intended_position`);
        the environment's ``info["x_d"]`` reports the master position then.
        """
        xd = self.operator.x_d
        if xd is None:
            kind = type(self.scenario.operator).__name__
            raise ValueError(f"the operator ({kind}) of scenario {self.scenario.name!r} has no intended position "
                             "(check has_intended_position first)")
        return xd.value(t)


def pack(op: OperatorForce, env: EnvironmentForce) -> np.ndarray:
    """The kernel array of :mod:`pneutele_gym.physics.loads` for a realized operator and environment: the header,
    then the packed profiles A, H, R (:meth:`Profile.pack`), written into one array."""
    A, H, R = op.A, env.H, env.R
    n_a, n_h = A.packed_size, H.packed_size
    out = np.zeros(S_HEADER + n_a + n_h + R.packed_size)
    out[S_K_H] = op.k_h
    out[S_B_H] = op.b_h
    out[S_K_ENV] = env.K
    out[S_X_C] = env.x_c
    out[S_D_ENV] = env.D
    out[S_ONE_SIDED] = 1.0 if env.one_sided else 0.0
    out[S_V_REF] = env.v_ref
    out[S_R_MASTER] = 1.0 if env.r_on_master else 0.0
    out[S_OFF_A] = S_HEADER
    out[S_OFF_H] = S_HEADER + n_a
    out[S_OFF_R] = S_HEADER + n_a + n_h
    A.pack_into(out, S_HEADER)
    H.pack_into(out, S_HEADER + n_a)
    R.pack_into(out, S_HEADER + n_a + n_h)
    return out


__all__ = ["Scenario", "Realization", "pack", "Profile"]
