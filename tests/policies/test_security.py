"""Opening a run folder runs no code from it: crafted pickles in vecnormalize.pkl, in model.zip's data and in place
of policy.pt stay inert through every entry that loads policies; ``trusted=True`` is the only way to reach them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from fixtures.sb3_runs import Payload, payload_bytes, plant_payload_in_zip, sb3_run

from agents.evaluate import main as evaluate_main
from baselines import benchmark
from pneutele_gym.policies import PolicyFileError, TrustedSB3Policy, convert_sb3_run, load_policy
from pneutele_gym.stability import cli as stability_cli


def _crafted(folder: Path, marker: Path, *, safe: bool) -> Path:
    """A genuine run whose SB3 pickles carry the payload (and, with ``safe``, its genuine safe files beside)."""
    sb3_run(folder, "ppo", "residual", safe=safe, pickles=True)
    (folder / "vecnormalize.pkl").write_bytes(payload_bytes(marker))
    plant_payload_in_zip(folder / "model.zip", marker)
    return folder


def test_the_payloads_are_live(tmp_path: Path):
    """Control: each crafted file does run its payload when unpickled, so the tests below can fail."""
    import pickle

    marker = tmp_path / "marker"
    pickle.loads(payload_bytes(marker))
    assert marker.exists()
    marker.unlink()
    run = _crafted(tmp_path / "run", marker, safe=False)
    (run / "vecnormalize.pkl").unlink()  # the zip's data alone
    with pytest.raises(Exception):  # noqa: B017  (the payload returns None where SB3 expects a space)
        load_policy(run, trusted=True)
    assert marker.exists()


def test_trusted_is_the_only_way_to_reach_the_vecnormalize_pickle(tmp_path: Path):
    marker = tmp_path / "marker"
    run = tmp_path / "run"
    sb3_run(run, "ppo", "residual", safe=False, pickles=True)
    (run / "vecnormalize.pkl").write_bytes(payload_bytes(marker))
    with pytest.raises(PolicyFileError, match=r"vecnormalize\.pkl is there, but it is a pickle"):
        load_policy(run)
    assert not marker.exists()
    with pytest.raises(PolicyFileError, match="does not hold VecNormalize"):
        load_policy(run, trusted=True)
    assert marker.exists()


@pytest.mark.parametrize("entry", ["folder", "model.zip", "policy.pt"])
def test_safe_loading_runs_nothing(tmp_path: Path, entry: str):
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", marker, safe=True)
    policy = load_policy(run if entry == "folder" else run / entry)
    assert not isinstance(policy, TrustedSB3Policy)
    policy.predict(torch.zeros(15).numpy())
    assert not marker.exists()


def test_pickle_folder_without_safe_files_is_refused_and_runs_nothing(tmp_path: Path):
    """The crafted folder of an attacker: config.yml, model.zip and vecnormalize.pkl only."""
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", marker, safe=False)
    for target in (run, run / "model.zip"):
        with pytest.raises(PolicyFileError, match=r"refusing to run on raw observations"):
            load_policy(target)
    assert not marker.exists()


def test_crafted_policy_pt_is_refused_and_runs_nothing(tmp_path: Path):
    marker = tmp_path / "marker"
    run = tmp_path / "run"
    sb3_run(run)
    torch.save({"action_net.weight": Payload(marker)}, run / "policy.pt")  # a torch file holding the payload
    with pytest.raises(PolicyFileError, match=r"policy\.pt: not a readable torch weights file"):
        load_policy(run)
    (run / "policy.pt").write_bytes(payload_bytes(marker))  # a bare pickle
    with pytest.raises(PolicyFileError, match=r"policy\.pt: not a readable torch weights file"):
        load_policy(run)
    assert not marker.exists()


def test_convert_requires_trusted(tmp_path: Path):
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", marker, safe=False)
    with pytest.raises(PermissionError, match="trusted=True"):
        convert_sb3_run(run, trusted=False)
    with pytest.raises(PermissionError):
        convert_sb3_run(run, trusted="yes")  # type: ignore[arg-type]
    assert not marker.exists()


def test_convert_of_a_trusted_run_gives_the_same_actions(tmp_path: Path):
    from fixtures.sb3_runs import observations

    run = tmp_path / "run"
    reference = sb3_run(run, "ppo", "residual", safe=False, pickles=True)
    convert_sb3_run(run, trusted=True)
    (run / "model.zip").unlink()
    (run / "vecnormalize.pkl").unlink()
    obs = observations("residual", n_episodes=1)
    a, _ = load_policy(run).predict(obs)
    b, _ = reference.predict(obs)
    assert (a == b).all()


# ---- every command that opens a run ------------------------------------------------------------------------------

def test_evaluate_runs_nothing(tmp_path: Path, capsys):
    marker = tmp_path / "marker"
    safe = _crafted(tmp_path / "safe", marker, safe=True)
    unsafe = _crafted(tmp_path / "unsafe", marker, safe=False)
    assert evaluate_main(["--model", str(safe), "--scenario", "soft-spring", "--episodes", "1",
                          "--episode-seconds", "0.05"]) == 0
    assert "rms_error" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        evaluate_main(["--model", str(unsafe), "--episodes", "1", "--episode-seconds", "0.05"])
    assert "--model:" in capsys.readouterr().err
    assert not marker.exists()


def test_benchmark_runs_nothing(tmp_path: Path, capsys):
    marker = tmp_path / "marker"
    safe = _crafted(tmp_path / "safe", marker, safe=True)
    unsafe = _crafted(tmp_path / "unsafe", marker, safe=False)
    common = ["--suite", "tiny", "--seeds", "1", "--policy", "smc", "--no-lyapunov", "--no-plots", "-q",
              "--out", str(tmp_path / "bench")]
    assert benchmark.main([*common, "--model", f"mine={safe}"]) == 0
    assert (tmp_path / "bench" / "episodes.csv").read_text().count("mine") == 1
    with pytest.raises(SystemExit):
        benchmark.main([*common, "--model", f"theirs={unsafe}"])
    assert "--model theirs:" in capsys.readouterr().err
    assert not marker.exists()


def test_stability_cli_runs_nothing(tmp_path: Path, capsys):
    marker = tmp_path / "marker"
    safe = _crafted(tmp_path / "safe", marker, safe=True)
    unsafe = _crafted(tmp_path / "unsafe", marker, safe=False)
    out = tmp_path / "le.json"
    assert stability_cli.main(["closed-loop", "--policy", str(safe), "--scenario", "soft-spring", "--seconds", "0.05",
                               "-k", "1", "--out", "", "--json", str(out)]) == 0
    assert "exponents" in json.loads(out.read_text())
    with pytest.raises(SystemExit, match="--policy: .*refusing to run on raw observations"):
        stability_cli.main(["closed-loop", "--policy", str(unsafe), "--seconds", "0.05", "--out", ""])
    assert not marker.exists()


def test_stability_map_runs_nothing(tmp_path: Path):
    from pneutele_gym.stability.studies.sweep import env_point

    marker = tmp_path / "marker"
    unsafe = _crafted(tmp_path / "unsafe", marker, safe=False)
    with pytest.raises(PolicyFileError):
        env_point(scenario="soft-spring", t_final=0.05, policy_path=str(unsafe))
    assert not marker.exists()


def test_map_cli_refuses_before_the_sweep_and_runs_nothing(tmp_path: Path, monkeypatch):
    from pneutele_gym import cli

    marker = tmp_path / "marker"
    unsafe = _crafted(tmp_path / "unsafe", marker, safe=False)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="--policy: .*refusing to run on raw observations"):
        cli.main(["map", "--policy", str(unsafe), "--x", "K_rb", "300", "--y", "stiffness", "1000"])
    assert not marker.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unsafe"]  # nothing written
