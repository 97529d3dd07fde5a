"""Valve: sonic/subsonic orifice flow (eqs. 9, 10) and the first-order spool (eq. 11).

Conventions (docs/model.md, docs/errata.md E1-E3):

* ``orifice_flux(p_up, p_down)`` is the mass flow per unit orifice area [kg/(s m^2)] from ``p_up`` to
  ``p_down``. With r = p_down/p_up: choked (sonic) for r <= b, ``C p_up gamma_bar / sqrt(T)``; subsonic for
  r > b, the same times ``sqrt(1 - ((r - b)/(1 - b))^n)``. The two branches meet at r = b (continuity),
  and the flux vanishes at r = 1. ``n`` is ``subsonic_exponent`` (2: Sanville's ellipse).
  The code evaluates this law without forming the ratio (the branch tests are r <= b as p_down <= b p_up and
  r >= 1 as p_down >= p_up) and, for n = 2, without a division: with y = (r - b)/(1 - b),
  p_up^2 (1 - y^2) = p_up^2 (1 - y)(1 + y) = (p_up - p_down)(p_up + p_down - 2 b p_up) / (1 - b)^2, so the
  subsonic flux is ``C gamma_bar / (sqrt(T) (1 - b)) sqrt((p_up - p_down)(p_up + p_down - 2 b p_up))``, exactly
  zero at equal pressures and free of the cancellation in 1 - y^2 near them. It differs from the ratio form by
  rounding only; a branch test can decide differently from ``p_down / p_up <= b`` only when the two sides are
  within rounding of each other, where both branches give the same flux to rounding (continuity at r = b). Within
  a few units in the last place of equal pressures the ratio form rounded y to 1 (flux 0) or lost most digits of
  1 - y^2; this form gives the law's small flux there (of order 1e-8 of the choked one).
* The upstream pressure is always the higher one: ``signed_flux(p_a, p_b)`` reverses the flow when
  ``p_b > p_a`` (a chamber compressed above supply pressure by the piston pushes air back into the supply),
  which the paper's one-way law cannot express. This keeps the flux continuous, zero at equal pressures.
* For x_v >= 0 chamber 1 is fed from the supply and chamber 2 exhausts to atmosphere; for x_v < 0 the
  reverse (eq. 10 with its upstream pressures corrected, errata E2, E3).
"""

from __future__ import annotations

import math

from numba import njit

from pneutele_gym._indices import (
    P_b,
    P_choked_gain,
    P_inv_tau,
    P_K_v,
    P_P_a,
    P_P_s,
    P_subsonic_exponent,
    P_subsonic_gain,
    P_w,
)


@njit(cache=True, inline="always")
def orifice_flux(p_up: float, p_down: float, par) -> float:
    """Mass flux per unit area [kg/(s m^2)] through the orifice from ``p_up`` to ``p_down`` (p_up >= p_down).

    Eq. 10's law in the ratio-free form of the module docstring (choked for p_down <= b p_up, zero for
    p_down >= p_up).
    """
    b = par[P_b]
    bp = b * p_up
    if p_down <= bp:  # r <= b: choked
        return par[P_choked_gain] * p_up
    if p_down >= p_up:  # r >= 1 (y >= 1)
        return 0.0
    n = par[P_subsonic_exponent]
    if n == 2.0:  # Sanville's ellipse: p_up sqrt(1 - y^2) = sqrt((p_up - p_down)(p_up + p_down - 2 b p_up)) / (1 - b)
        return par[P_subsonic_gain] * math.sqrt((p_up - p_down) * (p_up + p_down - 2.0 * bp))
    y = (p_down - bp) / ((1.0 - b) * p_up)
    if y >= 1.0:  # only by rounding, p_down just below p_up
        return 0.0
    return par[P_choked_gain] * p_up * math.sqrt(1.0 - y**n)


@njit(cache=True, inline="always")
def signed_flux(p_a: float, p_b: float, par) -> float:
    """Flux per unit area from ``p_a`` to ``p_b``; negative when the flow runs from ``p_b`` to ``p_a``."""
    if p_a >= p_b:
        p_up, p_down, sign = p_a, p_b, 1.0
    else:
        p_up, p_down, sign = p_b, p_a, -1.0
    return sign * orifice_flux(p_up, p_down, par)


@njit(cache=True, inline="always")
def chamber_fluxes(P1: float, P2: float, forward: bool, par):
    """The paper's phi_1, phi_2 (eq. 10) for one flow direction, signed as in eq. 9.

    ``forward`` (x_v >= 0): phi_1 = flux supply -> chamber 1, phi_2 = flux chamber 2 -> atmosphere.
    Otherwise: phi_1 = flux chamber 1 -> atmosphere, phi_2 = flux supply -> chamber 2. With eq. 9
    (mdot_i = w x_v phi_i) and eqs. 5, 6, mdot_1 > 0 fills chamber 1 and mdot_2 > 0 empties chamber 2.
    """
    if forward:
        a1, b1, a2, b2 = par[P_P_s], P1, P2, par[P_P_a]
    else:
        a1, b1, a2, b2 = P1, par[P_P_a], par[P_P_s], P2
    return signed_flux(a1, b1, par), signed_flux(a2, b2, par)


@njit(cache=True, inline="always")
def mass_flows_branch(P1: float, P2: float, x_v: float, forward: bool, par):
    """(mdot_1, mdot_2) [kg/s] of eq. 9 with the flow direction ``forward`` given (eq. 10's branch for x_v >= 0
    if True) instead of read from the sign of ``x_v``: the smooth continuation of one branch across x_v = 0,
    which the integrator uses on a piece of a period where it knows the spool's sign."""
    phi1, phi2 = chamber_fluxes(P1, P2, forward, par)
    wx = par[P_w] * x_v
    return wx * phi1, wx * phi2


@njit(cache=True, inline="always")
def mass_flows(P1: float, P2: float, x_v: float, par):
    """(mdot_1, mdot_2) [kg/s] of eq. 9: mdot_1 enters chamber 1, mdot_2 leaves chamber 2."""
    return mass_flows_branch(P1, P2, x_v, x_v >= 0.0, par)


@njit(cache=True, inline="always")
def spool_rate(x_v: float, u_volts: float, par) -> float:
    """dx_v/dt of eq. 11 [m/s]; ``u_volts`` is the command relative to the 5 V neutral, in [-u_max, u_max]."""
    return (-x_v + par[P_K_v] * u_volts) * par[P_inv_tau]
