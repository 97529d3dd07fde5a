"""Chambers, piston and end stops under arbitrary valve command sequences (open loop)."""

import numpy as np
import pytest

from pneutele_gym._indices import NX, X_P1, X_P2, X_VS, X_XS
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, simulate_commands
from pneutele_gym.physics.plant import chamber_volumes, plant_rhs
from pneutele_gym.scenarios import PRESETS

P = PneumaticParams()
PAR = P.as_array()
DT = 0.002


def command_sequences(rng, n=1500):
    """Random, bang-bang, alternating every sample, saturated both ways, random holds."""
    yield rng.uniform(-5, 5, n)
    yield np.repeat(rng.choice([-5.0, 5.0], n // 50 + 1), 50)[:n]
    yield np.where(np.arange(n) % 2 == 0, 5.0, -5.0)
    yield np.full(n, 5.0)
    yield np.full(n, -5.0)
    hold = int(rng.integers(5, 200))
    yield np.repeat(rng.uniform(-5, 5, n // hold + 1), hold)[:n]


def run(name, u, seed=0):
    real = PRESETS[name].realize(np.random.default_rng(seed), P, len(u) * DT)
    return simulate_commands(real.initial_state, u, PAR, real.packed, DT, DEFAULT_SUBSTEPS, True)


@pytest.mark.parametrize("name", ["free-space", "human-force", "paper-step"])
def test_pressures_stay_between_atmosphere_and_supply(name):
    # With Table 1's mass and friction and no spring to release energy, the piston never compresses a chamber
    # faster than the valve restores it: the bounds hold to round-off. (A light, barely damped piston can
    # overshoot by its momentum: tests/envs/test_robustness.py checks the general, physical invariant.)
    rng = np.random.default_rng(7)
    for u in command_sequences(rng):
        tr = run(name, u)
        p = tr[:, [X_P1, X_P2]]
        assert np.all(np.isfinite(tr))
        assert p.min() >= P.P_a * (1 - 1e-9)
        assert p.max() <= P.P_s * (1 + 1e-9)


@pytest.mark.parametrize("name", ["soft-spring", "stiff-spring"])
def test_pressure_excursions_only_when_the_piston_compresses_or_expands_the_chamber(name):
    # A compressed spring can drive the piston faster than the orifice vents: the chamber being compressed
    # then rises above P_s (or the expanding one falls below P_a). That is physics, and only that may happen:
    # measured here, at most about 2.2 kPa above P_s with the soft spring (docs/model.md).
    rng = np.random.default_rng(11)
    for u in command_sequences(rng):
        tr = run(name, u)
        dx = np.diff(tr[:, X_XS])
        for col, shrinking in ((X_P1, dx < 0), (X_P2, dx > 0)):
            p = tr[:, col]
            dp = np.diff(p)
            # outside [P_a, P_s] the valve only ever pulls the pressure back; it moves further out only
            # over a sample in which the piston shrinks (above P_s) or grows (below P_a) the chamber
            out_high = (p[1:] > P.P_s + 1.0) & (dp > 0)
            out_low = (p[1:] < P.P_a - 1.0) & (dp < 0)
            assert np.all(shrinking[out_high]) and np.all(~shrinking[out_low])
        assert np.all(tr[:, [X_P1, X_P2]] > 0.5 * P.P_a) and np.all(tr[:, [X_P1, X_P2]] < 1.1 * P.P_s)


@pytest.mark.parametrize("name", ["free-space", "soft-spring", "stiff-spring", "human-force", "paper-step"])
def test_end_stops_hold_the_piston_in_the_stroke(name):
    rng = np.random.default_rng(3)
    for u in command_sequences(rng):
        tr = run(name, u)
        x = tr[:, X_XS]
        assert x.min() >= 0.0 and x.max() <= P.L
        v1, v2 = chamber_volumes(x, PAR)
        assert np.all(v1 >= P.V0) and np.all(v2 >= P.V0)


def test_full_command_drives_piston_onto_the_stop_and_it_rests_there():
    tr = run("free-space", np.full(1500, 5.0))
    assert tr[-1, X_XS] == P.L and tr[-1, X_VS] == 0.0
    # at rest on the stop, with the net force into the stop, the acceleration is zero
    dx = np.empty(NX)
    plant_rhs(3.0, tr[-1], 5.0, PAR, PRESETS["free-space"].realize(np.random.default_rng(0), P, 1.0).packed,
              (0.0, 0.0), True, dx)
    assert dx[X_VS] == 0.0 and dx[X_XS] == 0.0
    tr = run("free-space", np.full(1500, -5.0))
    assert tr[-1, X_XS] == 0.0 and tr[-1, X_VS] == 0.0


def test_closed_valve_keeps_the_air_mass():
    # with x_v = 0 and no command, P V^(alpha gamma) is conserved along the motion (eqs. 5, 6 with mdot = 0)
    real = PRESETS["human-force"].realize(np.random.default_rng(0), P, 2.0)
    tr = simulate_commands(real.initial_state, np.zeros(500), PAR, real.packed, DT, DEFAULT_SUBSTEPS, True)
    v1, v2 = chamber_volumes(tr[:, X_XS], PAR)
    n = P.alpha * P.gamma
    inv1 = tr[:, X_P1] * v1**n
    inv2 = tr[:, X_P2] * v2**n
    assert np.ptp(tr[:, X_XS]) > 1e-3  # the human force moves the piston
    assert np.ptp(inv1) / inv1[0] < 1e-9 and np.ptp(inv2) / inv2[0] < 1e-9
