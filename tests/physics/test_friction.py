"""LuGre friction (eqs. 3, 4): steady state is the Stribeck curve."""

import math

import numpy as np
import pytest

from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.friction import bristle_rate, friction_force, steady_state_friction, stribeck

P = PneumaticParams()
PAR = P.as_array()


@pytest.mark.parametrize("v", [-0.2, -0.02, -1e-3, 5e-3, 0.02, 0.1, 1.0])
def test_steady_state_friction_is_stribeck_curve(v):
    # integrate dz/dt at constant velocity until steady; F_f -> sign(v) g(v)
    t_relax = (P.F_c + P.F_s) / (P.sigma_0 * abs(v))  # time constant of eq. 4 at constant v, generous
    z, h = 0.0, 40 * t_relax / 100_000
    for _ in range(100_000):
        k1 = bristle_rate(v, z, PAR)
        k2 = bristle_rate(v, z + 0.5 * h * k1, PAR)
        k3 = bristle_rate(v, z + 0.5 * h * k2, PAR)
        k4 = bristle_rate(v, z + h * k3, PAR)
        z += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    g = P.F_c + (P.F_s - P.F_c) * math.exp(-((v / P.v_sv) ** 2))
    assert z == pytest.approx(math.copysign(g / P.sigma_0, v), rel=1e-9)
    assert friction_force(v, z, PAR) == pytest.approx(math.copysign(g, v), rel=1e-9)
    assert steady_state_friction(v, PAR) == pytest.approx(math.copysign(g, v), rel=1e-12)


def test_stribeck_limits():
    assert stribeck(0.0, PAR) == pytest.approx(P.F_s)
    assert stribeck(10.0, PAR) == pytest.approx(P.F_c)
    v = np.linspace(0, 0.2, 101)
    assert np.all(np.diff([stribeck(x, PAR) for x in v]) <= 0)


def test_bristles_hold_at_rest():
    # at zero velocity the bristle state does not move: the friction is a spring sigma_0 z (stiction)
    assert bristle_rate(0.0, 3e-3, PAR) == 0.0
    assert friction_force(0.0, 3e-3, PAR) == pytest.approx(P.sigma_0 * 3e-3)
