"""Rendering: headless frames that show the state."""

import os

import numpy as np
import pytest

import pneutele_gym  # noqa: F401

pytest.importorskip("pygame")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def test_rgb_frames_change_with_the_state(make_env):
    env = make_env(scenario="stiff-spring", render_mode="rgb_array", action_mode="direct")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert np.array_equal(first, env.render())  # same state, same picture
    for _ in range(200):  # full command: chamber 1 fills (redder), the piston moves right
        env.step(np.array([1.0], dtype=np.float32))
    later = env.render()
    assert later.shape == first.shape
    changed = np.any(later != first, axis=2)
    assert changed.mean() > 0.01
    # chamber 1's shading (a pixel left of the piston's start, in the cylinder) turned from blue-ish to red-ish
    y, x = 70, 80
    assert int(later[y, x, 0]) - int(later[y, x, 2]) > int(first[y, x, 0]) - int(first[y, x, 2])
    env.close()


def test_human_mode_runs_headless(make_env):
    env = make_env(scenario="soft-spring", render_mode="human", episode_seconds=0.1)
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.zeros(1, dtype=np.float32))
    assert env.render() is None
    env.close()
    assert env.unwrapped.metadata["render_fps"] == 50
