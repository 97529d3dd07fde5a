"""Where the benchmark writes, and what it says when none of the requested policies exists."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pytest

from baselines import benchmark

REPO = Path(__file__).resolve().parents[2]


def _tracked_outputs() -> dict[Path, float]:
    return {p: p.stat().st_mtime for d in ("docs/benchmark", "docs/figures") for p in (REPO / d).glob("*")}


def test_default_output_is_runs_benchmark_never_docs(tmp_path: Path, monkeypatch):
    before = _tracked_outputs()
    monkeypatch.chdir(tmp_path)
    assert benchmark.main(["--suite", "tiny", "--seeds", "1", "--policy", "smc", "--no-lyapunov", "-q"]) == 0
    out = tmp_path / "runs" / "benchmark"
    with (out / "episodes.csv").open() as fh:
        assert [r["policy"] for r in csv.DictReader(fh)] == ["smc"]
    assert (out / "summary.md").exists() and (out / "spectra.json").exists()
    assert list((out / "figures").glob("benchmark-*.png"))  # figures go beside the tables by default
    assert _tracked_outputs() == before  # docs/benchmark and docs/figures untouched
    assert sorted(os.listdir(tmp_path)) == ["runs"]


def test_out_and_figures_are_where_told(tmp_path: Path):
    out, figs = tmp_path / "a" / "tables", tmp_path / "b"
    assert benchmark.main(["--suite", "tiny", "--seeds", "1", "--policy", "pid", "--no-lyapunov", "-q",
                           "--out", str(out), "--figures", str(figs)]) == 0
    assert (out / "summary.csv").exists() and list(figs.glob("benchmark-*.png"))
    assert not (out / "figures").exists()


def test_no_requested_policy_exists_says_so(tmp_path: Path, capsys):
    before = _tracked_outputs()
    with pytest.raises(SystemExit) as info:
        benchmark.main(["--suite", "tiny", "--seeds", "1", "--policy", "ppo-residual", "--policy", "ppo-direct",
                        "--trained", str(tmp_path / "empty"), "--out", str(tmp_path / "out")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "none of the requested policies exists" in err and "ppo-residual" in err and str(tmp_path) in err
    assert not (tmp_path / "out").exists()
    assert _tracked_outputs() == before


def test_model_folder_without_runs_is_named(tmp_path: Path, capsys):
    (tmp_path / "nothing").mkdir()
    with pytest.raises(SystemExit):
        benchmark.main(["--suite", "tiny", "--policy", "smc", "--model", f"x={tmp_path / 'nothing'}",
                        "--out", str(tmp_path / "out")])
    assert "--model x: no run (config.yml + policy.pt)" in capsys.readouterr().err


def test_write_csv_refuses_no_rows(tmp_path: Path):
    with pytest.raises(ValueError, match="no rows"):
        benchmark.write_csv(tmp_path / "x.csv", [])


def test_lyapunov_members_limits_the_spectra_to_the_first_members():
    """``lyapunov_members=1``: only a policy's first member gets the exponent; the episodes are the same."""
    import math

    from baselines.suite import suite
    from pneutele_gym.control import SMCPolicy

    two = benchmark.BenchPolicy("smc-twice", [("a", SMCPolicy()), ("b", SMCPolicy())], {"action_mode": "direct"})
    scen = suite("tiny")[:1]
    rows, _ = benchmark.run(scen, [two], [900000], 1, benchmark.LYAPUNOV_SETTINGS["tiny"], log=lambda s: None,
                            lyapunov_members=1)
    by_member = {r["member"]: r for r in rows}
    assert math.isfinite(by_member["a"][benchmark.LYAP]) and by_member["a"]["verdict"]
    assert math.isnan(by_member["b"][benchmark.LYAP]) and by_member["b"]["verdict"] == ""
    assert by_member["a"]["rms_error"] == by_member["b"]["rms_error"]  # the same deterministic episode


@pytest.mark.parametrize("bad", [["--lyapunov-members", "0"], ["--lyapunov-max-seconds", "-1"],
                                 ["--lyapunov-max-seconds", "nan"]])
def test_bad_lyapunov_budget_flags_are_usage_errors(tmp_path: Path, bad, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--suite", "tiny", "--out", str(tmp_path / "b"), *bad])
    assert exc.value.code == 2
    assert bad[0] in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
