"""The compiled part of one environment step: integrate the period, update the SMC, fill the signals.

The signal vector ``sig`` (layout: :data:`pneutele_gym.layout.SIGNALS`, indices ``SIG_*``) holds every physical
quantity the environment reports, at the sample instant that ends the step; the observation and the info row
are built from it.

:func:`copy_step` and :func:`copy_refresh` are one whole step (action -> command -> physics -> observation,
reward, info) and the signal refresh after a reset, for one copy of the environment. They take three records
(named tuples of arrays, which numba compiles like separate arguments): :class:`CopyBuffers`, what the copy
updates in place; :class:`Drive`, its episode's plant and scenario; :class:`StepModel`, what all copies share.
The single environment calls them directly; the vector environment calls them for every copy inside one
parallel loop (:func:`pneutele_gym.envs.vector_env.vector_step`, on batches of the same records), and so does
the stability package's compiled path, so all run the same code. The small parts of :func:`copy_step`, and
:func:`copy_step` itself, are inlined into the kernels that call them (``compiled(inline=True)``: passing the
records from one compiled function to the next cost more than the small parts' work), so each of those kernels
holds its own compiled copy of these few operations, which give the same numbers to the bit (tests compare the
single env with the vector env). The integrator's period,
:func:`~pneutele_gym.physics.integrator.rk4_period`, is called, not inlined, and compiled once for every kernel.
The kernels are compiled by :func:`pneutele_gym.physics.jit.compiled` (no reference counting, see there). An edit
of this module recompiles the cached kernels of the other modules that inline it too (their stamp covers every
compiled source, :mod:`pneutele_gym._kernel_cache`; docs/performance.md, numba's cache).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pneutele_gym._indices import (
    C_DT,
    C_MODE,
    C_RESIDUAL_SCALE,
    C_S_CHATTERING,
    C_S_TRACKING,
    C_S_TRANSPARENCY,
    C_W_CHATTERING,
    C_W_TRACKING,
    C_W_TRANSPARENCY,
    INFO_STOPHITS,
    INFO_T,
    INFO_UAPPLIED,
    INFO_USMC,
    INFO_USMCRAW,
    INFO_XD,
    N_CFG,
    N_INFO,
    N_OBS,
    N_SIG,
    NX,
    SIG_AM,
    SIG_AS,
    SIG_E,
    SIG_EDOT,
    SIG_FENVMASTER,
    SIG_FEXT,
    SIG_FH,
    SIG_FM,
    SIG_INTE,
    SIG_P1,
    SIG_P2,
    SIG_S,
    SIG_STOPHITS,
    SIG_UPREV,
    SIG_USMC,
    SIG_USMCRAW,
    SIG_VM,
    SIG_VS,
    SIG_XM,
    SIG_XS,
    SIG_XV,
    SIG_Z,
    X_P1,
    X_P2,
    X_VM,
    X_VS,
    X_XM,
    X_XS,
    X_XV,
    X_Z,
    P_K_fs,
    P_u_max,
)
from pneutele_gym.control.smc import DIRECTION_COMMAND, SMCSignals, model_rates_at, smc_core
from pneutele_gym.layout import INFO_NAMES, OBSERVATION, SIGNAL_NAMES, index
from pneutele_gym.physics.integrator import (
    EXT_A,
    EXT_COLS,
    EXT_DA,
    EXT_DH,
    EXT_DR,
    EXT_FE,
    EXT_FH,
    EXT_H,
    EXT_R,
    WORK_ROWS,
    rk4_period,
)
from pneutele_gym.physics.jit import compiled
from pneutele_gym.physics.loads import env_force_at, profile_value, sample_loads
from pneutele_gym.physics.plant import plant_rhs_at, rendered_force

SIG_NAMES = SIGNAL_NAMES  #: the signals' layout (:data:`pneutele_gym.layout.SIGNALS`)
SIG = index(SIG_NAMES)
#: The signal each observation entry scales, in the observation's order (:data:`pneutele_gym.layout.OBSERVATION`).
OBS_SOURCE = np.array([SIG[f[1]] for f in OBSERVATION], dtype=np.int64)

#: Signals copied unchanged into the info row: info entry ``_INFO_DST[j]`` gets signal ``_INFO_SRC[j]``. (Arrays, which
#: numba compiles as constants: its loop in :func:`fill_info` unrolls into direct copies, where a loop over a tuple
#: of pairs jumped through a table at every entry.)
_INFO_FROM_SIG = tuple(
    (INFO_NAMES.index(n), SIG[n]) for n in INFO_NAMES if n in SIG and not n.startswith("u_") and n != "stop_hits"
)
_INFO_DST = np.array([d for d, _ in _INFO_FROM_SIG], dtype=np.int64)
_INFO_SRC = np.array([s for _, s in _INFO_FROM_SIG], dtype=np.int64)

#: The values of the ``C_MODE`` entry of a copy's per-step configuration (float64 vector, built by
#: :func:`step_config`; layout :data:`pneutele_gym.layout.CONFIG`, indices ``C_*``).
MODE_DIRECT = 0.0
MODE_RESIDUAL = 1.0
_REWARD_TERMS = ("tracking", "chattering", "transparency")  #: the weights' and scales' keys, in the layout's order


class StepModel(NamedTuple):
    """What every copy of one environment shares, read-only: the controller, the step's configuration and the
    observation's scaling and bounds."""

    cpar: np.ndarray  #: the controller's model of the plant (``PneumaticParams.as_array()``)
    gains: np.ndarray  #: the SMC's gains (``SMCGains.as_array()``)
    cfg: np.ndarray  #: per-step configuration (layout: the ``C_*`` indices, built by :func:`step_config`)
    n_sub: int  #: RK4 substeps per control period
    obs_offset: np.ndarray  #: observation = (value - obs_offset) / obs_scale (``envs.observation``)
    obs_scale: np.ndarray
    obs_low: np.ndarray  #: the observation Box's bounds (float32)
    obs_high: np.ndarray


class CopyBuffers(NamedTuple):
    """The arrays one copy of the environment updates in place (for a batch: the same arrays with a leading
    axis over copies, see :func:`buffers_row`)."""

    x: np.ndarray  #: plant state (layout: :data:`pneutele_gym.layout.STATE`, ``X_*``, ``NX``)
    ctl: np.ndarray  #: controller memory: integral of e [m s], e at the previous sample [m], last command [V]
    sig: np.ndarray  #: signals at the present sample (layout: ``SIG_NAMES``)
    obs: np.ndarray  #: observation (float32, layout: ``envs.observation.OBS_NAMES``)
    info: np.ndarray  #: info row (layout: ``INFO_NAMES``)
    #: samples at the RK4 stage times of the period, (2 n_sub + 1, ``EXT_COLS``): the user forces (F_h, F_ext) in
    #: columns 0, 1; the integrator's scenario profiles in the others (``physics.integrator.rk4_period``)
    ext: np.ndarray
    dext: np.ndarray  #: their rates at the period's end
    work: np.ndarray  #: scratch, (``WORK_ROWS``, NX)


class Drive(NamedTuple):
    """What drives one copy's episode: its plant and its realized scenario (for a batch: one row per copy)."""

    par: np.ndarray  #: the plant's parameter array (``PneumaticParams.as_array()``)
    scen: np.ndarray  #: the packed scenario (``Realization.packed``)
    xd: np.ndarray  #: the operator's intended position as a packed profile (``[nan, 0, 0]`` for none)


@compiled(inline=True)  # a call instead cost 8 % of a step (docs/performance.md, "Start-up")
def fill_signals(buf, drive, model, direction):
    """Evaluate the SMC and every reported signal at the present sample for the copy's plant state ``buf.x``.

    ``drive.par`` is the plant's parameter array, ``model.cpar`` the controller's model of it: the SMC senses the
    plant's state and its derivatives ideally (they come from the plant's right-hand side) and computes its command
    with the model ``cpar`` (the same values as ``par`` unless the environment was given ``controller_params``).
    The integral of e is ``buf.ctl[0]``. The sample's inputs are in the last row of ``buf.ext``: user force samples
    (columns ``EXT_FH``, ``EXT_FE``), the scenario's profiles and their rates (``EXT_A`` .. ``EXT_DR``: the period's
    last stage, :func:`env_step`, or their direct evaluation, :func:`copy_refresh`); the user forces' rates are in
    ``buf.dext``.
    """
    x = buf.x
    sig = buf.sig
    par = drive.par
    scen = drive.scen
    row = buf.ext[buf.ext.shape[0] - 1]
    fh_x = row[EXT_FH]
    fe_x = row[EXT_FE]
    a_t = row[EXT_A]
    h_t = row[EXT_H]
    r_t = row[EXT_R]
    int_e = buf.ctl[0]
    dx = buf.work[0]
    F_ext, F_h, _ = plant_rhs_at(x, 0.0, par, scen, (a_t, h_t, r_t, fh_x, fe_x), True, dx)
    jerk_m, dF_ext = model_rates_at(x, dx, par, scen, (row[EXT_DA], row[EXT_DH], r_t, row[EXT_DR]),
                                    (buf.dext[0], buf.dext[1]))
    signals = SMCSignals(x[X_XS] - x[X_XM], x[X_VS] - x[X_VM], dx[X_VS] - dx[X_VM], jerk_m, x[X_XS], x[X_VS],
                         dx[X_VS], x[X_P1], x[X_P2], dF_ext, int_e, x[X_XV])
    u_raw, S = smc_core(signals, model.cpar, model.gains, direction)
    umax = par[P_u_max]
    sig[SIG_XS] = x[X_XS]
    sig[SIG_VS] = x[X_VS]
    sig[SIG_AS] = dx[X_VS]
    sig[SIG_P1] = x[X_P1]
    sig[SIG_P2] = x[X_P2]
    sig[SIG_XV] = x[X_XV]
    sig[SIG_Z] = x[X_Z]
    sig[SIG_XM] = x[X_XM]
    sig[SIG_VM] = x[X_VM]
    sig[SIG_AM] = dx[X_VM]
    sig[SIG_FEXT] = F_ext
    sig[SIG_FM] = rendered_force(F_ext, par, scen)
    sig[SIG_FH] = F_h
    sig[SIG_FENVMASTER] = env_force_at(x[X_XM], x[X_VM], x[X_VM], h_t, r_t, scen) + fe_x
    sig[SIG_USMCRAW] = u_raw
    sig[SIG_USMC] = min(max(u_raw, -umax), umax)
    sig[SIG_S] = S
    sig[SIG_INTE] = int_e
    sig[SIG_E] = x[X_XS] - x[X_XM]
    sig[SIG_EDOT] = x[X_VS] - x[X_VM]


@compiled(inline=True)
def env_step(t, u_applied, buf, drive, model, direction):
    """Hold ``u_applied`` [V about neutral] for one period from ``t``, then refresh ``buf.ctl`` and ``buf.sig``.

    ``ctl[0]`` is the integral of e (trapezoidal at the samples, as a digital controller computes it),
    ``ctl[1]`` the error at the previous sample. ``buf.ext`` (2 n_sub + 1, ``EXT_COLS``) holds user force samples
    at the RK4 stage times in its first two columns, ``buf.dext`` their rates at t + dt; the integrator fills its
    other columns with the scenario's profiles, and their rates at t + dt in the last row, which the signals read.
    ``buf.work`` is scratch of shape (``WORK_ROWS``, NX).
    """
    dt = model.cfg[C_DT]
    x = buf.x
    ctl = buf.ctl
    hits = rk4_period((t, dt, model.n_sub), x, u_applied, drive.par, drive.scen, buf.ext, True, buf.work)
    e = x[X_XS] - x[X_XM]
    ctl[0] += 0.5 * dt * (ctl[1] + e)
    ctl[1] = e
    fill_signals(buf, drive, model, direction)
    buf.sig[SIG_STOPHITS] = hits


@compiled(inline=True)
def fill_obs(sig, offset, scale, obs):
    """The observation (float32) from the signals: entry j is ``(sig[OBS_SOURCE[j]] - offset[j]) / scale[j]``, in
    the order of :data:`pneutele_gym.layout.OBSERVATION`."""
    for j in range(OBS_SOURCE.shape[0]):
        obs[j] = (sig[OBS_SOURCE[j]] - offset[j]) / scale[j]


def step_config(dt: float, action_mode: str, residual_scale: float, weights: dict[str, float],
                scales: dict[str, float]) -> np.ndarray:
    """The configuration vector that :func:`copy_step` reads (layout: the ``C_*`` indices)."""
    cfg = np.empty(N_CFG)
    cfg[C_DT] = dt
    cfg[C_MODE] = MODE_DIRECT if action_mode == "direct" else MODE_RESIDUAL
    cfg[C_RESIDUAL_SCALE] = residual_scale
    cfg[C_W_TRACKING], cfg[C_W_CHATTERING], cfg[C_W_TRANSPARENCY] = (weights[k] for k in _REWARD_TERMS)
    cfg[C_S_TRACKING], cfg[C_S_CHATTERING], cfg[C_S_TRANSPARENCY] = (scales[k] for k in _REWARD_TERMS)
    return cfg


@compiled(inline=True)
def applied_command(a, sig, par, cfg):
    """The valve command [V about neutral] that action ``a`` (finite, in [-1, 1]) applies over the next period.

    ``direct``: u_max a. ``residual``: the SMC command as the observation reports it (float32), plus
    residual_scale u_max a, clipped to [-u_max, u_max].
    """
    umax = par[P_u_max]
    if cfg[C_MODE] == MODE_DIRECT:
        return umax * a
    u_ref = umax * np.float64(np.float32(sig[SIG_USMC] / umax))
    return min(max(u_ref + cfg[C_RESIDUAL_SCALE] * umax * a, -umax), umax)


@compiled(inline=True)
def step_reward(sig, du, par, cfg):
    """r = -(w_track (e / 1 mm)^2 + w_chatter (du / 1 V)^2 + w_transp (e_F / 1 N)^2) (see the env docstring)."""
    e = sig[SIG_E] / cfg[C_S_TRACKING]
    c = du / cfg[C_S_CHATTERING]
    r = cfg[C_W_TRACKING] * e * e + cfg[C_W_CHATTERING] * c * c
    if cfg[C_W_TRANSPARENCY] > 0.0:
        ef = sig[SIG_FM] / par[P_K_fs] - sig[SIG_FENVMASTER]
        ef /= cfg[C_S_TRANSPARENCY]
        r += cfg[C_W_TRANSPARENCY] * ef * ef
    return -r


@compiled(inline=True)
def fill_info(t, sig, u_applied, par, xd, info):
    """The info row at time ``t``: signals, commands in 0-10 V and the operator's intended position.

    ``xd`` is the intended position's profile (:meth:`pneutele_gym.scenarios.Profile.pack`), or ``[nan, 0, 0]``
    when the operator has none: x_d is then the master position (every info value stays finite).
    """
    umax = par[P_u_max]
    for j in range(_INFO_DST.shape[0]):
        info[_INFO_DST[j]] = sig[_INFO_SRC[j]]
    info[INFO_T] = t
    info[INFO_USMC] = umax + sig[SIG_USMC]
    info[INFO_USMCRAW] = umax + sig[SIG_USMCRAW]
    info[INFO_UAPPLIED] = umax + u_applied
    x_d = profile_value(xd, 0, t)
    info[INFO_XD] = x_d if x_d == x_d else sig[SIG_XM]
    info[INFO_STOPHITS] = sig[SIG_STOPHITS]


@compiled(inline=True)
def obs_inside(obs, low, high) -> bool:
    """True if every entry of ``obs`` lies in [low, high] (False for NaN)."""
    for j in range(obs.shape[0]):
        if not (obs[j] >= low[j] and obs[j] <= high[j]):
            return False
    return True


@compiled(inline=True)
def copy_step(a, k, buf, drive, model):
    """One step of one environment copy from sample ``k``: returns (reward, observation inside its bounds).

    ``a`` is the action (finite, clipped to [-1, 1]); ``buf`` the copy's :class:`CopyBuffers` (updated in place:
    plant state, controller memory, signals, observation, info row), ``drive`` its :class:`Drive` (plant and
    scenario of the episode), ``model`` the shared :class:`StepModel`.
    """
    par = drive.par
    cfg = model.cfg
    dt = cfg[C_DT]
    ctl = buf.ctl
    u = applied_command(a, buf.sig, par, cfg)
    env_step(k * dt, u, buf, drive, model, DIRECTION_COMMAND)
    du = u - ctl[2]
    ctl[2] = u
    buf.sig[SIG_UPREV] = u
    fill_obs(buf.sig, model.obs_offset, model.obs_scale, buf.obs)
    inside = obs_inside(buf.obs, model.obs_low, model.obs_high)
    reward = step_reward(buf.sig, du, par, cfg)
    fill_info((k + 1) * dt, buf.sig, u, par, drive.xd, buf.info)
    return reward, inside


@compiled
def copy_refresh(k, buf, drive, model):
    """Signals, SMC command, observation and info of one copy at sample ``k`` for its present state (after a
    reset or a restored state); user force samples at that instant are in the last row of ``buf.ext``, which
    receives the scenario's profiles and rates at k dt by direct evaluation (no period ended there)."""
    t = k * model.cfg[C_DT]
    sample_loads(t, drive.scen, buf.ext[buf.ext.shape[0] - 1], EXT_A, EXT_DA)
    fill_signals(buf, drive, model, DIRECTION_COMMAND)
    buf.sig[SIG_STOPHITS] = 0.0  # no period was integrated
    buf.sig[SIG_UPREV] = buf.ctl[2]
    fill_obs(buf.sig, model.obs_offset, model.obs_scale, buf.obs)
    fill_info(t, buf.sig, buf.ctl[2], drive.par, drive.xd, buf.info)


@compiled
def buffers_row(bufs, i):
    """Copy ``i``'s :class:`CopyBuffers` (views of row ``i``) from a batch whose arrays have one row per copy."""
    return CopyBuffers(bufs.x[i], bufs.ctl[i], bufs.sig[i], bufs.obs[i], bufs.info[i], bufs.ext[i], bufs.dext[i],
                       bufs.work[i])


@compiled
def drive_row(drives, i):
    """Copy ``i``'s :class:`Drive` from a batch whose arrays have one row per copy."""
    return Drive(drives.par[i], drives.scen[i], drives.xd[i])


def new_buffers(substeps: int, copies: int | None = None) -> CopyBuffers:
    """Zeroed :class:`CopyBuffers` for one copy (``copies=None``) or a batch with one row per copy."""
    lead = () if copies is None else (int(copies),)
    return CopyBuffers(
        x=np.zeros(lead + (NX,)), ctl=np.zeros(lead + (3,)), sig=np.zeros(lead + (N_SIG,)),
        obs=np.zeros(lead + (N_OBS,), dtype=np.float32), info=np.zeros(lead + (N_INFO,)),
        ext=np.zeros(lead + (2 * int(substeps) + 1, EXT_COLS)), dext=np.zeros(lead + (2,)),
        work=np.zeros(lead + (WORK_ROWS, NX)),
    )


__all__ = [
    "StepModel", "CopyBuffers", "Drive", "buffers_row", "drive_row", "new_buffers",
    "env_step", "fill_signals", "fill_obs", "copy_step", "copy_refresh", "step_config", "SIG", "SIG_NAMES",
    "INFO_NAMES",
]
