"""Trained policies from files, without running any code stored in them.

:func:`load_policy` reads a training run folder (or one of its weight files) and returns a policy with the
``predict(obs, deterministic=True)`` interface of :class:`pneutele_gym.control.SMCPolicy`: raw observations of
``PneumaticTeleop-v0`` in, the frozen training normalization applied, the deterministic action out, with the
shapes and values stable-baselines3's own ``model.predict`` gives after ``VecNormalize.normalize_obs``.

A run folder in the safe format holds::

    config.yml           algorithm, env_kwargs (action mode, residual scale), hyperparameters (network
                         architecture, activation, normalize), and a ``policy_files`` entry naming the two below
    policy.pt            the policy network's weights: a torch state dict, read with ``torch.load(weights_only=True)``
    normalization.json   the observation statistics (mean, variance, epsilon, clip) as plain numbers, if the run
                         normalized its observations (an ``.npz`` of the same arrays is read too, without pickle)

Nothing in these files is executed: YAML is read with ``yaml.safe_load``, the weights with torch's weights-only
unpickler (tensors and plain containers only), the statistics with ``json`` or ``numpy.load(allow_pickle=False)``.
The network is rebuilt from ``config.yml`` (PPO's Gaussian MLP policy, SAC's and TD3's MLP actors) and its weights
are loaded into it.

stable-baselines3's own files are different: ``vecnormalize.pkl`` is a pickle and the ``data`` entry of a
``model.zip`` holds cloudpickled objects, and unpickling either runs whatever code a crafted file asks for. They are
read only with ``trusted=True`` (see :func:`load_policy`), and :func:`convert_sb3_run` turns a trusted SB3 run into
the safe format. Without ``trusted=True``, a ``model.zip`` is only ever opened as a zip archive to read its
``policy.pth`` weights entry with the weights-only unpickler; its ``data`` entry is never read.

Pure numpy and torch: this module imports stable-baselines3 only on the ``trusted=True`` path.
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
from torch import nn

from pneutele_gym.runs import CONFIG_FILE, NORMALIZATION_FILE, SB3_MODEL_FILE, SB3_VECNORM_FILE, WEIGHTS_FILE, RunFolder

FORMAT = "pneutele-policy-1"
ALGOS = ("ppo", "sac", "td3")
#: ``policy_kwargs`` entries that do not change the deterministic actor network (or only its training).
_HARMLESS_POLICY_KWARGS = {"net_arch", "activation_fn", "log_std_init", "ortho_init", "optimizer_kwargs",
                           "optimizer_class", "n_critics", "share_features_extractor", "normalize_images"}
_DEFAULT_NET_ARCH = {"ppo": [64, 64], "sac": [256, 256], "td3": [400, 300]}
_DEFAULT_ACTIVATION = {"ppo": "tanh", "sac": "relu", "td3": "relu"}
_ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu")
#: The environment's default ``residual_scale`` (``PneumaticTeleopEnv``), for runs whose env_kwargs omit it.
DEFAULT_RESIDUAL_SCALE = 0.2


class PolicyFileError(ValueError):
    """A policy file (or run folder) that cannot be loaded; the message names the file and what is wrong."""


# ----------------------------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------------------------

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


# ----------------------------------------------------------------------------------------------------------------
# Networks (the deterministic actors of SB3's MLP policies, with SB3's parameter names)
# ----------------------------------------------------------------------------------------------------------------

def _activation(name: Any, label: str) -> type[nn.Module]:
    table: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU,
                                         "leaky_relu": nn.LeakyReLU, "gelu": nn.GELU}
    if not isinstance(name, str) or name.lower() not in table:
        raise PolicyFileError(f"{label}: policy_kwargs.activation_fn must be one of {list(_ACTIVATIONS)}, "
                              f"got {name!r}")
    return table[name.lower()]


def _mlp(sizes: list[int], activation: type[nn.Module], out: int | None = None, squash: bool = False) -> nn.Sequential:
    """SB3's ``create_mlp``: Linear + activation per hidden layer, then an optional output layer (and tanh)."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), activation()]
    if out is not None:
        layers.append(nn.Linear(sizes[-1], out))
        if squash:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class _PPOActor(nn.Module):
    """PPO's ``MlpPolicy`` mean action: ``action_net(mlp_extractor.policy_net(obs))`` (SB3's keys)."""

    def __init__(self, sizes: list[int], activation: type[nn.Module], act_dim: int) -> None:
        super().__init__()
        self.mlp_extractor = nn.ModuleDict({"policy_net": _mlp(sizes, activation)})
        self.action_net = nn.Linear(sizes[-1], act_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.action_net(self.mlp_extractor["policy_net"](obs))


class _SACActor(nn.Module):
    """SAC's deterministic action: ``tanh(actor.mu(actor.latent_pi(obs)))`` (SB3's keys)."""

    def __init__(self, sizes: list[int], activation: type[nn.Module], act_dim: int) -> None:
        super().__init__()
        self.actor = nn.ModuleDict({"latent_pi": _mlp(sizes, activation), "mu": nn.Linear(sizes[-1], act_dim)})

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor["mu"](self.actor["latent_pi"](obs)))


class _TD3Actor(nn.Module):
    """TD3's action: ``actor.mu(obs)``, an MLP ending in tanh (SB3's keys)."""

    def __init__(self, sizes: list[int], activation: type[nn.Module], act_dim: int) -> None:
        super().__init__()
        self.actor = nn.ModuleDict({"mu": _mlp(sizes, activation, act_dim, squash=True)})

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor["mu"](obs)


_ACTORS: dict[str, type[nn.Module]] = {"ppo": _PPOActor, "sac": _SACActor, "td3": _TD3Actor}


def _actor_arch(algo: str, policy_kwargs: Mapping[str, Any], label: str) -> list[int]:
    arch = policy_kwargs.get("net_arch", _DEFAULT_NET_ARCH[algo])
    if isinstance(arch, Mapping):
        if "pi" not in arch:
            raise PolicyFileError(f"{label}: policy_kwargs.net_arch mapping needs a 'pi' entry, got {dict(arch)}")
        arch = arch["pi"]
    if not isinstance(arch, list | tuple) or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0
                                                      for n in arch):
        raise PolicyFileError(f"{label}: policy_kwargs.net_arch must be a list of positive layer sizes, "
                              f"got {arch!r}")
    return [int(n) for n in arch]


def build_actor(algo: str, policy_kwargs: Mapping[str, Any], obs_dim: int, act_dim: int,
                label: str = "policy_kwargs") -> nn.Module:
    """The deterministic actor of ``algo``'s SB3 ``MlpPolicy`` as a torch module whose ``state_dict`` keys are
    the SB3 policy's (``mlp_extractor.policy_net.*`` and ``action_net.*`` for PPO, ``actor.latent_pi.*`` and
    ``actor.mu.*`` for SAC, ``actor.mu.*`` for TD3); calling it gives the pre-clip (PPO) or squashed (SAC, TD3)
    action."""
    if algo not in _ACTORS:
        raise PolicyFileError(f"{label}: algo {algo!r} is not supported by the safe loader (supported: {ALGOS})")
    unknown = sorted(set(policy_kwargs) - _HARMLESS_POLICY_KWARGS)
    if unknown:
        raise PolicyFileError(f"{label}: policy_kwargs {unknown} are not supported by the safe loader "
                              f"(supported: {sorted(_HARMLESS_POLICY_KWARGS)})")
    arch = _actor_arch(algo, policy_kwargs, label)
    act = _activation(policy_kwargs.get("activation_fn", _DEFAULT_ACTIVATION[algo]), label)
    return _ACTORS[algo]([obs_dim, *arch], act, act_dim)


def _load_into(module: nn.Module, state: dict[str, Any], label: str) -> None:
    """Copy the entries of ``state`` that ``module`` needs (all of them, with matching shapes) into it."""
    wanted = module.state_dict()
    missing = [k for k in wanted if k not in state]
    if missing:
        raise PolicyFileError(f"{label}: the weights lack {missing[:4]}{' ...' if len(missing) > 4 else ''} "
                              "(a different algorithm or architecture than config.yml says?)")
    bad = [f"{k}: {tuple(state[k].shape)} (config.yml: {tuple(v.shape)})" for k, v in wanted.items()
           if tuple(state[k].shape) != tuple(v.shape)]
    if bad:
        raise PolicyFileError(f"{label}: weight shapes differ from the network config.yml describes: {bad[:3]}")
    if not all(bool(torch.isfinite(state[k]).all()) for k in wanted):
        raise PolicyFileError(f"{label}: the weights hold NaN or infinite values")
    module.load_state_dict({k: state[k].to(v.dtype) for k, v in wanted.items()}, strict=True)
    module.eval()


# ----------------------------------------------------------------------------------------------------------------
# The policy
# ----------------------------------------------------------------------------------------------------------------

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

    def __init__(self, actor: nn.Module | None, algo: str, squash: bool, action_low: np.ndarray,
                 action_high: np.ndarray,
                 obs_dim: int, normalization: ObsNormalization | None, env_kwargs: Mapping[str, Any],
                 name: str, path: Path) -> None:
        self.actor = actor
        self.algo = algo
        self.squash = squash
        self.action_low = np.asarray(action_low, dtype=np.float32)
        self.action_high = np.asarray(action_high, dtype=np.float32)
        self.obs_dim = int(obs_dim)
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
        super().__init__(None, algo, bool(model.policy.squash_output), space.low, space.high,
                         int(np.prod(model.observation_space.shape)), None, env_kwargs, name, path)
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
    _load_into(actor, state, str(weights_path))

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
    return LoadedPolicy(actor, run_algo, run_algo != "ppo", low, high, obs_dim, normalization, env_kwargs,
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


# ----------------------------------------------------------------------------------------------------------------
# Saving
# ----------------------------------------------------------------------------------------------------------------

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
