"""The hyperparameter files are rl-zoo3's format: its loader reads them (when rl-zoo3 is installed), and their
rl-zoo3 entry holds only keys rl-zoo3 knows, in the forms it documents (always checked)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
import yaml

from agents.config import ALGOS, ENV_ID, PROJECT_SECTION, load_config, parse_kwargs_string

HYPERPARAMS = Path(__file__).resolve().parents[2] / "agents" / "hyperparams"
#: rl-zoo3's own keys of an entry (ExperimentManager._preprocess_hyperparams pops these; the rest goes to the
#: algorithm's constructor).
ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "policy_kwargs", "noise_type",
            "noise_std", "env_wrapper", "vec_env_wrapper", "callback", "frame_stack", "monitor_kwargs"}
#: The constructor arguments of the algorithms (what may remain after rl-zoo3 pops its keys).
ALGO_ARGS = {
    "ppo": {"learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
            "clip_range_vf", "normalize_advantage", "ent_coef", "vf_coef", "max_grad_norm", "use_sde",
            "sde_sample_freq", "target_kl"},
    "sac": {"learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma", "train_freq",
            "gradient_steps", "ent_coef", "target_update_interval", "target_entropy", "use_sde"},
    "td3": {"learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma", "train_freq",
            "gradient_steps", "policy_delay", "target_policy_noise", "target_noise_clip"},
}


def _table(algo: str) -> dict:
    return yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text())


@pytest.mark.parametrize("algo", ALGOS)
def test_the_zoo_entry_holds_only_keys_rl_zoo3_knows(algo):
    import stable_baselines3

    table = _table(algo)
    entry = table[ENV_ID]  # rl-zoo3 looks the entry up by the environment id
    unknown = set(entry) - ZOO_KEYS - ALGO_ARGS[algo]
    assert not unknown, f"{algo}.yml: keys rl-zoo3 would pass to {algo.upper()}(): {unknown}"
    cls = getattr(stable_baselines3, algo.upper())
    import inspect

    params = set(inspect.signature(cls.__init__).parameters)
    assert set(entry) - ZOO_KEYS <= params, set(entry) - ZOO_KEYS - params
    # the forms rl-zoo3 documents: policy_kwargs a "dict(...)" string with nn.<Module> activations, schedules
    # "lin_<x>", normalize a bool or mapping, env_kwargs a mapping naming the configuration
    kw = parse_kwargs_string(entry["policy_kwargs"])
    assert entry["policy_kwargs"].startswith("dict(") and "nn." in entry["policy_kwargs"]
    assert isinstance(kw["net_arch"], list)
    assert isinstance(entry["normalize"], (bool, dict))
    assert {"scenario", "action_mode"} <= set(entry["env_kwargs"])
    assert entry["callback"] == "agents.callbacks.ZeroInitCallback"
    for value in entry.values():
        if isinstance(value, str) and value.startswith("lin_"):
            float(value[4:])
    # the project's keys are in their own section, which rl-zoo3 never reads
    assert {"zero_init", "base"} <= set(table[PROJECT_SECTION][f"{ENV_ID}/mixed/residual"])


@pytest.mark.parametrize("algo", ALGOS)
def test_rl_zoo3s_loader_reads_the_files(algo, tmp_path):
    pytest.importorskip("rl_zoo3", reason="rl_zoo3 is not installed (not in the dev extra, see docs/learning.md)")
    from rl_zoo3.exp_manager import ExperimentManager

    import pneutele_gym  # noqa: F401  (registers the environment, as --gym-packages pneutele_gym does)

    em = ExperimentManager(argparse.Namespace(), algo, ENV_ID, str(tmp_path), config=str(HYPERPARAMS / f"{algo}.yml"),
                           verbose=0)
    hyperparams, _ = em.read_hyperparameters()
    hyperparams, _, callbacks, _ = em._preprocess_hyperparams(hyperparams)
    ours = load_config(algo, "mixed", "residual")
    assert em.n_timesteps == ours.n_timesteps and em.n_envs == ours.n_envs
    assert em.env_kwargs["scenario"] == "mixed" and em.env_kwargs["action_mode"] == "residual"
    assert [type(c).__name__ for c in callbacks] == ["ZeroInitCallback"]
    assert hyperparams["policy_kwargs"]["net_arch"] == ours.policy_kwargs["net_arch"]


def test_the_safe_reader_refuses_code():
    assert parse_kwargs_string("dict(net_arch=[8], activation_fn=th.nn.ReLU)") == {"net_arch": [8],
                                                                                  "activation_fn": "relu"}
    for bad in ("dict(x=__import__('os').system('true'))", "dict(x=open('f'))", "[1, 2]", "dict(x=1 + y)"):
        with pytest.raises(ValueError):
            parse_kwargs_string(bad)
