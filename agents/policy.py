"""A saved model and its ``VecNormalize`` statistics as one policy with SB3's ``predict`` interface.

A run directory (or a shipped one under ``agents/trained/``) holds::

    model.zip          the SB3 model
    vecnormalize.pkl   the observation statistics it was trained with (absent if normalize was off)
    config.yml         algorithm, env_kwargs, hyperparameters, the command and seed that produced it

:class:`LearnedPolicy` takes *raw* observations of ``PneumaticTeleop-v0`` (as the environment returns them),
normalizes them with the frozen training statistics, and returns the model's deterministic action, exactly what
the model saw in training. It is what the benchmark, ``agents.evaluate`` and the stability evaluator call.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

ALGO_CLASSES: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.yml"
# Schedules are only needed to train on: loading for inference replaces them, so a model never fails to load
# because a schedule's class moved (rl-zoo3's enjoy.py does the same).
_INFERENCE_OBJECTS = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}


def load_vecnormalize(path: str | Path) -> VecNormalize:
    """``VecNormalize`` statistics saved with ``VecNormalize.save``, frozen (no updates, rewards untouched)."""
    with Path(path).open("rb") as fh:
        vn = pickle.load(fh)
    if not isinstance(vn, VecNormalize):
        raise TypeError(f"{path} does not hold VecNormalize statistics (got {type(vn).__name__})")
    vn.training = False
    vn.norm_reward = False
    return vn


def read_run_config(directory: str | Path) -> dict[str, Any]:
    """The ``config.yml`` of a run directory (empty dict if there is none)."""
    path = Path(directory) / CONFIG_FILE
    if not path.exists():
        return {}
    with path.open() as fh:
        return dict(yaml.safe_load(fh) or {})


class LearnedPolicy:
    """A trained SB3 model behind the ``predict(obs, deterministic=True)`` interface of ``SMCPolicy``.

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
        self.model = model
        self.normalizer = normalizer
        self.env_kwargs = dict(env_kwargs or {})
        self.name = name

    @property
    def action_mode(self) -> str:
        return str(self.env_kwargs.get("action_mode", "residual"))

    def eval_env_kwargs(self) -> dict[str, Any]:
        """The options an evaluation environment needs to apply this policy's actions as in training."""
        keep = ("action_mode", "residual_scale", "params", "gains", "substeps")
        return {k: v for k, v in self.env_kwargs.items() if k in keep}

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        if self.normalizer is None:
            return obs
        return np.asarray(self.normalizer.normalize_obs(obs), dtype=np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's action for a raw observation of shape (15,) or (n, 15)."""
        return self.model.predict(self.normalize(observation), state, episode_start, deterministic)

    @classmethod
    def load(cls, path: str | Path, algo: str | None = None, name: str | None = None) -> LearnedPolicy:
        """Load ``model.zip`` (or a directory holding it) with the ``vecnormalize.pkl`` and ``config.yml``
        beside it, or a checkpoint ``checkpoints/<algo>_<n>_steps.zip`` with its own VecNormalize statistics and
        its run's ``config.yml``. ``algo`` is read from ``config.yml`` unless given."""
        path = Path(path)
        model_path = path / MODEL_FILE if path.is_dir() else path
        if not model_path.exists():
            runs = sorted(p.parent.name for p in path.glob(f"*/{MODEL_FILE}")) if path.is_dir() else []
            hint = f" (it holds the runs {runs}: pass one of them)" if runs else ""
            raise FileNotFoundError(f"no model at {model_path}{hint}")
        directory = model_path.parent
        if directory.name == "checkpoints" and not (directory / CONFIG_FILE).exists():
            directory = directory.parent  # a checkpoint of a run: the run's config.yml is one level up
        config = read_run_config(directory)
        algo = algo or config.get("algo")
        if algo not in ALGO_CLASSES:
            raise ValueError(f"cannot tell the algorithm of {model_path}: pass algo= (one of {sorted(ALGO_CLASSES)})")
        model = ALGO_CLASSES[algo].load(model_path, device="cpu", custom_objects=_INFERENCE_OBJECTS)
        vec_path = _vecnormalize_beside(model_path)
        normalizer = load_vecnormalize(vec_path) if vec_path is not None else None
        env_kwargs = dict(config.get("env_kwargs") or {})
        return cls(model, normalizer, env_kwargs, name or config.get("name") or directory.name)


def _vecnormalize_beside(model_path: Path) -> Path | None:
    """``vecnormalize.pkl`` beside ``model.zip``; for a checkpoint ``<p>_<n>_steps.zip`` the checkpoint's own
    ``<p>_vecnormalize_<n>_steps.pkl``."""
    plain = model_path.parent / VECNORM_FILE
    if model_path.name == MODEL_FILE:
        return plain if plain.exists() else None
    stem = model_path.stem
    if stem.endswith("_steps"):
        prefix, _, rest = stem[: -len("_steps")].rpartition("_")
        candidate = model_path.parent / f"{prefix}_vecnormalize_{rest}_steps.pkl"
        if candidate.exists():
            return candidate
    return plain if plain.exists() else None
