"""Residual learning on top of SMC: start the policy at exactly zero residual.

In ``action_mode="residual"`` the environment applies u = clip(u_SMC + residual_scale * 5 V * a, 0, 10 V). A
policy whose deterministic action is exactly 0 therefore *is* SMC, bit for bit (tests/agents/test_agents.py checks it).
:func:`zero_init_policy` makes a freshly built SB3 model such a policy: the last linear layer of its action head
gets zero weights and bias, so the mean action is 0 for every observation, and the exploration noise starts at
the configured standard deviation. Training then starts from the SMC closed loop and moves away from it only as
far as the returns reward. (:class:`agents.callbacks.ZeroInitCallback` does the same as a callback, for trainers that
build the model themselves.)

The hidden layers keep their random initialization: with a zero last layer, the gradient with respect to that
layer is nonzero (it is the hidden features times the advantage-weighted score), so learning proceeds normally.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn


def _zero_linear(layer: nn.Module, bias: float = 0.0) -> None:
    if not isinstance(layer, nn.Linear):
        raise TypeError(f"expected a torch.nn.Linear as last layer, got {type(layer).__name__}")
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.fill_(bias)


def _last_linear(module: nn.Module) -> nn.Linear:
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if not linears:
        raise TypeError(f"{type(module).__name__} has no linear layer")
    return linears[-1]


def zero_init_policy(model: Any, log_std_init: float | None = None) -> None:
    """Zero the last layer of ``model``'s action head, in place, so that its deterministic action is 0.

    Works for SB3's PPO/A2C (``action_net`` and the state-independent ``log_std``), SAC (``actor.mu``; the
    state-dependent ``actor.log_std`` layer gets zero weights and bias ``log_std_init``) and TD3/DDPG (the last
    linear layer of ``actor.mu`` before its tanh; the target actor is synchronized).

    Args:
        model: a stable-baselines3 model, freshly constructed (do not call it on a model being resumed).
        log_std_init: initial log standard deviation of the Gaussian policy (PPO, SAC); None keeps the
            value set by ``policy_kwargs`` (PPO) or -3 (SAC's layer bias). Ignored by TD3 (its exploration
            noise is the action noise).
    """
    policy = model.policy
    if hasattr(policy, "action_net"):  # on-policy actor-critic (PPO, A2C)
        _zero_linear(policy.action_net)
        if log_std_init is not None and isinstance(getattr(policy, "log_std", None), nn.Parameter):
            with torch.no_grad():
                policy.log_std.fill_(float(log_std_init))
        return
    actor = getattr(policy, "actor", None)
    if actor is None or not hasattr(actor, "mu"):
        raise TypeError(f"zero_init_policy does not know the policy class {type(policy).__name__}")
    _zero_linear(_last_linear(actor.mu))
    log_std = getattr(actor, "log_std", None)
    if isinstance(log_std, nn.Linear):  # SAC without gSDE
        _zero_linear(log_std, -3.0 if log_std_init is None else float(log_std_init))
    actor_target = getattr(policy, "actor_target", None)
    if actor_target is not None:  # TD3, DDPG
        actor_target.load_state_dict(actor.state_dict())


def initial_action_std(model: Any) -> float:
    """The exploration standard deviation of a freshly zero-initialized Gaussian policy (NaN if none)."""
    policy = model.policy
    log_std = getattr(policy, "log_std", None)
    if isinstance(log_std, nn.Parameter):
        return float(torch.exp(log_std).mean())
    actor = getattr(policy, "actor", None)
    layer = getattr(actor, "log_std", None)
    if isinstance(layer, nn.Linear):
        return float(torch.exp(layer.bias).mean())
    return math.nan
