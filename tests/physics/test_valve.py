"""Orifice flow (eqs. 9, 10): regimes, continuity, direction, reverse flow."""

import math

import numpy as np
import pytest

from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.valve import chamber_fluxes, mass_flows, orifice_flux, signed_flux

P = PneumaticParams()
PAR = P.as_array()
CHOKED = P.C * P.P_s * P.gamma_bar / math.sqrt(P.T)


def test_choked_flux_is_independent_of_downstream_pressure():
    for pd in [0.0, 0.5e5, 1.0e5]:  # r = pd / Ps <= b = 0.2
        assert orifice_flux(P.P_s, pd, PAR) == pytest.approx(CHOKED, rel=1e-15)
    # C Ps gamma_bar / sqrt(T) with Table 1: 0.7 * 5e5 * 0.040418 / sqrt(300) = 816.7 kg/(s m^2)
    assert CHOKED == pytest.approx(0.7 * 5e5 * 0.0404183 / math.sqrt(300.0), rel=1e-5)


def test_subsonic_flux_follows_sanville_ellipse():
    for r in [0.3, 0.5, 0.8, 0.95]:
        y = (r - P.b) / (1 - P.b)
        assert orifice_flux(P.P_s, r * P.P_s, PAR) == pytest.approx(CHOKED * math.sqrt(1 - y * y), rel=1e-13)


def test_continuity_at_sonic_boundary_and_zero_at_equal_pressure():
    pb = P.b * P.P_s
    below = orifice_flux(P.P_s, pb * (1 - 1e-12), PAR)
    above = orifice_flux(P.P_s, pb * (1 + 1e-12), PAR)
    assert above == pytest.approx(below, rel=1e-9)
    assert orifice_flux(P.P_s, P.P_s, PAR) == 0.0
    # the printed exponent (gamma-1)/gamma is continuous too, but its slope at r = b is infinite
    q = P.replace(subsonic_exponent=(P.gamma - 1) / P.gamma).as_array()
    assert orifice_flux(P.P_s, pb * (1 + 1e-9), q) == pytest.approx(CHOKED, rel=1e-2)


def test_flux_monotone_in_pressure_ratio():
    r = np.linspace(0.0, 1.0, 2001)
    q = np.array([orifice_flux(P.P_s, x * P.P_s, PAR) for x in r])
    assert np.all(np.diff(q) <= 1e-12)


def test_signed_flux_is_antisymmetric():
    for pa, pb in [(3e5, 2e5), (5e5, 1e5), (1.2e5, 4.9e5)]:
        assert signed_flux(pa, pb, PAR) == -signed_flux(pb, pa, PAR)


@pytest.mark.parametrize("P1,P2", [(2e5, 3e5), (3e5, 3e5), (4.5e5, 1.5e5)])
def test_flow_direction_for_each_spool_sign(P1, P2):
    # x_v > 0: chamber 1 fills from supply (mdot1 > 0), chamber 2 exhausts (mdot2 > 0 leaves chamber 2)
    m1, m2 = mass_flows(P1, P2, 1e-3, PAR)
    assert m1 > 0 and m2 > 0
    # x_v < 0: chamber 1 exhausts (mdot1 < 0), chamber 2 fills (mdot2 < 0, i.e. -mdot2 enters)
    m1, m2 = mass_flows(P1, P2, -1e-3, PAR)
    assert m1 < 0 and m2 < 0
    assert mass_flows(P1, P2, 0.0, PAR) == (0.0, 0.0)


def test_upstream_pressures_are_the_physical_ones():
    # x_v >= 0, chamber 2 exhausting: flux uses the chamber pressure P2 upstream (erratum E2), not P_s
    P2 = 2e5
    _, phi2 = chamber_fluxes(3e5, P2, True, PAR)
    y = (P.P_a / P2 - P.b) / (1 - P.b)
    assert phi2 == pytest.approx(P.C * P2 * P.gamma_bar / math.sqrt(P.T) * math.sqrt(1 - y * y), rel=1e-13)
    # x_v < 0, chamber 2 filling: upstream is the supply (erratum E3), not P1
    _, phi2 = chamber_fluxes(3e5, 4e5, False, PAR)
    y = (4e5 / P.P_s - P.b) / (1 - P.b)
    assert phi2 == pytest.approx(CHOKED * math.sqrt(1 - y * y), rel=1e-13)


def test_reverse_flow_above_supply():
    # a chamber compressed above supply pushes air back into the supply line
    m1, _ = mass_flows(5.5e5, 2e5, 1e-3, PAR)
    assert m1 < 0


def test_ratio_free_evaluation_matches_the_ratio_law():
    # the code forms neither p_down / p_up nor 1 - y^2 (module docstring); the law of eq. 10 written with the ratio,
    # evaluated here in Python, must agree to rounding wherever it is well conditioned (r not within 1e-3 of 1)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        p_up = float(rng.uniform(1e4, 2e6))
        r = float(rng.uniform(0.0, 0.999))
        p_down = r * p_up
        rr = p_down / p_up
        if rr <= P.b:
            expected = P.C * p_up * P.gamma_bar / math.sqrt(P.T)
        else:
            y = (rr - P.b) / (1 - P.b)
            expected = P.C * p_up * P.gamma_bar / math.sqrt(P.T) * math.sqrt(1 - y * y)
        assert orifice_flux(p_up, p_down, PAR) == pytest.approx(expected, rel=1e-12)


def test_flux_zero_only_at_equal_pressures():
    # sqrt(1 - y^2) vanishes at r = 1 only: zero at equal pressures, positive just below, at any pressure level
    for p in [1.1e4, 1e5, 3.3e5, 5e5, 1.7e6]:
        assert orifice_flux(p, p, PAR) == 0.0
        below = float(np.nextafter(p, 0.0))
        # phi ~ choked sqrt(2 (1 - r) / (1 - b)) as r -> 1; 1 - r is one unit in the last place of p, relative
        rel_gap = (p - below) / p
        near = P.C * p * P.gamma_bar / math.sqrt(P.T) * math.sqrt(2 * rel_gap / (1 - P.b))
        assert orifice_flux(p, below, PAR) == pytest.approx(near, rel=1e-6)
