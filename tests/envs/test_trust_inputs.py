"""Allowed inputs that used to hang, crash mid-episode or give a wrong answer without a warning.

Each test reproduces a failure of the earlier code (stated in its docstring) and checks the behaviour now: the
input runs, or it is refused when it is made with a message naming the argument. Expected numbers come from
analytic results (the Lyapunov exponents of linear maps and flows) or from the physics (ranges, the stroke).
"""

from __future__ import annotations

import math
import signal

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.observation import obs_bounds
from pneutele_gym.envs.vector_env import SeedError, pcg64_seed_state
from pneutele_gym.params import PneumaticParams, SMCGains
from pneutele_gym.scenarios import (
    ConstantForce,
    HumanForce,
    PeriodicMotion,
    RandomMotion,
    Scenario,
    Spring,
)
from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.jacobians import MIN_REL_STEP


class _Deadline:
    """Raise TimeoutError if the block runs longer than ``seconds`` (the old seeding looped forever)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def __enter__(self):
        def boom(signum, frame):
            raise TimeoutError(f"still running after {self.seconds} s")

        self._old = signal.signal(signal.SIGALRM, boom)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, self._old)
        return False


def smc_rollout(env, steps: int | None = None) -> int:
    """Run ``env`` under the SMC reference (its own action mode) to the end of the episode; the steps taken."""
    obs, _ = env.reset(seed=0)
    policy = SMCPolicy(env.unwrapped.action_mode)
    n = env.unwrapped.max_steps if steps is None else steps
    for k in range(n):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, _, truncated, _ = env.step(action)
        assert env.observation_space.contains(obs), f"step {k}: {obs}"
        if truncated:
            return k + 1
    return n


def bang_bang_rollout(env) -> int:
    """Run ``env`` (direct mode) with the full valve command one way for the first half of the episode and the
    other way after: the spool saturates at K_v u_max and the piston crosses the stroke onto both stops."""
    env.reset(seed=0)
    n = env.unwrapped.max_steps
    for k in range(n):
        obs, _, _, truncated, _ = env.step(np.array([1.0 if k < n // 2 else -1.0], dtype=np.float32))
        assert env.observation_space.contains(obs), f"step {k}: {obs}"
        if truncated:
            return k + 1
    return n


# ---------------------------------------------------------------------------------------------------- seeds
def test_negative_seeds_are_refused_by_the_vector_env_like_the_single_env_and_numpy():
    """``reset(seed=-1)`` of the native vector env looped forever with growing memory (its PCG64 seeding shifted a
    negative int right until it reached 0, which it never does)."""
    with pytest.raises(ValueError):
        np.random.SeedSequence(-1)
    single = gym.make("PneumaticTeleop-v0", scenario="free-space")
    with pytest.raises(gym.error.Error, match="greater or equal to zero"):
        single.reset(seed=-1)
    v = gym.make_vec("PneumaticTeleop-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     scenario="free-space")
    v.reset(seed=0)
    with _Deadline(3.0):  # (the old code looped here, its memory growing ~0.45 GiB/s)
        for bad in (-1, np.int64(-3), [0, -1], [-(2**70), None]):
            with pytest.raises(SeedError, match="seed.* must be .*>= 0|non-negative"):
                v.reset(seed=bad)
        with pytest.raises(ValueError):  # a SeedError is a ValueError (numpy's) and a gymnasium.error.Error
            v.reset(seed=-1)
        with pytest.raises(gym.error.Error):
            v.reset(seed=-1)
        with pytest.raises(SeedError, match="seed must be >= 0, got -1"):
            pcg64_seed_state(-1)
    # the refused seeds left nothing behind: a valid seed still reproduces the single environment
    obs, _ = v.reset(seed=5)
    ref, _ = single.reset(seed=6)
    np.testing.assert_array_equal(obs[1], ref)
    big = 2**70 + 3
    assert pcg64_seed_state(big) == np.random.PCG64(np.random.SeedSequence(big)).state


# ---------------------------------------------------------------------------------------------------- Jacobians
def _inplace_scale(factor):
    def f(x):
        x *= factor
        return x

    return f


@pytest.mark.parametrize("kind", ["identity", "view", "inplace"])
def test_map_exponents_of_functions_that_return_or_update_their_argument(kind):
    """The difference quotient kept ``f(x + h)`` while it moved the point to ``x - h``: when f returned its
    argument (or a view of it) both were the same array and the identity map came out [-inf, -inf]
    "exponentially stable" (truth: [0, 0], marginal)."""
    fn = {"identity": lambda x: x, "view": lambda x: x[:], "inplace": _inplace_scale(0.5)}[kind]
    truth = 0.0 if kind != "inplace" else math.log(0.5)  # F(x) = c x: both exponents ln|c| per iteration
    res = lyapunov_spectrum_map(fn, [0.1, 0.2], 2000)
    np.testing.assert_allclose(res.exponents, [truth, truth], atol=1e-9)
    assert res.verdict == ("marginal" if kind != "inplace" else "exponentially stable")
    assert res.settings["fd_step"] is not None and min(res.settings["fd_step"]) >= MIN_REL_STEP


@pytest.mark.parametrize("kind", ["identity", "view", "inplace"])
def test_flow_exponents_of_functions_that_return_or_update_their_argument(kind):
    """``lyapunov_spectrum(lambda x: x, ...)`` gave [0, 0] "marginal"; x' = x has both exponents 1 (unstable),
    x' = -x both -1."""
    fn = {"identity": lambda x: x, "view": lambda x: x[:], "inplace": _inplace_scale(-1.0)}[kind]
    truth = 1.0 if kind != "inplace" else -1.0
    res = lyapunov_spectrum(fn, [0.1, 0.2], 5.0)
    np.testing.assert_allclose(res.exponents, [truth, truth], rtol=1e-6)
    assert res.verdict == ("unstable" if truth > 0 else "exponentially stable")


def test_difference_steps_below_rounding_are_refused_and_the_step_used_is_reported():
    """Any positive fd_step was accepted: 1e-300 rounded the step to nothing and gave -inf "exponentially
    stable"."""
    for bad in (1e-300, 1e-16, [1e-5, 1e-14]):
        with pytest.raises(ValueError, match=r"fd_step = .* below the smallest usable relative step 1e-13"):
            lyapunov_spectrum_map(lambda x: 0.5 * x, [0.1, 0.2], 100, fd_step=bad)
        with pytest.raises(ValueError, match=r"fd_step = .* below the smallest usable relative step 1e-13"):
            lyapunov_spectrum(lambda x: -x, [0.1, 0.2], 1.0, fd_step=bad)
    res = lyapunov_spectrum_map(lambda x: 0.5 * x, [0.1, 0.2], 100, fd_step=[1e-6, 1e-13])
    assert res.settings["fd_step"] == [1e-6, 1e-13]
    np.testing.assert_allclose(res.exponents, [math.log(0.5)] * 2, atol=1e-6)
    res = lyapunov_spectrum(lambda x: -x, [0.1, 0.2], 1.0, jacobian=lambda x: -np.eye(2))
    assert res.settings["fd_step"] is None  # an analytic Jacobian takes no step


def test_closed_loop_steps_below_float32_rounding_are_refused_before_anything_runs():
    """``closed_loop_spectrum(..., fd_step=1e-7)`` on paper-step read lambda_1 = 18.2 "chaotic" (the float32
    actions' rounding divided by the step); now such steps are refused up front, naming the floor."""
    from pneutele_gym.stability import closed_loop_spectrum

    env = gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct")
    match = r"fd_step = .* below the smallest usable relative step 1e-05.*float32"
    for bad in (1e-7, 3e-6, 1e-300):
        with pytest.raises(ValueError, match=match):
            closed_loop_spectrum(env, SMCPolicy("direct"), t_final=1.0, fd_step=bad)
    with pytest.raises(RuntimeError, match="reset"):  # refused before the reset: the env was never reset
        env.unwrapped.set_state(np.zeros(10))
    with pytest.raises(ValueError, match=match):  # one per entry
        closed_loop_spectrum(env, SMCPolicy("direct"), t_final=1.0, fd_step=[1e-5] * 9 + [1e-6],
                             tangent="jacobian")


# ---------------------------------------------------------------------------------------------------- bounds
def test_observation_bounds_follow_the_parameters_and_keep_the_layout_for_table1():
    low, high = obs_bounds()
    from pneutele_gym.envs.observation import OBS_FIELDS

    np.testing.assert_array_equal(high, np.array([f[3] for f in OBS_FIELDS], dtype=np.float32))
    np.testing.assert_array_equal(low, -high)
    names = [f[0] for f in OBS_FIELDS]
    _, h2 = obs_bounds(PneumaticParams(L=2.0))
    assert h2[names.index("e")] >= 2 * 2.0 / 0.01  # |e| <= 2 L = 4 m, scale 1 cm
    # a controller that assumes a 0.49 m stroke sees the plant's x_s = 0.5 m at (0.5 - 0.245) / 0.245
    _, h3 = obs_bounds(PneumaticParams(), PneumaticParams(L=0.49))
    assert h3[names.index("x_s")] >= (0.5 - 0.245) / 0.245
    # a controller that assumes u_max = 4.95 V sees the plant's saturated 5 V as 5 / 4.95
    _, h4 = obs_bounds(PneumaticParams(), PneumaticParams(u_max=4.95))
    for n in ("u_smc", "u_prev"):
        assert h4[names.index(n)] >= 5.0 / 4.95


def test_a_long_stroke_runs_a_whole_episode():
    """``PneumaticParams(L=2.0)`` (allowed to 5 m) raised FloatingPointError at step 237: the tracking error's
    bound was 1 m whatever the stroke."""
    env = gym.make("PneumaticTeleop-v0", scenario="mixed", params=PneumaticParams(L=2.0), episode_seconds=3.0)
    assert smc_rollout(env) == env.unwrapped.max_steps
    from pneutele_gym.scenarios.presets import PRESETS

    for name in PRESETS:  # and every preset in direct mode, under the SMC and with full-scale commands
        env = gym.make("PneumaticTeleop-v0", scenario=name, action_mode="direct", params=PneumaticParams(L=2.0),
                       episode_seconds=2.0)
        assert smc_rollout(env) == env.unwrapped.max_steps, name
        assert bang_bang_rollout(env) == env.unwrapped.max_steps, name  # x_s crosses 2 m: |e| ~ 1.9 m


MISMATCHES = [{"u_max": 4.95}, {"L": 0.49}, {"K_v": 1.2e-4}, {"P_s": 1.2e5}]


@pytest.mark.parametrize("mismatch", MISMATCHES, ids=lambda m: next(iter(m)))
@pytest.mark.parametrize("mode", ["direct", "residual"])
def test_in_range_model_mismatches_run_on_every_preset(mismatch, mode):
    """``controller_params`` u_max 4.95 crashed at step 1, L 0.49 once x_s > 0.49, K_v 1.2e-4 at step 6, P_s 1.2e5
    at reset: the observation is scaled by the controller's model but was bounded as if by the plant's."""
    from pneutele_gym.scenarios.presets import PRESETS

    for name in PRESETS:
        env = gym.make("PneumaticTeleop-v0", scenario=name, action_mode=mode, controller_params=mismatch,
                       episode_seconds=2.0)
        assert smc_rollout(env) == env.unwrapped.max_steps, name
        if mode == "direct":  # full-scale commands: the spool at K_v u_max, the piston on both stops
            assert bang_bang_rollout(env) == env.unwrapped.max_steps, name


# ---------------------------------------------------------------------------------------------------- springs
def _spring_env(spring):
    scen = Scenario(ConstantForce(1.0), spring, start=0.1)
    return gym.make("PneumaticTeleop-v0", scenario=scen, action_mode="direct", episode_seconds=0.2)


def _launch_speed(u, spring):
    """The speed [m/s] the spring's stored energy K d^2 / 2 at the 0.1 m start gives the piston (M v^2 / 2)."""
    d = spring.compression(0.1)
    return math.sqrt(spring.stiffness * d * d / u.params.M)


def test_a_spring_compressed_from_the_start_gets_the_substeps_it_needs_and_runs():
    """``Spring(1e7, contact=0.0)`` from 0.1 m gave an all-NaN state at step 1 with the automatic substeps: the
    substep rule took the bristles' rate sigma_0 v / F_c at the pneumatic force's speed only, not at the speed
    the spring's stored energy gives (the piston reaches the stop at 0 within the first period)."""
    spring = Spring(1e7, contact=0.0)
    env = _spring_env(spring)
    u = env.unwrapped
    v = _launch_speed(u, spring)
    assert u.substeps >= math.ceil(0.002 * u.params.sigma_0 * v / u.params.F_c)
    assert smc_rollout(env) == u.max_steps


def test_a_two_sided_spring_far_from_its_contact_is_resolved_and_the_guard_names_it():
    """``Spring(1e6, contact=0.4, one_sided=False)`` from 0.1 m starts with 3e5 N and gave e_dot = -3.7e25 at
    step 1 (the integration diverged), blamed on "the simulation". Resolved, the piston flies through its stroke
    at the ~200 m/s its 4.5e4 J give, beyond the slave's 100 m/s range: refused at the first step, finite and
    physical, naming the spring."""
    spring = Spring(1e6, contact=0.4, one_sided=False)
    env = _spring_env(spring)
    u = env.unwrapped
    v = _launch_speed(u, spring)
    assert u.substeps >= math.ceil(0.002 * u.params.sigma_0 * v / u.params.F_c)
    env.reset(seed=0)
    with pytest.raises(FloatingPointError, match=r"spring \(stiffness 1e\+06 N/m, contact 0.4 m, two-sided, "
                                                 r"3e\+05 N at the start\)"):
        env.step(np.zeros(1, dtype=np.float32))
    x = u.buffers.x
    assert np.all(np.isfinite(x))
    assert 100.0 < abs(x[1]) <= 1.05 * math.hypot(v, 10.0)  # energy: no faster than the spring (and air) allow


# ---------------------------------------------------------------------------------------------------- episodes
@pytest.mark.parametrize("seconds", [1e-9, 1e-6, 1e-4, 0.0019])
def test_episodes_shorter_than_one_step_are_refused_when_made(seconds):
    """``episode_seconds=1e-9`` raised ZeroDivisionError at reset, 1e-6..1e-4 FloatingPointError (the random
    motion was normalised by its peak over a span in which it had not moved, then run for a whole 2 ms step)."""
    with pytest.raises(ValueError, match=r"episode_seconds must be at least one control period \(0.002 s\)"):
        gym.make("PneumaticTeleop-v0", episode_seconds=seconds)
    with pytest.raises(ValueError, match="RandomMotion: duration .* too short"):
        RandomMotion().realize(np.random.default_rng(0), PneumaticParams(), seconds if seconds < 1e-5 else 1e-12)


def test_one_step_episodes_run():
    env = gym.make("PneumaticTeleop-v0", scenario="mixed", episode_seconds=0.002)
    for seed in range(5):
        env.reset(seed=seed)
        _, _, _, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        assert truncated


# ---------------------------------------------------------------------------------------------------- parameters
def test_in_range_parameter_combinations_run_or_are_refused_when_made():
    """K_v = 2e-3 with P_s = 2e6 and V0 = 1e-6 (each in range) crashed mid-episode; so did SMCGains(delta=1e4)."""
    p = PneumaticParams(K_v=2e-3, P_s=2e6, V0=1e-6)
    try:
        env = gym.make("PneumaticTeleop-v0", scenario="soft-spring", params=p, episode_seconds=1.0)
    except ValueError as exc:  # too stiff to simulate: refused naming the parameters
        assert "K_v" in str(exc) and "V0" in str(exc)
    else:
        assert smc_rollout(env) == env.unwrapped.max_steps
    env = gym.make("PneumaticTeleop-v0", scenario="soft-spring", gains=SMCGains(delta=1e4), episode_seconds=1.0)
    assert smc_rollout(env) == env.unwrapped.max_steps


@pytest.mark.parametrize("make,match", [
    (lambda: ConstantForce(1e5), r"force must be in \["),
    (lambda: PeriodicMotion(amplitude=10.0), r"amplitude must be in \["),
    (lambda: HumanForce(peak=1e-300, max_damping=1e300), r"max_damping must be in \["),
])
def test_operator_magnitudes_beyond_the_rig_are_refused_when_made(make, match):
    """``ConstantForce(1e5)`` and ``PeriodicMotion(amplitude=10)`` were accepted and failed later naming an
    observation; ``HumanForce(peak=1e-300, max_damping=1e300)`` raised a bare ZeroDivisionError."""
    with pytest.raises(ValueError, match=match):
        make()


def test_a_tiny_human_force_runs():
    """peak / max_damping underflowed to a zero velocity scale; it is now at least 1e-4 m/s."""
    h = HumanForce(peak=1e-300, mode="resistive")
    assert h.velocity_scale == 1e-4
    env = gym.make("PneumaticTeleop-v0", scenario=Scenario(PeriodicMotion(), h), episode_seconds=0.2)
    assert smc_rollout(env) == env.unwrapped.max_steps


# ---------------------------------------------------------------------------------------------------- set_state
def test_set_state_accepts_its_documented_margin_and_is_atomic():
    """x_s = -0.8 % of L (inside the documented 1 % margin) raised, and the refused state stayed in the env."""
    env = gym.make("PneumaticTeleop-v0", scenario="free-space", action_mode="direct")
    env.reset(seed=0)
    u = env.unwrapped
    s = u.get_state()
    s[0] = -0.008 * u.params.L
    u.set_state(s)
    np.testing.assert_array_equal(u.get_state(), s)
    s[9] = -1.008 * u.params.u_max  # u_prev just past saturation, inside its margin too
    u.set_state(s)
    before = u.get_state()
    obs_before = u.observe()
    bad = before.copy()
    bad[7] = 1e9  # v_m far outside its range: refused by the observation check after the state was applied
    with pytest.raises(FloatingPointError, match="left its bound"):
        u.set_state(bad)
    np.testing.assert_array_equal(u.get_state(), before)
    np.testing.assert_array_equal(u.observe(), obs_before)
    env.step(np.zeros(1, dtype=np.float32))  # and the env goes on from the state it kept
