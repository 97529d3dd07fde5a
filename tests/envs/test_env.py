"""PneumaticTeleop-v0: API checkers, determinism, bad input, SMC tracking."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pneutele_gym  # noqa: F401
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs import OBS_INDEX
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.params import PneumaticParams
from pneutele_gym.scenarios import FunctionForce, FunctionOperator, HumanForce, PeriodicMotion, Scenario, Spring

# Documented bound (docs/environment.md): under the sampled SMC the slave follows the periodic master
# motion of the spring scenarios with an RMS error below 0.5 mm and a peak below 1.5 mm (0.1 % / 0.3 %
# of the stroke).
RMS_BOUND = 0.5e-3
PEAK_BOUND = 1.5e-3



@pytest.mark.parametrize("mode", ["direct", "residual"])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(make_env, mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(action_mode=mode, episode_seconds=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize("scenario", ["soft-spring", "stiff-spring"])
def test_smc_follows_periodic_master_motion(make_env, scenario):
    env = make_env(scenario=scenario, episode_seconds=10.0, action_mode="direct")
    info = rollout(env, SMCPolicy("direct"), seed=0).info
    e, x_m, f = info["e"], info["x_m"], info["F_ext"]
    assert np.ptp(x_m) > 0.09  # the master really moved through 0.10 -> 0.20 m
    assert f.min() < -50.0  # and the slave really pushed into the spring
    assert np.sqrt(np.mean(e**2)) < RMS_BOUND
    assert np.abs(e).max() < PEAK_BOUND


def test_rendered_force_is_scaled_external_force_and_changes_the_master_motion(make_env):
    env = make_env(scenario="stiff-spring", action_mode="direct", episode_seconds=4.0)
    info = rollout(env, SMCPolicy("direct"), seed=0).info
    k_fs = env.unwrapped.params.K_fs
    assert all(fm == pytest.approx(k_fs * f, rel=1e-12, abs=1e-15) for fm, f in zip(info["F_m"], info["F_ext"],
                                                                                   strict=True))
    # in contact the master lags its intended position by about F_m / k_m (eq. 1 at low frequency)
    i = int(np.argmin(info["F_ext"]))
    assert info["x_d"][i] - info["x_m"][i] == pytest.approx(-info["F_m"][i] / 1000.0, rel=0.2)


def test_same_seed_same_episode_bit_for_bit(make_env):
    def trace(seed):
        env = make_env(scenario="mixed", episode_seconds=1.0)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        rows = [obs]
        for _ in range(300):
            obs, r, *_ = env.step(env.action_space.sample())
            rows.append(np.append(obs, r))
        return np.concatenate(rows)

    a, b, c = trace(5), trace(5), trace(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_episode_length_and_truncation(make_env):
    env = make_env(scenario="free-space", episode_seconds=0.1)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1))[3] for _ in range(50)]
    assert flags == [False] * 49 + [True]


def test_info_carries_raw_signals_and_obs_scaling(make_env):
    env = make_env(scenario="soft-spring", action_mode="residual")
    obs, info = env.reset(seed=0)
    for _ in range(100):
        obs, r, _, _, info = env.step(np.array([0.3]))
    for key in ["x_m", "x_s", "v_m", "v_s", "P1", "P2", "x_v", "F_ext", "F_m", "u_smc", "u_applied", "S"]:
        assert np.isfinite(info[key])
    assert obs[OBS_INDEX["e"]] == pytest.approx((info["x_s"] - info["x_m"]) / 1e-2, rel=1e-5)
    assert obs[OBS_INDEX["P1"]] == pytest.approx((info["P1"] - 3e5) / 2e5, rel=1e-5, abs=1e-6)
    # residual mode: applied = SMC command + 0.2 * 5 V * a (clipped to 0..10 V); u_prev holds it
    assert 0.0 <= info["u_applied"] <= 10.0
    assert obs[OBS_INDEX["u_prev"]] == pytest.approx((info["u_applied"] - 5.0) / 5.0, rel=1e-5, abs=1e-6)


def test_residual_command_is_smc_plus_scaled_action(make_env):
    env = make_env(scenario="soft-spring", action_mode="residual", residual_scale=0.1)
    obs, info = env.reset(seed=0)
    for _ in range(20):
        u_smc = 5.0 + 5.0 * float(obs[OBS_INDEX["u_smc"]])
        obs, _, _, _, info = env.step(np.array([0.5]))
        assert info["u_applied"] == pytest.approx(min(max(u_smc + 0.1 * 5.0 * 0.5, 0.0), 10.0), abs=1e-5)


def test_action_outside_box_is_clipped(make_env):
    def first_step(a):
        env = make_env(scenario="free-space", action_mode="direct")
        env.reset(seed=0)
        return env.step(np.array([a], dtype=np.float32))

    big, one = first_step(7.0), first_step(1.0)
    assert np.array_equal(big[0], one[0]) and big[4]["u_applied"] == 10.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(make_env, bad):
    env = make_env(scenario="free-space")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.unwrapped.step(np.array([bad]))


def test_wrong_action_shape_raises(make_env):
    env = make_env(scenario="free-space")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.unwrapped.step(np.zeros(2))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"scenario": "moon-landing"}, "unknown scenario"),
        ({"operator": "telepathy"}, "unknown operator"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"episode_seconds": 0.0}, "episode_seconds"),
        ({"episode_seconds": float("nan")}, "episode_seconds"),
        ({"residual_scale": -0.1}, "residual_scale"),
        ({"reward_weights": {"tracking": -1.0}}, "tracking"),
        ({"reward_weights": {"speed": 1.0}}, "unknown reward weight"),
        ({"substeps": 0}, "substeps"),
    ],
)
def test_bad_options_raise_clear_errors(make_env, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_bad_physical_parameters_raise_clear_errors(make_env):
    with pytest.raises(ValueError, match="sigma_0"):
        make_env(params=PneumaticParams().replace(sigma_0=0.0))
    with pytest.raises(ValueError, match="stiffness"):
        Spring(stiffness=-5.0)
    with pytest.raises(ValueError, match="peak"):
        HumanForce(peak=float("inf"))
    with pytest.raises(ValueError, match="frequency"):
        PeriodicMotion(frequency=0.0)
    with pytest.raises(ValueError, match="outside the stroke"):  # refused when the env is made, not at reset
        make_env(scenario=Scenario(PeriodicMotion(start=0.7), Spring()))


def test_user_force_functions_are_applied_and_checked(make_env):
    push = FunctionForce(lambda t: 20.0 * np.sin(2 * np.pi * t))
    hand = FunctionOperator(lambda t: np.full_like(t, 150.0), start=0.15)
    env = make_env(scenario=Scenario(hand, push), action_mode="residual")
    env.reset(seed=0)
    for _ in range(125):  # t = 0.25 s: sin = 1
        _, _, _, _, info = env.step(np.zeros(1))
    assert info["F_ext"] == pytest.approx(20.0, rel=1e-9)
    assert info["F_h"] == pytest.approx(150.0)
    bad = make_env(scenario=Scenario(hand, FunctionForce(lambda t: t * np.nan)))
    with pytest.raises(ValueError, match="force_fn"):
        bad.reset(seed=0)


def test_smc_policy_predict_interface(make_env):
    env = make_env(scenario="soft-spring", action_mode="direct")
    obs, _ = env.reset(seed=0)
    pol = SMCPolicy.for_env(env)
    a, state = pol.predict(obs, deterministic=True)
    assert a.shape == (1,) and state is None and env.action_space.contains(a)
    batch, _ = pol.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 1)
    assert np.all(SMCPolicy("residual").predict(obs)[0] == 0)
    with pytest.raises(ValueError, match="shape"):
        pol.predict(np.zeros(3))


def test_operator_override_starts_at_its_own_position(make_env):
    env = make_env(scenario="paper-step", operator="periodic")
    _, info = env.reset(seed=0)
    assert info["x_m"] == 0.10 and info["x_s"] == 0.10  # PeriodicMotion's default start, not paper-step's 0
    env = make_env(scenario="soft-spring", operator="constant-force")
    _, info = env.reset(seed=0)
    assert info["x_m"] == 0.10  # a constant force has no start of its own: the scenario's is kept


def test_set_time_and_set_state_replay_a_step_exactly(make_env):
    env = make_env(scenario="human-force", action_mode="direct").unwrapped
    env.reset(seed=2)
    for _ in range(30):
        env.step(np.array([0.1]))
    s, t = env.get_state(), env.time
    first = env.step(np.array([-0.4]))[0]
    for _ in range(10):
        env.step(np.array([0.7]))
    env.set_time(t)
    env.set_state(s)
    assert np.array_equal(env.step(np.array([-0.4]))[0], first)
    with pytest.raises(ValueError, match="sample time"):
        env.set_time(0.0031)
    with pytest.raises(ValueError, match="sample time"):
        env.set_time(-0.002)
