"""The training vector environment: ``n_envs`` seeded copies of ``PneumaticTeleop-v0`` behind ``VecNormalize``.

Two implementations, one trajectory (``SB3VecEnv`` follows ``DummyVecEnv`` of single environments step for step,
tests/envs/test_vector_env.py), chosen by the config's ``vec_env``:

* ``native`` (the default): :class:`pneutele_gym.envs.sb3_vec.SB3VecEnv`, the copies stepped by one compiled
  parallel kernel, under ``VecMonitor`` (episode returns for the logs) and :class:`VecStepTimer`.
* ``dummy``: SB3's ``DummyVecEnv`` of ``StepTimer(Monitor(gym.make("PneumaticTeleop-v0", **env_kwargs)))``, one
  Python environment per copy (any option of the single environment, sensors and channels included).

The timers add up the wall time spent inside the environments' ``step`` and ``reset``, which is how
docs/learning.md measures the environment's share of training time.

Seeds: sub-environment ``i`` of training seed ``s`` is reset first with seed ``TRAIN_SEED_STRIDE * s + i`` and
then continues its own random stream, so no two training seeds share episodes and none share the benchmark's
evaluation seeds (``pneutele_gym.envs.metrics.EVAL_SEED_BASE`` and up) or the validation episodes of
:data:`VALIDATION_SEED_BASE`.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecMonitor, VecNormalize

import pneutele_gym  # noqa: F401  (registers PneumaticTeleop-v0)
from agents.config import ENV_ID, RunConfig
from pneutele_gym.envs.sb3_vec import SB3VecEnv

TRAIN_SEED_STRIDE = 1000
VALIDATION_SEED_BASE = 800_000  #: seeds of the periodic validation episodes (agents.train --eval-freq)
VEC_ENVS = ("native", "dummy")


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


class VecStepTimer(VecEnvWrapper):
    """Adds up the wall time [s] spent in ``step_wait`` and ``reset`` of the wrapped ``VecEnv`` (all copies at
    once); ``env_steps`` counts copy-steps."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.env_seconds = 0.0
        self.env_steps = 0

    def reset(self) -> Any:
        t0 = time.perf_counter()
        out = self.venv.reset()
        self.env_seconds += time.perf_counter() - t0
        return out

    def step_async(self, actions: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.venv.step_async(actions)
        self.env_seconds += time.perf_counter() - t0

    def step_wait(self) -> Any:
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.env_seconds += time.perf_counter() - t0
        self.env_steps += self.num_envs
        return out


class VecLogReward(VecEnvWrapper):
    """Trains on r' = -log(1 - r / scale) instead of the environment's reward r <= 0 (``reward_log_scale``).

    Monotone in r per step, about r / scale for |r| << scale and only logarithmic beyond: a few saturating
    transients (per-step rewards of -100 and below, a step the valve cannot follow) no longer drown the per-step
    differences of order 1e-3 that smooth tracking and chattering make. The objective changes with it (a sum of
    logs, not of rewards); evaluation and the benchmark still score the environment's own reward.
    """

    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        if not scale > 0:
            raise ValueError(f"reward_log_scale must be > 0, got {scale!r}")
        self.scale = float(scale)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        r = np.minimum(np.asarray(rewards, dtype=np.float64), 0.0)
        return obs, (-np.log1p(-r / self.scale)).astype(np.float32), dones, infos


def make_env(env_kwargs: dict[str, Any]) -> gym.Env:
    """One timed, monitored ``PneumaticTeleop-v0``."""
    return StepTimer(Monitor(gym.make(ENV_ID, **env_kwargs)))


def make_raw_env(cfg: RunConfig) -> VecEnv:
    """The unseeded, unnormalized training ``VecEnv`` of ``cfg`` (``cfg.vec_env``: ``native`` or ``dummy``)."""
    kwargs = dict(cfg.env_kwargs)
    if cfg.vec_env == "native":
        return VecStepTimer(VecMonitor(SB3VecEnv(num_envs=cfg.n_envs, **kwargs)))
    if cfg.vec_env == "dummy":
        return DummyVecEnv([lambda: make_env(kwargs) for _ in range(cfg.n_envs)])
    raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {cfg.vec_env!r}")


def make_train_env(cfg: RunConfig, seed: int, gamma: float | None = None, seed_offset: int = 0) -> VecEnv:
    """The training ``VecEnv`` of ``cfg`` for training seed ``seed`` (``VecNormalize`` if configured).

    ``gamma`` is the discount used by ``VecNormalize``'s reward normalization (the algorithm's, unless the
    ``normalize`` mapping sets its own). Sub-environment ``i`` is seeded ``TRAIN_SEED_STRIDE * seed + seed_offset
    + i``.
    """
    venv = make_raw_env(cfg)
    venv.seed(TRAIN_SEED_STRIDE * seed + seed_offset)  # sub-environment i gets seed + i (both implementations)
    if cfg.reward_log_scale is not None:
        venv = VecLogReward(venv, cfg.reward_log_scale)
    if cfg.normalize is not None:
        options = dict(cfg.normalize)
        if gamma is not None:
            options.setdefault("gamma", gamma)
        venv = VecNormalize(venv, **options)
    return venv


def _timer(venv: VecEnv) -> VecStepTimer | None:
    v: Any = venv
    while isinstance(v, VecEnvWrapper):
        if isinstance(v, VecStepTimer):
            return v
        v = v.venv
    return None


def env_seconds(venv: VecEnv) -> tuple[float, int]:
    """Total wall time [s] spent inside the sub-environments so far, and their total number of steps."""
    timer = _timer(venv)
    if timer is not None:
        return timer.env_seconds, timer.env_steps
    seconds = venv.get_attr("env_seconds")
    steps = venv.get_attr("env_steps")
    return float(sum(seconds)), int(sum(steps))
