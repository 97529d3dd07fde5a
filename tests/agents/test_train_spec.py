"""A training run as data: the TrainSpec record (validation, YAML round trip, the CLI's flags), the RunFolder
layout (paths, collision-free creation, the root it never leaves) and ``train(spec)`` writing exactly that
layout, loadable by ``load_policy``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.config import Budget, TrainSpec, TrainSpecError, load_config, recorded_hyperparams
from agents.train import parse_spec, train
from pneutele_gym.control.bases import base_gains
from pneutele_gym.outputs import OutputPathError
from pneutele_gym.policies import load_policy
from pneutele_gym.runs import RUN_FILES, ExistingRunError, RunFolder

torch.set_num_threads(1)
# The tiny PPO run of tests/agents/test_agents.py: 2 sub-environments of 0.1 s episodes, 64-step rollouts.
TINY = {"n_timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
        "env_kwargs": {"episode_seconds": 0.1}, "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -2.3}}


def _spec(**options) -> TrainSpec:
    return TrainSpec.from_hyperparams("ppo", overrides=dict(TINY), progress_bar=False, **options)


# ---------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize("field, value", [
    ("algo", "a2c"), ("action_mode", "sideways"), ("seeds", (-1,)), ("seeds", ()), ("seeds", (0.5,)),
    ("save_every", 0), ("eval_every", -1), ("eval_episodes", 0), ("eval_seconds", math.nan),
    ("lyapunov_every", -3), ("lyapunov_scenario", "nope"), ("lyapunov_seconds", 0.0),
    ("lyapunov_max_seconds", math.inf), ("save_every", True)])
def test_a_bad_field_is_refused_naming_it(field, value):
    spec = _spec()
    with pytest.raises(TrainSpecError, match=f"TrainSpec.{field}") as exc:
        spec.replace(**{field: value})
    assert exc.value.field == field


def test_contradictions_and_unknown_fields_are_named():
    spec = _spec()
    with pytest.raises(TrainSpecError, match="run_dir") as exc:
        spec.replace(seeds=(0, 1), run_dir=Path("one-folder"))
    assert exc.value.field == "run_dir"
    with pytest.raises(TrainSpecError, match="init_from"):
        spec.replace(resume=Path("ckpt.zip"), init_from=Path("a-run"))
    with pytest.raises(TrainSpecError, match="'sav_every'"):
        spec.replace(sav_every=5)
    with pytest.raises(TrainSpecError, match="'sav_every'"):
        TrainSpec.from_dict({**spec.to_dict(), "sav_every": 5})
    with pytest.raises(TrainSpecError, match="TrainSpec.hyperparams is required"):
        TrainSpec.from_dict({"algo": "ppo"})
    with pytest.raises(ValueError, match="n_timesteps must be >= 1"):  # a hyperparameter: resolve's message
        spec.with_hyperparams({"n_timesteps": 0})
    with pytest.raises(ValueError, match="vec_env"):
        spec.with_hyperparams({"vec_env": "threads"})


def test_the_spec_is_frozen_and_reads_as_the_resolved_config():
    spec = _spec(seeds=(3,))
    with pytest.raises(AttributeError):
        spec.algo = "sac"  # type: ignore[misc]  # frozen: this assignment is the error tested
    cfg = load_config("ppo", overrides=dict(TINY))
    assert spec.budget == Budget(256, 2, "native")
    assert spec.env_kwargs == cfg.env_kwargs and spec.config.raw == cfg.raw and spec.base == "paper-smc"
    changed = spec.config
    changed.env_kwargs["scenario"] = "stiff-spring"  # a copy: the spec is unchanged
    assert spec.env_kwargs["scenario"] == "mixed"


# ---------------------------------------------------------------------------------------------- as data
def test_yaml_round_trip_gives_the_same_spec():
    spec = TrainSpec.from_hyperparams("sac", overrides={"n_timesteps": 600, "n_envs": 2}, seeds=(1, 2),
                                      log_folder=Path("elsewhere"), eval_every=300, lyapunov_every=600,
                                      lyapunov_scenario="soft-spring", command="python -m agents.train --algo sac")
    text = spec.to_yaml()
    back = TrainSpec.from_yaml(text)
    assert back == spec and back.to_yaml() == text
    assert back.config.raw == spec.config.raw and back.env_kwargs == spec.env_kwargs
    assert back.log_folder == Path("elsewhere") and back.seeds == (1, 2)
    with pytest.raises(TrainSpecError, match="mapping"):
        TrainSpec.from_yaml("- ppo\n")


def test_a_recorded_base_keeps_the_gains_the_run_started_with():
    spec = TrainSpec.from_hyperparams("ppo", overrides={**TINY, "base": "tuned-smc"})
    assert spec.base == "tuned-smc" and spec.env_kwargs["gains"] == base_gains("tuned-smc").to_dict()
    # what config.yml records, with gains that differ from today's tuned file (a run started before a retune)
    old_gains = {**spec.env_kwargs["gains"], "lam": 123.0}
    record = {"env_kwargs": {**spec.env_kwargs, "gains": old_gains}, "hyperparams": spec.hyperparams}
    again = TrainSpec(algo="ppo", hyperparams=recorded_hyperparams(record))
    assert again.base == "tuned-smc" and again.env_kwargs["gains"] == old_gains
    assert TrainSpec.from_yaml(again.to_yaml()).env_kwargs["gains"] == old_gains
    with pytest.raises(ValueError, match="not both"):  # a hyperparameter file gives one of the two
        load_config("ppo", overrides={"base": "tuned-smc", "env_kwargs": {"gains": old_gains}})


# ---------------------------------------------------------------------------------------------- the CLI
def test_the_flags_become_the_spec(tmp_path: Path):
    spec, args = parse_spec(["--algo", "sac", "--seed", "3", "4", "--base", "bl-smc", "--log-folder",
                             str(tmp_path / "runs"), "--eval-freq", "0", "--save-freq", "700", "--hyperparams",
                             "n_timesteps=600", "n_envs=2", "policy_kwargs={net_arch: [8]}", "--no-tensorboard"])
    assert (spec.algo, spec.seeds, spec.base, spec.budget) == ("sac", (3, 4), "bl-smc", Budget(600, 2, "native"))
    assert spec.env_kwargs["gains"] == base_gains("bl-smc").to_dict()
    entry = load_config("sac").policy_kwargs
    # a mapping merges into the entry's: the entry's other policy_kwargs stay
    assert spec.config.policy_kwargs == {**entry, "net_arch": [8]}
    assert (spec.eval_every, spec.save_every, spec.tensorboard, spec.progress_bar) == (0, 700, False, True)
    assert spec.log_folder == tmp_path / "runs" and spec.command.startswith("python -m agents.train --algo sac")
    assert args.threads == 1
    assert not (tmp_path / "runs").exists()  # reading the flags makes no folder


def test_a_bad_flag_is_a_usage_error_naming_the_flag(tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as exc:
        parse_spec(["--log-folder", str(tmp_path / "runs"), "--eval-seconds", "nan"])
    assert exc.value.code == 2 and "--eval-seconds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_spec(["--run-dir", str(tmp_path / "a"), "--seed", "1", "2"])
    assert "--run-dir" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "a").exists()


# ---------------------------------------------------------------------------------------------- the folder
def test_run_folder_names_every_file(tmp_path: Path):
    run = RunFolder(tmp_path / "r")
    assert [p.name for p in (run.config, run.weights, run.normalization, run.timing, run.checkpoints, run.tb)] == [
        "config.yml", "policy.pt", "normalization.json", "timing.json", "checkpoints", "tb"]
    assert run.checkpoint("sac", 600) == tmp_path / "r" / "checkpoints" / "sac_600_steps.zip"
    assert run.checkpoint_vecnormalize("sac", 600).name == "sac_vecnormalize_600_steps.pkl"
    assert run.checkpoint_replay_buffer("sac", 600).name == "sac_replay_buffer_600_steps.pkl"
    assert RunFolder.of_checkpoint(run.checkpoint("sac", 600)) == (
        run, run.checkpoint_vecnormalize("sac", 600), run.checkpoint_replay_buffer("sac", 600))
    with pytest.raises(ValueError, match="not a checkpoint"):
        RunFolder.of_checkpoint(run.weights)
    run.checkpoints.mkdir(parents=True)
    ckpt = run.checkpoint("ppo", 128)
    ckpt.write_bytes(b"")
    assert RunFolder.locate(ckpt) == (run, ckpt)  # a checkpoint's run is the folder above checkpoints/
    assert RunFolder.locate(run.path) == (run, None)
    with pytest.raises(FileNotFoundError):
        RunFolder.locate(run.weights)
    assert not run.holds_run() and run.existing_files() == ["checkpoints"]
    run.config.write_text("{}\n")
    run.weights.write_bytes(b"")
    (run.path / "notes.txt").write_text("mine")
    assert run.holds_run()
    run.clear()
    assert sorted(p.name for p in run.path.iterdir()) == ["notes.txt"]  # only the run's own files go


def test_fresh_folders_never_collide_and_stay_under_the_root(tmp_path: Path):
    root = tmp_path / "runs"
    first = RunFolder.fresh(root, "ppo", "mixed-residual", "seed0")
    assert first.path == root / "ppo" / "mixed-residual" / "seed0" and first.path.is_dir()
    assert RunFolder.fresh(root, "ppo", "mixed-residual", "seed0") == first  # empty: still free
    first.config.write_text("{}\n")
    second = RunFolder.fresh(root, "ppo", "mixed-residual", "seed0")
    second.timing.write_text("{}\n")
    third = RunFolder.fresh(root, "ppo", "mixed-residual", "seed0")
    assert [f.path.name for f in (first, second, third)] == ["seed0", "seed0-2", "seed0-3"]
    for parts in (("..", "escaped"), ("ppo", "..", "..", "escaped"), (str(tmp_path / "abs"),)):
        with pytest.raises(OutputPathError, match="outside"):
            RunFolder.fresh(root, *parts)
    assert not (tmp_path / "escaped").exists() and not (tmp_path / "abs").exists()
    with pytest.raises(ValueError, match="name parts"):
        RunFolder.fresh(root)


# ---------------------------------------------------------------------------------------------- train(spec)
@pytest.mark.heavy
def test_train_writes_exactly_the_run_folders_files_and_loads(tmp_path: Path):
    spec = _spec(seeds=(0,), log_folder=tmp_path / "runs", save_every=128)
    run = train(spec)
    assert run == RunFolder(tmp_path / "runs" / "ppo" / "mixed-residual" / "seed0")
    names = {p.name for p in run.path.iterdir()}
    assert names == {run.weights.name, run.normalization.name, run.config.name, run.timing.name,
                     run.checkpoints.name, run.tb.name}
    assert names <= set(RUN_FILES)
    assert {p.name for p in run.checkpoints.iterdir()} == {
        run.checkpoint(a, n).name for a, n in (("ppo", 128), ("ppo", 256))} | {
        run.checkpoint_vecnormalize(a, n).name for a, n in (("ppo", 128), ("ppo", 256))}
    assert any(run.tb.rglob("events.out.tfevents.*"))
    policy = load_policy(run.path)
    assert policy.algo == "ppo" and policy.normalization is not None
    obs = np.zeros((3, policy.obs_dim), dtype=np.float32)
    action, _ = policy.predict(obs)
    assert action.shape == (3, 1) and np.all(np.isfinite(action))
    # the same spec again: a new folder beside the first, which stays as it was
    before = run.weights.read_bytes()
    again = train(spec.replace(tensorboard=False))
    assert again.path == run.path.with_name("seed0-2") and run.weights.read_bytes() == before
    with pytest.raises(ExistingRunError):
        train(spec.replace(run_dir=run.path))
    with pytest.raises(TrainSpecError, match="seeds"):
        train(spec.replace(seeds=(0, 1)))
