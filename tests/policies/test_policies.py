"""The library's policy loader: the same actions as the genuine SB3 model + VecNormalize, shapes, bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from fixtures.sb3_runs import observations, sb3_run

from pneutele_gym.policies import (
    LoadedPolicy,
    PolicyFileError,
    TrustedSB3Policy,
    load_policy,
    read_normalization,
)

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "agents" / "trained").glob("*/seed*"))


def _assert_same_actions(reference, policy, obs: np.ndarray) -> None:
    ref_batch, _ = reference.predict(obs, deterministic=True)
    got_batch, state = policy.predict(obs, deterministic=True)
    assert state is None
    assert got_batch.shape == ref_batch.shape == (len(obs), 1) and got_batch.dtype == ref_batch.dtype
    np.testing.assert_allclose(got_batch, ref_batch, rtol=0, atol=1e-6)
    for o in obs[::25]:  # one observation at a time: the (1,)-shaped action SB3 returns
        ref, _ = reference.predict(o, deterministic=True)
        got, _ = policy.predict(o, deterministic=True)
        assert got.shape == ref.shape == (1,)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
    # the comparison is not trivial: actions vary and many lie strictly inside the action range
    inside = np.abs(ref_batch) < 0.999
    assert inside.mean() > 0.2 and np.std(ref_batch[inside]) > 0.05


@pytest.mark.parametrize("mode", ["residual", "direct"])
def test_ppo_actions_equal_the_sb3_model_with_vecnormalize(tmp_path: Path, mode: str):
    reference = sb3_run(tmp_path / "run", "ppo", mode, pickles=True, residual_scale=0.35 if mode == "residual"
                        else None)
    obs = observations(mode)
    assert len(obs) >= 300
    policy = load_policy(tmp_path / "run")
    assert isinstance(policy, LoadedPolicy) and not policy.trusted and policy.normalization is not None
    _assert_same_actions(reference, policy, obs)
    # and SB3's own loaders on the pickles it saved (the trusted path) agree too
    trusted = load_policy(tmp_path / "run", trusted=True)
    assert isinstance(trusted, TrustedSB3Policy)
    _assert_same_actions(trusted, policy, obs)
    # the caller learns how to build the env
    assert policy.action_mode == mode
    if mode == "residual":
        assert policy.residual_scale == 0.35
        assert policy.eval_env_kwargs() == {"action_mode": "residual", "residual_scale": 0.35}
    else:
        assert policy.eval_env_kwargs() == {"action_mode": "direct"}


def test_ppo_without_normalization(tmp_path: Path):
    reference = sb3_run(tmp_path / "run", "ppo", "direct", normalize=False)
    policy = load_policy(tmp_path / "run")
    assert policy.normalization is None
    _assert_same_actions(reference, policy, observations("direct"))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_actors_equal_the_sb3_model(tmp_path: Path, algo: str):
    reference = sb3_run(tmp_path / "run", algo, "direct", net_arch=[32, 32])
    policy = load_policy(tmp_path / "run")
    assert policy.algo == algo and policy.squash
    _assert_same_actions(reference, policy, observations("direct"))


def test_normalization_statistics_are_exact(tmp_path: Path):
    """JSON holds the float64 statistics exactly (repr round-trips), and npz is read as well."""
    reference = sb3_run(tmp_path / "run", "ppo", "residual")
    stats = read_normalization(tmp_path / "run" / "normalization.json")
    rms = reference.normalizer.obs_rms  # type: ignore[union-attr]
    assert np.array_equal(stats.mean, rms.mean) and np.array_equal(stats.var, rms.var)
    np.savez(tmp_path / "stats.npz", obs_mean=rms.mean, obs_var=rms.var, epsilon=1e-8, clip_obs=10.0)
    npz = read_normalization(tmp_path / "stats.npz")
    assert np.array_equal(npz.mean, rms.mean) and np.array_equal(npz.var, rms.var)


@pytest.mark.parametrize("run", SHIPPED, ids=[f"{p.parent.name}/{p.name}" for p in SHIPPED])
def test_shipped_runs_load_safely_and_hold_no_pickle(run: Path):
    assert not list(run.glob("*.pkl")) and not list(run.glob("*.zip")), "shipped runs are in the safe format only"
    policy = load_policy(run)
    algo = "ppo" if run.parent.name == "flagship" else run.parent.name.split("-")[0]  # <algo>-<mode>-<mix>
    assert policy.normalization is not None and policy.algo == algo
    assert policy.action_mode == ("direct" if "direct" in run.parent.name else "residual")
    obs = observations(policy.action_mode, n_episodes=1, steps=50)
    a, _ = policy.predict(obs)
    assert a.shape == (len(obs), 1) and np.all(np.abs(a) <= 1.0)


def test_shipped_runs_exist():
    names = {p.parent.name for p in SHIPPED}
    assert {"ppo-residual-mixed", "ppo-direct-mixed"} <= names


def test_predict_checks_its_input(tmp_path: Path):
    sb3_run(tmp_path / "run", "ppo", "residual")
    policy = load_policy(tmp_path / "run")
    obs = observations("residual", n_episodes=1, steps=3)
    with pytest.raises(ValueError, match=r"observation must have shape \(15,\) or \(B, 15\)"):
        policy.predict(np.zeros(14))
    with pytest.raises(ValueError, match="observation must have shape"):
        policy.predict(obs[None])
    with pytest.raises(ValueError, match="NaN or infinite"):
        policy.predict(np.full(15, np.nan))
    with pytest.raises(ValueError, match="real numeric"):
        policy.predict(np.array(["0.5"] * 15))
    with pytest.raises(ValueError, match="deterministic"):
        policy.predict(obs[0], deterministic=False)
    assert policy.predict(obs[0].astype(np.float64))[0].dtype == np.float32


# ---- files that must be refused with a message naming them ------------------------------------------------------

def test_config_that_is_a_list_is_refused_naming_the_file(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    (run / "config.yml").write_text("- algo: ppo\n- env_kwargs: {}\n")
    with pytest.raises(PolicyFileError, match=r"config\.yml: must hold a mapping.*list"):
        load_policy(run)


def test_other_algo_than_the_run_is_refused(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    with pytest.raises(PolicyFileError, match=r"algo 'sac' was asked for, but .*config\.yml says the model is 'ppo'"):
        load_policy(run, algo="sac")
    assert load_policy(run, algo="ppo").algo == "ppo"


def test_unsupported_algo_is_refused_naming_it(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    cfg["algo"] = "a2c"
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(PolicyFileError, match=r"algo 'a2c' is not supported"):
        load_policy(run)


@pytest.mark.parametrize("cut", [0, 100, 0.5, -10])
def test_truncated_weights_are_refused_naming_the_file(tmp_path: Path, cut):
    run = tmp_path / "run"
    sb3_run(run)
    raw = (run / "policy.pt").read_bytes()
    n = int(len(raw) * cut) if isinstance(cut, float) else cut if cut >= 0 else len(raw) + cut
    (run / "policy.pt").write_bytes(raw[:n])
    with pytest.raises(PolicyFileError, match=r"policy\.pt: not a readable torch weights file"):
        load_policy(run)


def test_truncated_sb3_zip_is_refused_naming_the_file(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run, "ppo", "direct", normalize=False, safe=False, pickles=True)
    load_policy(run)  # the weights entry of an intact model.zip is read without its pickled data
    raw = (run / "model.zip").read_bytes()
    (run / "model.zip").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PolicyFileError, match=r"model\.zip: not a readable stable-baselines3 archive"):
        load_policy(run)
    (run / "model.zip").write_bytes(raw[:100])
    with pytest.raises(PolicyFileError, match=r"model\.zip: not a readable stable-baselines3 archive"):
        load_policy(run)


def test_weights_of_another_architecture_are_refused(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    cfg["hyperparams"]["policy_kwargs"]["net_arch"] = [32, 32]
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(PolicyFileError, match=r"policy\.pt: weight shapes differ from the network config\.yml"):
        load_policy(run)


def test_weights_with_nan_are_refused(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    state = torch.load(run / "policy.pt", weights_only=True)
    state["action_net.bias"][:] = float("nan")
    torch.save(state, run / "policy.pt")
    with pytest.raises(PolicyFileError, match="NaN or infinite"):
        load_policy(run)


def test_missing_normalization_is_an_error_never_raw_observations(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    (run / "normalization.json").unlink()
    with pytest.raises(PolicyFileError, match=r"normalization\.json: missing, but .*config\.yml says the run "
                                              r"normalized its observations"):
        load_policy(run)


def test_stray_vecnormalize_pickle_is_not_ignored(tmp_path: Path):
    """A run whose config does not declare normalization but has VecNormalize statistics beside its weights."""
    run = tmp_path / "run"
    sb3_run(run, "ppo", "residual", safe=False, pickles=True)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    del cfg["hyperparams"]["normalize"]
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(PolicyFileError, match=r"vecnormalize\.pkl: VecNormalize statistics sit beside"):
        load_policy(run)


def test_corrupt_normalization_is_refused_naming_the_file(tmp_path: Path):
    run = tmp_path / "run"
    sb3_run(run)
    (run / "normalization.json").write_text('{"obs_mean": [0.0, 1.0], "obs_var": [1.0]}')
    with pytest.raises(PolicyFileError, match=r"normalization\.json: obs_mean and obs_var must be vectors"):
        load_policy(run)
    (run / "normalization.json").write_text('{"obs_mean": [0.0]')
    with pytest.raises(PolicyFileError, match=r"normalization\.json: not a readable normalization file"):
        load_policy(run)
    (run / "normalization.json").write_text(json.dumps({"obs_mean": [0.0] * 14, "obs_var": [1.0] * 14}))
    with pytest.raises(PolicyFileError, match=r"json: statistics of 14 observations, the weights take 15"):
        load_policy(run)
    (run / "normalization.json").write_text(json.dumps({"obs_mean": [0.0] * 15, "obs_var": [1.0] * 14 + [-1.0]}))
    with pytest.raises(PolicyFileError, match=r"normalization\.json: obs_mean must be finite and obs_var finite"):
        load_policy(run)


def test_folder_without_config_names_what_is_missing(tmp_path: Path):
    sb3_run(tmp_path / "runs" / "seed0")
    with pytest.raises(PolicyFileError, match=r"config\.yml: no such file.*holds the runs \['seed0'\]"):
        load_policy(tmp_path / "runs")
    with pytest.raises(PolicyFileError, match="no such file or folder"):
        load_policy(tmp_path / "nowhere")


# ---- the commands load through load_policy --------------------------------------------------------------------

def test_commands_refuse_another_algo_naming_the_flag(tmp_path: Path, capsys):
    from agents.evaluate import main as evaluate_main
    from pneutele_gym.stability import cli as stability_cli

    run = tmp_path / "run"
    sb3_run(run)
    with pytest.raises(SystemExit):
        evaluate_main(["--model", str(run), "--algo", "sac"])
    assert "--model: " in capsys.readouterr().err
    with pytest.raises(SystemExit, match=r"--policy: .*algo 'sac' was asked for.*'ppo'"):
        stability_cli.main(["closed-loop", "--policy", str(run), "--algo", "sac", "--out", ""])
    with pytest.raises(SystemExit, match=r"--action-mode direct contradicts the run's 'residual'"):
        stability_cli.main(["closed-loop", "--policy", str(run), "--action-mode", "direct", "--out", ""])


def test_stability_cli_scores_the_controller_evaluate_runs(tmp_path: Path, monkeypatch):
    """``pneutele stability closed-loop --policy RUN`` hands the evaluator the run's own env options and a policy
    whose actions are the genuine SB3 model's with its VecNormalize (what agents.evaluate runs)."""
    import pneutele_gym.stability.loop.closed_loop as closed_loop
    from pneutele_gym.stability import cli as stability_cli

    run = tmp_path / "run"
    reference = sb3_run(run, "ppo", "residual", residual_scale=0.35)
    seen = {}
    real = closed_loop.closed_loop_spectrum

    def spy(env, policy, **kwargs):
        seen["env"], seen["policy"] = env, policy
        return real(env, policy, **kwargs)

    monkeypatch.setattr(closed_loop, "closed_loop_spectrum", spy)
    assert stability_cli.main(["closed-loop", "--policy", str(run), "--scenario", "soft-spring", "--seconds", "0.05",
                               "-k", "1", "--out", ""]) == 0
    base = seen["env"].unwrapped
    assert base.action_mode == "residual" and base.residual_scale == 0.35
    obs = observations("residual", n_episodes=1)
    _assert_same_actions(reference, seen["policy"], obs)


def test_stability_cli_needs_neither_agents_nor_sb3(tmp_path: Path):
    """As the installed ``pneutele`` script would run: only the pneutele_gym package importable, no agents."""
    import os
    import subprocess
    import sys

    run = tmp_path / "run"
    sb3_run(run)
    site = tmp_path / "site"
    site.mkdir()
    (site / "pneutele_gym").symlink_to(REPO / "pneutele_gym")
    code = ("import sys; from pneutele_gym.cli import main; rc = main(['stability', 'closed-loop', '--policy', "
            f"{str(run)!r}, '--scenario', 'soft-spring', '--seconds', '0.02', '-k', '1', '--out', '']); "
            "assert 'agents' not in sys.modules and 'stable_baselines3' not in sys.modules, 'imported'; "
            "import importlib.util; assert importlib.util.find_spec('agents') is None, 'agents reachable'; "
            "sys.exit(rc)")
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Lyapunov spectrum" in out.stdout


@pytest.mark.parametrize(("entry", "value", "message"), [
    ("action_low", ["x"], "action_low/high must be finite vectors"),
    ("action_high", [float("inf")], "action_low/high must be finite vectors"),
    ("action_high", [-2.0], "action_low/high must be finite vectors"),
    ("observation_dim", 14, "weights take 15 inputs"),
])
def test_bad_policy_files_entry_is_named(tmp_path: Path, entry, value, message):
    run = tmp_path / "run"
    sb3_run(run)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    cfg["policy_files"][entry] = value
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(PolicyFileError, match=message):
        load_policy(run)
