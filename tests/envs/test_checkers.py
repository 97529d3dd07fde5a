"""What a newcomer runs first: Gymnasium's and stable-baselines3's environment checkers, on every preset and both
action modes, with warnings as errors; and a headless machine's output stays free of display errors."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pneutele_gym  # noqa: F401
from pneutele_gym.scenarios import PRESETS

CASES = [(s, m) for s in PRESETS for m in ("direct", "residual")]


@pytest.mark.parametrize("scenario,mode", CASES)
def test_gymnasium_check_env_passes_with_warnings_as_errors(make_env, scenario, mode):
    env = make_env(scenario=scenario, action_mode=mode, episode_seconds=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # includes its render check, which makes a render_mode="human" copy


@pytest.mark.parametrize("scenario,mode", CASES)
def test_sb3_check_env_passes(make_env, scenario, mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(scenario=scenario, action_mode=mode, episode_seconds=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize("scenario,mode", CASES)
def test_every_info_value_is_finite(make_env, scenario, mode):
    env = make_env(scenario=scenario, action_mode=mode, episode_seconds=0.1)
    _, info = env.reset(seed=0)
    infos = [info]
    for _ in range(5):
        infos.append(env.step(env.action_space.sample())[4])
    for info in infos:
        bad = {k: v for k, v in info.items() if not np.isfinite(v)}
        assert not bad, bad


def test_x_d_is_the_master_position_without_an_intended_position(make_env):
    env = make_env(scenario="paper-step")  # a constant hand force: no intended position
    _, info = env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["x_d"] == info["x_m"]


def test_headless_check_env_prints_nothing_about_a_display():
    code = (
        "import gymnasium as gym, pneutele_gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "check_env(gym.make('PneumaticTeleop-v0', scenario='soft-spring', episode_seconds=0.1).unwrapped)\n"
        "print('done')\n"
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp"}  # no DISPLAY, WAYLAND_DISPLAY or XDG_RUNTIME_DIR
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                         cwd=".")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("done")
    assert "XDG_RUNTIME_DIR" not in out.stderr and "error" not in out.stderr.lower(), out.stderr
