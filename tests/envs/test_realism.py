"""Sensors + Kalman filter in the loop, and the delayed, lossy communication channel."""

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.channel import Channel
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.estimation import EstimatorSettings, SensorModel


def episode(n=400, seed=0, **kw):
    """The environment after ``n`` SMC steps from its reset, and the info series (entry 0: the reset's)."""
    env = gym.make("PneumaticTeleop-v0", scenario="stiff-spring", action_mode="direct", **kw)
    return env, rollout(env, SMCPolicy("direct"), seed=seed, max_steps=n).info


def test_constant_delays_deliver_exactly_the_past_samples():
    _, infos = episode(channel=Channel(delay_to_slave=0.010, delay_to_master=0.006))
    x_m = infos["x_m"]
    seen = infos["x_m_est"]
    np.testing.assert_array_equal(seen[5:], x_m[:-5])  # 10 ms = 5 samples late at the slave controller
    f = infos["F_ext"]
    fm = infos["F_m"]
    np.testing.assert_allclose(fm[3:], 0.01 * f[:-3], rtol=1e-15, atol=1e-15)  # 6 ms = 3 samples


def test_lost_packets_leave_the_newest_received_value():
    _, infos = episode(channel=Channel(delay_to_slave=0.004, jitter=0.004, loss=0.3))
    x_m = infos["x_m"]
    seen = infos["x_m_est"]
    index = [int(np.flatnonzero(x_m == s)[0]) for s in seen]  # every value seen was a real past sample
    assert all(i <= k - 2 or k < 2 for k, i in enumerate(index))  # at least the 2-sample base delay
    assert np.all(np.diff(index) >= 0)  # never older than what was already held
    assert np.any(np.diff(index) == 0)  # losses and jitter make it hold sometimes


def test_delay_degrades_tracking():
    _, ideal = episode(n=1500)
    _, late = episode(n=1500, channel=Channel(delay_to_slave=0.02, delay_to_master=0.02))
    rms = [np.sqrt(np.mean(run["e"] ** 2)) for run in (ideal, late)]
    assert rms[1] > 2 * rms[0]


def test_smc_on_estimates_tracks_and_the_estimates_follow_the_truth():
    _, infos = episode(n=2500, sensors=SensorModel())
    late = {k: v[500:] for k, v in infos.items()}
    v = late["v_s"]
    v_est = late["v_s_est"]
    # better than differencing the measurements: 2 um noise over 2 ms is ~1.4 mm/s, 1 um steps ~0.5 mm/s
    assert np.sqrt(np.mean((v_est - v) ** 2)) < 0.01
    e = late["e"]
    assert np.sqrt(np.mean(e**2)) < 1.0e-3  # documented: about 0.25 mm RMS with the default tuning


def test_sensor_runs_are_seeded():
    _, a = episode(n=100, seed=4, sensors=SensorModel())
    _, b = episode(n=100, seed=4, sensors=SensorModel())
    _, c = episode(n=100, seed=5, sensors=SensorModel())
    assert a["v_s_est"].tolist() == b["v_s_est"].tolist()
    assert a["v_s_est"].tolist() != c["v_s_est"].tolist()


def test_observe_estimated_shows_the_controllers_view():
    env, infos = episode(n=50, sensors=SensorModel(), observation="estimated")
    obs = env.unwrapped.observe()
    from pneutele_gym.envs import OBS_INDEX

    assert obs[OBS_INDEX["v_s"]] == pytest.approx(infos["v_s_est"][-1] / 0.5, rel=1e-6)
    assert obs[OBS_INDEX["u_smc"]] == pytest.approx((infos["u_smc"][-1] - 5.0) / 5.0, rel=1e-6, abs=1e-7)


def test_state_with_a_delay_line_replays_exactly_and_feeds_the_lyapunov_evaluator(make_env):
    env = make_env(scenario="paper-step", action_mode="direct",
                   channel=Channel(delay_to_slave=0.004, delay_to_master=0.002), episode_seconds=1.0).unwrapped
    obs, _ = env.reset(seed=0)
    pol = SMCPolicy("direct")
    for _ in range(40):
        obs, *_ = env.step(pol.predict(obs)[0])
    s, t = env.get_state(), env.time
    assert s.shape == (10 + 2 * 4 + 1,) and env.state_scales().shape == s.shape
    a = pol.predict(obs)[0]
    first = env.step(a)[0]
    for _ in range(7):
        env.step(np.array([0.3]))
    env.set_time(t)
    env.set_state(s)
    assert np.array_equal(env.step(a)[0], first)

    from pneutele_gym.stability import closed_loop_spectrum

    res = closed_loop_spectrum(env, pol, t_final=0.3, k=2)
    assert res.exponents.shape == (2,) and np.all(np.isfinite(res.exponents))


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        ({"channel": "slow"}, TypeError, "channel must be a Channel"),
        ({"estimator": EstimatorSettings()}, ValueError, "estimator settings need sensors"),
        ({"observation": "maybe"}, ValueError, "observation must be one of"),
        ({"observe": "estimated"}, TypeError, "now called observation="),
        ({"sensors": "noisy"}, TypeError, "sensors must be a SensorModel"),
    ],
)
def test_bad_realism_options(make_env, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        make_env(**kwargs)


def test_channel_validation_and_random_state_refused(make_env):
    with pytest.raises(ValueError, match=r"loss must be in \[0, 1\)"):
        Channel(loss=1.0)
    with pytest.raises(ValueError, match="delay_to_slave must be >= 0"):
        Channel(delay_to_slave=-0.01)
    env = make_env(sensors=SensorModel()).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="random"):
        env.get_state()


def test_vector_env_refuses_the_python_loop_options():
    with pytest.raises(ValueError, match="SyncVectorEnv or AsyncVectorEnv"):
        gym.make_vec("PneumaticTeleop-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     channel=Channel(delay_to_slave=0.01))


def test_get_state_holds_all_the_loops_memory(make_env):
    # two different histories brought to the same get_state() must continue identically: no hidden memory
    # (the held rendered force once was: it made the Lyapunov evaluator report ~100 1/s instead of ~0)
    def make():
        return make_env(scenario="stiff-spring", action_mode="direct",
                        channel=Channel(delay_to_slave=0.006, delay_to_master=0.004)).unwrapped

    pol = SMCPolicy("direct")
    a, b = make(), make()
    obs, _ = a.reset(seed=1)
    for _ in range(900):  # well into the contact with the spring, where F_m matters
        obs, *_ = a.step(pol.predict(obs)[0])
    b.reset(seed=1)
    for _ in range(300):
        b.step(np.array([0.5]))
    b.set_time(a.time)
    b.set_state(a.get_state())
    assert np.array_equal(a.observe(), b.observe())
    for _ in range(20):
        act = pol.predict(a.observe())[0]
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        assert np.array_equal(oa, ob) and ra == rb


def test_the_held_rendered_force_is_a_setting_of_the_environment(make_env):
    from pneutele_gym.physics.loads import S_FM_HELD, S_FM_VALUE

    ideal = make_env(scenario="stiff-spring").unwrapped
    ideal.reset(seed=0)
    assert not ideal.rendered_force_held and ideal.drive.scen[S_FM_HELD] == 0.0
    for kw in ({"channel": Channel(delay_to_master=0.004)}, {"sensors": SensorModel()}):
        env = make_env(scenario="stiff-spring", **kw).unwrapped
        assert env.rendered_force_held
        for seed in (0, 1):
            env.reset(seed=seed)
            assert env.drive.scen[S_FM_HELD] == 1.0  # from the first sample on, F_m is what the channel delivered
            assert env.realization.packed[S_FM_HELD] == 0.0  # the drawn scenario itself is left as drawn
            info = env.step(np.zeros(1))[4]
            assert info["F_m"] == env.drive.scen[S_FM_VALUE]  # the held value is what the master renders
