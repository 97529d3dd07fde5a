"""Trained policies for the commands of ``agents``: loading a run, and SB3 models in memory.

A run directory (or a shipped one under ``agents/trained/``) holds::

    config.yml           algorithm, env_kwargs, hyperparameters, the command and seed that produced it
    policy.pt            the policy network's weights (a torch state dict)
    normalization.json   the observation statistics it was trained with (absent if normalize was off)
    checkpoints/         stable-baselines3's own files (``<algo>_<n>_steps.zip`` + VecNormalize ``.pkl``), which
                         ``python -m agents.train --resume`` needs; they are pickles, read only to resume

:meth:`LearnedPolicy.load` is :func:`pneutele_gym.policies.load_policy`: it reads the safe files without executing
anything from them and returns a policy that takes *raw* observations of ``PneumaticTeleop-v0``, normalizes them
with the frozen training statistics and returns the model's deterministic action, exactly what the SB3 model and
its ``VecNormalize`` give. It is what the benchmark, ``agents.evaluate`` and the stability evaluator call.

:class:`LearnedPolicy` itself wraps an SB3 model *in memory* (with its ``VecNormalize``), e.g. during training.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from pneutele_gym.policies import LoadedPolicy, TrustedSB3Policy, load_policy, read_config
from pneutele_gym.runs import RunFolder

ALGO_CLASSES: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
__all__ = ["ALGO_CLASSES", "LearnedPolicy", "LoadedPolicy", "load_vecnormalize", "read_run_config"]


def load_vecnormalize(path: str | Path, trusted: bool = False) -> VecNormalize:
    """``VecNormalize`` statistics saved with ``VecNormalize.save``, frozen (no updates, rewards untouched).

    This unpickles the file, which runs any code a crafted file holds: it needs ``trusted=True``, for checkpoints
    of your own runs (a run's safe statistics are ``normalization.json``, read by
    :func:`pneutele_gym.policies.read_normalization`).
    """
    if not trusted:
        raise PermissionError(f"loading {path} unpickles it, which runs any code a crafted file holds: pass "
                              "trusted=True for your own checkpoints (the safe statistics of a run are its "
                              "normalization.json, pneutele_gym.policies.read_normalization)")
    with Path(path).open("rb") as fh:
        vn = pickle.load(fh)
    if not isinstance(vn, VecNormalize):
        raise TypeError(f"{path} does not hold VecNormalize statistics (got {type(vn).__name__})")
    vn.training = False
    vn.norm_reward = False
    return vn


def read_run_config(directory: str | Path) -> dict[str, Any]:
    """The ``config.yml`` of a run directory (empty dict if there is none; an error naming it if not a mapping)."""
    path = RunFolder(Path(directory)).config
    if not path.exists():
        return {}
    return read_config(path)


class LearnedPolicy(TrustedSB3Policy):
    """An SB3 model in memory (with its ``VecNormalize``) behind the interface of the loaded policies
    (:class:`pneutele_gym.policies.TrustedSB3Policy`, whose ``predict`` it is: raw observations in, the frozen
    statistics applied, the model's action out), e.g. for training's validation.

    Args:
        model: the SB3 model.
        normalizer: its frozen ``VecNormalize`` (or None if it was trained on raw observations).
        env_kwargs: the ``gym.make`` options it was trained with (``action_mode``, ``residual_scale``, ...);
            evaluation must use the same action mode and residual scale.
        name: a label for tables and plots.
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        normalizer: VecNormalize | None = None,
        env_kwargs: dict[str, Any] | None = None,
        name: str = "learned",
    ) -> None:
        super().__init__(model, normalizer, dict(env_kwargs or {}), type(model).__name__.lower(), name,
                         Path("<in memory>"))

    @property
    def normalizer(self) -> VecNormalize | None:
        """The frozen ``VecNormalize`` (None for raw observations)."""
        return self.vecnormalize

    @staticmethod
    def load(path: str | Path, algo: str | None = None, name: str | None = None,
             trusted: bool = False) -> LoadedPolicy:
        """A saved run (its folder, or its ``policy.pt``): :func:`pneutele_gym.policies.load_policy`.

        ``algo``, if given, must be the one ``config.yml`` names. ``trusted=True`` loads SB3's pickles instead
        (``model.zip``, ``vecnormalize.pkl``, or a checkpoint with its own statistics), which runs any code a
        crafted file holds: only for files you trust.
        """
        return load_policy(path, algo=algo, name=name, trusted=trusted)
