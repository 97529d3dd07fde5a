"""What a policy is (:class:`Policy`), and the base of the policies that compute their action from the
environment's observation, decoded by name (:class:`ObservationPolicy`: the SMC, the PID).

:class:`Policy` is the type a policy is taken as: by the rollout and the metrics (:mod:`pneutele_gym.envs.rollout`,
:mod:`pneutele_gym.envs.metrics`), the ``pneutele`` command, the benchmark and the tuner; the stability evaluator's
closed loop and training's callbacks take any such object too. It is stable-baselines3's interface, so an SB3 model
is a policy as well (it has no ``reset``: the rollout calls ``reset`` where there is one).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from pneutele_gym.layout import OBSERVATION_NAMES

N_OBS = len(OBSERVATION_NAMES)


def check_observation(observation: Any) -> np.ndarray:
    """``observation`` as float64 of shape ``(N_OBS,)`` or ``(n, N_OBS)``; ValueError naming a wrong shape or the
    non-finite entries."""
    obs = np.asarray(observation, dtype=np.float64)
    if obs.ndim not in (1, 2) or obs.shape[-1] != N_OBS:
        raise ValueError(f"observation must have shape ({N_OBS},) or (n, {N_OBS}), got {obs.shape}")
    if not np.all(np.isfinite(obs)):
        bad = np.flatnonzero(~np.isfinite(obs.reshape(-1, N_OBS)).all(axis=0))
        raise ValueError(f"observation must be finite, got non-finite entries at indices {bad.tolist()}")
    return obs


class Policy(Protocol):
    """A policy: ``predict`` as stable-baselines3's (observation or batch in, ``(action, state)`` out) and
    ``reset`` before an episode (forget any memory; the policies of this package have none)."""

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]: ...

    def reset(self) -> None: ...


class ObservationPolicy:
    """A policy with the stable-baselines3 ``predict`` interface whose action is a function of the observation
    (layout :data:`pneutele_gym.layout.OBSERVATION`): subclasses implement :meth:`act`."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1], shape ``obs.shape[:-1]``, for checked float64 observations (one or a batch)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Nothing to forget: the action is a function of the observation alone."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """``(actions, state)``: float32 of shape ``(1,)`` for one observation, ``(n, 1)`` for a batch."""
        action = self.act(check_observation(observation))
        return np.asarray(action)[..., None].astype(np.float32), state
