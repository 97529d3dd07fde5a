"""Operators and slave environments: the forces they produce follow their definitions."""

import numpy as np
import pytest

from pneutele_gym._indices import X_XM
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, simulate_commands
from pneutele_gym.physics.loads import env_force, operator_force
from pneutele_gym.scenarios import (
    PRESETS,
    Combined,
    ConstantForce,
    FreeSpace,
    HumanForce,
    PeriodicMotion,
    Profile,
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


def _peak_by_exact_grid(c0, h, t_end):
    """Profile.peak_abs's documented algorithm with every value evaluated directly (numpy sin and cos at every grid
    point): 32 points per period of the fastest harmonic, the grid maxima within max|p''| dt^2 / 8 of the largest,
    each refined by 60 bisections of p'(t) = 0 in its two grid intervals."""
    prof = Profile(c0, h)
    w = np.abs(h[:, 2])
    n = max(2, int(np.ceil(t_end * w.max() / (2.0 * np.pi) * 32.0)) + 1)
    dt = t_end / (n - 1)
    margin = float(np.sum(np.hypot(h[:, 0], h[:, 1]) * w * w)) * dt * dt / 8.0
    i = np.arange(n)
    v = np.abs(prof.value(i * dt))
    best = float(v.max())
    inner = i[1:-1][(v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:]) & (v[1:-1] >= best - margin)]
    ts = inner * dt
    lo, hi = np.maximum(ts - dt, 0.0), np.minimum(ts + dt, t_end)
    sgn = np.sign(prof.value(ts))
    ok = (sgn * prof.rate(lo) >= 0.0) & (sgn * prof.rate(hi) <= 0.0)
    lo, hi, sgn = lo[ok], hi[ok], sgn[ok]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = sgn * prof.rate(mid) >= 0.0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return max([best, *np.abs(prof.value(0.5 * (lo + hi))).tolist()])


def test_peak_abs_is_the_exact_grid_search_to_the_bit():
    """The compiled peak search scans the grid by angle addition and decides on exact values: its result is the
    one of evaluating every grid point directly, bit for bit (random profiles, with offsets that put the peak at
    an end of the interval, short and long episodes)."""
    rng = np.random.default_rng(42)
    for _ in range(300):
        n_h = int(rng.integers(1, 13))
        h = np.column_stack([rng.normal(size=n_h), rng.normal(size=n_h), 2 * np.pi * rng.uniform(0.05, 20.0, n_h)])
        c0 = float(rng.choice([0.0, 0.7, -3.0])) * float(np.abs(h[:, :2]).sum())
        t_end = float(rng.choice([0.3, 10.0, 61.7]))
        assert Profile(c0, h).peak_abs(t_end) == _peak_by_exact_grid(c0, h, t_end)


def test_peak_abs_of_sinusoids_is_their_amplitude():
    # a sin(w t) + b cos(w t) reaches hypot(a, b) within every period; with an offset c0, |c0| + hypot(a, b)
    for a, b, c0 in [(3.0, 4.0, 0.0), (-1.0, 0.5, 0.0), (0.2, -0.1, -2.0), (1.0, 1.0, 5.0)]:
        peak = Profile(c0, np.array([[a, b, 2 * np.pi * 0.7]])).peak_abs(10.0)
        assert peak == pytest.approx(abs(c0) + np.hypot(a, b), rel=1e-14)


def test_profiles_refuse_non_finite_values_on_every_path():
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="harmonics must be finite"):
            Profile(0.0, np.array([[1.0, bad, 2.0]]))  # a float64 array of the right shape: the fast path
        with pytest.raises(ValueError, match="steps must be finite"):
            Profile(0.0, steps=np.array([[1.0, bad]]))
        with pytest.raises(ValueError, match="harmonics must be finite"):
            Profile.from_arrays(0.0, np.array([[1.0, 0.0, bad]]), np.zeros((0, 2)))
        with pytest.raises(ValueError, match="c0 must be finite"):
            Profile.from_arrays(bad, np.zeros((0, 3)), np.zeros((0, 2)))
        with pytest.raises(ValueError, match="must be finite"), np.errstate(over="ignore"):
            Profile(0.0, np.array([[1e308, 0.0, 1.0]])).scaled(1e10)  # overflows to inf: refused, not kept
    with pytest.raises(ValueError, match=r"harmonics must have shape \(n, 3\)"):
        Profile(0.0, np.zeros((2, 2)))
    big = Profile(0.0, np.array([[1e308, 1e308, 1.0]]))  # large but finite: accepted
    assert big.harmonics[0, 0] == 1e308 and (big + big).harmonics.shape == (2, 3)


def test_profile_arithmetic_refuses_overflow_and_keeps_shared_zeros_immutable():
    from pneutele_gym.scenarios.profile import ZERO, constant

    with pytest.raises(ValueError, match="c0 must be finite"):
        Profile(1e308) + Profile(1e308)  # the sum of the constants overflows: refused
    with pytest.raises(ValueError, match="c0 must be finite"):
        constant(np.nan)
    assert ZERO.c0 == 0.0 and ZERO.is_zero() and HumanForce().realize(np.random.default_rng(0), P, 1.0).R is ZERO
    with pytest.raises(ValueError, match="read-only"):
        ZERO.harmonics[:] = 1.0  # shared by every force without that term: it cannot be changed
    h = np.asfortranarray(np.random.default_rng(1).uniform(-1.0, 1.0, (4, 3)))
    for rows in (h, np.ascontiguousarray(h)):  # the compiled copy and numpy's give a k, b k, w alike
        scaled = Profile(0.5, rows).scaled(-3.0)
        assert np.array_equal(scaled.harmonics, h * np.array([-3.0, -3.0, 1.0])) and scaled.c0 == -1.5


def test_combined_flattens_nested_parts_also_when_unpickled_without_its_cache():
    import pickle

    inner = Combined((Spring(500.0, 0.1, damping=3.0), HumanForce(20.0, mode="resistive")))
    outer = Combined((inner, HumanForce(20.0, mode="resistive", band=(0.2, 2.0))))  # one v_ref: they may add
    assert outer.load_bounds() == (500.0, 3.0, 2 * 20.0 / HumanForce(20.0).velocity_scale)  # each at its slope
    state = pickle.loads(pickle.dumps(outer))
    del state.__dict__["_flat_parts"]  # as an object pickled before the flattened parts were kept
    assert state == outer and state.load_bounds() == outer.load_bounds()
    assert np.array_equal(realize(PeriodicMotion(), state, seed=3), realize(PeriodicMotion(), outer, seed=3))


def _mixed_reference(rng):
    """The mixed scenario's documented draw, with numpy's rng.uniform and the checked public constructors."""
    start = float(rng.uniform(0.06, 0.20))
    kind = int(rng.integers(3))
    if kind == 0:
        op = PeriodicMotion(start=start, amplitude=float(rng.uniform(0.02, 0.08)),
                            frequency=float(rng.uniform(0.1, 0.6)))
    elif kind == 1:
        op = RandomMotion(start=start + 0.06, amplitude=float(rng.uniform(0.02, 0.06)))
    else:
        times = np.sort(rng.uniform(0.2, 8.0, 3))
        pos = rng.uniform(0.05, 0.30, 3)
        op = StepSequence(start=start, positions=tuple(map(float, pos)), times=tuple(map(float, times)))
    parts = []
    if rng.random() < 0.6:
        parts.append(Spring(stiffness=float(np.exp(rng.uniform(np.log(300.0), np.log(5000.0)))),
                            contact=float(rng.uniform(0.12, 0.30))))
    if rng.random() < 0.5:
        parts.append(HumanForce(peak=float(rng.uniform(20.0, 60.0)),
                                mode=("push", "resistive", "assistive")[int(rng.integers(3))]))
    env = Combined(tuple(parts)) if parts else FreeSpace()
    return Scenario(op, env, start=op.start_position(), name="mixed")


def test_mixed_draws_are_what_numpy_and_the_checked_constructors_give():
    """The mixed scenario builds its draws without their constructors' checks (they cost more than the draws) and
    draws its scalar uniforms as numpy's formula low + (high - low) * rng.random(): every draw must equal the
    reference draw with rng.uniform and the checked constructors, leave the generator where it does, and realize
    to the same packed arrays."""
    import dataclasses

    mixed = PRESETS["mixed"]
    kinds = set()
    for seed in range(400):
        ours, ref = np.random.default_rng(seed), np.random.default_rng(seed)
        scen, expected = mixed.sample(ours), _mixed_reference(ref)
        assert scen == expected and ours.random() == ref.random()
        env = scen.environment
        parts = env.parts if isinstance(env, Combined) else (env,)
        for obj in (scen.operator, *parts, env, scen):
            assert dataclasses.replace(obj) == obj  # the checks accept it
        assert env.load_bounds() == expected.environment.load_bounds()
        kinds.add((type(scen.operator).__name__, tuple(type(p).__name__ for p in parts)))
        a = scen.realize(np.random.default_rng(seed), P, 10.0)
        b = expected.realize(np.random.default_rng(seed), P, 10.0)
        assert np.array_equal(a.packed, b.packed) and np.array_equal(a.initial_state, b.initial_state)
    assert len(kinds) == 12  # 3 operators x (free, spring, human, spring + human)


def test_step_sequence_refuses_what_is_not_a_finite_target_or_time():
    with pytest.raises(ValueError, match=r"positions\[1\] must be finite"):
        StepSequence(positions=(0.1, np.nan), times=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"times\[0\] must be finite"):
        StepSequence(positions=(0.1,), times=(np.inf,))
    with pytest.raises(TypeError, match=r"positions\[0\] must be a real number"):
        StepSequence(positions=("0.1",), times=(1.0,))
    ints = Scenario(StepSequence(start=0, positions=(1, 0), times=(1, 2)), FreeSpace()).realize(
        np.random.default_rng(0), P, 3.0)  # integers are accepted and realized as floats
    assert ints.operator.x_d.steps.dtype == np.float64 and ints.operator.x_d.steps.tolist() == [[1.0, 1.0], [2.0, -1.0]]
