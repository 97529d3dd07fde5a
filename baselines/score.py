"""The benchmark's score: per held-out scenario and per policy, so that no single scenario carries it.

    python -m baselines.score                                   # from docs/benchmark/episodes.csv into runs/benchmark/
    python -m baselines.score --episodes runs/benchmark/episodes.csv
    python -m baselines.score --out docs/benchmark --figures docs/figures      # regenerate the shipped score

Computed from a benchmark's ``episodes.csv`` (one row per member, scenario and evaluation seed; no episode is
re-run). For every scenario and policy:

* the **mean reward** over its n = members x evaluation seeds episodes and its **95 % interval**, the Student-t
  interval mean +- t(0.975, n - 1) s / sqrt(n) (s the sample standard deviation; the episodes are treated as
  independent draws, although a learned policy's members and seeds are nested; n = 1 has no interval);
* the **ratio to the paper's SMC** and the **ratio to the best tuned classical baseline** (the best mean reward of
  ``smc-tuned``, ``bl-smc`` and ``pid`` on that scenario). Rewards are negative costs, so the ratios are defined so
  that better = larger: ``reference_reward / policy_reward`` (2.0: half the reference's cost; 0.5: twice it). A
  reward >= 0 has no such ratio and is refused;
* its **rank** by mean reward (1 = best; ties share the better rank);
* whether it **wins outside the intervals** (its interval's lower end above every other policy's upper end) and
  whether it **beats the best classical baseline outside the intervals** (for a classical baseline: the best of the
  other two).

The **suite score** weighs the scenarios alike: the geometric mean over scenarios of the ratio to the best classical
baseline (1.0: as good as the best classical baseline on average in log cost; a scenario whose rewards are 1000x
larger counts no more than any other), with a 95 % stratified percentile-bootstrap interval (episodes resampled
within each scenario and policy, as in Agarwal et al., "Deep reinforcement learning at the edge of the
statistical precipice", NeurIPS 2021; with 3-9 episodes per cell it is narrower than a calibrated interval would
be, and zero where the episodes do not vary), the same geometric mean of the ratios to the paper's SMC, and the
counts of scenarios won and of scenarios where the best classical baseline is beaten, both outside the intervals.

Outputs (``--out``, default ``runs/benchmark``): ``score.md`` and ``score.csv`` (one row per scenario and policy);
``--figures`` (default ``<out>/figures``): ``pareto-<scenario>.png`` (RMS error against chattering, one point per
policy and member, the mean over its evaluation seeds; the non-dominated points joined) and ``pareto.png`` (all
scenarios in one figure).
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

PAPER = "smc"
CLASSICAL = ("smc-tuned", "bl-smc", "pid")
REWARD = "mean_reward"
TEXT_COLUMNS = ("policy", "member", "scenario", "verdict")
DEFAULT_EPISODES = Path(__file__).resolve().parents[1] / "docs" / "benchmark" / "episodes.csv"
BOOTSTRAP = 2000

#: Two-sided 95 % quantiles of Student's t, t(0.975, df), for df = 1..30 (standard tables, e.g. NIST/SEMATECH
#: e-Handbook of Statistical Methods, table 1.3.6.7.2, to six decimals); beyond, the Cornish-Fisher expansion
#: around the normal quantile.
_T975 = (12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157, 2.228139,
         2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905, 2.109816, 2.100922, 2.093024, 2.085963,
         2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831, 2.048407, 2.045230, 2.042272)
_Z975 = 1.959963984540054


def t975(df: int) -> float:
    """Student's t quantile t(0.975, df) (the half-width factor of a two-sided 95 % interval)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return float(z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
                 + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def mean_interval(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its two-sided 95 % Student-t interval (NaN ends for a single value)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("no values")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"non-finite values: {x[~np.isfinite(x)].tolist()}")
    m = float(np.mean(x))
    if x.size == 1:
        return m, math.nan, math.nan
    half = t975(x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    return m, m - half, m + half


def ratio(reference: float, reward: float, what: str = "") -> float:
    """``reference / reward`` for negative rewards: > 1 when ``reward`` is better (a smaller cost)."""
    if not (reference < 0 and reward < 0):
        raise ValueError(f"reward ratios need negative rewards (costs){' (' + what + ')' if what else ''}: "
                         f"reference {reference!r}, reward {reward!r}")
    return reference / reward


def ranks(means: dict[str, float]) -> dict[str, int]:
    """Rank by mean reward, 1 = best (largest); equal means share the better rank."""
    order = sorted(means.values(), reverse=True)
    return {p: 1 + order.index(m) for p, m in means.items()}


def read_episodes(path: Path) -> list[dict[str, Any]]:
    """The rows of a benchmark's ``episodes.csv`` (numbers as floats, ``seed`` as int)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (a benchmark's episodes.csv)")
    rows = []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"policy", "member", "scenario", "seed", REWARD} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: not a benchmark episodes.csv, missing columns {sorted(missing)}")
        for r in reader:
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in TEXT_COLUMNS:
                    row[k] = v
                elif k == "seed":
                    row[k] = int(v)
                else:
                    row[k] = float(v) if v not in ("", "nan") else math.nan
            rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no episodes")
    return rows


@dataclass
class Cell:
    """One policy on one scenario."""

    scenario: str
    policy: str
    rewards: np.ndarray
    mean: float
    low: float
    high: float
    ratio_paper: float
    ratio_classical: float
    best_classical: str
    rank: int
    wins: bool  #: the interval lies above every other policy's
    beats_classical: bool  #: the interval lies above the best (other) classical baseline's
    rms_error: float
    chattering: float
    verdicts: str


def _above(low: float, high: float) -> bool:
    return math.isfinite(low) and math.isfinite(high) and low > high


def _best_classical(means: dict[str, float], exclude: str = "") -> str | None:
    present = [p for p in CLASSICAL if p in means and p != exclude]
    return max(present, key=lambda p: means[p]) if present else None


def score_cells(rows: Iterable[dict[str, Any]]) -> list[Cell]:
    """Every (scenario, policy) cell, scenarios and policies in the rows' order."""
    groups: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in rows:
        groups.setdefault(r["scenario"], {}).setdefault(r["policy"], []).append(r)
    cells: list[Cell] = []
    for scen, by_policy in groups.items():
        if PAPER not in by_policy:
            raise ValueError(f"scenario {scen!r}: the paper's SMC ({PAPER!r}) has no episodes")
        stats = {}
        for pol, rs in by_policy.items():
            rewards = np.array([r[REWARD] for r in rs], dtype=float)
            try:
                stats[pol] = (rewards, *mean_interval(rewards))
            except ValueError as exc:
                raise ValueError(f"scenario {scen!r}, policy {pol!r}: {exc}") from None
        means = {p: s[1] for p, s in stats.items()}
        rank = ranks(means)
        best = _best_classical(means)
        if best is None:
            raise ValueError(f"scenario {scen!r}: no tuned classical baseline ({', '.join(CLASSICAL)}) has episodes")
        for pol, (rewards, m, lo, hi) in stats.items():
            others = [stats[p] for p in stats if p != pol]
            rival = _best_classical(means, exclude=pol) if pol in CLASSICAL else best
            rs = by_policy[pol]
            verdicts = [str(r.get("verdict", "")) for r in rs if r.get("verdict") not in (None, "")]
            cells.append(Cell(
                scen, pol, rewards, m, lo, hi,
                ratio(means[PAPER], m, f"{scen}, {pol}"), ratio(means[best], m, f"{scen}, {pol}"), best, rank[pol],
                bool(others) and all(_above(lo, o[3]) for o in others),
                rival is not None and rival != pol and _above(lo, stats[rival][3]),
                float(np.nanmean([r.get("rms_error", math.nan) for r in rs])),
                float(np.nanmean([r.get("chattering", math.nan) for r in rs])),
                ", ".join(dict.fromkeys(verdicts)),
            ))
    return cells


def geometric_mean(values: Sequence[float]) -> float:
    x = np.asarray(values, dtype=float)
    if x.size == 0 or np.any(~(x > 0)):
        raise ValueError(f"a geometric mean needs positive values, got {x.tolist()}")
    return float(np.exp(np.mean(np.log(x))))


@dataclass
class SuiteScore:
    policy: str
    scenarios: int
    geo_classical: float
    geo_classical_low: float
    geo_classical_high: float
    geo_paper: float
    wins: int
    beats_classical: int
    mean_rank: float


def suite_scores(cells: list[Cell], bootstrap: int = BOOTSTRAP, seed: int = 0) -> list[SuiteScore]:
    """Per policy: the geometric means of its ratios (with the bootstrap interval of the one to the best
    classical baseline) and its counts, over the scenarios it ran (policies in the cells' order)."""
    scenarios = list(dict.fromkeys(c.scenario for c in cells))
    policies = list(dict.fromkeys(c.policy for c in cells))
    by = {(c.scenario, c.policy): c for c in cells}
    rng = np.random.default_rng(seed)
    # resampled means of every cell: boot[(scenario, policy)][b]
    boot = {k: np.mean(c.rewards[rng.integers(0, c.rewards.size, (bootstrap, c.rewards.size))], axis=1)
            for k, c in by.items()}
    out = []
    for pol in policies:
        mine = [by[(s, pol)] for s in scenarios if (s, pol) in by]
        logs = np.zeros(bootstrap)
        for c in mine:
            best_b = np.max(np.stack([boot[(c.scenario, p)] for p in CLASSICAL if (c.scenario, p) in by]), axis=0)
            logs += np.log(best_b / boot[(c.scenario, pol)])
        geo_b = np.exp(logs / len(mine))
        out.append(SuiteScore(
            pol, len(mine), geometric_mean([c.ratio_classical for c in mine]),
            float(np.percentile(geo_b, 2.5)), float(np.percentile(geo_b, 97.5)),
            geometric_mean([c.ratio_paper for c in mine]), sum(c.wins for c in mine),
            sum(c.beats_classical for c in mine), float(np.mean([c.rank for c in mine]))))
    return out


def _g(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    a = abs(x)
    if a >= 1000:
        return f"{x:,.0f}"
    if a >= 100:
        return f"{x:.1f}"
    return f"{x:.4g}"


def _ratio_s(x: float) -> str:
    return f"{x:,.0f}x" if x >= 1000 else f"{x:.3g}x"


def markdown(cells: list[Cell], suite: list[SuiteScore], source: str) -> str:
    scenarios = list(dict.fromkeys(c.scenario for c in cells))
    n_scen = len(scenarios)
    lines = [
        "# Benchmark score",
        "",
        f"Computed by `python -m baselines.score` from `{source}` (no episode re-run). Rewards are the environment's "
        "mean per-step reward (negative: a cost). Ratios are `reference reward / policy reward`, so **larger is "
        "better** (2x: half the reference's cost). Best classical = the best of the tuned `smc-tuned`, `bl-smc` "
        "and `pid` on each scenario. Intervals: 95 % Student-t over the n = members x evaluation seeds episodes. "
        "\"won\" = the policy's interval lies above every other policy's; \"> classical\" = above the best (other) "
        "classical baseline's. The stability verdicts are the benchmark's (the λ_max columns of its episodes: the "
        "members and seeds that got a spectrum), listed as found.",
        "",
        "## Suite score (every scenario weighted alike)",
        "",
        "| rank | policy | geometric mean of ratio to best classical [95 % bootstrap] | geometric mean of ratio to "
        "paper SMC | scenarios won outside intervals | scenarios > best classical outside intervals | mean rank |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, s in enumerate(sorted(suite, key=lambda s: -s.geo_classical), 1):
        lines.append(f"| {i} | {s.policy} | {s.geo_classical:.3g} [{s.geo_classical_low:.3g}, "
                     f"{s.geo_classical_high:.3g}] | {_ratio_s(s.geo_paper)} | {s.wins}/{s.scenarios} | "
                     f"{s.beats_classical}/{s.scenarios} | {s.mean_rank:.2f} |")
    if any(s.scenarios != n_scen for s in suite):
        lines.append("")
        lines.append(f"A policy that ran fewer than the {n_scen} scenarios is scored over those it ran.")
    lines += [
        "",
        "The bootstrap resamples the episodes within each scenario and policy (2000 resamples, stratified as in "
        "Agarwal et al., NeurIPS 2021); with 3-9 episodes per cell it is narrower than a calibrated interval would "
        "be, and it has no width where the episodes do not vary (a fixed controller on a deterministic scenario).",
        "",
        "## Per scenario",
    ]
    for scen in scenarios:
        mine = sorted((c for c in cells if c.scenario == scen), key=lambda c: (c.rank, c.policy))
        best = mine[0].best_classical
        lines += [
            "",
            f"### {scen}",
            "",
            f"Best classical baseline: `{best}`.",
            "",
            "| rank | policy | n | mean reward [95 % interval] | ratio to paper SMC | ratio to best classical | won | "
            "> classical | RMS e [mm] | chattering [V/s] | stability verdict |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in mine:
            ci = f"[{_g(c.low)}, {_g(c.high)}]" if math.isfinite(c.low) else "[no interval: n = 1]"
            lines.append(f"| {c.rank} | {c.policy} | {c.rewards.size} | {_g(c.mean)} {ci} | {_ratio_s(c.ratio_paper)} "
                         f"| {_ratio_s(c.ratio_classical)} | {'yes' if c.wins else ''} | "
                         f"{'yes' if c.beats_classical else ''} | {c.rms_error:.4g} | {c.chattering:.4g} | "
                         f"{c.verdicts or 'n/a'} |")
    return "\n".join(lines) + "\n"


def write_csv(path: Path, cells: list[Cell]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "policy", "n", "mean_reward", "ci95_low", "ci95_high", "ratio_to_paper_smc",
                    "ratio_to_best_classical", "best_classical", "rank", "won_outside_intervals",
                    "beats_best_classical_outside_intervals", "rms_error", "chattering", "verdicts"])
        for c in cells:
            w.writerow([c.scenario, c.policy, c.rewards.size, repr(c.mean), repr(c.low), repr(c.high),
                        repr(c.ratio_paper), repr(c.ratio_classical), c.best_classical, c.rank, int(c.wins),
                        int(c.beats_classical), repr(c.rms_error), repr(c.chattering), c.verdicts])


def pareto_points(rows: Iterable[dict[str, Any]], scenario: str) -> list[tuple[str, str, float, float]]:
    """(policy, member, RMS error, chattering) per policy member on ``scenario``, means over evaluation seeds."""
    acc: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for r in rows:
        if r["scenario"] == scenario:
            acc.setdefault((r["policy"], r["member"]), []).append((r["rms_error"], r["chattering"]))
    return [(p, m, float(np.mean([v[0] for v in vs])), float(np.mean([v[1] for v in vs])))
            for (p, m), vs in acc.items()]


def non_dominated(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates (smaller is better in each)."""
    keep = []
    for i, (a, b) in enumerate(points):
        if not any((c <= a and d <= b) and (c < a or d < b) for j, (c, d) in enumerate(points) if j != i):
            keep.append(i)
    return keep


def plot_pareto(rows: list[dict[str, Any]], figures: Path) -> list[Path]:
    """``pareto-<scenario>.png`` per scenario and ``pareto.png`` with all of them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    colors = {p: f"C{i % 10}" for i, p in enumerate(policies)}
    markers = {p: "os^Dv<>pPX*h"[i % 12] for i, p in enumerate(policies)}
    figures.mkdir(parents=True, exist_ok=True)

    def draw(ax: Any, scen: str) -> None:
        pts = [p for p in pareto_points(rows, scen) if p[2] > 0 and p[3] > 0 and all(map(math.isfinite, p[2:]))]
        for pol in policies:
            mine = [p for p in pts if p[0] == pol]
            if mine:
                ax.scatter([p[2] for p in mine], [p[3] for p in mine], color=colors[pol], marker=markers[pol],
                           s=28, label=pol, alpha=0.85)
        front = sorted((pts[i] for i in non_dominated([(p[2], p[3]) for p in pts])), key=lambda p: p[2])
        if front:
            ax.plot([p[2] for p in front], [p[3] for p in front], color="k", lw=0.8, ls="--", alpha=0.6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(scen, fontsize=9)
        ax.grid(alpha=0.3, which="both")

    paths = []
    for scen in scenarios:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        draw(ax, scen)
        ax.set_xlabel("RMS tracking error [mm]")
        ax.set_ylabel("chattering [V/s]")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = figures / f"pareto-{scen}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    cols = min(3, len(scenarios))
    nrows = math.ceil(len(scenarios) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.4 * nrows), squeeze=False)
    for ax, scen in zip(axes.flat, scenarios, strict=False):
        draw(ax, scen)
    for ax in list(axes.flat)[len(scenarios):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("RMS error [mm]")
    for ax in axes[:, 0]:
        ax.set_ylabel("chattering [V/s]")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 9), fontsize=8)
    fig.suptitle("RMS error against chattering, one point per policy member (mean over evaluation seeds); "
                 "dashed: non-dominated", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    path = figures / "pareto.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [*paths, path]


def write_score(rows: list[dict[str, Any]], out: Path, figures: Path | None, source: str) -> str:
    """Write ``score.md``, ``score.csv`` (and the Pareto figures unless ``figures`` is None); returns the Markdown."""
    cells = score_cells(rows)
    text = markdown(cells, suite_scores(cells), source)
    out.mkdir(parents=True, exist_ok=True)
    (out / "score.md").write_text(text)
    write_csv(out / "score.csv", cells)
    if figures is not None:
        plot_pareto(rows, figures)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.score", description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=Path, default=DEFAULT_EPISODES,
                        help="a benchmark's episodes.csv (default: the shipped docs/benchmark/episodes.csv)")
    parser.add_argument("--out", type=Path, default=Path("runs") / "benchmark",
                        help="folder of score.md and score.csv (default: runs/benchmark)")
    parser.add_argument("--figures", type=Path, default=None,
                        help="folder of the Pareto plots (default: <out>/figures)")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        rows = read_episodes(args.episodes)
        try:
            source = str(args.episodes.resolve().relative_to(Path.cwd().resolve()))
        except ValueError:
            source = str(args.episodes)
        text = write_score(rows, args.out, None if args.no_plots else (args.figures or args.out / "figures"),
                           source)
    except (OSError, ValueError) as exc:
        parser.error(f"--episodes {args.episodes}: {exc}")
    if not args.quiet:
        print(text)
    print(f"score of {len(rows)} episodes -> {args.out / 'score.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
