"""The natively vectorized PneumaticTeleop-v0: equal to N single environments, gymnasium and SB3 interfaces.

The reference for every expected value is the single environment (``gym.make("PneumaticTeleop-v0")``) seeded
``seed + i`` and given the same actions: the vector env runs the same compiled step for each copy, so the
comparison is exact (``np.array_equal``), which is well within "floating-point tolerance".
"""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import pneutele_gym  # noqa: F401
from pneutele_gym._indices import X_P1, X_P2, P_K_fs
from pneutele_gym.envs.vector_env import PARALLEL_MIN_COPIES, PneumaticTeleopVectorEnv, pcg64_seed_state
from pneutele_gym.scenarios import PRESETS, FunctionForce, FunctionOperator, Scenario, Spring

SHORT = 0.03  # [s] 15 steps: several autoresets in a short test


def make_vec(n: int, **kwargs) -> PneumaticTeleopVectorEnv:
    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(venv, PneumaticTeleopVectorEnv)
    return venv


def python_force_scenario() -> Scenario:
    return Scenario(
        FunctionOperator(force_fn=lambda t: 2.0 * np.sin(3.0 * t)),
        Spring(800.0, contact=0.05) + FunctionForce(lambda t: 5.0 * np.cos(7.0 * t)),
        start=0.04,
    )


def assert_same_as_singles(n: int, steps: int, seed: int, **kwargs) -> None:
    """Step a vector env and n single envs (NEXT_STEP autoreset emulated) with the same random actions."""
    venv = make_vec(n, **kwargs)
    singles = [gym.make("PneumaticTeleop-v0", **kwargs) for _ in range(n)]
    obs, info = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        o, inf = env.reset(seed=seed + i)
        assert np.array_equal(obs[i], o)
        for key, value in inf.items():
            np.testing.assert_array_equal(info[key][i], value)
    rng = np.random.default_rng(seed)
    pending_reset = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(steps):
        actions = rng.uniform(-1.2, 1.2, (n, 1)).astype(np.float32)  # some outside the Box: clipped alike
        obs, rew, term, trunc, info = venv.step(actions)
        for i, env in enumerate(singles):
            if pending_reset[i]:
                o, inf = env.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, inf = env.step(actions[i])
            pending_reset[i] = te or tr
            assert np.array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            for key, value in inf.items():
                np.testing.assert_array_equal(info[key][i], value)
                assert info["_" + key][i]
    assert resets >= n  # the comparison crossed autoreset boundaries


@pytest.mark.parametrize(
    ("scenario", "mode"),
    [("mixed", "residual"), ("mixed", "direct"), ("human-force", "residual"), ("paper-step", "direct")],
)
def test_trajectories_equal_single_envs_across_autoresets(scenario, mode):
    assert_same_as_singles(3, 40, seed=7, scenario=scenario, action_mode=mode, episode_seconds=SHORT,
                           reward_weights={"transparency": 0.5})


@pytest.mark.parametrize("mode", ["direct", "residual"])
@pytest.mark.parametrize("scenario", sorted(PRESETS))
def test_resets_equal_single_env_resets(scenario, mode):
    """Every preset, both action modes: each copy's reset (first, a later one continuing its generator, and one
    reseeding it) draws the single environment's episode: the same packed scenario, intended position, plant,
    observation and info."""
    n = 4
    venv = make_vec(n, scenario=scenario, action_mode=mode, plant_randomization={"mass": 0.1})
    singles = [gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode=mode, plant_randomization={"mass": 0.1})
               for _ in range(n)]
    mask = np.array([True, False, True, True])
    for seed, reset_mask in ((5, None), (None, mask), (None, None), (2**40 + 3, mask)):
        options = None if reset_mask is None else {"reset_mask": reset_mask}
        obs, info = venv.reset(seed=seed, options=options)
        for i, env in enumerate(singles):
            if reset_mask is not None and not reset_mask[i]:
                continue
            o, inf = env.reset(seed=None if seed is None else seed + i)
            drive = env.unwrapped.drive
            row = venv.unwrapped.drives
            width = drive.scen.shape[0]
            assert np.array_equal(row.scen[i, :width], drive.scen) and not row.scen[i, width:].any()
            assert np.array_equal(row.xd[i, : drive.xd.shape[0]], drive.xd, equal_nan=True)
            assert np.array_equal(row.par[i], drive.par)
            assert np.array_equal(obs[i], o)
            for key, value in inf.items():
                assert info[key][i] == value


def test_parallel_kernel_equals_single_envs():
    """Enough copies for the threaded kernel (the tests above use the serial one)."""
    assert_same_as_singles(PARALLEL_MIN_COPIES + 2, 20, seed=100, episode_seconds=SHORT)


def test_threads_or_calling_thread_give_the_same_steps():
    """The parallel and the serial kernel, and threads="auto" switching between them as it times them, step the
    copies identically (across autoresets)."""
    n = PARALLEL_MIN_COPIES + 4
    envs = {mode: make_vec(n, threads=mode, episode_seconds=SHORT) for mode in ("auto", True, False)}
    assert not envs[False].uses_threads and envs[True].uses_threads
    first = [env.reset(seed=21)[0] for env in envs.values()]
    assert all(np.array_equal(o, first[0]) for o in first)
    rng = np.random.default_rng(21)
    for _ in range(140):  # the automatic choice times both kernels, then probes the slower one every 128 steps
        actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        outs = [env.step(actions) for env in envs.values()]
        for obs, rew, term, trunc, info in outs[1:]:
            assert np.array_equal(obs, outs[0][0]) and np.array_equal(rew, outs[0][1])
            assert np.array_equal(term, outs[0][2]) and np.array_equal(trunc, outs[0][3])
            assert all(np.array_equal(info[k], outs[0][4][k]) for k in info)
    timed = envs["auto"].kernel_timings
    assert len(timed[True]) > 0 and len(timed[False]) > 0  # both ways ran
    with pytest.raises(ValueError, match="threads must be 'auto', True or False"):
        make_vec(2, threads="yes")
    with pytest.raises(ValueError, match="threads must be"):
        make_vec(2, threads=1)


def test_python_force_functions_are_sampled_like_the_single_env():
    assert_same_as_singles(2, 25, seed=3, scenario=python_force_scenario(), action_mode="direct",
                           episode_seconds=SHORT)


def test_make_vec_uses_the_native_env_by_default_and_follows_the_vector_conventions():
    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=4, episode_seconds=SHORT)
    assert isinstance(venv, PneumaticTeleopVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (4, 15) and venv.action_space.shape == (4, 1)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (4, 15) and obs.dtype == np.float32 and venv.observation_space.contains(obs)
    obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert rew.shape == term.shape == trunc.shape == (4,)
    assert info["x_s"].shape == (4,) and info["_x_s"].all() and info["stop_hits"].dtype == np.int64
    venv.close()


def test_seeding_follows_sync_vector_env():
    kwargs = {"scenario": "mixed", "episode_seconds": SHORT}
    sync = gym.make_vec("PneumaticTeleop-v0", num_envs=3, vectorization_mode="sync", **kwargs)
    native = make_vec(3, **kwargs)
    for seed in (11, [4, 9, 2]):
        assert np.array_equal(native.reset(seed=seed)[0], sync.reset(seed=seed)[0])
    a = np.zeros((3, 1), np.float32)
    for _ in range(20):  # None keeps each copy's generator, across autoresets too
        assert np.array_equal(native.step(a)[0], sync.step(a)[0])
    assert np.array_equal(native.reset()[0], sync.reset()[0])


def test_reseeding_in_place_starts_where_numpys_seeded_generator_starts():
    """A copy given a seed again is reseeded in place: to the state of numpy's PCG64(SeedSequence(seed)), which
    gymnasium's np_random(seed) returns, for seeds of one to several 32-bit words."""
    seeds = [0, 1, 7, 12345, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**63 + 11, 2**64, 2**96 + 5, 2**128 + 2**70 + 9,
             2**160 - 1, 10**40]
    for seed in seeds + np.random.default_rng(3).integers(0, 2**63, 200).tolist():
        assert pcg64_seed_state(seed) == np.random.PCG64(np.random.SeedSequence(seed)).state, seed
    venv = make_vec(2, scenario="mixed", episode_seconds=SHORT)
    first, _ = venv.reset(seed=[2**33, 4])
    for _ in range(20):  # through an autoreset: the generators have moved on
        venv.step(np.zeros((2, 1), np.float32))
    again, _ = venv.reset(seed=[2**33, 4])
    assert np.array_equal(again, first) and venv.np_random_seeds == [2**33, 4]


def test_reset_mask_resets_only_the_masked_copies():
    venv = make_vec(3, scenario="soft-spring", episode_seconds=1.0)
    first, _ = venv.reset(seed=0)
    for _ in range(5):
        obs, *_ = venv.step(np.ones((3, 1), np.float32))
    mask = np.array([False, True, False])
    again, info = venv.reset(options={"reset_mask": mask})
    assert np.array_equal(again[1], first[1]) and np.array_equal(again[[0, 2]], obs[[0, 2]])
    assert info["_t"].tolist() == mask.tolist() and info["t"][1] == 0.0
    assert venv.times.tolist() == pytest.approx([0.01, 0.0, 0.01])


def test_bad_input_raises_value_errors_naming_the_problem():
    venv = make_vec(2, episode_seconds=SHORT)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 1)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 1\)"):
        venv.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"finite; copies \[1\]"):
        venv.step(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([np.inf, 0.0]))
    with pytest.raises(ValueError, match="list of 2 seeds"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    with pytest.raises(ValueError, match="unknown reset option"):
        venv.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="num_envs"):
        make_vec(0)
    with pytest.raises(ValueError, match="render_mode"):
        make_vec(2, render_mode="rgb_array")
    with pytest.raises(ValueError, match="unknown scenario"):
        make_vec(2, scenario="nope")


def test_state_leaving_the_physical_range_names_the_copy():
    venv = make_vec(2, episode_seconds=SHORT)
    venv.reset(seed=0)
    venv.buffers.x[1, 7] = 1.0e3  # master velocity [m/s] of copy 1: the master leaves every physical range
    with pytest.raises(FloatingPointError, match=r"copy 1: observation '\w+' = .* left its bound"):
        venv.step(np.zeros((2, 1), np.float32))


@pytest.mark.parametrize(
    ("buffer", "copy", "column", "value", "message"),
    [
        # a chamber far below vacuum: one period of flow does not bring it back above 0, the observation stays in
        # its bounds, so only the guard catches it
        ("x", 2, X_P2, -1.0e5, r"(?s)copy 2: a chamber pressure became <= 0 .* the integrator did not resolve"),
        ("x", 1, X_P1, -1.0e5, r"copy 1: a chamber pressure became <= 0"),
        # a previous command of 1e200 V: (du / 1 V)^2 overflows, the reward is -inf
        ("ctl", 1, 2, 1.0e200, r"copy 1: .* the reward is not finite .*reward np.float64\(-inf\)"),
    ],
)
def test_unphysical_state_names_the_copy(buffer, copy, column, value, message):
    venv = make_vec(3, scenario="free-space", episode_seconds=SHORT)
    venv.reset(seed=0)
    getattr(venv.buffers, buffer)[copy, column] = value
    with pytest.raises(FloatingPointError, match=message):
        venv.step(np.zeros((3, 1), np.float32))


@pytest.mark.parametrize("threads", [False, True])
def test_division_by_zero_in_the_step_reaches_the_guard(threads):
    """The kernels are compiled with numba's numpy error model: a division by zero gives inf or NaN (no exception
    from compiled code), which the guard reports. A force-feedback gain of 0 in copy 1's plant (a value the
    parameters' checks refuse) makes the transparency term 0 / 0 in free space: F_m = K_fs F_ext = 0 and
    e_F = F_m / K_fs - F_env_master."""
    n = PARALLEL_MIN_COPIES + 1  # enough copies for the threads
    venv = make_vec(n, scenario="free-space", episode_seconds=SHORT, reward_weights={"transparency": 0.5},
                    threads=threads)
    assert venv.uses_threads == threads
    venv.reset(seed=0)
    venv.drives.par[1, P_K_fs] = 0.0
    with pytest.raises(FloatingPointError, match=r"copy 1: .* the reward is not finite .*reward np.float64\(nan\)"):
        venv.step(np.zeros((n, 1), np.float32))


def test_returned_arrays_belong_to_the_caller():
    """Every array reset and step return is the caller's: later steps and resets leave it as it was, it shares no
    memory with the env's buffers or with another returned array, and each ``_key`` mask is its own array."""
    n = 3
    venv = make_vec(n, scenario="mixed", episode_seconds=SHORT)
    obs, info = venv.reset(seed=0)
    kept = [obs, *info.values()]
    for _ in range(2):
        out = venv.step(np.full((n, 1), 0.5, np.float32))
        kept += [*out[:4], *out[4].values()]
    saved = [a.copy() for a in kept]
    for _ in range(20):  # across an autoreset (an episode is 15 steps), then a masked reset
        venv.step(np.full((n, 1), -0.5, np.float32))
    venv.reset(options={"reset_mask": np.array([True, False, True])})
    assert all(np.array_equal(a, b) for a, b in zip(kept, saved, strict=True))
    internal = [*venv.buffers, *venv.drives]
    for j, a in enumerate(kept):
        assert a.flags.writeable
        assert not any(np.shares_memory(a, b) for b in internal + kept[j + 1:] if b is not a)
    masks = [v for k, v in info.items() if k.startswith("_")]
    assert len(masks) == len(info) // 2
    masks[0][1] = False
    assert all(m[1] for m in masks[1:])


def test_sb3_adapter_equals_dummy_vec_env_of_single_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from pneutele_gym.envs.sb3_vec import SB3VecEnv

    kwargs = {"scenario": "mixed", "episode_seconds": SHORT}
    ours = SB3VecEnv(num_envs=3, info_keys=("e",), **kwargs)
    ref = DummyVecEnv([lambda: gym.make("PneumaticTeleop-v0", **kwargs) for _ in range(3)])
    ours.seed(5)
    ref.seed(5)
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(35):
        actions = rng.uniform(-1.0, 1.0, (3, 1)).astype(np.float32)
        obs, rew, done, infos = ours.step(actions)
        obs_r, rew_r, done_r, infos_r = ref.step(actions)
        assert np.array_equal(obs, obs_r) and np.array_equal(rew, rew_r) and np.array_equal(done, done_r)
        for mine, theirs in zip(infos, infos_r, strict=True):
            assert mine["TimeLimit.truncated"] == theirs["TimeLimit.truncated"] and mine["e"] == theirs["e"]
            assert ("terminal_observation" in mine) == ("terminal_observation" in theirs)
            if "terminal_observation" in theirs:
                assert np.array_equal(mine["terminal_observation"], theirs["terminal_observation"])
                ends += 1
    assert ends >= 3
    assert ours.get_attr("action_mode") == ["residual"] * 3


@pytest.mark.heavy
def test_ppo_learns_a_few_hundred_steps_on_the_adapter_with_vec_normalize():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from pneutele_gym.envs.sb3_vec import SB3VecEnv

    venv = VecNormalize(VecMonitor(SB3VecEnv(num_envs=4, scenario="soft-spring", episode_seconds=0.1)))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    assert len(model.ep_info_buffer) > 0  # episodes ended and were reset through the adapter
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4, 1) and np.all(np.abs(action) <= 1.0)


def test_vector_actions_follow_the_single_env_rules():
    env = PneumaticTeleopVectorEnv(num_envs=2, scenario="free-space")
    env.reset(seed=0)
    for bad, exc in ((np.array([["0.5"], ["0.5"]]), TypeError), (np.array([True, False]), TypeError),
                     (np.array([0.5 + 1j, 0.0]), TypeError), (np.zeros((2, 2)), ValueError), (0.5, ValueError)):
        with pytest.raises(exc, match="actions"):
            env.step(bad)
    env.step([0, 1])  # integers are real numbers


def test_user_parallel_code_in_two_threads_survives_torch_and_the_vector_env():
    """After ``import torch`` and ``import pneutele_gym.envs.vector_env``, two user threads each running their own
    ``@njit(parallel=True)`` function must not abort the interpreter. The module used to set numba's threading
    layer priority at import (workqueue first once torch was loaded), and workqueue aborts on concurrent parallel
    regions ("Concurrent access", exit 134); importing it must leave numba's own priority as it was."""
    code = (
        "import threading\n"
        "import numpy as np\n"
        "from numba import config, njit, prange, threading_layer\n"
        "default = list(config.THREADING_LAYER_PRIORITY)\n"
        "import torch\n"
        "import pneutele_gym.envs.vector_env\n"
        "assert list(config.THREADING_LAYER_PRIORITY) == default, config.THREADING_LAYER_PRIORITY\n"
        "@njit(parallel=True)\n"
        "def total(a):\n"
        "    s = 0.0\n"
        "    for i in prange(a.shape[0]):\n"
        "        s += a[i] * a[i]\n"
        "    return s\n"
        "a = np.ones(100_000)\n"
        "total(a)\n"
        "def run():\n"
        "    for _ in range(2000):\n"
        "        assert total(a) == 100_000.0\n"
        "ts = [threading.Thread(target=run) for _ in range(2)]\n"
        "[t.start() for t in ts]; [t.join() for t in ts]\n"
        "print('done', threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[0] == "done"


def test_vector_kernels_compile_once_whatever_the_number_of_copies():
    """One process that steps one copy, then a few, then enough for the parallel kernel: every compiled function of
    the vector env has one signature. (The info table used to be column-major, which is also C-contiguous at one
    copy: numba typed it differently and compiled the vector kernels a second time.)"""
    code = (
        "import numpy as np\n"
        "from numba.core.registry import CPUDispatcher\n"
        "from pneutele_gym.envs import vector_env as ve\n"
        f"for n in (1, 3, {PARALLEL_MIN_COPIES + 1}):\n"
        "    env = ve.PneumaticTeleopVectorEnv(n, scenario='paper-step', episode_seconds=0.02)\n"
        "    env.reset(seed=0)\n"
        "    for _ in range(12):\n"
        "        env.step(np.zeros((n, 1), dtype=np.float32))\n"
        "    env.close()\n"
        "for name in ('step_block', 'vector_step', 'vector_step_serial', 'take_actions', 'vector_refresh'):\n"
        "    fn = getattr(ve, name)\n"
        "    assert isinstance(fn, CPUDispatcher), name\n"
        "    print(name, len(fn.signatures))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    counts = {name: int(c) for name, c in (line.split() for line in out.stdout.splitlines())}
    # the entry points ran, so each holds exactly one compiled (or cached) version; step_block is compiled only
    # when its callers are (a warm cache loads them without it), so it holds one or none
    assert {k: counts.pop(k) for k in ("vector_step", "vector_step_serial", "take_actions", "vector_refresh")} == {
        "vector_step": 1, "vector_step_serial": 1, "take_actions": 1, "vector_refresh": 1}
    assert counts["step_block"] <= 1, counts
