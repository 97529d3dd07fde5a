"""``PneumaticTeleop-v0``: bilateral teleoperation of a pneumatic cylinder under sliding mode control."""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pneutele_gym._indices import N_OBS, NX, X_P1, X_P2, X_XM, X_XS
from pneutele_gym.envs.config import CONTROL_PERIOD, RENDER_MODES, REWARD_SCALES, TeleopConfig, make_config
from pneutele_gym.envs.kernel import (
    INFO_NAMES,
    CopyBuffers,
    Drive,
    StepModel,
    copy_refresh,
    copy_step,
    new_buffers,
    step_config,
)
from pneutele_gym.envs.observation import OBS_NAMES, obs_offset_scale
from pneutele_gym.envs.realism import RealisticLoop
from pneutele_gym.layout import LOOP_STATE
from pneutele_gym.params import PneumaticParams, check_finite
from pneutele_gym.physics.jit import compiled_entry
from pneutele_gym.physics.loads import S_FM_HELD
from pneutele_gym.scenarios.scenario import Realization, Scenario

_FD_EPS = 1e-6  # [s] central-difference step for the rates of users' force functions
SET_STATE_MARGIN = 0.01  #: relative margin of set_state's x_s and u_prev checks (finite-difference perturbations)
_NO_PROFILE = np.array([np.nan, 0.0, 0.0])  # packed profile whose value is NaN (no intended position)
#: Options :meth:`PneumaticTeleopEnv.with_config` may change while keeping the present episode: they change how the
#: loop is integrated, acted on, rewarded or drawn, not what the episode's plant, scenario and loop memory are.
EPISODE_KEEPING_FIELDS = frozenset({"substeps", "action_mode", "residual_scale", "reward_weights", "render_mode"})


def pack_intended(real: Realization) -> np.ndarray:
    """The operator's intended position x_d(t) as a packed profile for the kernels (value NaN if it has none)."""
    xd = real.operator.x_d
    return _NO_PROFILE if xd is None else xd.pack()


def sample_python_forces(
    real: Realization, t: float, dt: float, stage_offsets: np.ndarray, ext: np.ndarray, dext: np.ndarray
) -> None:
    """Evaluate a realization's Python force functions for the period from ``t``: the samples at the RK4 stage
    times ``t + stage_offsets`` go into ``ext`` (columns F_h, F_ext), their rates at ``t + dt`` into ``dext``."""
    ts = t + stage_offsets
    t1 = t + dt
    for col, fn, name in ((0, real.fh_fn, "operator force_fn"), (1, real.fe_fn, "force_fn")):
        if fn is None:
            continue
        vals = np.asarray(fn(ts), dtype=np.float64)
        if vals.shape != ts.shape or not np.all(np.isfinite(vals)):
            raise ValueError(f"{name} must return finite values of shape {ts.shape} for times {ts[:2]}..., "
                             f"got {vals!r}")
        ext[:, col] = vals
        pair = np.asarray(fn(np.array([t1 - _FD_EPS, t1 + _FD_EPS])), dtype=np.float64)
        rate = (pair[1] - pair[0]) / (2.0 * _FD_EPS) if pair.shape == (2,) else math.nan
        if not math.isfinite(rate):
            raise ValueError(f"{name} must return finite values of shape (2,) for times {t1 - _FD_EPS!r}, "
                             f"{t1 + _FD_EPS!r} (its rate), got {pair!r}")
        dext[col] = rate


def check_action_array(action: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``action`` as a float64 array of exactly ``shape``, from an array or (nested) list of real numbers.

    Refuses, naming ``name``: strings, bools, complex, datetime and object values (``TypeError``), any other
    shape, scalars and 0-d arrays included (``ValueError``). Finiteness is the caller's check.
    """
    if isinstance(action, (str, bytes, bool, np.bool_)):
        raise TypeError(f"{name} must be an array of real numbers, got {type(action).__name__} {action!r}")
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be an array of real numbers (float or integer dtype), got dtype {arr.dtype} "
                        f"({action!r})")
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    return arr.astype(np.float64)


def obs_inside_bounds(obs: np.ndarray, low: np.ndarray, high: np.ndarray) -> bool:
    """True if every entry of ``obs`` lies in [low, high] (False for NaN)."""
    return bool(np.all((obs >= low) & (obs <= high)))


class PneumaticTeleopEnv(gym.Env):
    """
    ## Description

    A human moves a haptic master (a PHANTOM-type device, eq. 1 of the paper); a double-rod pneumatic
    cylinder driven by a proportional 5/3 valve (eqs. 2-11, Table 1) follows it under sliding mode control;
    the force F_ext that the slave's environment exerts is scaled by K_fs and rendered to the operator's
    hand (F_m = K_fs F_ext, eq. 23), which changes the master's motion. The model is the paper's, with the
    corrections of docs/errata.md and three things a real rig has: stroke end stops, a saturated 0-10 V
    valve command with 5 V neutral, and a 500 Hz controller (zero-order hold between samples).

    Each step is one 2 ms control period: the valve command is held while a compiled RK4 integrator
    advances master, slave, chambers, spool and LuGre friction over ``substeps`` substeps.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``. In ``action_mode="direct"`` the action is the valve command,
    u = 5 V + 5 V * a. In ``action_mode="residual"`` (the default) it is added, scaled, to the SMC command of
    this sample: u = u_SMC + residual_scale * 5 V * a, with u_SMC as the observation reports it (entry
    ``u_smc``, rounded to float32 like every action), so a zero residual applies exactly the command that
    ``SMCPolicy`` applies in direct mode. The applied command is clipped to [0, 10] V. An action is an array
    (or list) of shape ``(1,)`` of real numbers (float or integer dtype); values outside [-1, 1] are clipped to
    it. Anything else raises: a scalar, a 0-d or (1, 1) array, a string, a bool, a complex or datetime value
    (``TypeError``), a wrong shape, NaN or infinity (``ValueError``).

    ## Observation Space

    ``Box(-bound, bound, (15,), float32)``, each entry (value - offset) / scale (declared in
    ``pneutele_gym.layout.OBSERVATION``; see also docs/environment.md):

    | idx | name   | unit  | offset / scale                                   | Box bound |
    |-----|--------|-------|--------------------------------------------------|-----------|
    | 0   | e      | m     | 0 / 0.01 (e = x_s - x_m)                         | 100       |
    | 1   | e_dot  | m/s   | 0 / 0.1                                          | 1e3       |
    | 2   | x_m    | m     | L/2 / L/2                                        | 10        |
    | 3   | v_m    | m/s   | 0 / 0.5                                          | 200       |
    | 4   | a_m    | m/s^2 | 0 / 5                                            | 1e5       |
    | 5   | x_s    | m     | L/2 / L/2                                        | 1 (exact) |
    | 6   | v_s    | m/s   | 0 / 0.5                                          | 200       |
    | 7   | P1     | Pa    | (P_s + P_a)/2 / (P_s - P_a)/2                    | 10        |
    | 8   | P2     | Pa    | (P_s + P_a)/2 / (P_s - P_a)/2                    | 10        |
    | 9   | x_v    | m     | 0 / (K_v * 5 V)                                  | 2         |
    | 10  | F_ext  | N     | 0 / 100                                          | 1e5       |
    | 11  | S      | m/s^2 | 0 / 1 (sliding variable, eq. 37)                 | 1e9       |
    | 12  | int_e  | m s   | 0 / 1e-4                                         | 1e9       |
    | 13  | u_smc  | V     | 5 / 5 (SMC command of this sample, saturated)    | 1 (exact) |
    | 14  | u_prev | V     | 5 / 5 (command applied over the last period)     | 1 (exact) |

    Entries are scaled to order one in normal operation and never clipped. The bounds are Table 1's with the
    controller's model equal to the plant; in general each is the largest |observation| the entry's physical range
    on the plant gives under the controller's scaling (``pneutele_gym.envs.observation.obs_bounds``: the stroke,
    the plant's command range, |e| <= 2 L, ...), so they follow ``params``, ``controller_params`` and
    ``plant_randomization``. The bounds other than the exact ones lie far outside what the rig can reach; a
    state that leaves them raises ``FloatingPointError`` (the simulation would have left the physical range),
    never a silent clip.

    ## Rewards

    r = -( w_track (e / 1 mm)^2 + w_chatter (du / 1 V)^2 + w_transp (e_F / 1 N)^2 ), with e the tracking
    error at the end of the step, du the change of the applied command from the previous sample, and
    e_F = F_m / K_fs - F_env(x_m) the force-transparency error: the rendered force, scaled back, minus the
    force the environment would exert on the operator's hand at the master's position. Default weights
    ``{"tracking": 1.0, "chattering": 0.02, "transparency": 0.0}`` (reasoning in docs/environment.md). Random
    direct actions score about -1e4 per step (a tracking error of centimetres); SMC scores about -1.

    ## Starting State

    Master and slave at rest at the scenario's start position (e = 0), spool centred, bristles relaxed,
    both chambers at the scenario's pressure (3 bar by default). Random scenario draws (the ``mixed``
    preset, random operator motions, human force profiles) use the seeded ``np_random``.

    ## Episode End

    No termination (the end stops keep every state physical); truncation after ``episode_seconds``.

    ## Arguments

    ```python
    gym.make("PneumaticTeleop-v0", scenario="mixed", operator=None, episode_seconds=10.0,
             action_mode="residual", residual_scale=0.2, reward_weights=None, params=None, gains=None,
             controller_params=None, plant_randomization=None, substeps=None)
    gym.make("PneumaticTeleop-v0", config=TeleopConfig(scenario="mixed", ...))  # the same options as one record
    ```

    Every keyword is a field of :class:`pneutele_gym.envs.config.TeleopConfig`, which validates them once; with
    ``config=`` the keywords given besides it replace its fields. ``env.config`` is the record the environment
    was made from, and :meth:`with_config` makes a changed copy (after a reset, one that continues the episode).

    * ``scenario``: a preset name (``paper-step``, ``soft-spring``, ``stiff-spring``, ``human-force``,
      ``free-space``, ``mixed``) or a ``pneutele_gym.scenarios.Scenario``.
    * ``operator``: overrides the scenario's operator: a name (``constant-force``, ``periodic``,
      ``random-motion``, ``steps``) or a ``pneutele_gym.scenarios.Operator``.
    * ``episode_seconds``: episode length [s] in [0.002, 1e5] (a multiple of 2 ms is used: round(T / 2 ms) steps;
      less than one 2 ms step is refused).
    * ``action_mode``: ``"direct"`` or ``"residual"``; ``residual_scale``: fraction in (0, 2] of the 5 V half
      range that a residual action of 1 adds.
    * ``reward_weights``: dict with any of ``tracking``, ``chattering``, ``transparency``, each in [0, 1e6].
    * ``params``: ``PneumaticParams`` of the plant (Table 1 by default); ``gains``: ``SMCGains`` of the SMC
      (paper gains; ``SMCGains(phi=...)`` for the boundary-layer law). In residual mode the SMC with these gains is
      the base the residual adds to. Either may also be a mapping of its fields (YAML configs).
    * ``controller_params``: the ``PneumaticParams`` the SMC's model uses (default: ``params``, an exact model).
      A different one is model uncertainty as on a real rig: the plant evolves with ``params``, the SMC computes
      its command with ``controller_params``; the observation is scaled with ``controller_params`` too (what the
      controller knows). A mapping of fields is accepted.
    * ``plant_randomization``: a ``PlantRandomization`` (or a mapping of its spreads): relative spreads of mass,
      LuGre and viscous friction, discharge coefficient, valve gain and time constant, dead volumes, supply
      pressure and temperature; the plant of each episode is drawn from ``params`` with them, from the seeded
      ``np_random`` after the scenario's draws (``plant_params`` is the episode's plant). The SMC keeps
      ``controller_params``. Default None: the plant is ``params`` in every episode.
    * ``substeps``: RK4 substeps per 2 ms. ``None`` (default): 3 (``DEFAULT_SUBSTEPS``, docs/numerics.md), or
      more when the parameters and the scenario make the equations stiffer than 3 substeps resolve
      (``pneutele_gym.physics.integrator.required_substeps``; up to 500, beyond which the parameters are refused
      with a message naming them). An explicit value below the required count is refused.
    * ``render_mode``: ``None``, ``"rgb_array"`` (``render()`` returns an (H, W, 3) uint8 frame) or ``"human"``
      (a pygame window, updated every 10 steps, i.e. at ``metadata["render_fps"] = 50`` frames per simulated
      second). The frame shows the cylinder with both chambers shaded by pressure, the piston, rod and handle,
      the spring and its contact, the haptic handle with the operator's intended position, and arrows for F_ext
      and the rendered force F_m. Needs pygame (``pip install pneutele-gym[render]``).

    * ``sensors``: a ``pneutele_gym.estimation.SensorModel`` (noise and quantization of positions, pressures and
      force): the SMC then runs on Kalman-filter estimates (``estimator``: ``EstimatorSettings``) instead of the
      true state. ``channel``: a ``pneutele_gym.envs.channel.Channel`` (delay, jitter, packet loss, both
      directions; default ideal). ``observation``: ``"true"`` (default) or ``"estimated"`` (the controller's
      view; the keyword was ``observe`` before, which is refused with a ``TypeError`` naming the new one, so as
      not to be confused with the :meth:`observe` method).
      See docs/estimation.md. With any of these, ``get_state`` also holds the channel's contents, and it refuses
      when the loop is random (sensor noise, jitter, loss).

    ``info`` carries the raw physical signals at the end of the step (SI units, volts for commands):
    ``t, x_m, x_s, v_m, v_s, a_m, a_s, P1, P2, x_v, z, F_ext, F_m, F_h, F_env_master, u_smc, u_smc_raw,
    u_applied, S, int_e, e, x_d, stop_hits`` (``u_*`` in 0-10 V, ``u_smc_raw`` before saturation, ``x_d``
    the operator's intended position, or the master position ``x_m`` for an operator without one (a force
    operator), ``stop_hits`` the substeps in which a stop was hit). Every value is finite.

    ## Version History

    * v0: initial release.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(self, config: TeleopConfig | None = None, **options: Any) -> None:
        """Made from ``config`` (a :class:`~pneutele_gym.envs.config.TeleopConfig`) with ``options`` replaced in
        it, or from the keyword ``options`` alone (the fields of the config; validated there)."""
        cfg = self._config = make_config(config, **options)
        self.scenario, self.operator_override = cfg.scenario_object, cfg.operator_object
        self.episode_seconds, self.max_steps = cfg.episode_seconds, cfg.max_steps
        self.action_mode, self.residual_scale = cfg.action_mode, cfg.residual_scale
        self.reward_weights = cfg.reward_weights.as_dict()
        self.params, self.gains = cfg.params, cfg.gains
        #: The SMC's model of the plant (the plant's own parameters unless given).
        self.controller_params = cfg.model_params
        #: Relative spreads of the plant drawn per episode (None: the plant is ``params`` in every episode).
        self.plant_randomization = cfg.plant_randomization
        #: The plant of the present episode (``params`` unless ``plant_randomization`` draws another).
        self.plant_params = self.params
        self.substeps = n = cfg.resolved_substeps
        self.render_mode = cfg.render_mode
        self.channel, self.sensors = cfg.channel, cfg.sensors
        self.dt = CONTROL_PERIOD
        self._renderer: Any = None
        self._last_info: dict[str, Any] = {}
        self._nominal_par = self.params.as_array()
        low, high = cfg.observation_bounds(0.0)
        #: what set_state admits: the Box widened by its margin on x_s and u_prev (finite-difference perturbations)
        self._state_low, self._state_high = cfg.observation_bounds(SET_STATE_MARGIN)
        self.observation_space = spaces.Box(low, high, (N_OBS,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        offset, scale = obs_offset_scale(self.controller_params)
        self._model = StepModel(
            cpar=self.controller_params.as_array(), gains=self.gains.as_array(),
            cfg=step_config(self.dt, self.action_mode, self.residual_scale, self.reward_weights, REWARD_SCALES),
            n_sub=int(n), obs_offset=offset, obs_scale=scale, obs_low=low, obs_high=high,
        )
        self._use_buffers(new_buffers(n))
        self._drive = Drive(self._nominal_par, np.zeros(0), _NO_PROFILE)
        self._step_fn: Any = None  # copy_step / copy_refresh compiled for the types of the records (reset)
        self._refresh_fn: Any = None
        self._k = 0
        self._real: Realization | None = None
        self._realism = RealisticLoop(self, config=cfg) if cfg.realistic else None
        #: Whether the force rendered to the operator is the value the realistic loop delivered through the
        #: channel and holds for the period (its every sample writes it), rather than K_fs F_ext of the present
        #: state: set in each episode's packed scenario (``physics.loads.S_FM_HELD``) when the episode is drawn.
        self.rendered_force_held = self._realism is not None

    def _use_buffers(self, buf: CopyBuffers) -> None:
        """Take ``buf`` as the compiled step's buffers (and the RK4 stage times of its substep count)."""
        self._buf = buf
        # short names for the arrays of the buffers (the same arrays)
        self._x, self._ctl, self._sig, self._obs = buf.x, buf.ctl, buf.sig, buf.obs
        self._info_row, self._ext, self._dext = buf.info, buf.ext, buf.dext
        self._stage_offsets = np.arange(2 * self.substeps + 1) * (0.5 * self.dt / self.substeps)

    @property
    def config(self) -> TeleopConfig:
        """The options this environment was made from (``gym.make(id, config=env.config)`` makes its twin)."""
        return self._config

    def with_config(self, **changes: Any) -> PneumaticTeleopEnv:
        """A new environment made from ``config.replace(**changes)``; this one is not changed.

        Before the first reset it is simply that environment. After a reset it continues the present episode
        from where this one is: the same realized scenario, plant, random generator state, sample, loop state and
        realistic-loop memory, so ``env.with_config(substeps=n)`` is the same sampled loop integrated at ``n`` RK4
        substeps (the stability evaluator's resolution check). Mid-episode only the options that keep the
        episode meaningful may change (``EPISODE_KEEPING_FIELDS``: substeps, action_mode, residual_scale,
        reward_weights, render_mode); any other raises ``ValueError``.
        """
        new = type(self)(config=self._config.replace(**changes))
        if self._real is not None:
            others = sorted(set(changes) - EPISODE_KEEPING_FIELDS)
            if others:
                raise ValueError(f"with_config after reset() keeps the present episode, which {others} would change; "
                                 f"make a new environment instead: PneumaticTeleopEnv(config=env.config.replace(...))")
            new._continue_episode(self)
        return new

    def _continue_episode(self, other: PneumaticTeleopEnv) -> None:
        """Take over ``other``'s present episode (see :meth:`with_config`): copies of its generator, plant and
        episode arrays, its loop state and sample; the signals and observation recomputed at this substep count."""
        self._np_random = copy.deepcopy(other._np_random)
        self._np_random_seed = other._np_random_seed
        self._real, self.plant_params, self._k = other._real, other.plant_params, other._k
        self._drive = Drive(*(a.copy() for a in other._drive))
        for name in ("x", "ctl", "sig", "obs", "info", "dext"):
            getattr(self._buf, name)[...] = getattr(other._buf, name)
        self._last_info = dict(other._last_info)
        self._bind_kernels()
        self.refresh_signals()
        if other._realism is not None:
            # the loop's memory (filter, channel contents, controller integral), bound to this env
            self._realism = copy.deepcopy(other._realism, {id(other): self})
            self._realism.apply()

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"reset takes no options in the single environment, got {sorted(options)!r}")
        super().reset(seed=seed)
        self._real = self.draw_realization(self.np_random)
        self.plant_params, par = self.draw_plant(self.np_random)
        packed = self._real.packed
        if self.rendered_force_held:
            packed = packed.copy()  # the realistic loop writes the held force into it: the episode's own copy
            packed[S_FM_HELD] = 1.0
        self._drive = Drive(par, packed, pack_intended(self._real))
        if self._step_fn is None:
            self._bind_kernels()
        self._x[:] = self._real.initial_state
        self._ctl[:] = 0.0
        self._ctl[1] = self._x[X_XS] - self._x[X_XM]
        self._k = 0
        self._ext[:] = 0.0
        self._dext[:] = 0.0
        self.refresh_signals()
        if self._realism is not None:
            self._realism.reset()
        self._check_physical()
        info = self._info()
        self._last_info = info
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), info

    def draw_realization(self, rng: np.random.Generator) -> Realization:
        """The scenario of a new episode, its random draws made with ``rng`` (what :meth:`reset` starts)."""
        scen = self.scenario.sample(rng)
        if self.operator_override is not None:
            # the overriding operator's own start position wins: its motion begins at rest there
            own = self.operator_override.start_position()
            start = scen.initial_position() if own is None else own
            scen = Scenario(self.operator_override, scen.environment, start, scen.pressure, scen.name)
        return scen.realize(rng, self.params, self.episode_seconds)

    def draw_plant(self, rng: np.random.Generator) -> tuple[PneumaticParams, np.ndarray]:
        """The plant of a new episode and its kernel array: ``params``, or a draw of ``plant_randomization``
        made with ``rng`` (what :meth:`reset` does after :meth:`draw_realization`)."""
        if self.plant_randomization is None or self.plant_randomization.is_zero:
            return self.params, self._nominal_par
        plant = self.plant_randomization.sample(rng, self.params)
        return plant, plant.as_array()

    def step(self, action):
        if self._real is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        if self._real.has_python_forces:
            self._sample_python_forces(self._k * self.dt)
        reward, inside = self._step_fn(a, self._k, self._buf, self._drive, self._model)
        self._k += 1
        if not inside:
            self._raise_outside()
        if not (self._x[X_P1] > 0.0 and self._x[X_P2] > 0.0 and math.isfinite(reward)):
            self._raise_unphysical(reward)
        if self._realism is not None:
            self._realism.update()
        truncated = self._k >= self.max_steps
        info = self._info()
        self._last_info = info
        if self.render_mode == "human" and self._k % self._frame_skip == 0:
            self.render()
        return self._obs.copy(), reward, False, truncated, info

    # ------------------------------------------------------------------ rendering
    @property
    def _frame_skip(self) -> int:
        return max(1, int(round(1.0 / (self.metadata["render_fps"] * self.dt))))

    def render(self):
        """``rgb_array``: the present frame as an (H, W, 3) uint8 array; ``human``: draw it in a window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._real is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from pneutele_gym.envs.rendering import TeleopRenderer

            self._renderer = TeleopRenderer(self.params, self.render_mode, self.metadata["render_fps"])
        env = self._real.environment
        spring = (env.K, env.x_c) if env.K > 0 else None
        self._renderer.draw(self._last_info, spring)
        if self.render_mode == "human":
            self._renderer.show()
            return None
        return self._renderer.frame()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; a copy draws afresh
        state["_step_fn"] = state["_refresh_fn"] = None  # compiled entries do not pickle; a copy looks them up
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self._real is not None:
            self._bind_kernels()

    def _bind_kernels(self) -> None:
        """Look up the compiled step and refresh for the types of this environment's records (once: the records'
        array types never change)."""
        self._step_fn = compiled_entry(copy_step, 0.0, 0, self._buf, self._drive, self._model)
        self._refresh_fn = compiled_entry(copy_refresh, 0, self._buf, self._drive, self._model)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers
    def _check_action(self, action: Any) -> float:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
            a = float(action[0])  # the common case, without a conversion
        else:
            a = check_action_array(action, (1,), "action")[0]
        if not math.isfinite(a):
            raise ValueError(f"action must be finite, got {a!r}")
        return min(max(a, -1.0), 1.0)  # documented: actions outside the Box are clipped

    def _check_physical(self, low: np.ndarray | None = None, high: np.ndarray | None = None) -> None:
        """What step checks after every period, for the state a reset or a restored state gives (``low``,
        ``high``: the bounds, default the Box's)."""
        low = self._model.obs_low if low is None else low
        high = self._model.obs_high if high is None else high
        if not obs_inside_bounds(self._obs, low, high):
            self._raise_outside(low, high)
        bad = [k for k, v in zip(INFO_NAMES, self._info_row.tolist(), strict=True) if not math.isfinite(v)]
        if bad:
            raise FloatingPointError(f"the signals {bad} are not finite at t = {self._k * self.dt:.4f} s (plant "
                                     f"state {self._x!r}); check the gains, the scenario and its force functions")

    def _raise_unphysical(self, reward: float) -> None:
        if not math.isfinite(reward):
            raise FloatingPointError(f"the reward is not finite ({reward!r}) at t = {self._k * self.dt:.4f} s")
        raise FloatingPointError(
            f"a chamber pressure became <= 0 at t = {self._k * self.dt:.4f} s (P1 = {self._x[X_P1]!r} Pa, "
            f"P2 = {self._x[X_P2]!r} Pa; plant state {self._x!r}): the integrator did not resolve these parameters; "
            f"pass more substeps{self._outside_hint('P1')}"
        )

    def _raise_outside(self, low: np.ndarray | None = None, high: np.ndarray | None = None) -> None:
        low = self._model.obs_low if low is None else low
        high = self._model.obs_high if high is None else high
        inside = (self._obs >= low) & (self._obs <= high)
        i = int(np.flatnonzero(~inside)[0])  # also catches NaN
        raise FloatingPointError(
            f"observation {OBS_NAMES[i]!r} = {self._obs[i]!r} left its bound "
            f"{high[i]!r} at t = {self._k * self.dt:.4f} s (plant state {self._x!r}): "
            f"the simulation has left the physical range{self._outside_hint(OBS_NAMES[i])}"
        )

    def _outside_hint(self, name: str) -> str:
        """What to check when the state left its physical range: the scenario's spring, when there is one (a stiff
        or preloaded spring is what drives these parameters' fastest motions)."""
        env = None if self._real is None else self._real.environment
        if env is None or not env.K > 0.0:
            return ""
        d0 = self._real.initial_state[X_XS] - env.x_c if self._real is not None else 0.0
        d0 = abs(d0) if not env.one_sided else max(d0, 0.0)
        return (f"; the scenario's spring (stiffness {env.K:g} N/m, contact {env.x_c:g} m, "
                f"{'one-sided' if env.one_sided else 'two-sided'}, {env.K * d0:.4g} N at the start) drives it: a "
                f"softer or less compressed spring, or more substeps than {self.substeps}, keeps it in range")

    def _sample_python_forces(self, t: float) -> None:
        assert self._real is not None
        sample_python_forces(self._real, t, self.dt, self._stage_offsets, self._ext, self._dext)

    def refresh_signals(self) -> None:
        """Recompute the SMC command, signals, observation and info row for the present state and sample (what
        :meth:`set_state` and :meth:`set_time` do after changing them)."""
        assert self._real is not None
        if self._real.has_python_forces:
            self._sample_python_forces(self._k * self.dt - self.dt)  # puts the samples at t in the last row
        self._refresh_fn(self._k, self._buf, self._drive, self._model)

    def _info(self) -> dict[str, Any]:
        info = dict(zip(INFO_NAMES, self._info_row.tolist(), strict=True))
        info["stop_hits"] = int(info["stop_hits"])
        if self._realism is not None:
            info = self._realism.info(info)
        return info

    # ------------------------------------------------------------------ state access (analysis)
    @property
    def time(self) -> float:
        """Simulated time of the present sample [s]."""
        return self._k * self.dt

    @property
    def sample(self) -> int:
        """Index k of the present sample (time k dt)."""
        return self._k

    @property
    def model(self) -> StepModel:
        """The compiled step's shared, read-only arguments: the controller's parameter array and gains, the step
        configuration, the substeps and the observation's scaling and bounds (:class:`~pneutele_gym.envs.kernel.
        StepModel`). With :attr:`drive` and :attr:`buffers` it is what :func:`~pneutele_gym.envs.kernel.copy_step`
        takes: analysis code (the compiled stability path) steps copies of this environment with it."""
        return self._model

    @property
    def drive(self) -> Drive:
        """The present episode's plant parameter array, packed scenario and intended-position profile
        (:class:`~pneutele_gym.envs.kernel.Drive`; replaced at every reset, do not write into it)."""
        return self._drive

    @property
    def buffers(self) -> CopyBuffers:
        """The arrays the compiled step updates in place: plant state, controller memory, signals, observation,
        info row, force samples, scratch (:class:`~pneutele_gym.envs.kernel.CopyBuffers`). Read them; change the
        state only through :meth:`set_state`, which checks it (a value written into ``buffers.x`` directly skips
        those checks and is caught only by the step's own guard against an unphysical state: that is how the
        guard is tested)."""
        return self._buf

    @property
    def stage_offsets(self) -> np.ndarray:
        """Times of the RK4 stages within a period, from its start [s] (where Python force functions are
        sampled)."""
        return self._stage_offsets

    @property
    def realism(self) -> RealisticLoop | None:
        """The sensors / estimator / channel loop around the compiled step, or None for the ideal loop."""
        return self._realism

    @property
    def realization(self) -> Realization:
        """The realized scenario of the present episode (after reset)."""
        if self._real is None:
            raise RuntimeError("call reset() first")
        return self._real

    def get_state(self) -> np.ndarray:
        """A copy of the sampled closed loop's state: plant (x_s, v_s, P1, P2, x_v, z, x_m, v_m), then the
        controller's integral of e [m s] and the last applied command [V about neutral]; with a constant-delay
        channel, then the payloads in flight (master signals x_m, v_m, a_m, j_m per sample to the slave, then the
        forces to the master). Not available with sensor noise or a random channel (the loop is random)."""
        if self._realism is None:
            return np.concatenate([self._x, [self._ctl[0], self._ctl[2]]])
        return np.concatenate([self._x, [self._realism.int_e, self._ctl[2]], self._realism.extra_state()])

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_state` at the present time (SMC and observation recomputed).

        x_s and u_prev may lie up to 1 % of the stroke and of the command range beyond their ranges (the
        observation may then exceed its Box by as much: finite-difference perturbations of a state on a stop or at
        saturation); anything else outside is refused, and a refused state leaves the environment as it was.
        """
        arr = np.asarray(state, dtype=np.float64)
        n = NX + 2 + (0 if self._realism is None else self._realism.extra_scales().size)
        if arr.shape != (n,):
            raise ValueError(f"state must have shape ({n},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"state must be finite, got {arr!r}")
        if self._real is None:
            raise RuntimeError("call reset() before set_state()")
        p = self.params
        v = arr.tolist()  # plain floats in the messages below
        for i, name in ((X_P1, "P1"), (X_P2, "P2")):
            if not 0.0 < v[i] <= 3.0 * p.P_s:
                raise ValueError(f"state {name} = {v[i]!r} Pa must be in (0, 3 P_s] = (0, {3.0 * p.P_s:g}] Pa")
        # x_s and u_prev may exceed their ranges by 1 %: finite-difference perturbations of a state on a stop or
        # at a saturated command (the stability evaluator) step just past them; the next step projects them back
        m = SET_STATE_MARGIN
        if not -m * p.L <= v[X_XS] <= (1.0 + m) * p.L:
            raise ValueError(f"state x_s = {v[X_XS]!r} m is outside the stroke [0, {p.L}] m (1 % margin)")
        if not abs(v[NX + 1]) <= (1.0 + m) * p.u_max:
            raise ValueError(f"state u_prev = {v[NX + 1]!r} V (about the neutral) must be in "
                             f"[{-p.u_max}, {p.u_max}] V (1 % margin)")
        old = self.get_state()  # (refuses a random loop before anything changes)
        try:
            self._apply_state(arr)
            self._check_physical(self._state_low, self._state_high)
        except BaseException:
            self._apply_state(old)  # atomic: a refused state leaves the environment as it was
            raise

    def _apply_state(self, arr: np.ndarray) -> None:
        self._x[:] = arr[:NX]
        self._ctl[0] = arr[NX]
        self._ctl[1] = self._x[X_XS] - self._x[X_XM]
        self._ctl[2] = arr[NX + 1]
        self.refresh_signals()
        if self._realism is not None:
            self._realism.set_extra_state(arr[NX], arr[NX + 2:])

    def set_time(self, t: float) -> None:
        """Move the episode clock to the sample at time ``t`` [s] (a multiple of ``dt`` within the episode).

        The state is kept; the SMC command and the observation are recomputed for the new time. Analysis code
        (the stability evaluator) uses it with :meth:`set_state` to apply the map twice at the same instant.
        """
        t = check_finite("t", t)
        k = int(round(t / self.dt)) if abs(t) <= self.max_steps * self.dt + 1.0 else -1
        if not (0 <= k <= self.max_steps) or abs(k * self.dt - t) > 1e-9 * max(1.0, abs(t)):
            raise ValueError(f"t must be a sample time k * {self.dt} s with 0 <= k <= {self.max_steps}, got {t!r}")
        if self._real is None:
            raise RuntimeError("call reset() before set_time()")
        memory = None if self._realism is None else self._realism.extra_state()  # refuses a random loop
        self._k = k
        self.refresh_signals()
        if self._realism is not None:
            assert memory is not None
            self._realism.set_extra_state(self._realism.int_e, memory)  # the controller's view at the new time

    def state_scales(self) -> np.ndarray:
        """Typical magnitude of each entry of :meth:`get_state` (for finite differences)."""
        base = np.array([scale for _, scale in LOOP_STATE])
        return base if self._realism is None else np.concatenate([base, self._realism.extra_scales()])

    def observe(self) -> np.ndarray:
        """The observation of the present state."""
        return self._obs.copy()

    @property
    def observation_names(self) -> tuple[str, ...]:
        return OBS_NAMES
