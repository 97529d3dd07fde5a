"""Sensors, state estimation and the communication channel around the compiled step (single env).

With ``sensors=`` and/or a non-ideal ``channel=``, the SMC no longer reads the true plant state. Every 2 ms:

1. the instruments measure x_s, x_m, P1, P2 and F_ext (:class:`~pneutele_gym.estimation.SensorModel`, with the
   environment's seeded ``np_random``);
2. a Kalman filter (:class:`~pneutele_gym.estimation.StateEstimator`) turns the positions into velocities,
   accelerations and the master's jerk, and the force into its rate; without sensors the exact sampled signals
   are used instead;
3. the master's signals travel to the slave controller and the force travels back through the
   :class:`~pneutele_gym.envs.channel.Channel` (delay, jitter, loss; the receiver holds the newest packet);
4. the SMC law (:func:`pneutele_gym.control.smc.smc_core`) runs on what the slave controller has, with its
   own integral of the error; the master renders K_fs times the force it received, held for the period.

The observation then carries that controller's command, sliding variable and integral of e (``u_smc``, ``S``,
``int_e``); with ``observation="estimated"`` its other entries are the controller's view too (estimates and what the
channel delivered; the unmeasured spool entry is K_v u_prev, where the last command sends it). Rewards and
``info`` stay on the true state; ``info["u_smc"]``, ``S``, ``int_e`` and ``F_m`` are the controller's and the
rendered force, and ``info`` gains the controller's view (``x_s_est``, ``v_s_est``, ``a_s_est``, ``x_m_est``,
``v_m_est``, ``a_m_est``, ``j_m_est``, ``dF_ext_est``). The natively vectorized environment does not run this
loop and rejects these options.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numba import njit

from pneutele_gym._indices import X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, P_K_fs, P_K_v, P_u_max
from pneutele_gym.control.smc import DIRECTION_COMMAND, SMCSignals, model_rates_at, smc_core
from pneutele_gym.envs.channel import Channel, Link
from pneutele_gym.envs.config import TeleopConfig, check_realism
from pneutele_gym.envs.kernel import INFO_NAMES, SIG, CopyBuffers, Drive, StepModel
from pneutele_gym.envs.observation import OBS_INDEX
from pneutele_gym.estimation import EST, EstimatorSettings, SensorModel, StateEstimator
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import EXT_A, EXT_DA, EXT_DH, EXT_DR, EXT_FE, EXT_FH, EXT_H, EXT_R
from pneutele_gym.physics.jit import compiled_entry
from pneutele_gym.physics.loads import S_FM_VALUE, sample_loads
from pneutele_gym.physics.plant import plant_rhs_at


class LoopHost(Protocol):
    """What the loop reads of the environment it runs in (:class:`~pneutele_gym.envs.PneumaticTeleopEnv`'s public
    analysis interface): its clock, records, generator and plant parameters, and the refresh of its signals."""

    dt: float
    params: PneumaticParams

    @property
    def sample(self) -> int: ...
    @property
    def buffers(self) -> CopyBuffers: ...
    @property
    def drive(self) -> Drive: ...
    @property
    def model(self) -> StepModel: ...
    @property
    def np_random(self) -> np.random.Generator: ...
    def refresh_signals(self) -> None: ...


_MASTER = slice(3, 7)  # x_m, v_m, a_m, j_m in the estimate vector


@njit(cache=True)
def true_signals(t, buf, drive, dx, out):
    """The exact sampled signals of a copy (:class:`~pneutele_gym.envs.kernel.CopyBuffers` ``buf``, its
    :class:`~pneutele_gym.envs.kernel.Drive`) at the sample time ``t`` in the estimator's layout (``EST_NAMES``):
    what ideal sensors deliver. User force samples at ``t`` are in the last row of ``buf.ext`` (zeros for compiled
    scenarios), their rates in ``buf.dext``. The scenario's profiles and rates at ``t`` are put into that row by
    direct evaluation, as :func:`~pneutele_gym.envs.kernel.copy_refresh` does (the loop refreshes the env's signals
    at every sample, so what the sensors see and what the env reports are the same values, whether the sample was
    reached by a step or by a restored state), and read from it as
    :func:`~pneutele_gym.envs.kernel.fill_signals` does."""
    x = buf.x
    par = drive.par
    scen = drive.scen
    row = buf.ext[buf.ext.shape[0] - 1]
    sample_loads(t, scen, row, EXT_A, EXT_DA)
    r_t = row[EXT_R]
    F_ext, _, _ = plant_rhs_at(x, 0.0, par, scen, (row[EXT_A], row[EXT_H], r_t, row[EXT_FH], row[EXT_FE]), True,
                               dx)
    jerk_m, dF_ext = model_rates_at(x, dx, par, scen, (row[EXT_DA], row[EXT_DH], r_t, row[EXT_DR]),
                                    (buf.dext[0], buf.dext[1]))
    out[0] = x[X_XS]
    out[1] = x[X_VS]
    out[2] = dx[X_VS]
    out[3] = x[X_XM]
    out[4] = x[X_VM]
    out[5] = dx[X_VM]
    out[6] = jerk_m
    out[7] = x[X_P1]
    out[8] = x[X_P2]
    out[9] = F_ext
    out[10] = dF_ext


#: The types of the law's signals (all float64) for the compiled function's lookup.
_FLOAT_SIGNALS = SMCSignals(*([0.0] * 12))


class RealisticLoop:
    """The measured, estimated and transmitted signals of one environment (see the module docstring)."""

    def __init__(self, env: LoopHost, sensors: SensorModel | None = None, estimator: EstimatorSettings | None = None,
                 channel: Channel | None = None, observation: str = "true", *,
                 config: TeleopConfig | None = None) -> None:
        """The loop of ``env`` with the given instruments, filter settings, channel and observation mode, or with
        those of ``config`` (a :class:`~pneutele_gym.envs.config.TeleopConfig`, already validated)."""
        if config is not None:
            if sensors is not None or estimator is not None or channel is not None or observation != "true":
                raise ValueError("pass either config or sensors, estimator, channel and observation, not both")
            sensors, estimator, channel, observation = (config.sensors, config.estimator, config.channel,
                                                        config.observation)
        else:
            check_realism(sensors, estimator, channel, observation)
        channel = Channel() if channel is None else channel
        self.env = env
        self.sensors = sensors
        self.channel = channel
        self.observation = observation
        if sensors is not None and estimator is None:
            estimator = EstimatorSettings(position_sigma=max(sensors.position_noise, 0.3 * sensors.position_resolution,
                                                             1e-9),
                                          force_sigma=max(sensors.force_noise, 0.3 * sensors.force_resolution, 1e-6))
        self.estimator = None if sensors is None else StateEstimator(env.dt, estimator)
        self.to_slave = Link(channel.delay_to_slave, channel.jitter, channel.loss, env.dt)
        self.to_master = Link(channel.delay_to_master, channel.jitter, channel.loss, env.dt)
        self.truth = np.zeros(len(EST))
        self.view = np.zeros(len(EST))  # what the slave controller has (master part after the channel)
        self.int_e = 0.0
        self.e_prev = 0.0
        self.u_smc = 0.0
        self.S = 0.0
        self._dx = np.zeros(8)
        # the SMC law's compiled function, looked up once per model: numba would type the named tuple of signals
        # in Python at every call (a few microseconds, more than the law)
        self._smc_model: Any = None
        self._smc: Any = None

    # ------------------------------------------------------------------ per sample
    def _true(self) -> np.ndarray:
        env = self.env
        true_signals(env.sample * env.dt, env.buffers, env.drive, self._dx, self.truth)
        return self.truth.copy()

    def _measure_and_estimate(self, first: bool) -> np.ndarray:
        truth = self._true()
        if self.estimator is None:
            return truth
        assert self.sensors is not None
        z = self.sensors.measure(truth[[0, 3, 7, 8, 9]], self.env.np_random)
        return self.estimator.reset(z) if first else self.estimator.update(z)

    def reset(self) -> None:
        env = self.env  # its episode's scenario holds the rendered force (env.rendered_force_held)
        est = self._measure_and_estimate(first=True)
        self.to_slave.reset(est[_MASTER], env.sample)
        self.to_master.reset(np.array([est[EST["F_ext"]]]), env.sample)
        self.int_e = 0.0
        self.e_prev = est[EST["x_s"]] - est[EST["x_m"]]
        self._control(est, first=True)

    def update(self) -> None:
        """After the plant reached the present sample: measure, estimate, transmit, control, render."""
        self._control(self._measure_and_estimate(first=False), first=False)

    def _control(self, est: np.ndarray, first: bool) -> None:
        env = self.env
        rng = env.np_random
        k = env.sample
        drive, model = env.drive, env.model
        # the force goes to the master first: from this instant on the operator feels what arrived ...
        force = self.to_master.transmit(k, np.array([est[EST["F_ext"]]]), rng)
        drive.scen[S_FM_VALUE] = drive.par[P_K_fs] * float(force[0])
        if self.estimator is None:
            # ... so the exact master acceleration and jerk at this instant are those under the new F_m (the
            # previous held value is then no hidden memory of the loop)
            est = self._true()
        view = est.copy()
        view[_MASTER] = self.to_slave.transmit(k, est[_MASTER], rng)
        e = view[EST["x_s"]] - view[EST["x_m"]]
        if not first:
            self.int_e += 0.5 * env.dt * (self.e_prev + e)
        self.e_prev = e
        signals = SMCSignals(
            e, view[EST["v_s"]] - view[EST["v_m"]], view[EST["a_s"]] - view[EST["a_m"]], view[EST["j_m"]],
            view[EST["x_s"]], view[EST["v_s"]], view[EST["a_s"]], view[EST["P1"]], view[EST["P2"]],
            view[EST["dF_ext"]], self.int_e, 0.0,
        )
        if self._smc_model is not model:  # the law's compiled function for this model's arrays (see __init__)
            self._smc = compiled_entry(smc_core, _FLOAT_SIGNALS, model.cpar, model.gains, DIRECTION_COMMAND)
            self._smc_model = model
        u, S = self._smc(signals, model.cpar, model.gains, DIRECTION_COMMAND)
        umax = drive.par[P_u_max]
        self.u_smc = min(max(u, -umax), umax)
        self.S = S
        self.view = view
        self.apply()

    def apply(self) -> None:
        """Put the controller's command (and view) into the env's signals and observation (after the env's own
        refresh, which it runs)."""
        env = self.env
        buf, drive, model = env.buffers, env.drive, env.model
        # the true signals at this instant under the rendered force just set (master acceleration), keeping the
        # step's end-stop count
        hits = INFO_NAMES.index("stop_hits")
        kept = buf.info[hits]
        env.refresh_signals()
        buf.info[hits] = kept
        buf.sig[SIG["u_smc"]] = self.u_smc
        buf.sig[SIG["F_m"]] = drive.scen[S_FM_VALUE]
        o = buf.obs
        off, sc = model.obs_offset, model.obs_scale
        i = OBS_INDEX
        # the controller's own internals replace those of the ideal-sensing SMC the kernel evaluated
        for name, val in (("u_smc", self.u_smc), ("S", self.S), ("int_e", self.int_e)):
            o[i[name]] = (val - off[i[name]]) / sc[i[name]]
        if self.observation == "estimated":
            v = self.view
            vals = {
                "e": v[EST["x_s"]] - v[EST["x_m"]], "e_dot": v[EST["v_s"]] - v[EST["v_m"]], "x_m": v[EST["x_m"]],
                "v_m": v[EST["v_m"]], "a_m": v[EST["a_m"]], "x_s": min(max(v[EST["x_s"]], 0.0), env.params.L),
                "v_s": v[EST["v_s"]], "P1": v[EST["P1"]], "P2": v[EST["P2"]], "F_ext": v[EST["F_ext"]],
                "x_v": drive.par[P_K_v] * buf.ctl[2],
            }
            for name, val in vals.items():
                o[i[name]] = (val - off[i[name]]) / sc[i[name]]

    def info(self, info: dict[str, Any]) -> dict[str, Any]:
        info["u_smc"] = self.env.params.u_max + self.u_smc
        info["S"] = self.S
        info["int_e"] = self.int_e
        info["F_m"] = float(self.env.drive.scen[S_FM_VALUE])
        for name in ("v_s", "a_s", "x_s", "x_m", "v_m", "a_m", "j_m", "dF_ext"):
            info[f"{name}_est"] = float(self.view[EST[name]])
        return info

    # ------------------------------------------------------------------ state (deterministic channels only)
    def extra_state(self) -> np.ndarray:
        """The channel's contents: the controller's memory besides its integral of e (the error at the last
        sample is recomputed from the state)."""
        if self.sensors is not None:
            raise ValueError("sensor noise makes the closed loop random: use sensors=None for state access")
        return np.concatenate([self.to_slave.contents(), self.to_master.contents()])

    def set_extra_state(self, int_e: float, flat: np.ndarray) -> None:
        """Restore :meth:`extra_state` (and the integral of e) at the present sample, then redo its control."""
        if self.sensors is not None:
            raise ValueError("sensor noise makes the closed loop random: use sensors=None for state access")
        n1, n2 = self.to_slave.n * 4, self.to_master.n
        if flat.shape != (n1 + n2,):
            raise ValueError(f"channel state must have shape ({n1 + n2},), got {flat.shape}")
        self.int_e = float(int_e)
        k = self.env.sample
        self.to_slave.restore(flat[:n1], 4, k)
        self.to_master.restore(flat[n1:], 1, k)
        self._control(self._measure_and_estimate(first=False), first=True)

    def extra_scales(self) -> np.ndarray:
        return np.concatenate([np.tile([1e-3, 1e-2, 1.0, 10.0], self.to_slave.n), np.full(self.to_master.n, 1.0)])
