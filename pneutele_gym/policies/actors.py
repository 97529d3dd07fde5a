"""The deterministic actors of stable-baselines3's MLP policies as torch modules, with SB3's parameter names, so
that a saved ``policy.pt`` loads into them as it is."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from pneutele_gym.policies.files import ALGOS, PolicyFileError

#: ``policy_kwargs`` entries that do not change the deterministic actor network (or only its training).
_HARMLESS_POLICY_KWARGS = {"net_arch", "activation_fn", "log_std_init", "ortho_init", "optimizer_kwargs",
                           "optimizer_class", "n_critics", "share_features_extractor", "normalize_images"}
_DEFAULT_NET_ARCH = {"ppo": [64, 64], "sac": [256, 256], "td3": [400, 300]}
_DEFAULT_ACTIVATION = {"ppo": "tanh", "sac": "relu", "td3": "relu"}
_ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu")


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


def load_weights_into(module: nn.Module, state: dict[str, Any], label: str) -> None:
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

