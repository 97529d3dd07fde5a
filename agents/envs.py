"""The training vector environment: ``n_envs`` seeded copies of ``PneumaticTeleop-v0`` behind ``VecNormalize``.

Every sub-environment is ``StepTimer(Monitor(gym.make("PneumaticTeleop-v0", **env_kwargs)))``: ``Monitor``
records episode returns for the logs, :class:`StepTimer` (the outermost layer) adds up the wall time spent inside
``step`` and ``reset`` of everything below it, which is how docs/learning.md measures the environment's share of
training time.

Seeds: sub-environment ``i`` of training seed ``s`` is reset first with seed ``TRAIN_SEED_STRIDE * s + i`` and
then continues its own random stream, so no two training seeds share episodes and none share the benchmark's
evaluation seeds (``baselines.suite.EVAL_SEED_BASE`` and up).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

import pneutele_gym  # noqa: F401  (registers PneumaticTeleop-v0)
from agents.config import ENV_ID, RunConfig

TRAIN_SEED_STRIDE = 1000


class StepTimer(gym.Wrapper):
    """Adds up the wall time [s] spent in ``step`` and ``reset`` of the wrapped environment.

    ``env_seconds`` and ``env_steps`` are read back through ``VecEnv.get_attr``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.env_seconds = 0.0
        self.env_steps = 0

    def step(self, action: Any) -> Any:
        t0 = time.perf_counter()
        out = self.env.step(action)
        self.env_seconds += time.perf_counter() - t0
        self.env_steps += 1
        return out

    def reset(self, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.env_seconds += time.perf_counter() - t0
        return out


def make_env(env_kwargs: dict[str, Any]) -> gym.Env:
    """One timed, monitored ``PneumaticTeleop-v0``."""
    return StepTimer(Monitor(gym.make(ENV_ID, **env_kwargs)))


def make_train_env(cfg: RunConfig, seed: int, gamma: float | None = None) -> VecEnv:
    """The training ``VecEnv`` of ``cfg`` for training seed ``seed`` (``VecNormalize`` if configured).

    ``gamma`` is the discount used by ``VecNormalize``'s reward normalization (the algorithm's, unless the
    ``normalize`` mapping sets its own).
    """
    kwargs = dict(cfg.env_kwargs)
    venv: VecEnv = DummyVecEnv([lambda: make_env(kwargs) for _ in range(cfg.n_envs)])
    venv.seed(TRAIN_SEED_STRIDE * seed)  # DummyVecEnv seeds sub-environment i with seed + i
    if cfg.normalize is not None:
        options = dict(cfg.normalize)
        if gamma is not None:
            options.setdefault("gamma", gamma)
        venv = VecNormalize(venv, **options)
    return venv


def env_seconds(venv: VecEnv) -> tuple[float, int]:
    """Total wall time [s] spent inside the sub-environments so far, and their total number of steps."""
    seconds = venv.get_attr("env_seconds")
    steps = venv.get_attr("env_steps")
    return float(sum(seconds)), int(sum(steps))
