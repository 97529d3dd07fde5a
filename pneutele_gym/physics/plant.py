"""The assembled right-hand side: master + arm (eq. 1), piston (eq. 2), LuGre (eqs. 3, 4), chambers
(eqs. 5-8), valve flow (eqs. 9, 10) and spool (eq. 11), with the stroke end stops.

End stops (not in the paper; docs/model.md): the piston is confined to 0 <= x_s <= L. In the right-hand
side, a piston resting on a stop (at the stop, not moving away) whose net force pushes into the stop has
zero acceleration: the stop carries the force. After every integrator substep, :func:`project_stops` puts
a piston that crossed a stop back on it and removes the velocity into the stop (a perfectly inelastic
impact, restitution 0). Since V0 > 0, neither chamber volume can reach zero.
"""

from __future__ import annotations

from numba import njit

from pneutele_gym._indices import (
    P_A,
    P_B,
    P_L,
    P_V0,
    X_P1,
    X_P2,
    X_VM,
    X_VS,
    X_XM,
    X_XS,
    X_XV,
    X_Z,
    P_alpha_gamma_A,
    P_b_m,
    P_gamma_RT,
    P_inv_M,
    P_inv_m_m,
    P_K_fs,
    P_k_m,
)
from pneutele_gym.physics.friction import lugre
from pneutele_gym.physics.loads import S_FM_HELD, S_FM_VALUE, env_force_at, operator_force_at, time_loads
from pneutele_gym.physics.valve import mass_flows_branch, spool_rate


@njit(cache=True, inline="always")
def chamber_volumes(x_s: float, par):
    """(V1, V2) [m^3] of eqs. 7, 8."""
    return par[P_V0] + par[P_A] * x_s, par[P_V0] + par[P_A] * (par[P_L] - x_s)


@njit(cache=True, inline="always")
def rendered_force(F_ext: float, par, scen):
    """The force rendered to the operator's hand: F_m = K_fs F_ext (eq. 23), or the value a communication channel
    delivered and holds (scenario entry ``S_FM_HELD`` set: ``S_FM_VALUE``)."""
    return par[P_K_fs] * F_ext if scen[S_FM_HELD] == 0.0 else scen[S_FM_VALUE]


@njit(cache=True, inline="always")
def plant_rhs_at(x, u_volts, par, scen, loads, stops, dx):
    """:func:`plant_rhs` with the time profiles already evaluated: ``loads`` is the tuple
    ``(a_t, h_t, r_t, fh_extra, fe_extra)`` of the profiles' values A(t), H(t), R(t) (from
    :func:`pneutele_gym.physics.loads.time_loads` at the instant of interest) and the user's extra forces."""
    return plant_rhs_branch(x, u_volts, par, scen, loads, stops, x[X_XV] >= 0.0, dx)


@njit(cache=True, inline="always")
def plant_rhs_branch(x, u_volts, par, scen, loads, stops, forward, dx):
    """:func:`plant_rhs_at` with the valve's flow direction given: eq. 10's branch for x_v >= 0 if ``forward``,
    whatever the sign of ``x[X_XV]`` (:func:`pneutele_gym.physics.valve.mass_flows_branch`). The integrator
    passes the branch the spool is on over the piece of the period it integrates."""
    a_t, h_t, r_t, fh_extra, fe_extra = loads
    x_s = x[X_XS]
    v_s = x[X_VS]
    P1 = x[X_P1]
    P2 = x[X_P2]
    x_v = x[X_XV]
    z = x[X_Z]
    x_m = x[X_XM]
    v_m = x[X_VM]
    A = par[P_A]
    V1, V2 = chamber_volumes(x_s, par)
    mdot1, mdot2 = mass_flows_branch(P1, P2, x_v, forward, par)
    F_ext = env_force_at(x_s, v_s, v_m, h_t, r_t, scen) + fe_extra
    F_f, dz = lugre(v_s, z, par)
    a_s = (A * (P1 - P2) + F_ext - F_f - par[P_B] * v_s) * par[P_inv_M]
    if stops:
        L = par[P_L]
        if (x_s <= 0.0 and v_s <= 0.0 and a_s < 0.0) or (x_s >= L and v_s >= 0.0 and a_s > 0.0):
            a_s = 0.0
    grt = par[P_gamma_RT]
    ag = par[P_alpha_gamma_A] * v_s
    inv_v1v2 = 1.0 / (V1 * V2)  # one division for 1/V1 = V2/(V1 V2) and 1/V2 = V1/(V1 V2)
    dx[X_XS] = v_s
    dx[X_VS] = a_s
    dx[X_P1] = (grt * mdot1 - ag * P1) * (V2 * inv_v1v2)
    dx[X_P2] = (-grt * mdot2 + ag * P2) * (V1 * inv_v1v2)
    dx[X_XV] = spool_rate(x_v, u_volts, par)
    dx[X_Z] = dz
    F_h = operator_force_at(x_m, v_m, a_t, scen) + fh_extra
    dx[X_XM] = v_m
    F_m = rendered_force(F_ext, par, scen)
    dx[X_VM] = (F_h + F_m - par[P_b_m] * v_m - par[P_k_m] * x_m) * par[P_inv_m_m]
    return F_ext, F_h, F_f


@njit(cache=True, inline="always")
def plant_rhs(t, x, u_volts, par, scen, extra, stops, dx):
    """Write dx/dt of the plant state ``x`` into ``dx``; return (F_ext, F_h, F_f).

    ``u_volts`` is the valve command relative to neutral [V] (already saturated by the caller),
    ``extra`` = ``(fh_extra, fe_extra)`` are forces added to F_h/F_ext [N], ``stops`` enables the end stops.
    """
    a_t, h_t, r_t = time_loads(t, scen)
    fh_extra, fe_extra = extra
    return plant_rhs_at(x, u_volts, par, scen, (a_t, h_t, r_t, fh_extra, fe_extra), stops, dx)


@njit(cache=True, inline="always")
def project_stops(x, par) -> bool:
    """Put a piston that left the stroke back on the stop it crossed; True if a stop was hit."""
    L = par[P_L]
    if x[X_XS] < 0.0:
        x[X_XS] = 0.0
        if x[X_VS] < 0.0:
            x[X_VS] = 0.0
        return True
    if x[X_XS] > L:
        x[X_XS] = L
        if x[X_VS] > 0.0:
            x[X_VS] = 0.0
        return True
    return False
