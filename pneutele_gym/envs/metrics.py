"""The evaluation metrics of an episode of ``PneumaticTeleop-v0``, and the evaluation seeds.

An episode is run by :func:`pneutele_gym.envs.rollout.rollout`; :meth:`Trace.of` keeps its signals (the steps'
values, without the reset's) and :func:`episode_metrics` reduces them. Signals come from ``info``, sampled at the
end of every 2 ms step:

=================  ===========  ======================================================================
``rms_error``      mm           RMS of the tracking error e = x_s - x_m
``peak_error``     mm           max |e|
``transparency``   N            RMS of e_F = F_m / K_fs - F_env_master (the rendered force, scaled back,
                                minus the force the environment would exert at the master's position;
                                the env's transparency term)
``chattering``     V/s          total variation of the applied valve command, sum |u_k - u_{k-1}|,
                                per second of episode (divide by 500 for the mean change per sample)
``effort``         V            RMS of the applied command about the 5 V neutral
``stop_hits``      steps        number of 2 ms steps in which an end stop was hit
``mean_reward``    1            mean per-step reward of the env's default weights
=================  ===========  ======================================================================

:func:`evaluate` gives the metrics of one episode per seed; :func:`batch_metrics` three of them (mean reward, RMS
error, chattering) over episodes run as the copies of the native vector environment (training's validation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pneutele_gym import ENV_ID
from pneutele_gym.control.policy import Policy
from pneutele_gym.envs.rollout import Rollout, rollout, rollout_batch

#: First evaluation seed: the benchmark's held-out episodes and ``agents.evaluate`` start here, far above every
#: training seed (training uses seeds below 1000 per training seed) and the tuner's (500 and up).
EVAL_SEED_BASE = 900_000

METRICS: tuple[tuple[str, str, str], ...] = (
    ("rms_error", "mm", "RMS tracking error"),
    ("peak_error", "mm", "peak tracking error"),
    ("transparency", "N", "RMS force-transparency error"),
    ("chattering", "V/s", "total variation of the valve command per second"),
    ("effort", "V", "RMS valve command about neutral"),
    ("stop_hits", "steps", "steps with an end-stop hit"),
    ("mean_reward", "1", "mean reward per step"),
)
SIGNALS = ("t", "x_m", "x_s", "x_d", "e", "F_ext", "F_m", "F_env_master", "u_smc", "u_applied", "stop_hits")


@dataclass
class Trace:
    """The signals of one episode (arrays over steps, SI units, commands in volts 0-10) and its rewards."""

    signals: dict[str, np.ndarray]
    rewards: np.ndarray
    K_fs: float
    dt: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @classmethod
    def of(cls, episode: Rollout, env: gym.Env) -> Trace:
        """The :data:`SIGNALS` of ``episode`` (run on ``env``, wrapped or not): the steps' values, without the
        reset's, as float64."""
        base: Any = env.unwrapped
        return cls({k: episode.info[k][1:].astype(np.float64) for k in SIGNALS}, episode.rewards,
                   float(base.params.K_fs), float(base.dt))


def episode_metrics(trace: Trace) -> dict[str, float]:
    """The metrics of the module docstring for one episode."""
    e = trace["e"]
    u = trace["u_applied"]
    u_full = np.concatenate([[5.0], u])  # the command before the first step is the 5 V neutral
    duration = len(u) * trace.dt
    e_f = trace["F_m"] / trace.K_fs - trace["F_env_master"]
    return {
        "rms_error": float(np.sqrt(np.mean(e * e)) * 1e3),
        "peak_error": float(np.max(np.abs(e)) * 1e3),
        "transparency": float(np.sqrt(np.mean(e_f * e_f))),
        "chattering": float(np.sum(np.abs(np.diff(u_full))) / duration),
        "effort": float(np.sqrt(np.mean((u - 5.0) ** 2))),
        "stop_hits": float(np.count_nonzero(trace["stop_hits"])),
        "mean_reward": float(np.mean(trace.rewards)),
    }


def evaluate(policy: Policy, env_kwargs: dict[str, Any], seeds: Sequence[int]) -> list[dict[str, float]]:
    """Metrics of one deterministic episode of ``policy`` per seed on ``gym.make(ENV_ID, **env_kwargs)``."""
    env = gym.make(ENV_ID, **env_kwargs)
    try:
        return [episode_metrics(Trace.of(rollout(env, policy, seed=s), env)) for s in seeds]
    finally:
        env.close()


def batch_metrics(policy: Policy, env_kwargs: dict[str, Any], seeds: list[int], seconds: float) -> dict[str, float]:
    """Mean reward, RMS error [mm] and chattering [V/s] of ``policy`` (deterministic) over one episode per seed,
    the episodes run as copies of the native vector environment (equal to single environments with those seeds).

    The definitions are :func:`episode_metrics`' (``mean_reward``, ``rms_error``, ``chattering``), averaged over
    the episodes. Training's validation line uses it.
    """
    from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv

    venv = PneumaticTeleopVectorEnv(num_envs=len(seeds), **{**env_kwargs, "episode_seconds": seconds})
    try:
        n = len(seeds)
        e2, tv, rew = np.zeros(n), np.zeros(n), np.zeros(n)
        u_prev = np.full(n, 5.0)  # the command before the first step is the 5 V neutral

        def add(r: np.ndarray, info: dict[str, Any]) -> None:
            nonlocal e2, tv, rew, u_prev
            e2 += info["e"] ** 2
            tv += np.abs(info["u_applied"] - u_prev)
            u_prev = info["u_applied"]
            rew += r

        steps = rollout_batch(venv, policy, seeds, add)
        return {"mean_reward": float(np.mean(rew / steps)), "rms_error": float(np.mean(np.sqrt(e2 / steps)) * 1e3),
                "chattering": float(np.mean(tv / (steps * venv.dt)))}
    finally:
        venv.close()


__all__ = ["EVAL_SEED_BASE", "METRICS", "SIGNALS", "Trace", "batch_metrics", "episode_metrics", "evaluate"]
