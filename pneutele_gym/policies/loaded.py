"""Policies loaded from a run folder: :func:`load_policy` (safe files) and its ``trusted=True`` path (SB3's pickles).

:func:`load_policy` reads a run folder (or one of its weight files) and returns a :class:`LoadedPolicy`: raw
observations of ``PneumaticTeleop-v0`` in, the frozen training normalization applied, the deterministic action out,
with the shapes and values stable-baselines3's own ``model.predict`` gives after ``VecNormalize.normalize_obs``. The
network is rebuilt from ``config.yml`` (:func:`pneutele_gym.policies.actors.build_actor`) and its weights are loaded
into it. stable-baselines3 is imported only on the ``trusted=True`` path.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pneutele_gym.policies.actors import build_actor, load_weights_into
from pneutele_gym.policies.files import (
    ALGOS,
    ObsNormalization,
    PolicyFileError,
    read_config,
    read_normalization,
    read_weights,
    save_policy,
)
from pneutele_gym.runs import (
    CONFIG_FILE,
    NORMALIZATION_FILE,
    SB3_MODEL_FILE,
    SB3_VECNORM_FILE,
    WEIGHTS_FILE,
    RunFolder,
)

#: The environment's default ``residual_scale`` (``PneumaticTeleopEnv``), for runs whose env_kwargs omit it.
DEFAULT_RESIDUAL_SCALE = 0.2


@dataclass(frozen=True, eq=False)
class ActorIO:
    """What an actor network reads and writes: its algorithm (``"ppo"``, ``"sac"``, ``"td3"``), whether its output
    is squashed by tanh (SAC's and TD3's actors) or clipped to the bounds (PPO's Gaussian mean), the action bounds
    and the length of the observation it takes."""

    algo: str
    squash: bool
    action_low: np.ndarray
    action_high: np.ndarray
    obs_dim: int


class LoadedPolicy:
    """A trained policy read from the safe files (see the module docstring).

    ``predict(observation, deterministic=True)`` takes a raw observation of shape ``(obs_dim,)`` or a batch
    ``(B, obs_dim)`` and returns ``(action, None)`` of shape ``(act_dim,)`` or ``(B, act_dim)``, float32.

    Attributes:
        name: a label for tables and plots (``config.yml``'s ``name`` or the folder's name).
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        env_kwargs: the ``gym.make`` options it was trained with (from ``config.yml``).
        normalization: the frozen observation statistics, or None if the run used raw observations.
        path: the folder (or file) it was loaded from.
    """

    trusted = False

    def __init__(self, actor: nn.Module | None, io: ActorIO, normalization: ObsNormalization | None,
                 env_kwargs: Mapping[str, Any], name: str, path: Path) -> None:
        self.actor = actor
        self.algo = io.algo
        self.squash = bool(io.squash)
        self.action_low = np.asarray(io.action_low, dtype=np.float32)
        self.action_high = np.asarray(io.action_high, dtype=np.float32)
        self.obs_dim = int(io.obs_dim)
        self.normalization = normalization
        self.env_kwargs = dict(env_kwargs)
        self.name = name
        self.path = path

    @property
    def action_mode(self) -> str:
        """``"residual"`` or ``"direct"``: the env's action mode the policy was trained in."""
        return str(self.env_kwargs.get("action_mode", "residual"))

    @property
    def residual_scale(self) -> float:
        """The env's ``residual_scale`` the policy was trained with (used in residual mode)."""
        return float(self.env_kwargs.get("residual_scale", DEFAULT_RESIDUAL_SCALE))

    def eval_env_kwargs(self) -> dict[str, Any]:
        """The ``gym.make`` options an evaluation env needs to apply this policy's actions as in training."""
        keep = ("action_mode", "residual_scale", "params", "gains", "substeps")
        out = {k: v for k, v in self.env_kwargs.items() if k in keep}
        out.setdefault("action_mode", self.action_mode)
        return out

    def _check(self, observation: Any) -> tuple[np.ndarray, bool]:
        obs = np.asarray(observation)
        if obs.dtype.kind not in "fiu" or obs.dtype == np.bool_:
            raise ValueError(f"observation must be a real numeric array, got dtype {obs.dtype}")
        if obs.shape == (self.obs_dim,):
            batched = False
        elif obs.ndim == 2 and obs.shape[1] == self.obs_dim:
            batched = True
        else:
            raise ValueError(f"observation must have shape ({self.obs_dim},) or (B, {self.obs_dim}), "
                             f"got {obs.shape}")
        obs = obs.astype(np.float32)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation holds NaN or infinite values")
        return obs, batched

    def normalize(self, observation: Any) -> np.ndarray:
        """The observation as the network sees it (float32; normalized if the run normalized)."""
        obs, _ = self._check(observation)
        return obs if self.normalization is None else self.normalization(obs)

    def reset(self) -> None:
        """Nothing to forget: the network is a function of the observation alone."""

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The deterministic action for a raw observation ``(obs_dim,)`` or a batch ``(B, obs_dim)``."""
        if not deterministic:
            raise ValueError("a loaded policy acts deterministically only (deterministic=True)")
        obs, batched = self._check(observation)
        net_in = obs if self.normalization is None else self.normalization(obs)
        if self.actor is None:
            raise RuntimeError("this policy has no network")
        with torch.no_grad():
            out = self.actor(torch.as_tensor(net_in.reshape(-1, self.obs_dim)))
        actions = out.cpu().numpy().reshape((-1, *self.action_low.shape))
        if self.squash:
            actions = self.action_low + (0.5 * (actions + 1.0) * (self.action_high - self.action_low))
        else:
            actions = np.clip(actions, self.action_low, self.action_high)
        if not batched:
            actions = actions.squeeze(axis=0)
        return actions, state

    def __repr__(self) -> str:
        return f"LoadedPolicy({self.name!r}, algo={self.algo!r}, action_mode={self.action_mode!r})"


class TrustedSB3Policy(LoadedPolicy):
    """An SB3 model and its ``VecNormalize`` loaded with pickle (``load_policy(..., trusted=True)``)."""

    trusted = True

    def __init__(self, model: Any, vecnormalize: Any, env_kwargs: Mapping[str, Any], algo: str, name: str,
                 path: Path) -> None:
        space = model.action_space
        io = ActorIO(algo, bool(model.policy.squash_output), space.low, space.high,
                     int(np.prod(model.observation_space.shape)))
        super().__init__(None, io, None, env_kwargs, name, path)
        self.model = model
        self.vecnormalize = vecnormalize
        if vecnormalize is not None and vecnormalize.norm_obs:
            rms = vecnormalize.obs_rms
            self.normalization = ObsNormalization(rms.mean, rms.var, vecnormalize.epsilon, vecnormalize.clip_obs,
                                                  source=f"{path} (VecNormalize)")

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnormalize is not None:
            obs = np.asarray(self.vecnormalize.normalize_obs(obs), dtype=np.float32)
        return self.model.predict(obs, state, episode_start, deterministic)



def _run_folder(path: Path) -> tuple[Path, Path | None]:
    """(folder holding config.yml, the weights file given or None for "the folder's own")."""
    try:
        run, given = RunFolder.locate(path)
    except FileNotFoundError as exc:
        raise PolicyFileError(str(exc)) from None
    return run.path, given


def _runs_hint(folder: Path) -> str:
    runs = sorted(p.parent.name for p in folder.glob(f"*/{CONFIG_FILE}"))
    return f" (it holds the runs {runs}: pass one of them)" if runs else ""


def _normalize_on(hyperparams: Mapping[str, Any], label: str) -> bool:
    norm = hyperparams.get("normalize", False)
    if norm is None or norm is False:
        return False
    if norm is True:
        return True
    if isinstance(norm, Mapping):
        return bool(norm.get("norm_obs", True))
    raise PolicyFileError(f"{label}: hyperparams.normalize must be true, false or a mapping, got {norm!r}")


def _mapping(value: Any, what: str, label: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise PolicyFileError(f"{label}: {what} must be a mapping, got {type(value).__name__}")
    return dict(value)


def load_policy(path: str | Path, *, trusted: bool = False, algo: str | None = None,
                name: str | None = None) -> LoadedPolicy:
    """A trained policy from a run folder or one of its weight files, without executing code from the files.

    Args:
        path: a run folder (holding ``config.yml`` and ``policy.pt``, plus ``normalization.json`` if the run
            normalized observations), a ``policy.pt`` inside one, or an SB3 ``model.zip`` / checkpoint
            ``checkpoints/<algo>_<n>_steps.zip`` (its weights are read from the zip's ``policy.pth`` entry with
            the weights-only unpickler; its pickled ``data`` entry is not read).
        trusted: load with stable-baselines3's own ``<Algo>.load`` and ``VecNormalize`` pickle instead.
            **Warning:** this unpickles ``model.zip``'s ``data`` and ``vecnormalize.pkl``, which runs any code a
            crafted file holds. Use it only on files you made yourself or otherwise trust, e.g. once, to convert a
            run with :func:`convert_sb3_run`.
        algo: the algorithm the caller expects; an error if ``config.yml`` names another one.
        name: a label (default: ``config.yml``'s ``name``, else the folder's name).

    Raises:
        PolicyFileError (a ``ValueError``) naming the file and what is wrong: no config.yml, a config.yml that is
        not a mapping, an algorithm other than ``algo`` or not supported, unreadable or mismatched weights, a
        missing normalization file while ``config.yml`` says normalize is on, ...
    """
    path = Path(path)
    folder, weights_path = _run_folder(path)
    config_path = folder / CONFIG_FILE
    if not config_path.exists():
        raise PolicyFileError(f"{config_path}: no such file; a run folder holds config.yml next to its weights"
                              + _runs_hint(folder))
    config = read_config(config_path)
    label = str(config_path)
    run_algo = config.get("algo")
    if run_algo is None:
        raise PolicyFileError(f"{label}: no 'algo' entry (one of {list(ALGOS)})")
    if not isinstance(run_algo, str):
        raise PolicyFileError(f"{label}: 'algo' must be a name, got {run_algo!r}")
    run_algo = run_algo.lower()
    if algo is not None and algo.lower() != run_algo:
        raise PolicyFileError(f"{path}: algo {algo!r} was asked for, but {label} says the model is {run_algo!r}")
    if run_algo not in ALGOS:
        raise PolicyFileError(f"{label}: algo {run_algo!r} is not supported (supported: {list(ALGOS)})")
    env_kwargs = _mapping(config.get("env_kwargs"), "env_kwargs", label)
    mode = env_kwargs.get("action_mode", "residual")
    if mode not in ("residual", "direct"):
        raise PolicyFileError(f"{label}: env_kwargs.action_mode must be 'residual' or 'direct', got {mode!r}")
    hyper = _mapping(config.get("hyperparams"), "hyperparams", label)
    label_name = name or str(config.get("name") or folder.name)
    if trusted:
        return _load_trusted(folder, weights_path, run_algo, env_kwargs, hyper, label_name)

    files = _mapping(config.get("policy_files"), "policy_files", label)
    if weights_path is None:
        weights_path = folder / str(files.get("weights", WEIGHTS_FILE))
        if not weights_path.exists():
            zipped = folder / SB3_MODEL_FILE
            if zipped.exists():
                weights_path = zipped
            else:
                raise PolicyFileError(f"{weights_path}: no such weights file" + _runs_hint(folder))
    state = read_weights(weights_path)
    policy_kwargs = _mapping(hyper.get("policy_kwargs"), "hyperparams.policy_kwargs", label)
    if policy_kwargs.get("use_sde"):
        raise PolicyFileError(f"{label}: policies with use_sde are not supported by the safe loader")
    first = {"ppo": "mlp_extractor.policy_net.0.weight", "sac": "actor.latent_pi.0.weight",
             "td3": "actor.mu.0.weight"}[run_algo]
    if first not in state:
        raise PolicyFileError(f"{weights_path}: no {first!r} entry: these are not the weights of a {run_algo} "
                              f"MLP policy as {label} says")
    obs_dim = int(state[first].shape[1])
    try:
        low = np.asarray(files.get("action_low", [-1.0]), dtype=np.float32)
        high = np.asarray(files.get("action_high", [1.0]), dtype=np.float32)
    except (TypeError, ValueError):
        low = high = np.zeros(0, np.float32)
    if (low.shape != high.shape or low.ndim != 1 or low.size == 0 or not np.all(np.isfinite(low))
            or not np.all(np.isfinite(high)) or not np.all(low < high)):
        raise PolicyFileError(f"{label}: policy_files.action_low/high must be finite vectors of one length with "
                              f"low < high, got {files.get('action_low')!r} and {files.get('action_high')!r}")
    if "observation_dim" in files and files["observation_dim"] != obs_dim:
        raise PolicyFileError(f"{weights_path}: weights take {obs_dim} inputs, {label} says "
                              f"observation_dim {files['observation_dim']!r}")
    actor = build_actor(run_algo, policy_kwargs, obs_dim, int(low.size), label)
    load_weights_into(actor, state, str(weights_path))

    normalization = None
    norm_name = files.get("normalization", NORMALIZATION_FILE)
    norm_path = folder / str(norm_name) if norm_name else None
    if _normalize_on(hyper, label):
        if weights_path.suffix == ".zip" and weights_path.name != SB3_MODEL_FILE:
            raise PolicyFileError(f"{weights_path}: a checkpoint's normalization statistics exist only as a pickle; "
                                  "load it with trusted=True if you trust the file, or evaluate the run's final "
                                  "policy.pt")
        if norm_path is None or not norm_path.exists():
            pickle_hint = (f" ({SB3_VECNORM_FILE} is there, but it is a pickle: read it only with trusted=True, "
                           "or convert the run with convert_sb3_run)") if (folder / SB3_VECNORM_FILE).exists() else ""
            raise PolicyFileError(f"{norm_path or folder}: missing, but {label} says the run normalized its "
                                  f"observations (hyperparams.normalize); refusing to run on raw observations"
                                  + pickle_hint)
        normalization = read_normalization(norm_path)
        if normalization.mean.size != obs_dim:
            raise PolicyFileError(f"{norm_path}: statistics of {normalization.mean.size} observations, the weights "
                                  f"take {obs_dim}")
    elif norm_path is not None and norm_path.exists() and "normalization" in files:
        raise PolicyFileError(f"{label}: names a normalization file {norm_path.name} but hyperparams.normalize "
                              "is off")
    elif (folder / SB3_VECNORM_FILE).exists():
        raise PolicyFileError(f"{folder / SB3_VECNORM_FILE}: VecNormalize statistics sit beside the weights, but "
                              f"{label} does not say the run normalized (hyperparams.normalize) and the file is a "
                              "pickle, read only with trusted=True; refusing to run on raw observations")
    return LoadedPolicy(actor, ActorIO(run_algo, run_algo != "ppo", low, high, obs_dim), normalization, env_kwargs,
                        label_name, path)


def _load_trusted(folder: Path, model_path: Path | None, algo: str, env_kwargs: dict[str, Any],
                  hyper: dict[str, Any], name: str) -> TrustedSB3Policy:
    """The pickle path of :func:`load_policy` (``trusted=True``): SB3's own loaders."""
    import pickle

    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    model_path = model_path or folder / SB3_MODEL_FILE
    if model_path.suffix != ".zip" or not model_path.exists():
        raise PolicyFileError(f"{model_path}: trusted=True loads an SB3 model.zip, and there is none")
    inference = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    model = getattr(sb3, algo.upper()).load(model_path, device="cpu", custom_objects=inference)
    vec_path = _vecnormalize_beside(model_path)
    vecnorm = None
    if vec_path is not None:
        with vec_path.open("rb") as fh:
            vecnorm = pickle.load(fh)  # noqa: S301  (trusted=True: the caller vouches for the file)
        if not isinstance(vecnorm, VecNormalize):
            raise PolicyFileError(f"{vec_path}: does not hold VecNormalize statistics ({type(vecnorm).__name__})")
        vecnorm.training = False
        vecnorm.norm_reward = False
    elif _normalize_on(hyper, str(folder / CONFIG_FILE)):
        raise PolicyFileError(f"{model_path.parent / SB3_VECNORM_FILE}: missing, but config.yml says the run "
                              "normalized its observations; refusing to run on raw observations")
    return TrustedSB3Policy(model, vecnorm, env_kwargs, algo, name, folder)


def _vecnormalize_beside(model_path: Path) -> Path | None:
    """``vecnormalize.pkl`` beside ``model.zip``; for a checkpoint ``<p>_<n>_steps.zip`` its own
    ``<p>_vecnormalize_<n>_steps.pkl``."""
    plain = model_path.parent / SB3_VECNORM_FILE
    stem = model_path.stem
    if model_path.name != SB3_MODEL_FILE and stem.endswith("_steps"):
        prefix, _, rest = stem[: -len("_steps")].rpartition("_")
        candidate = model_path.parent / f"{prefix}_vecnormalize_{rest}_steps.pkl"
        if candidate.exists():
            return candidate
    return plain if plain.exists() else None



def convert_sb3_run(path: str | Path, *, trusted: bool) -> Path:
    """Write the safe files beside a stable-baselines3 run's ``model.zip`` and ``vecnormalize.pkl``.

    This unpickles the SB3 files (it must, to read them), so it refuses unless ``trusted=True`` is passed
    explicitly: run it only on a run you trust. Afterwards :func:`load_policy` reads the run without pickle, and
    the pickle files can be deleted. Returns the run folder.
    """
    if trusted is not True:
        raise PermissionError("convert_sb3_run unpickles model.zip and vecnormalize.pkl: pass trusted=True "
                              "only for a run you trust")
    policy = load_policy(path, trusted=True)
    assert isinstance(policy, TrustedSB3Policy)
    folder = _run_folder(Path(path))[0]
    save_policy(folder, policy.model, policy.vecnormalize)
    return folder
