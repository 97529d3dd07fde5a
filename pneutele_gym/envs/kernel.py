"""The compiled part of one environment step: integrate the period, update the SMC, fill the signals.

The signal vector ``sig`` (layout: the ``SIG_*`` indices) holds every physical quantity the environment
reports, at the sample instant that ends the step; the observation is built from it.
"""

from __future__ import annotations

from numba import njit

from pneutele_gym.control.smc import smc_law
from pneutele_gym.params import P_K_fs, P_u_max
from pneutele_gym.physics.integrator import rk4_period
from pneutele_gym.physics.loads import env_force
from pneutele_gym.physics.plant import plant_rhs
from pneutele_gym.physics.state import NX, X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, X_XV, X_Z

SIG_NAMES = (
    "x_s", "v_s", "a_s", "P1", "P2", "x_v", "z", "x_m", "v_m", "a_m",
    "F_ext", "F_m", "F_h", "F_env_master", "u_smc", "u_smc_raw", "S", "int_e", "e", "stop_hits",
)
SIG = {n: i for i, n in enumerate(SIG_NAMES)}
N_SIG = len(SIG_NAMES)
_S_XS, _S_VS, _S_AS, _S_P1, _S_P2, _S_XV, _S_Z, _S_XM, _S_VM, _S_AM = range(10)
_S_FEXT, _S_FM, _S_FH, _S_FENVM, _S_USMC, _S_URAW, _S_S, _S_INTE, _S_E, _S_HITS = range(10, 20)


@njit(cache=True)
def fill_signals(t, x, int_e, par, gains, scen, fh_x, fe_x, dfh_x, dfe_x, direction, work, sig):
    """Evaluate the SMC and every reported signal at time ``t`` for plant state ``x``."""
    dx = work[0]
    F_ext, F_h, _ = plant_rhs(t, x, 0.0, par, scen, fh_x, fe_x, True, dx)
    u_raw, S = smc_law(t, x, int_e, par, gains, scen, fh_x, fe_x, dfh_x, dfe_x, True, direction, work[1])
    umax = par[P_u_max]
    sig[_S_XS] = x[X_XS]
    sig[_S_VS] = x[X_VS]
    sig[_S_AS] = dx[X_VS]
    sig[_S_P1] = x[X_P1]
    sig[_S_P2] = x[X_P2]
    sig[_S_XV] = x[X_XV]
    sig[_S_Z] = x[X_Z]
    sig[_S_XM] = x[X_XM]
    sig[_S_VM] = x[X_VM]
    sig[_S_AM] = dx[X_VM]
    sig[_S_FEXT] = F_ext
    sig[_S_FM] = par[P_K_fs] * F_ext
    sig[_S_FH] = F_h
    sig[_S_FENVM] = env_force(t, x[X_XM], x[X_VM], scen) + fe_x
    sig[_S_URAW] = u_raw
    sig[_S_USMC] = min(max(u_raw, -umax), umax)
    sig[_S_S] = S
    sig[_S_INTE] = int_e
    sig[_S_E] = x[X_XS] - x[X_XM]


@njit(cache=True)
def env_step(t, x, ctl, u_applied, par, gains, scen, ext, dext, dt, n_sub, direction, work, sig):
    """Hold ``u_applied`` [V about neutral] for ``dt`` from ``t``, then refresh ``ctl`` and ``sig``.

    ``ctl[0]`` is the integral of e (trapezoidal at the samples, as a digital controller computes it),
    ``ctl[1]`` the error at the previous sample. ``ext`` (2 n_sub + 1, 2) holds user force samples at the
    RK4 stage times, ``dext`` their rates at t + dt. ``work`` is scratch of shape (5, NX).
    """
    hits = rk4_period(t, x, u_applied, par, scen, dt, n_sub, ext, True, work)
    e = x[X_XS] - x[X_XM]
    ctl[0] += 0.5 * dt * (ctl[1] + e)
    ctl[1] = e
    last = ext.shape[0] - 1
    fill_signals(t + dt, x, ctl[0], par, gains, scen, ext[last, 0], ext[last, 1], dext[0], dext[1],
                 direction, work, sig)
    sig[_S_HITS] = hits


@njit(cache=True)
def fill_obs(sig, u_prev, offset, scale, obs):
    """The observation (float32) from the signals, in the order of ``envs.observation.OBS_NAMES``."""
    obs[0] = (sig[_S_E] - offset[0]) / scale[0]
    obs[1] = (sig[_S_VS] - sig[_S_VM] - offset[1]) / scale[1]
    obs[2] = (sig[_S_XM] - offset[2]) / scale[2]
    obs[3] = (sig[_S_VM] - offset[3]) / scale[3]
    obs[4] = (sig[_S_AM] - offset[4]) / scale[4]
    obs[5] = (sig[_S_XS] - offset[5]) / scale[5]
    obs[6] = (sig[_S_VS] - offset[6]) / scale[6]
    obs[7] = (sig[_S_P1] - offset[7]) / scale[7]
    obs[8] = (sig[_S_P2] - offset[8]) / scale[8]
    obs[9] = (sig[_S_XV] - offset[9]) / scale[9]
    obs[10] = (sig[_S_FEXT] - offset[10]) / scale[10]
    obs[11] = (sig[_S_S] - offset[11]) / scale[11]
    obs[12] = (sig[_S_INTE] - offset[12]) / scale[12]
    obs[13] = (sig[_S_USMC] - offset[13]) / scale[13]
    obs[14] = (u_prev - offset[14]) / scale[14]


__all__ = ["env_step", "fill_signals", "fill_obs", "SIG", "SIG_NAMES", "N_SIG", "NX"]
