"""Every option of ``PneumaticTeleop-v0`` in one frozen record, validated once: :class:`TeleopConfig`.

The single environment, the vector environment, the SB3 adapter, the realism loop and the stability evaluator's
rebuilt loops are all made from a :class:`TeleopConfig`; the keyword arguments of ``gym.make`` map onto its fields
one to one (:meth:`TeleopConfig.from_kwargs`)::

    cfg = TeleopConfig(scenario="soft-spring", action_mode="direct")
    env = gym.make("PneumaticTeleop-v0", config=cfg)            # the same env as gym.make(id, scenario=..., ...)
    finer = PneumaticTeleopEnv(config=cfg.replace(substeps=12))  # re-validated

A bad value raises when the record is made, ``ValueError`` (or ``TypeError`` for a wrong type) naming the field.
Besides checking each field, the record checks them together: the scenario and the operator against the plant's
stroke and pressures, the randomization spreads against the plant parameters' ranges, and the RK4 substep count
against the stiffness of the plant and the scenario (:attr:`TeleopConfig.resolved_substeps`). docs/environment.md
("Configuration") lists the fields.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneutele_gym.envs.channel import Channel
from pneutele_gym.envs.observation import obs_bounds
from pneutele_gym.estimation import EstimatorSettings, SensorModel
from pneutele_gym.params import (
    RANDOMIZED_FIELDS,
    PlantRandomization,
    PneumaticParams,
    SMCGains,
    check_in_range,
    check_nonnegative,
    check_positive,
)
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, MAX_SUBSTEPS, required_substeps, stiffness_rates
from pneutele_gym.scenarios.operators import Operator, make_operator
from pneutele_gym.scenarios.presets import make_scenario
from pneutele_gym.scenarios.scenario import Scenario

CONTROL_PERIOD = 0.002  #: [s] the rig's 500 Hz sampling
ACTION_MODES = ("direct", "residual")
OBSERVATION_MODES = ("true", "estimated")
RENDER_MODES = ("human", "rgb_array")
#: Reference magnitudes that make each reward term dimensionless: 1 mm, 1 V per sample, 1 N.
REWARD_SCALES = {"tracking": 1e-3, "chattering": 1.0, "transparency": 1.0}
#: Allowed ranges of the environment's options (docs/environment.md).
EPISODE_SECONDS_MAX = 1.0e5  #: [s] about 28 h, 5e7 steps
RESIDUAL_SCALE_MAX = 2.0  #: a residual of +-1 then spans the whole 0-10 V range from any SMC command
REWARD_WEIGHT_MAX = 1.0e6  #: keeps every reward term finite for any state inside the observation bounds


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's three terms (docs/environment.md, "Rewards"), each in [0, 1e6]."""

    tracking: float = 1.0  #: on (e / 1 mm)^2, the tracking error at the end of the step
    chattering: float = 0.02  #: on (du / 1 V)^2, the change of the applied command from the previous sample
    transparency: float = 0.0  #: on (e_F / 1 N)^2, the force-transparency error

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            name = f"reward_weights[{f.name!r}]"
            check_nonnegative(name, getattr(self, f.name))
            object.__setattr__(self, f.name, check_in_range(name, getattr(self, f.name), 0.0, REWARD_WEIGHT_MAX))

    @classmethod
    def from_mapping(cls, value: Any) -> RewardWeights:
        """The weights from ``None`` (the defaults), a ``RewardWeights`` or a dict of some of the weights (the
        others keep their defaults); unknown names raise ``ValueError``, another type ``TypeError``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise TypeError(f"reward_weights must be a dict, got {type(value).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = set(value) - set(known)
        if unknown:
            raise ValueError(f"unknown reward weight(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(**value)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


#: The default weights as a dict (what ``env.reward_weights`` holds without ``reward_weights``).
DEFAULT_REWARD_WEIGHTS = RewardWeights().as_dict()


def from_mapping(name: str, value: Any, cls: Any) -> Any:
    """``cls(**value)`` for a mapping (YAML configs), else ``value`` unchanged; unknown fields are named."""
    if not isinstance(value, dict):
        return value
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(value) - known
    if unknown:
        raise ValueError(f"{name}: unknown field(s) {sorted(unknown)}; known: {sorted(known)}")
    return cls(**value)


def check_spreads(spreads: PlantRandomization, params: PneumaticParams) -> None:
    """Refuse spreads that can draw a plant outside the parameters' ranges.

    Each entry's extreme factors 1 - s and 1 + s are applied to ``params`` (alone, then all entries together at
    either end); a plant a reset could draw but the parameters refuse raises ``ValueError`` naming the entry,
    ``plant_randomization.<entry>``, rather than the derived parameter in the middle of a later episode.
    """
    nonzero = {name: float(v) for name, v in spreads.to_dict().items() if v > 0.0}

    def draw(factors: dict[str, float]) -> None:
        changes = {f: getattr(params, f) * k for name, k in factors.items() for f in RANDOMIZED_FIELDS[name]}
        params.replace(**changes)

    for name, s in nonzero.items():
        for k in (1.0 - s, 1.0 + s):
            try:
                draw({name: k})
            except ValueError as exc:
                fields_ = ", ".join(RANDOMIZED_FIELDS[name])
                raise ValueError(f"plant_randomization.{name} = {s:g} can draw {fields_} x {k:g}, which the plant "
                                 f"parameters refuse ({exc}); lower the spread or change params") from None
    for k_sign in (-1.0, 1.0):
        try:
            draw({name: 1.0 + k_sign * s for name, s in nonzero.items()})
        except ValueError as exc:
            raise ValueError(f"plant_randomization {nonzero} can draw, with every entry at its "
                             f"{'lower' if k_sign < 0 else 'upper'} end together, a plant the parameters refuse "
                             f"({exc})") from None


def check_realism(sensors: Any, estimator: Any, channel: Any, observation: Any) -> None:
    """The options of the sensors / estimator / channel loop (:mod:`pneutele_gym.envs.realism`), each named."""
    if channel is not None and not isinstance(channel, Channel):
        raise TypeError(f"channel must be a Channel or None, got {type(channel).__name__}")
    if sensors is not None and not isinstance(sensors, SensorModel):
        raise TypeError(f"sensors must be a SensorModel or None, got {type(sensors).__name__}")
    if estimator is not None and not isinstance(estimator, EstimatorSettings):
        raise TypeError(f"estimator must be an EstimatorSettings or None, got {type(estimator).__name__}")
    if estimator is not None and sensors is None:
        raise ValueError("estimator settings need sensors=SensorModel(...)")
    if observation not in OBSERVATION_MODES:
        raise ValueError(f"observation must be one of {OBSERVATION_MODES}, got {observation!r}")


def spring_launch_speed(p: PneumaticParams, stiffness: float, compression: float) -> float:
    """The largest piston speed [m/s] a spring of ``stiffness`` compressed by ``compression`` at the start can
    give, with the pneumatic force's own (energy: M v^2 / 2 <= K d^2 / 2 + what the cylinder adds, whose speed
    is :func:`~pneutele_gym.physics.integrator.stiffness_rates`' min(f / B, sqrt(2 f L / M)), f = A (P_s - P_a))."""
    f_max = p.A * (p.P_s - p.P_a)
    v_pneumatic = min(f_max / p.B, math.sqrt(2.0 * f_max * p.L / p.M))
    return math.sqrt(stiffness * compression**2 / p.M + v_pneumatic**2)


@dataclass(frozen=True, repr=False)
class TeleopConfig:
    """The options of ``PneumaticTeleop-v0``, one field per keyword of ``gym.make`` (docs/environment.md).

    Frozen and validated when made (also by :meth:`replace`); hashable when its scenario and operator objects are.
    ``params``, ``gains``, ``controller_params`` and ``plant_randomization`` also take a mapping of fields (YAML
    configs), ``reward_weights`` a dict of some of the weights; they are stored as their records. ``repr`` names
    the fields that differ from their defaults.
    """

    #: A preset name (``paper-step``, ``soft-spring``, ``stiff-spring``, ``human-force``, ``free-space``, ``mixed``)
    #: or a :class:`~pneutele_gym.scenarios.Scenario`: the operator at the master, the slave's environment, the
    #: start.
    scenario: str | Scenario = "mixed"
    #: Overrides the scenario's operator: a name (``constant-force``, ``periodic``, ``random-motion``, ``steps``) or
    #: an :class:`~pneutele_gym.scenarios.Operator`; None keeps the scenario's.
    operator: str | Operator | None = None
    #: Episode length [s] in [0.002, 1e5]: round(T / 2 ms) steps, then ``truncated=True``.
    episode_seconds: float = 10.0
    #: ``"direct"`` (the action is the valve command) or ``"residual"`` (added, scaled, to the SMC command).
    action_mode: str = "residual"
    #: In (0, 2]: a residual action of 1 adds ``residual_scale`` x 5 V to the SMC command.
    residual_scale: float = 0.2
    #: The reward's weights (:class:`RewardWeights`; a dict of some of them also works).
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    #: The plant's parameters (Table 1, SI).
    params: PneumaticParams = field(default_factory=PneumaticParams)
    #: The SMC's gains.
    gains: SMCGains = field(default_factory=SMCGains)
    #: The model the SMC computes with and the observation's scaling; None: ``params``.
    controller_params: PneumaticParams | None = None
    #: Relative spreads of the plant drawn at every reset; None draws nothing.
    plant_randomization: PlantRandomization | None = None
    #: RK4 substeps per 2 ms period; None: ``DEFAULT_SUBSTEPS`` (3) raised to what the stiffness needs.
    substeps: int | None = None
    #: ``"rgb_array"``, ``"human"`` (pygame) or None.
    render_mode: str | None = None
    #: Noise and quantization of the instruments (:class:`~pneutele_gym.estimation.SensorModel`); None: ideal.
    sensors: SensorModel | None = None
    #: The Kalman filter's settings (needs ``sensors``); None: from the sensors' noise.
    estimator: EstimatorSettings | None = None
    #: Delay, jitter and loss between master and slave (:class:`~pneutele_gym.envs.channel.Channel`).
    channel: Channel = field(default_factory=Channel)
    #: ``"true"`` or ``"estimated"`` (the observation is the controller's view).
    observation: str = "true"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        scenario = make_scenario(self.scenario)
        operator = None if self.operator is None else make_operator(self.operator)
        check_positive("episode_seconds", self.episode_seconds)
        set_(self, "episode_seconds",
             check_in_range("episode_seconds", self.episode_seconds, 0.0, EPISODE_SECONDS_MAX, "s"))
        if self.episode_seconds < CONTROL_PERIOD:
            # an episode is a whole number of 2 ms steps, and the scenario's random motions are drawn for the
            # episode's span: a shorter one would run a step its motion was never drawn for
            raise ValueError(f"episode_seconds must be at least one control period ({CONTROL_PERIOD} s): an episode "
                             f"is a whole number of steps; got {self.episode_seconds!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        check_positive("residual_scale", self.residual_scale)
        set_(self, "residual_scale", check_in_range("residual_scale", self.residual_scale, 0.0, RESIDUAL_SCALE_MAX))
        set_(self, "reward_weights", RewardWeights.from_mapping(self.reward_weights))  # None: the defaults
        for name, cls, default in (("params", PneumaticParams, PneumaticParams), ("gains", SMCGains, SMCGains),
                                   ("controller_params", PneumaticParams, None)):
            article = "an" if cls is SMCGains else "a"
            value = from_mapping(name, getattr(self, name), cls)
            if value is None and default is not None:
                value = default()
            if value is not None and not isinstance(value, cls):
                raise TypeError(f"{name} must be {article} {cls.__name__}, got {type(value).__name__}")
            set_(self, name, value)
        if self.plant_randomization is not None:
            set_(self, "plant_randomization", PlantRandomization.from_mapping(self.plant_randomization))
            check_spreads(self.plant_randomization, self.params)
        s = self.substeps
        if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1):
            raise ValueError(f"substeps must be an integer >= 1 or None, got {s!r}")
        scenario.check_params(self.params)
        if operator is not None:
            own = operator.start_position()
            if own is not None and not 0.0 <= own <= self.params.L:
                raise ValueError(f"operator start position {own!r} m is outside the stroke [0, {self.params.L}] m")
            operator.check_params(self.params)
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {self.render_mode!r} is not supported; supported: {list(RENDER_MODES)}")
        check_realism(self.sensors, self.estimator, self.channel, self.observation)
        if self.channel is None:
            set_(self, "channel", Channel())
        # derived once (not fields: they follow from the fields)
        set_(self, "_scenario", scenario)
        set_(self, "_operator", operator)
        auto = max(DEFAULT_SUBSTEPS, needed_substeps(self, scenario, operator, self.substeps))
        set_(self, "_auto_substeps", auto)
        set_(self, "_substeps", auto if self.substeps is None else int(self.substeps))

    # ------------------------------------------------------------------ making and changing
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> TeleopConfig:
        """The config of ``gym.make("PneumaticTeleop-v0", **kwargs)``: one field per keyword (``None`` for
        ``reward_weights``, ``params``, ``gains`` or ``channel`` means the default, as the keywords always did);
        an unknown keyword raises ``TypeError``."""
        check_names(kwargs)
        return cls(**kwargs)

    def replace(self, **changes: Any) -> TeleopConfig:
        """A copy with ``changes`` (field names as in :meth:`from_kwargs`), validated again."""
        check_names(changes)
        return dataclasses.replace(self, **changes)

    def to_kwargs(self) -> dict[str, Any]:
        """The fields as keyword arguments (``TeleopConfig.from_kwargs(**cfg.to_kwargs()) == cfg``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    # ------------------------------------------------------------------ derived
    @property
    def scenario_object(self) -> Scenario:
        """The scenario (a preset name looked up)."""
        return self._scenario  # type: ignore[attr-defined]

    @property
    def operator_object(self) -> Operator | None:
        """The overriding operator (a name made into an :class:`~pneutele_gym.scenarios.Operator`), or None."""
        return self._operator  # type: ignore[attr-defined]

    @property
    def resolved_substeps(self) -> int:
        """The RK4 substeps per period the environment takes: ``substeps``, or :attr:`auto_substeps`."""
        return self._substeps  # type: ignore[attr-defined]

    @property
    def auto_substeps(self) -> int:
        """The count ``substeps=None`` takes: the default (``DEFAULT_SUBSTEPS``) raised to what the stiffness of
        the parameters and the scenario needs (the fewest substeps an explicit count may have, if more than 3)."""
        return self._auto_substeps  # type: ignore[attr-defined]

    @property
    def model_params(self) -> PneumaticParams:
        """The SMC's model of the plant: ``controller_params``, or ``params``."""
        return self.params if self.controller_params is None else self.controller_params

    @property
    def max_steps(self) -> int:
        """Steps of an episode: round(episode_seconds / 2 ms)."""
        return max(1, int(round(self.episode_seconds / CONTROL_PERIOD)))

    @property
    def realistic(self) -> bool:
        """Whether the sensors / estimator / channel loop runs (sensors, a non-ideal channel or
        ``observation="estimated"``)."""
        return self.sensors is not None or not self.channel.is_ideal or self.observation != "true"

    def observation_bounds(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The observation Box's bounds: the physical ranges of the plant under the controller's scaling
        (:func:`~pneutele_gym.envs.observation.obs_bounds`, with ``margin``), for ``params`` and, under
        ``plant_randomization``, for every plant the spreads can draw. Each entry's range depends on at most one
        randomized field (the pressures on P_s, the spool on K_v), so the largest bound over the plants with one
        spread at either end is the largest over all draws."""
        plants = [self.params]
        spreads = self.plant_randomization
        if spreads is not None:
            for name, group in RANDOMIZED_FIELDS.items():
                s = float(getattr(spreads, name))
                if s > 0.0:
                    plants += [self.params.replace(**{f: getattr(self.params, f) * (1.0 + sign * s) for f in group})
                               for sign in (-1.0, 1.0)]
        high = np.max([obs_bounds(p, self.model_params, margin, self.gains.delta)[1] for p in plants], axis=0)
        return -high, high

    def __repr__(self) -> str:
        changed = [f"{f.name}={getattr(self, f.name)!r}" for f in dataclasses.fields(self)
                   if getattr(self, f.name) != _default(f)]
        return f"TeleopConfig({', '.join(changed)})"


_FIELDS = {f.name: f for f in dataclasses.fields(TeleopConfig)}


def _default(f: dataclasses.Field[Any]) -> Any:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def check_names(options: dict[str, Any]) -> None:
    """Refuse, with ``TypeError``, keywords that are no field of :class:`TeleopConfig`."""
    if "observe" in options:
        raise TypeError(f"observe={options['observe']!r}: the option is now called observation= (observe() is the "
                        "method that returns the present observation)")
    unknown = sorted(set(options) - set(_FIELDS))
    if unknown:
        raise TypeError(f"unknown option(s) {unknown} of PneumaticTeleop-v0; known: {list(_FIELDS)}")


def make_config(config: TeleopConfig | None = None, **options: Any) -> TeleopConfig:
    """``config`` with ``options`` replaced, or the config of the keyword ``options`` alone (what the env, the
    vector env and the SB3 adapter are made from)."""
    if config is None:
        return TeleopConfig.from_kwargs(**options)
    if not isinstance(config, TeleopConfig):
        raise TypeError(f"config must be a TeleopConfig, got {type(config).__name__}")
    return config.replace(**options) if options else config


def needed_substeps(cfg: TeleopConfig, scenario: Scenario, operator: Operator | None, substeps: int | None) -> int:
    """The fewest RK4 substeps per period that resolve the fastest rate of the equations for ``cfg``'s plant (and
    spreads), ``scenario`` and ``operator``; ``ValueError`` naming the rate when that is more than
    ``MAX_SUBSTEPS``, or when ``substeps`` (an explicit count, or None) is fewer."""
    loads = scenario.load_bounds()
    if operator is not None:
        loads["grip_stiffness"], loads["grip_damping"] = operator.grip()
    rates = stiffest_rates(cfg, scenario, operator, loads)
    need, which = required_substeps(CONTROL_PERIOD, rates)
    rate, names = rates[which]
    why = (f"the fastest rate of the equations, the {which} ({rate:.3g} 1/s, set by {names}), needs "
           f"{need} RK4 substeps per {CONTROL_PERIOD * 1e3:g} ms")
    if need > MAX_SUBSTEPS:
        raise ValueError(f"these parameters are too stiff to simulate: {why} (at most {MAX_SUBSTEPS}); "
                         "change the parameters named")
    if substeps is not None and substeps < need:
        raise ValueError(f"substeps = {substeps} is too few: {why}")
    return int(need)


def stiffest_rates(cfg: TeleopConfig, scenario: Scenario, operator: Operator | None,
                   loads: dict[str, float]) -> dict[str, tuple[float, str]]:
    """The rates of :func:`~pneutele_gym.physics.integrator.stiffness_rates` for ``cfg.params``, or, under
    ``plant_randomization``, each rate at the stiffest plant the spreads can draw for it.

    Every rate is monotone in each parameter, so its largest value over the box of draws lies at the corner
    where each spread's factor (1 - s or 1 + s) is the one that raises it, whatever the other factors are.
    """
    own = None if operator is None else operator.start_position()
    K, d, what = scenario.spring_preload(own)

    def rates_of(p: PneumaticParams) -> dict[str, tuple[float, str]]:
        out = stiffness_rates(p, **loads)
        if K > 0.0 and d > 0.0:
            # a spring compressed at the start holds K d^2 / 2, which can launch the piston far faster than
            # the pneumatic force alone: the bristles' rate sigma_0 v / F_c at that speed
            v = spring_launch_speed(p, K, d)
            rate = p.sigma_0 * v / p.F_c
            if rate > out["bristles"][0]:
                out["bristles"] = (rate, f"sigma_0, F_c, M and {what}, compressed {d:.4g} m at the start "
                                         f"({K * d:.4g} N), which can launch the piston at {v:.4g} m/s")
        return out

    nominal = rates_of(cfg.params)
    spreads = cfg.plant_randomization
    if spreads is None or spreads.is_zero:
        return nominal
    groups = [(fields_, float(getattr(spreads, name))) for name, fields_ in RANDOMIZED_FIELDS.items()
              if getattr(spreads, name) > 0.0]

    def scaled(p: PneumaticParams, fields_: tuple[str, ...], factor: float) -> PneumaticParams:
        return p.replace(**{f: getattr(p, f) * factor for f in fields_})

    # For each group, the two one-sided rate dictionaries (from the nominal plant).
    sides = [(rates_of(scaled(cfg.params, f, 1.0 - s)), rates_of(scaled(cfg.params, f, 1.0 + s)))
             for f, s in groups]
    worst = {}
    for key in nominal:
        corner = cfg.params
        for (fields_, s), (low, high) in zip(groups, sides, strict=True):
            corner = scaled(corner, fields_, 1.0 + s if high[key][0] > low[key][0] else 1.0 - s)
        worst[key] = rates_of(corner)[key]
    return worst
