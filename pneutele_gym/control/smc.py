"""Sliding mode control of the slave (eqs. 12-21, with the corrections of docs/errata.md).

With e = x_s - x_m (eq. 13) and the integral sliding surface S = (d/dt + delta)^3 int e (eq. 12),

    S = edd + 3 delta ed + 3 delta^2 e + delta^3 int e                         (eq. 37)
    u = (xddd_m - delta^3 e - 3 delta^2 ed - 3 delta edd - F_x - K_rb tanh(a S)) / (w K_v P_x)

(``SMCGains(phi=...)`` > 0 replaces tanh(a S) by the boundary layer sat(S / phi), :func:`switching`)

(eqs. 14, 16, 20, 21; eq. 16 uses the master's *jerk*, errata E4), with

    P_x = gamma R T A / M (phi_1/V1 + phi_2/V2)                                (eq. 17)
    F_x = -(K xdot_s + B xdd_s - dF_ext/dt) / M,  K = alpha gamma A^2 (P1/V1 + P2/V2)   (eqs. 18, 19)

and dF_f/dt neglected as in the paper. ``u`` is the valve command relative to the 5 V neutral [V].

P_x depends on the flow direction. ``direction`` selects how it is chosen:

* ``DIRECTION_COMMAND`` (0, the default of the sampled controller): the direction the law itself commands.
  Since P_x > 0, sign(u) = sign(numerator), so the numerator's sign picks the branch of eq. 10 and the
  law is consistent without a spool measurement (the rig has none).
* ``DIRECTION_SPOOL`` (1): the sign of the present spool position x_v, as eq. 39 writes it (used by the
  paper's continuous-time closed loop, :func:`pneutele_gym.stability.studies.paper_loop.paper_closed_loop`).

The law is evaluated from the plant state (ideal sensing, as in the paper's simulation): the
accelerations and the master's jerk come from the model's right-hand side at the sample instant.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from pneutele_gym._indices import (
    G_A,
    G_DELTA,
    G_K_RB,
    G_PHI,
    OBS_USMC,
    P_A,
    P_B,
    P_M,
    P_R,
    P_T,
    X_P1,
    X_P2,
    X_VM,
    X_VS,
    X_XM,
    X_XS,
    X_XV,
    P_alpha,
    P_b_m,
    P_gamma,
    P_K_fs,
    P_k_m,
    P_K_v,
    P_m_m,
    P_w,
)
from pneutele_gym.control.policy import ObservationPolicy
from pneutele_gym.physics.elementary import tanh
from pneutele_gym.physics.loads import (
    S_FM_HELD,
    S_OFF_A,
    S_OFF_H,
    S_OFF_R,
    env_force_rate_at,
    operator_force_rate_at,
    profile_rate,
    profile_value_rate,
)
from pneutele_gym.physics.plant import chamber_volumes, plant_rhs
from pneutele_gym.physics.valve import chamber_fluxes

DIRECTION_COMMAND = 0
DIRECTION_SPOOL = 1

# P_x below this [m/s^3 per m^2 of orifice] means no flow can move the piston in the wanted direction
# (a chamber at the source pressure); the command then saturates in the wanted direction.
_PX_FLOOR = 1.0


class SMCSignals(NamedTuple):
    """The signals the control law is computed from (:func:`smc_core`), all floats.

    ``e, ed, edd``: error x_s - x_m and its two derivatives; ``jerk_m``: the master's jerk; ``x_s, v_s, a_s``: the
    slave; ``P1, P2``: chamber pressures; ``dF_ext``: rate of the external force; ``int_e``: integral of e;
    ``x_v``: the spool position (read only with ``DIRECTION_SPOOL``).
    """

    e: float
    ed: float
    edd: float
    jerk_m: float
    x_s: float
    v_s: float
    a_s: float
    P1: float
    P2: float
    dF_ext: float
    int_e: float
    x_v: float


class SMCLaw(NamedTuple):
    """How :func:`smc_law` evaluates the law: the gain array (``SMCGains.as_array()``), the flow-direction rule
    (``DIRECTION_COMMAND`` or ``DIRECTION_SPOOL``) and whether the plant model it differentiates has the end
    stops."""

    gains: np.ndarray
    direction: int
    stops: bool


@njit(cache=True, inline="always")
def model_rates(t, x, dx, par, scen, extra_rates):
    """(master jerk [m/s^3], dF_ext/dt [N/s]) from the model at the sample (ideal sensing), given ``dx``; the
    profiles' rates at ``t`` by direct evaluation (:func:`model_rates_at`); ``extra_rates`` = (dF_h extra,
    dF_ext extra) [N/s], the rates of the user's extra forces."""
    da_t = profile_rate(scen, int(scen[S_OFF_A]), t)
    dh_t = profile_rate(scen, int(scen[S_OFF_H]), t)
    r_t, dr_t = profile_value_rate(scen, int(scen[S_OFF_R]), t)
    return model_rates_at(x, dx, par, scen, (da_t, dh_t, r_t, dr_t), extra_rates)


@njit(cache=True, inline="always")
def model_rates_at(x, dx, par, scen, rates, extra_rates):
    """:func:`model_rates` from the profiles' values and rates at the sample: ``rates`` = ``(da_t, dh_t, r_t,
    dr_t)``, dA/dt, dH/dt, R(t), dR/dt (the environment's kernel takes them from the period's last stage row,
    :func:`pneutele_gym.physics.loads.stage_loads`).

    The master's jerk differentiates eq. 1: (dF_h/dt + dF_m/dt - b_m xdd_m - k_m xd_m) / m_m, with
    dF_m/dt = K_fs dF_ext/dt, or 0 while a communication channel holds the rendered force.
    """
    da_t, dh_t, r_t, dr_t = rates
    dfh_extra, dfe_extra = extra_rates
    a_s = dx[X_VS]
    a_m = dx[X_VM]
    dF_ext = env_force_rate_at(x[X_XS], x[X_VS], a_s, x[X_VM], a_m, (dh_t, r_t, dr_t), scen) + dfe_extra
    dF_h = operator_force_rate_at(x[X_VM], a_m, da_t, scen) + dfh_extra
    dF_m = par[P_K_fs] * dF_ext if scen[S_FM_HELD] == 0.0 else 0.0
    jerk_m = (dF_h + dF_m - par[P_b_m] * a_m - par[P_k_m] * x[X_VM]) / par[P_m_m]
    return jerk_m, dF_ext


@njit(cache=True, inline="always")
def smc_command(t, x, dx, int_e, par, scen, law, extra_rates):
    """:func:`smc_law` given ``dx``, the plant's dx/dt at ``x`` and zero command (as :func:`smc_law`
    computes it first): returns (u [V about neutral], S [m/s^2]). ``law`` is an :class:`SMCLaw`,
    ``extra_rates`` the rates of the user's extra forces (:func:`model_rates`)."""
    a_s = dx[X_VS]
    a_m = dx[X_VM]
    x_s = x[X_XS]
    v_s = x[X_VS]
    P1 = x[X_P1]
    P2 = x[X_P2]
    e = x_s - x[X_XM]
    ed = v_s - x[X_VM]
    edd = a_s - a_m
    jerk_m, dF_ext = model_rates(t, x, dx, par, scen, extra_rates)
    return smc_core(SMCSignals(e, ed, edd, jerk_m, x_s, v_s, a_s, P1, P2, dF_ext, int_e, x[X_XV]), par, law.gains,
                    law.direction)


@njit(cache=True, inline="always")
def switching(S, gains):
    """The smooth replacement of sign(S): tanh(a S) (eq. 21, ``phi = 0``; the inlined
    :func:`pneutele_gym.physics.elementary.tanh`, within 3.01 ulp) or the boundary layer sat(S / phi)."""
    phi = gains[G_PHI]
    if phi > 0.0:
        return min(max(S / phi, -1.0), 1.0)
    return tanh(gains[G_A] * S)


@njit(cache=True, inline="always")
def smc_core(sig, par, gains, direction):
    """The control law from its signals ``sig`` (an :class:`SMCSignals`; eqs. 14-21 with errata E4-E7): returns
    (u [V about neutral], S).

    With ideal sensing the signals come from the model (:func:`smc_command`); with sensors they come from the
    state estimator.
    """
    e, ed, edd, jerk_m, x_s, v_s, a_s, P1, P2, dF_ext, int_e, x_v = sig
    delta = gains[G_DELTA]
    S = edd + 3.0 * delta * ed + 3.0 * delta * delta * e + delta**3 * int_e
    A = par[P_A]
    V1, V2 = chamber_volumes(x_s, par)
    K = par[P_alpha] * par[P_gamma] * A * A * (P1 / V1 + P2 / V2)
    F_x = -(K * v_s + par[P_B] * a_s - dF_ext) / par[P_M]
    num = (
        jerk_m
        - delta**3 * e
        - 3.0 * delta * delta * ed
        - 3.0 * delta * edd
        - F_x
        - gains[G_K_RB] * switching(S, gains)
    )
    if direction == DIRECTION_SPOOL:
        forward = x_v >= 0.0
    else:
        forward = num >= 0.0
    phi1, phi2 = chamber_fluxes(P1, P2, forward, par)
    P_x = par[P_gamma] * par[P_R] * par[P_T] * A / par[P_M] * (phi1 / V1 + phi2 / V2)
    wkv = par[P_w] * par[P_K_v]
    if P_x < _PX_FLOOR:
        # No authority in this direction: command the valve fully open toward the wanted motion.
        return math.copysign(1.0e3, num), S
    return num / (wkv * P_x), S


@njit(cache=True)
def smc_law(t, x, int_e, par, scen, law, extra, dx):
    """The SMC command and sliding variable at one instant: returns (u [V about neutral], S [m/s^2]).

    ``x`` is the plant state, ``int_e`` the integral of the error [m s], ``law`` an :class:`SMCLaw`; ``extra`` =
    ``(fh_extra, fe_extra, dfh_extra, dfe_extra)`` are user forces added to F_h and F_ext [N] and their rates
    [N/s]; ``dx`` is scratch of length NX (overwritten with the plant's dx/dt at zero command). ``u`` is not
    saturated here.
    """
    fh_extra, fe_extra, dfh_extra, dfe_extra = extra
    plant_rhs(t, x, 0.0, par, scen, (fh_extra, fe_extra), law.stops, dx)
    return smc_command(t, x, dx, int_e, par, scen, law, (dfh_extra, dfe_extra))


class SMCPolicy(ObservationPolicy):
    """The paper's SMC as a policy with the stable-baselines3 ``predict`` interface.

    The environment evaluates the control law (:func:`smc_law`, from the true plant state at each 2 ms
    sample, with its gains) and reports the SMC command in the observation (entry ``u_smc``). This policy
    turns that entry into the action that applies it: in ``direct`` mode the normalized valve command,
    in ``residual`` mode a zero residual. ``predict`` works on single and batched observations.

    Args:
        action_mode: the environment's action mode, ``"direct"`` or ``"residual"``.
    """

    def __init__(self, action_mode: str = "direct") -> None:
        if action_mode not in ("direct", "residual"):
            raise ValueError(f"action_mode must be 'direct' or 'residual', got {action_mode!r}")
        self.action_mode = action_mode

    @classmethod
    def for_env(cls, env: Any) -> SMCPolicy:
        """The policy matching ``env``'s action mode (``env`` may be wrapped)."""
        return cls(env.unwrapped.action_mode)

    def act(self, obs: np.ndarray) -> np.ndarray:
        u_smc = obs[..., OBS_USMC]  # SMC command, saturated, scaled to [-1, 1]
        if self.action_mode == "direct":
            return np.clip(u_smc, -1.0, 1.0)
        return np.zeros_like(u_smc)
