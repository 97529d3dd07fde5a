"""Episodes of a policy in an environment: the rollout loops every caller shares, environment first.

:func:`rollout` resets one environment, then asks the policy for an action on every observation and steps,
until the episode terminates or is truncated (or after ``max_steps`` steps), and returns what happened as
arrays (:class:`Rollout`). It works with any Gymnasium environment (wrapped or not) and any
:class:`pneutele_gym.control.Policy` (``SMCPolicy``, the PID, a loaded learned policy, an SB3 model).

:func:`rollout_batch` runs one episode per seed as the copies of a vector environment (the native
``PneumaticTeleopVectorEnv``: equal to single environments with those seeds) and hands every step's rewards and
info to the caller, which accumulates what it needs (the validation metrics, the tuner's objective).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pneutele_gym.control.policy import Policy


@dataclass(frozen=True)
class Rollout:
    """One episode. Entry 0 of ``observations`` and of every ``info`` array is the reset's; entry k + 1 is what
    step k returned (so ``info[name][1:]`` are the steps' values, one per reward)."""

    observations: np.ndarray  #: (n + 1, *observation shape)
    actions: np.ndarray  #: (n, *action shape): the actions as the policy returned them
    rewards: np.ndarray  #: (n,) float64
    info: dict[str, np.ndarray]  #: every key of the reset's info, (n + 1,) each
    terminated: bool  #: the last step ended the episode (a terminal state)
    truncated: bool  #: the last step hit the time limit

    @property
    def steps(self) -> int:
        """Number of steps taken."""
        return int(self.rewards.size)

    def total_reward(self) -> float:
        """The sum of the rewards, added in the order they came (as a training loop adds them)."""
        total = 0.0
        for r in self.rewards.tolist():
            total += r
        return total


def rollout(env: Any, policy: Policy, *, seed: int | None = None, max_steps: int | None = None,
            deterministic: bool = True) -> Rollout:
    """Run one episode of ``policy`` in ``env`` from ``env.reset(seed=seed)``.

    Args:
        env: a Gymnasium environment (e.g. ``gym.make("PneumaticTeleop-v0", ...)``).
        policy: a :class:`~pneutele_gym.control.Policy` (its ``reset`` is called first, where it has one: an SB3
            model has none).
        seed: seed of the reset (``None``: the environment's own generator continues).
        max_steps: stop after this many steps even if the episode goes on (``None``: run to its end).
        deterministic: passed to ``predict``.

    Returns:
        The episode's observations, actions, rewards, info values and how it ended (:class:`Rollout`). The
        info arrays hold the keys of the reset's info; a step's info that lacks one raises ``KeyError``.
    """
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer)
                                  or max_steps < 1):
        raise ValueError(f"max_steps must be an integer >= 1 or None, got {max_steps!r}")
    _reset(policy)
    obs, info = env.reset(seed=seed)
    keys = tuple(info)
    observations = [obs]
    infos = [info]
    actions = []
    rewards: list[float] = []
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or len(rewards) < max_steps):
        action, _ = policy.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        infos.append(info)
    return Rollout(
        observations=np.asarray(observations), actions=np.asarray(actions), rewards=np.asarray(rewards, dtype=float),
        info={k: np.array([row[k] for row in infos]) for k in keys}, terminated=bool(terminated),
        truncated=bool(truncated),
    )


def rollout_batch(venv: Any, policy: Policy, seeds: Sequence[int],
                  on_step: Callable[[np.ndarray, dict[str, Any]], None]) -> int:
    """One episode per seed, the copies of ``venv`` (one copy per seed) stepped together for ``venv.max_steps``
    steps under ``policy`` (deterministic); after every step ``on_step(rewards, info)`` with the copies' rewards
    and info arrays. Returns the number of steps (the native vector env resets no copy before its time limit, and
    its episodes are that long)."""
    if len(seeds) != venv.num_envs:
        raise ValueError(f"one seed per copy: {venv.num_envs} copies, {len(seeds)} seeds")
    _reset(policy)
    obs, _ = venv.reset(seed=list(seeds))
    for _ in range(venv.max_steps):
        action, _ = policy.predict(obs, deterministic=True)
        obs, rewards, _, _, info = venv.step(action)
        on_step(rewards, info)
    return int(venv.max_steps)


def _reset(policy: Any) -> None:
    reset = getattr(policy, "reset", None)  # the package's policies have one; SB3 models do not
    if reset is not None:
        reset()


__all__ = ["Rollout", "rollout", "rollout_batch"]
