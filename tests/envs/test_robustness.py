"""Robustness: physical invariants under adversarial actions, long runs, reproducibility, pickling.

Pressure tolerance (docs/robustness.md): a chamber can be compressed above P_s (or expanded below P_a) when the
piston is driven faster than the orifice vents -- by a released spring, or by the momentum of a light piston
under bang-bang commands. That is physics, not numerics. The invariant checked is the physical one: a pressure
outside [P_a, P_s] moves further out only over a step in which the piston compresses (above P_s) or expands
(below P_a) that chamber, and it stays within loose sanity bounds (P_LOW_FACTOR, P_HIGH_FACTOR).
"""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pneutele_gym  # noqa: F401
from pneutele_gym.params import PneumaticParams
from pneutele_gym.scenarios import PRESETS

#: Sanity bounds of a pressure [Pa], as multiples of P_a and P_s. A piston driven into a chamber faster than the
#: orifice vents compresses it above P_s: measured up to P_s + 0.6 % of (P_s - P_a) with Table 1 and the soft
#: spring, and P_s + 21 % at the heavy corner of PARAM_RANGES (M = 4 kg, V0 = 0.8e-4 m^3, P_s = 4 bar) whose
#: momentum squeezes the small dead volume. The directional check in check_episode is the physical invariant.
P_LOW_FACTOR, P_HIGH_FACTOR = 0.2, 3.0
#: numerical tolerance, relative to the source pressure: RK4 steps across the square-root singularity of the flow
#: law at equal pressures (a chamber resting at its source pressure) could hover just past it (0.17 Pa with Table 1,
#: 1.05 Pa at the small-dead-volume corner V0 = 0.8e-4 m^3, P_s = 4 bar, at the 15 substeps of the first release);
#: the integrator now keeps each pressure within the bounds the exact solution obeys (docs/numerics.md).
PRESSURE_NUMERICAL_TOL = 1.0e-5

#: documented ranges of randomized parameters (docs/robustness.md)
PARAM_RANGES = {
    "M": (1.0, 4.0),
    "B": (20.0, 150.0),
    "F_c": (10.0, 50.0),
    "sigma_0": (2000.0, 1.0e4),
    "V0": (0.8e-4, 3.0e-4),
    "P_s": (4.0e5, 7.0e5),
    "tau": (2.0e-3, 1.0e-2),
    "K_fs": (0.005, 0.05),
}


def action_sequence(kind, n, rng):
    if kind == "random":
        return rng.uniform(-1, 1, n)
    if kind == "bang-bang":
        hold = int(rng.integers(1, 100))
        return np.repeat(rng.choice([-1.0, 1.0], n // hold + 1), hold)[:n]
    if kind == "alternating":
        return np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if kind == "saturated+":
        return np.full(n, 1.0)
    if kind == "saturated-":
        return np.full(n, -1.0)
    return np.repeat(rng.uniform(-1, 1, n // 50 + 1), 50)[:n]


KINDS = ["random", "bang-bang", "alternating", "saturated+", "saturated-", "held"]


def check_episode(env, actions, params):
    obs, info = env.reset(seed=int(actions.size))
    prev = info
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a]))
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert env.observation_space.contains(obs)
        assert 0.0 <= info["x_s"] <= params.L
        for key, shrinking in (("P1", info["x_s"] < prev["x_s"]), ("P2", info["x_s"] > prev["x_s"])):
            p, p0 = info[key], prev[key]
            assert P_LOW_FACTOR * params.P_a <= p <= P_HIGH_FACTOR * params.P_s
            if p > params.P_s * (1 + PRESSURE_NUMERICAL_TOL) and p > p0:
                assert shrinking, f"{key} rose above P_s = {params.P_s} to {p} without compression"
            if p < params.P_a * (1 - PRESSURE_NUMERICAL_TOL) and p < p0:
                assert not shrinking, f"{key} fell below P_a = {params.P_a} to {p} while compressed"
        prev = info
        if term or trunc:
            break


# derandomized: CI runs the same examples every time; run with --hypothesis-seed=random to explore further
@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    scenario=st.sampled_from(sorted(PRESETS)),
    kind=st.sampled_from(KINDS),
    mode=st.sampled_from(["direct", "residual"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_invariants_under_adversarial_actions(scenario, kind, mode, seed):
    params = PneumaticParams()
    env = gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode=mode, episode_seconds=1.0,
                   residual_scale=1.0)
    check_episode(env, action_sequence(kind, 500, np.random.default_rng(seed)), params)


@settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    scenario=st.sampled_from(sorted(PRESETS)),
    kind=st.sampled_from(KINDS),
    fractions=st.lists(st.floats(0.0, 1.0), min_size=len(PARAM_RANGES), max_size=len(PARAM_RANGES)),
    seed=st.integers(0, 2**31 - 1),
)
def test_invariants_with_randomized_parameters(scenario, kind, fractions, seed):
    changes = {k: lo + f * (hi - lo) for (k, (lo, hi)), f in zip(PARAM_RANGES.items(), fractions, strict=True)}
    changes["F_s"] = 1.17 * changes["F_c"]
    params = PneumaticParams().replace(**changes)
    env = gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode="direct", episode_seconds=1.0,
                   params=params)
    check_episode(env, action_sequence(kind, 500, np.random.default_rng(seed)), params)


def run_random(n_steps, seed=0):
    """n_steps of random actions across all presets; returns (steps, min/max of x_s, P)."""
    rng = np.random.default_rng(seed)
    names = sorted(PRESETS)
    envs = {n: gym.make("PneumaticTeleop-v0", scenario=n, episode_seconds=2.0, action_mode="direct") for n in names}
    done_steps = 0
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    k = 0
    while done_steps < n_steps:
        env = envs[names[k % len(names)]]
        k += 1
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        for _ in range(1000):
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 1))
            if not (np.all(np.isfinite(obs)) and np.isfinite(r)):
                raise AssertionError(f"non-finite output at step {done_steps}: {info}")
            v = np.array([info["x_s"], info["P1"], info["P2"]])
            lo, hi = np.minimum(lo, v), np.maximum(hi, v)
            done_steps += 1
            if term or trunc or done_steps >= n_steps:
                break
    return done_steps, lo, hi


def test_100k_random_steps_stay_finite_and_physical():
    p = PneumaticParams()
    n, lo, hi = run_random(100_000)
    assert n == 100_000
    assert lo[0] >= 0.0 and hi[0] <= p.L
    assert lo[1:].min() >= P_LOW_FACTOR * p.P_a and hi[1:].max() <= P_HIGH_FACTOR * p.P_s


@pytest.mark.slow
def test_1M_random_steps_stay_finite_and_physical():
    p = PneumaticParams()
    n, lo, hi = run_random(1_000_000, seed=1)
    assert n == 1_000_000
    assert lo[0] >= 0.0 and hi[0] <= p.L
    assert lo[1:].min() >= P_LOW_FACTOR * p.P_a and hi[1:].max() <= P_HIGH_FACTOR * p.P_s


def trajectory(env, seed, n=200):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = [obs]
    for _ in range(n):
        obs, r, *_ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        rows.append(np.append(obs, r))
    return np.concatenate(rows)


def test_reset_mid_episode_leaves_no_state_behind(make_env):
    env = make_env(scenario="mixed")
    fresh = trajectory(make_env(scenario="mixed"), seed=3)
    trajectory(env, seed=99, n=137)  # a different episode, abandoned midway
    assert np.array_equal(trajectory(env, seed=3), fresh)


def test_pickled_env_continues_identically(make_env):
    env = make_env(scenario="human-force")
    env.reset(seed=1)
    for _ in range(50):
        env.step(np.array([0.2], dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        a = np.array([-0.3], dtype=np.float32)
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        assert np.array_equal(o1, o2) and r1 == r2


def _make(scenario):
    # "module:id" makes a fresh subprocess import pneutele_gym (which registers the env) before making it
    return lambda: gym.make("pneutele_gym:PneumaticTeleop-v0", scenario=scenario, episode_seconds=0.2)


def test_async_vector_env_matches_single_envs_across_processes():
    names = ["soft-spring", "mixed"]
    venv = gym.vector.AsyncVectorEnv([_make(n) for n in names])
    try:
        obs, _ = venv.reset(seed=[10, 11])
        rows = [obs]
        actions = np.linspace(-1, 1, 2 * 60).reshape(60, 2, 1).astype(np.float32)
        for a in actions:
            obs, *_ = venv.step(a)
            rows.append(obs)
    finally:
        venv.close()
    got = np.stack(rows)
    for i, (name, seed) in enumerate(zip(names, [10, 11], strict=True)):
        env = _make(name)()
        o, _ = env.reset(seed=seed)
        exp = [o]
        for a in actions:
            o, r, term, trunc, _ = env.step(a[i])
            if term or trunc:  # AsyncVectorEnv autoresets on the next step (NEXT_STEP mode)
                break
            exp.append(o)
        np.testing.assert_array_equal(got[: len(exp), i], np.stack(exp))


def test_sb3_subproc_vec_env_runs():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([_make("stiff-spring"), _make("human-force")])
    try:
        venv.seed(5)
        obs = venv.reset()
        for _ in range(150):  # crosses the 100-step episode end: SB3 autoresets
            obs, rew, done, infos = venv.step(np.zeros((2, 1), dtype=np.float32))
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
    finally:
        venv.close()
    assert obs.shape == (2, 15)


def test_benchmark_results_survive_the_round_trip_through_disk(tmp_path):
    # a benchmark result written to disk reads back identically: floats as written by csv (repr, shortest
    # round-trip form) parse back to the same doubles
    import csv

    from baselines import benchmark
    from baselines.suite import suite

    bs = suite("tiny")
    policy = benchmark.make_policy("smc")
    rows, _ = benchmark.run(bs, [policy], [900_321], lyapunov_seeds=0, log=lambda s: None)
    path = tmp_path / "episodes.csv"
    benchmark.write_csv(path, rows)
    with path.open() as fh:
        back = list(csv.DictReader(fh))
    assert len(back) == len(rows)
    for row, got in zip(rows, back, strict=True):
        assert set(got) == set(row)
        for key, value in row.items():
            if isinstance(value, float):
                assert float(got[key]) == value or (np.isnan(value) and np.isnan(float(got[key]))), key
            else:
                assert got[key] == str(value), key
