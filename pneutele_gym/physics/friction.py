"""LuGre dry friction (eqs. 3, 4, 32) without its viscous term (the B xdot_s of eq. 2 is separate)."""

from __future__ import annotations

import math

from numba import njit

from pneutele_gym._indices import P_F_c, P_F_s, P_inv_v_sv, P_sigma_0, P_sigma_1
from pneutele_gym.physics.elementary import exp_nonpositive


@njit(cache=True, inline="always")
def stribeck(v: float, par) -> float:
    """g(v) = F_c + (F_s - F_c) exp(-(v / v_sv)^2) [N] (denominator of eq. 4), with the inlined
    :func:`pneutele_gym.physics.elementary.exp_nonpositive` (within 0.54 ulp; 0 once the exponent is below -745.14)."""
    q = v * par[P_inv_v_sv]
    return par[P_F_c] + (par[P_F_s] - par[P_F_c]) * exp_nonpositive(-q * q)


@njit(cache=True, inline="always")
def bristle_rate(v: float, z: float, par) -> float:
    """dz/dt of eq. 4 [m/s]."""
    return v - par[P_sigma_0] * abs(v) * z / stribeck(v, par)


@njit(cache=True, inline="always")
def lugre(v: float, z: float, par):
    """(F_f [N], dz/dt [m/s]) of eqs. 3, 4, 32 with one evaluation of the Stribeck curve."""
    dz = bristle_rate(v, z, par)
    return par[P_sigma_0] * z + par[P_sigma_1] * dz, dz


@njit(cache=True, inline="always")
def friction_force(v: float, z: float, par) -> float:
    """F_f = sigma_0 z + sigma_1 dz/dt [N] (eqs. 3, 32)."""
    return lugre(v, z, par)[0]


def steady_state_friction(v: float, par) -> float:
    """F_f at constant velocity v (dz/dt = 0): sign(v) g(v), the Stribeck curve [N]."""
    if v == 0.0:
        return 0.0
    return math.copysign(float(stribeck(v, par)), v)
