"""baselines.score on synthetic tables whose intervals, ratios, ranks and geometric means are known by hand."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np
import pytest

from baselines import score

REPO = Path(__file__).resolve().parents[2]


def _rows(table: dict[str, dict[str, list[float]]]) -> list[dict]:
    rows = []
    for scen, by_policy in table.items():
        for pol, rewards in by_policy.items():
            for k, r in enumerate(rewards):
                rows.append({"policy": pol, "member": f"m{k // 3}", "scenario": scen, "seed": 900000 + k % 3,
                             "mean_reward": r, "rms_error": 0.1 * (k + 1), "chattering": 10.0 * (k + 1),
                             "verdict": ""})
    return rows


def test_t_quantiles_are_students():
    stats = pytest.importorskip("scipy.stats")
    for df in (*range(1, 41), 60, 100, 1000):
        assert score.t975(df) == pytest.approx(float(stats.t.ppf(0.975, df)), rel=2e-5), df
    with pytest.raises(ValueError, match="degrees of freedom"):
        score.t975(0)


def test_mean_interval_by_hand():
    m, lo, hi = score.mean_interval([1.0, 2.0, 3.0])  # s = 1, n = 3: half-width t(0.975, 2) / sqrt(3)
    assert m == 2.0
    assert hi - m == pytest.approx(m - lo) == pytest.approx(4.3027 / math.sqrt(3), rel=1e-4)
    assert score.mean_interval([5.0, 5.0]) == (5.0, 5.0, 5.0)
    m, lo, hi = score.mean_interval([-3.0])
    assert m == -3.0 and math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ValueError, match="non-finite"):
        score.mean_interval([1.0, math.nan])


def test_ratio_is_larger_for_the_better_policy_and_refuses_non_costs():
    assert score.ratio(-1.0, -0.25) == 4.0  # a quarter of the reference's cost
    assert score.ratio(-1.0, -2.0) == 0.5
    with pytest.raises(ValueError, match="negative rewards"):
        score.ratio(-1.0, 0.0)


def test_ranks_share_ties():
    assert score.ranks({"a": -1.0, "b": -0.5, "c": -1.0, "d": -3.0}) == {"b": 1, "a": 2, "c": 2, "d": 4}


SYNTH = {
    # the learned policy: interval -0.2 +- t(0.975, 2) 0.01 / sqrt 3 = [-0.2248, -0.1752], above everyone's
    "A": {"smc": [-1.0] * 3, "smc-tuned": [-0.5] * 3, "bl-smc": [-0.4] * 3, "pid": [-2.0] * 3,
          "learned": [-0.19, -0.20, -0.21]},
    # the learned policy at twice the best classical cost; the tuned SMC's wide interval overlaps the BL-SMC's
    "B": {"smc": [-4.0] * 3, "smc-tuned": [-1.5, -0.5, -1.0], "bl-smc": [-1.1] * 3, "pid": [-3.0] * 3,
          "learned": [-2.0] * 3},
}


def test_cells_of_a_synthetic_table():
    cells = {(c.scenario, c.policy): c for c in score.score_cells(_rows(SYNTH))}
    a = cells[("A", "learned")]
    assert a.mean == pytest.approx(-0.2)
    assert a.high - a.mean == pytest.approx(4.3027 * 0.01 / math.sqrt(3), rel=1e-4)
    assert a.best_classical == "bl-smc"
    assert a.ratio_classical == pytest.approx(2.0) and a.ratio_paper == pytest.approx(5.0)
    assert a.rank == 1 and a.wins and a.beats_classical
    assert [cells[("A", p)].rank for p in ("bl-smc", "smc-tuned", "smc", "pid")] == [2, 3, 4, 5]
    assert cells[("A", "bl-smc")].beats_classical and not cells[("A", "bl-smc")].wins
    assert cells[("A", "smc-tuned")].ratio_classical == pytest.approx(0.8)
    b = cells[("B", "learned")]
    assert b.best_classical == "smc-tuned" and b.ratio_classical == pytest.approx(0.5)
    assert b.rank == 3 and not b.wins and not b.beats_classical
    # smc-tuned is best by its mean (-1.0 against -1.1) but its interval, -1 +- 1.242, does not clear bl-smc's
    assert cells[("B", "smc-tuned")].rank == 1 and not cells[("B", "smc-tuned")].beats_classical
    assert cells[("B", "bl-smc")].ratio_classical == pytest.approx(1.0 / 1.1)


def test_suite_score_is_the_geometric_mean_of_the_ratios():
    cells = score.score_cells(_rows(SYNTH))
    suite = {s.policy: s for s in score.suite_scores(cells, bootstrap=400)}
    learned = suite["learned"]
    assert learned.geo_classical == pytest.approx(math.sqrt(2.0 * 0.5))  # 2x on A, 0.5x on B: 1.0
    assert learned.geo_paper == pytest.approx(math.sqrt(5.0 * 2.0))
    assert learned.wins == 1 and learned.beats_classical == 1 and learned.mean_rank == 2.0
    assert learned.geo_classical_low <= learned.geo_classical <= learned.geo_classical_high
    pid = suite["pid"]
    assert pid.geo_classical == pytest.approx(math.sqrt(0.4 / 2.0 * 1.0 / 3.0))
    assert pid.geo_classical_low <= pid.geo_classical <= pid.geo_classical_high
    fixed = score.suite_scores(score.score_cells(_rows({"A": SYNTH["A"]})), bootstrap=50)
    pid_a = {s.policy: s for s in fixed}["pid"]  # every classical cell deterministic: the bootstrap has no width
    assert pid_a.geo_classical_low == pytest.approx(pid_a.geo_classical_high) == pytest.approx(0.2)
    # a scenario with costs a thousand times larger moves the suite score no more than any other
    big = {**SYNTH, "C": {p: [1000.0 * r for r in v] for p, v in SYNTH["A"].items()}}
    s3 = {s.policy: s for s in score.suite_scores(score.score_cells(_rows(big)), bootstrap=10)}
    assert s3["learned"].geo_classical == pytest.approx((2.0 * 0.5 * 2.0) ** (1 / 3))


def test_refusals_name_what_is_wrong():
    with pytest.raises(ValueError, match="paper's SMC"):
        score.score_cells(_rows({"A": {"pid": [-1.0]}}))
    with pytest.raises(ValueError, match="no tuned classical baseline"):
        score.score_cells(_rows({"A": {"smc": [-1.0], "x": [-2.0]}}))
    with pytest.raises(ValueError, match=r"A, x"):
        score.score_cells(_rows({"A": {"smc": [-1.0], "pid": [-1.0], "x": [0.5]}}))


def test_non_dominated_points():
    pts = [(1.0, 5.0), (2.0, 2.0), (3.0, 3.0), (5.0, 1.0), (1.0, 6.0)]
    assert score.non_dominated(pts) == [0, 1, 3]


def test_command_writes_under_runs_by_default(tmp_path: Path, monkeypatch):
    path = tmp_path / "episodes.csv"
    rows = _rows(SYNTH)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    monkeypatch.chdir(tmp_path)
    assert score.main(["--episodes", str(path), "-q"]) == 0
    out = tmp_path / "runs" / "benchmark"
    assert sorted(os.listdir(tmp_path)) == ["episodes.csv", "runs"]
    text = (out / "score.md").read_text()
    assert "| 1 | learned | 3 | -0.2 [-0.2248, -0.1752] | 5x | 2x | yes | yes |" in text
    with (out / "score.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 10
    assert {p.name for p in (out / "figures").iterdir()} == {"pareto-A.png", "pareto-B.png", "pareto.png"}


def test_command_refuses_a_file_that_is_not_a_benchmark(tmp_path: Path, capsys):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(SystemExit) as exc:
        score.main(["--episodes", str(bad), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "missing columns" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_shipped_score_agrees_with_the_shipped_summary():
    """The score's means are the benchmark summary's (the same episodes), and every cell has a rank."""
    rows = score.read_episodes(REPO / "docs" / "benchmark" / "episodes.csv")
    cells = score.score_cells(rows)
    with (REPO / "docs" / "benchmark" / "summary.csv").open() as fh:
        summary = {(r["scenario"], r["policy"]): float(r["mean_reward_mean"]) for r in csv.DictReader(fh)}
    assert len(cells) == len(summary)
    for c in cells:
        assert c.mean == pytest.approx(summary[(c.scenario, c.policy)], rel=1e-12)
        assert 1 <= c.rank <= 9 and np.isfinite(c.ratio_classical)
