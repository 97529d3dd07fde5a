"""The files of a saved policy, read and written without executing anything stored in them.

A run folder in the safe format holds ``config.yml`` (read with ``yaml.safe_load``), ``policy.pt`` (a torch state
dict, read with the weights-only unpickler; an SB3 ``model.zip`` is opened only as a zip archive for its
``policy.pth`` entry) and ``normalization.json`` (observation statistics as plain numbers; an ``.npz`` of the same
arrays is read with ``allow_pickle=False``). :func:`save_policy` writes them from an SB3 model in memory.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from pneutele_gym.runs import CONFIG_FILE, NORMALIZATION_FILE, WEIGHTS_FILE

FORMAT = "pneutele-policy-1"
ALGOS = ("ppo", "sac", "td3")


class PolicyFileError(ValueError):
    """A policy file (or run folder) that cannot be loaded; the message names the file and what is wrong."""


def read_config(path: str | Path) -> dict[str, Any]:
    """A run's ``config.yml`` as a mapping (safe YAML); :class:`PolicyFileError` naming the file otherwise."""
    path = Path(path)
    try:
        with path.open() as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise PolicyFileError(f"{path}: no such file (a run folder holds its config.yml)") from None
    except (OSError, yaml.YAMLError) as exc:
        raise PolicyFileError(f"{path}: not readable YAML ({exc})") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise PolicyFileError(f"{path}: must hold a mapping (algo: ..., env_kwargs: ...), "
                              f"but holds a {type(data).__name__}")
    return data


def _torch_load_weights(source: Any, label: str) -> dict[str, Any]:
    try:
        state = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated, corrupt or hostile file: torch raises many kinds
        raise PolicyFileError(f"{label}: not a readable torch weights file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, Mapping) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                                 for k, v in state.items()):
        raise PolicyFileError(f"{label}: must hold a state dict (parameter name -> tensor), "
                              f"got {type(state).__name__}")
    return dict(state)


def read_weights(path: str | Path) -> dict[str, Any]:
    """The state dict of a ``policy.pt`` (weights-only unpickler), or of the ``policy.pth`` entry of an SB3
    ``model.zip`` (opened as a zip archive; its pickled ``data`` entry is never read)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such weights file")
    if path.suffix == ".zip":
        try:
            with zipfile.ZipFile(path) as zf:
                raw = zf.read("policy.pth")
        except KeyError:
            raise PolicyFileError(f"{path}: not a readable stable-baselines3 archive (no policy.pth entry: "
                                  "truncated, or not an SB3 model)") from None
        except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
            raise PolicyFileError(f"{path}: not a readable stable-baselines3 archive ({exc})") from exc
        return _torch_load_weights(io.BytesIO(raw), f"{path} (entry policy.pth)")
    return _torch_load_weights(path, str(path))


class ObsNormalization:
    """Frozen observation statistics: ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``.

    The arithmetic is ``VecNormalize.normalize_obs``'s: float64 statistics, the result cast to float32.
    """

    def __init__(self, mean: Any, var: Any, epsilon: float = 1e-8, clip_obs: float = 10.0, *,
                 source: str = "normalization") -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.epsilon = float(epsilon)
        self.clip_obs = float(clip_obs)
        if self.mean.ndim != 1 or self.mean.shape != self.var.shape or self.mean.size == 0:
            raise PolicyFileError(f"{source}: obs_mean and obs_var must be vectors of one length, "
                                  f"got shapes {self.mean.shape} and {self.var.shape}")
        if not (np.all(np.isfinite(self.mean)) and np.all(np.isfinite(self.var)) and np.all(self.var >= 0)):
            raise PolicyFileError(f"{source}: obs_mean must be finite and obs_var finite and >= 0")
        if not (math.isfinite(self.epsilon) and self.epsilon > 0 and math.isfinite(self.clip_obs)
                and self.clip_obs > 0):
            raise PolicyFileError(f"{source}: epsilon and clip_obs must be finite and > 0, "
                                  f"got {self.epsilon!r} and {self.clip_obs!r}")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        out = np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)
        return out.astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "norm_obs": True, "obs_mean": self.mean.tolist(), "obs_var": self.var.tolist(),
                "epsilon": self.epsilon, "clip_obs": self.clip_obs}


def read_normalization(path: str | Path) -> ObsNormalization:
    """Observation statistics from JSON (``obs_mean``, ``obs_var``, ``epsilon``, ``clip_obs``) or an ``.npz``
    of the same names (read with ``allow_pickle=False``)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such normalization file")
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                data: dict[str, Any] = {k: npz[k] for k in npz.files}
        else:
            data = json.loads(path.read_text())
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise PolicyFileError(f"{path}: not a readable normalization file ({exc})") from exc
    if not isinstance(data, dict):
        raise PolicyFileError(f"{path}: must hold a mapping with obs_mean and obs_var, got {type(data).__name__}")
    missing = [k for k in ("obs_mean", "obs_var") if k not in data]
    if missing:
        raise PolicyFileError(f"{path}: missing {missing}")
    try:
        return ObsNormalization(data["obs_mean"], data["obs_var"], float(data.get("epsilon", 1e-8)),
                                float(data.get("clip_obs", 10.0)), source=str(path))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PolicyFileError):
            raise
        raise PolicyFileError(f"{path}: statistics are not numbers ({exc})") from exc




def save_policy(run_dir: str | Path, model: Any, vecnormalize: Any = None) -> dict[str, Any]:
    """Write the safe files of an SB3 ``model`` (and its ``VecNormalize``, if any) into ``run_dir``.

    ``policy.pt`` gets ``model.policy.state_dict()``, ``normalization.json`` the observation statistics, and the
    run's ``config.yml`` (created if absent) a ``policy_files`` entry naming them with the action bounds. Returns
    that entry. The model and its statistics are only read, never pickled.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in model.policy.state_dict().items()}
    torch.save(state, run_dir / WEIGHTS_FILE)
    space = model.action_space
    entry: dict[str, Any] = {
        "format": FORMAT,
        "weights": WEIGHTS_FILE,
        "normalization": None,
        "observation_dim": int(np.prod(model.observation_space.shape)),
        "action_low": [float(v) for v in np.asarray(space.low).ravel()],
        "action_high": [float(v) for v in np.asarray(space.high).ravel()],
    }
    norm_file = run_dir / NORMALIZATION_FILE
    if vecnormalize is not None and getattr(vecnormalize, "norm_obs", False):
        rms = vecnormalize.obs_rms
        stats = ObsNormalization(rms.mean, rms.var, vecnormalize.epsilon, vecnormalize.clip_obs).to_dict()
        stats["count"] = float(rms.count)
        norm_file.write_text(json.dumps(stats, indent=1) + "\n")
        entry["normalization"] = NORMALIZATION_FILE
    elif norm_file.exists():
        norm_file.unlink()  # stale statistics of an earlier run must not be picked up
    config_path = run_dir / CONFIG_FILE
    config = read_config(config_path) if config_path.exists() else {}
    config["policy_files"] = entry
    with config_path.open("w") as fh:
        yaml.safe_dump(config, fh, sort_keys=False)
    return entry
