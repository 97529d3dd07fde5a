"""The shared rollout loop returns, bit for bit, what stepping the environment by hand returns.

Each reference below is the loop its caller ran before it used :func:`pneutele_gym.envs.rollout.rollout`
(written out here once more, so that a change of the shared loop that changes a number fails).
"""

from __future__ import annotations

import numpy as np
import pytest

from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.scenarios import PRESETS


class RandomPolicy:
    """Uniform actions from its own generator (a policy whose actions the SMC does not decide)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, deterministic=True):
        return self.rng.uniform(-1.0, 1.0, 1).astype(np.float32), None


def by_hand(env, policy, seed, max_steps=None):
    obs, info = env.reset(seed=seed)
    observations, infos, actions, rewards = [obs], [info], [], []
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(info)
        actions.append(action)
        rewards.append(float(reward))
        done = terminated or truncated or (max_steps is not None and len(rewards) >= max_steps)
    return observations, infos, actions, rewards, terminated, truncated


@pytest.mark.parametrize("mode", ["direct", "residual"])
@pytest.mark.parametrize("scenario", sorted(PRESETS))
def test_rollout_equals_the_loop_by_hand(make_env, scenario, mode):
    for policy_a, policy_b in ((SMCPolicy(mode), SMCPolicy(mode)), (RandomPolicy(3), RandomPolicy(3))):
        env = make_env(scenario=scenario, action_mode=mode, episode_seconds=0.1)
        got = rollout(env, policy_a, seed=7)
        observations, infos, actions, rewards, terminated, truncated = by_hand(env, policy_b, seed=7)
        assert got.steps == len(rewards) == 50  # 0.1 s of 2 ms steps: the time limit ended it
        assert got.truncated and not got.terminated and (truncated, terminated) == (True, False)
        assert np.array_equal(got.observations, np.array(observations))
        assert got.observations.dtype == np.float32
        assert np.array_equal(got.actions, np.array(actions))
        assert np.array_equal(got.rewards, np.array(rewards))
        assert set(got.info) == set(infos[0])
        for key, values in got.info.items():
            assert np.array_equal(values, np.array([row[key] for row in infos])), key
        total = 0.0
        for r in rewards:
            total += r
        assert got.total_reward() == total


def test_rollout_stops_after_max_steps_and_refuses_a_bad_count(make_env):
    env = make_env(scenario="soft-spring", action_mode="direct", episode_seconds=1.0)
    got = rollout(env, SMCPolicy("direct"), seed=0, max_steps=12)
    assert got.steps == 12 and got.observations.shape == (13, 15) and got.info["t"].shape == (13,)
    assert not got.truncated and not got.terminated
    assert got.info["t"][-1] == pytest.approx(12 * 0.002, rel=1e-12)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="max_steps must be an integer >= 1"):
            rollout(env, SMCPolicy("direct"), max_steps=bad)


def test_the_commands_episode_series_is_the_loop_by_hand():
    import gymnasium as gym

    from pneutele_gym.cli import run_episode

    kwargs = {"scenario": "stiff-spring", "episode_seconds": 0.2, "action_mode": "residual"}
    got = run_episode(kwargs, RandomPolicy(1), seed=4)
    env = gym.make("PneumaticTeleop-v0", **kwargs)
    _, infos, _, rewards, _, _ = by_hand(env, RandomPolicy(1), seed=4)
    infos[0] = infos[0] | {"u_applied": infos[0]["u_smc"]}  # sample 0 reports the reset's SMC command
    want = {k: np.array([r[k] for r in infos]) for k in infos[0]}
    assert list(got) == list(want) + ["reward"]
    for key in want:
        assert np.array_equal(got[key], want[key]), key
    total = 0.0
    for r in rewards:
        total += r
    assert got["reward"].tolist() == [total]


def test_the_convergence_studys_commands_are_the_loop_by_hand():
    import gymnasium as gym

    from pneutele_gym.stability.studies.convergence import record_commands

    _, real, x0, cmds = record_commands("soft-spring", 0.2, seed=2)
    env = gym.make("PneumaticTeleop-v0", scenario="soft-spring", episode_seconds=0.2, action_mode="direct")
    _, infos, _, _, _, _ = by_hand(env, SMCPolicy("direct"), seed=2)
    umax = env.unwrapped.params.u_max
    assert np.array_equal(cmds, np.array([row["u_applied"] - umax for row in infos[1:]]))
    assert np.array_equal(x0, env.unwrapped.realization.initial_state)


def test_the_benchmarks_trace_is_the_loop_by_hand(make_env):
    from pneutele_gym.envs.metrics import SIGNALS, Trace

    env = make_env(scenario="mixed", episode_seconds=0.2)
    trace = Trace.of(rollout(env, RandomPolicy(9), seed=5, max_steps=60), env)
    _, infos, _, rewards, _, _ = by_hand(env, RandomPolicy(9), seed=5, max_steps=60)
    assert trace.rewards.tolist() == rewards
    for key in SIGNALS:
        want = np.asarray([float(row[key]) for row in infos[1:]])
        assert trace[key].dtype == want.dtype and np.array_equal(trace[key], want), key
