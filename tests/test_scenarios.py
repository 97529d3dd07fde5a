"""Operators and slave environments: the forces they produce follow their definitions."""

import numpy as np
import pytest

from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, simulate_commands
from pneutele_gym.physics.loads import env_force, operator_force
from pneutele_gym.physics.state import X_XM
from pneutele_gym.scenarios import (
    PRESETS,
    Combined,
    ConstantForce,
    FreeSpace,
    HumanForce,
    PeriodicMotion,
    RandomMotion,
    Scenario,
    Spring,
    StepSequence,
    pack,
)

P = PneumaticParams()
PAR = P.as_array()


def realize(op, env, seed=0, duration=10.0):
    rng = np.random.default_rng(seed)
    return pack(op.realize(rng, P, duration), env.realize(rng, P, duration))


def test_paper_presets():
    assert PRESETS["paper-step"].environment == Spring(100.0, contact=0.0)
    assert PRESETS["paper-step"].operator == ConstantForce(1.0)
    assert PRESETS["soft-spring"].environment.stiffness == 1200.0
    assert PRESETS["stiff-spring"].environment.stiffness == 10000.0
    assert PRESETS["human-force"].environment.peak == 70.0


def test_spring_is_free_space_before_contact():
    scen = realize(ConstantForce(0.0), Spring(1200.0, contact=0.15, damping=10.0))
    assert env_force(0.0, 0.149, 0.3, scen) == 0.0
    assert env_force(0.0, 0.17, 0.0, scen) == pytest.approx(-1200.0 * 0.02)
    assert env_force(0.0, 0.17, 0.1, scen) == pytest.approx(-1200.0 * 0.02 - 10.0 * 0.1)
    two = realize(ConstantForce(0.0), Spring(100.0, contact=0.0, one_sided=False))
    assert env_force(0.0, -0.01, 0.0, two) == pytest.approx(1.0)  # eq. 22 on both sides


def test_human_force_peak_and_smoothness():
    scen = realize(ConstantForce(0.0), HumanForce(peak=70.0), seed=3)
    t = np.linspace(0.0, 10.0, 4001)
    f = np.array([env_force(x, 0.1, 0.0, scen) for x in t])
    # normalised by its exact peak over the episode: a 4001-point grid sees at most 70 N, and misses the peak by
    # at most max|f''| h^2 / 8 <= 70 N * (2 pi * 1 Hz)^2 * 8 * (2.5 ms)^2 / 8 = 1.7e-2 N
    assert np.abs(f).max() <= 70.0 * (1 + 1e-12)
    assert np.abs(f).max() >= 70.0 - 70.0 * (2 * np.pi) ** 2 * 8 * 0.0025**2 / 8
    assert f.min() < -20.0 and f.max() > 20.0  # pushes both ways
    # band-limited to 1 Hz: |df/dt| <= 2 pi f_max * (sum of amplitudes) -> bounded by 2 pi * 1 Hz * peak * 8
    assert np.abs(np.diff(f) / np.diff(t)).max() < 2 * np.pi * 1.0 * 70.0 * 8
    other = realize(ConstantForce(0.0), HumanForce(peak=70.0), seed=4)
    assert env_force(1.0, 0.1, 0.0, other) != env_force(1.0, 0.1, 0.0, scen)  # seeded


@pytest.mark.parametrize("mode,sign", [("resistive", -1.0), ("assistive", 1.0)])
def test_resistive_and_assistive_forces(mode, sign):
    """Resistive: against the slave's motion; assistive: along the operator's (the master's) motion."""
    scen = realize(ConstantForce(0.0), HumanForce(peak=50.0, mode=mode), seed=1)
    for t in np.linspace(0, 10, 101):
        for v in (-0.2, -0.01, 0.01, 0.2):
            f = env_force(t, 0.1, v, scen, v) if mode == "resistive" else env_force(t, 0.1, 0.0, scen, v)
            assert sign * f * v >= 0.0
            assert abs(f) <= 50.0 + 1e-9


def test_combined_spring_and_human_add():
    spring, human = Spring(2000.0, contact=0.1), HumanForce(peak=30.0)
    both = realize(ConstantForce(0.0), Combined((spring, human)), seed=2)
    only_h = realize(ConstantForce(0.0), human, seed=2)
    only_s = realize(ConstantForce(0.0), spring, seed=2)
    for t, x in [(0.3, 0.05), (2.0, 0.12), (7.5, 0.2)]:
        assert env_force(t, x, 0.0, both) == pytest.approx(env_force(t, x, 0.0, only_h) + env_force(t, x, 0.0, only_s))
    assert (spring + human) == Combined((spring, human))
    with pytest.raises(ValueError, match="at most one Spring"):
        Combined((spring, Spring(10.0)))


def test_periodic_operator_moves_the_free_master_exactly_along_its_intention():
    op = PeriodicMotion(start=0.1, amplitude=0.05, frequency=0.5)
    scen = Scenario(op, FreeSpace())
    real = scen.realize(np.random.default_rng(0), P, 4.0)
    tr = simulate_commands(real.initial_state, np.zeros(2000), PAR, real.packed, 0.002, DEFAULT_SUBSTEPS, True)
    t = np.arange(2001) * 0.002
    x_d = 0.1 + 0.05 * (1 - np.cos(2 * np.pi * 0.5 * t))
    # eq. 1 driven by F_h = m xdd_d + b xd_d + k x_d from the same initial state: x_m = x_d (F_m = 0)
    np.testing.assert_allclose(tr[:, X_XM], x_d, atol=1e-9)
    np.testing.assert_allclose(real.intended_position(t), x_d, atol=1e-15)
    assert real.has_intended_position


def test_a_force_operator_has_no_intended_position_and_says_so():
    real = Scenario(ConstantForce(2.0), FreeSpace()).realize(np.random.default_rng(0), P, 1.0)
    assert not real.has_intended_position
    with pytest.raises(ValueError, match="has no intended position"):
        real.intended_position(np.linspace(0.0, 1.0, 5))


def test_random_motion_is_band_limited_and_scaled():
    op = RandomMotion(start=0.2, amplitude=0.06, band=(0.1, 0.5))
    real = op.realize(np.random.default_rng(9), P, 10.0)
    w = real.x_d.harmonics[:, 2]
    assert np.all((w >= 2 * np.pi * 0.1) & (w <= 2 * np.pi * 0.5))
    t = np.linspace(0, 10, 4001)
    dev = real.x_d.value(t) - 0.2
    # scaled by the exact peak over the episode: the grid sees at most 6 cm and misses the peak by at most
    # max|x''| h^2 / 8 <= sum_k |c_k| w_k^2 h^2 / 8
    h = real.x_d.harmonics
    d2 = float(np.sum(np.hypot(h[:, 0], h[:, 1]) * h[:, 2] ** 2))
    assert np.abs(dev).max() <= 0.06 * (1 + 1e-12)
    assert np.abs(dev).max() >= 0.06 - d2 * (t[1] - t[0]) ** 2 / 8
    assert dev[0] == pytest.approx(0.0, abs=1e-15) and real.x_d.rate(0.0) == pytest.approx(0.0, abs=1e-15)


def test_step_sequence_settles_at_its_targets():
    op = StepSequence(start=0.1, positions=(0.15,), times=(0.2,))
    real = Scenario(op, FreeSpace()).realize(np.random.default_rng(0), P, 3.0)
    tr = simulate_commands(real.initial_state, np.zeros(1500), PAR, real.packed, 0.002, DEFAULT_SUBSTEPS, True)
    assert tr[-1, X_XM] == pytest.approx(0.15, abs=1e-6)  # k_m x_m = k_m x_target at rest
    assert operator_force(0.1, 0.1, 0.0, real.packed) == pytest.approx(P.k_m * 0.1)


def test_mixed_draws_differ_by_seed_and_repeat_with_it():
    mixed = PRESETS["mixed"]
    a = mixed.sample(np.random.default_rng(1))
    b = mixed.sample(np.random.default_rng(1))
    c = mixed.sample(np.random.default_rng(2))
    assert a == b and a != c
