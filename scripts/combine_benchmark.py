"""Combine the outputs of several ``baselines.benchmark`` runs (other policies, same suite and seeds) into one.

    .venv/bin/python scripts/combine_benchmark.py runs/benchA runs/benchB --out docs/benchmark --figures docs/figures

Each input folder holds a run's ``episodes.csv`` and ``spectra.json``. The episodes are put in the benchmark's
order (scenario, then policy as in ``baselines.benchmark.POLICY_ORDER``, member, seed), summarized with the
benchmark's own ``summarize`` and ``markdown`` and written as the benchmark writes them (``episodes.csv``,
``summary.csv``, ``summary.md``, ``spectra.json``). The plots are redrawn from the first evaluation seed's episode
of each policy's first member, run again (deterministic: the same episode the benchmark plots). A (policy,
member, scenario, seed) found in two inputs, or inputs with different seeds, are refused.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from baselines import benchmark  # noqa: E402
from baselines.suite import suite  # noqa: E402

TEXT = ("policy", "member", "scenario", "verdict")


def read_rows(folder: Path) -> list[dict[str, Any]]:
    path = folder / "episodes.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{folder}: no episodes.csv (not a benchmark output)")
    rows = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in TEXT:
                    row[k] = v
                elif k == "seed":
                    row[k] = int(v)
                else:
                    row[k] = float(v) if v not in ("", "nan") else math.nan
            rows.append(row)
    return rows


def combine(folders: list[Path], suite_name: str = "held-out") -> tuple[list[dict[str, Any]], list[Any]]:
    """The episodes of ``folders`` in the benchmark's order, and their spectra."""
    rows: list[dict[str, Any]] = []
    spectra: list[Any] = []
    seen: dict[tuple[str, str, str, int], Path] = {}
    seed_sets = []
    for folder in folders:
        own = read_rows(folder)
        seed_sets.append(sorted({r["seed"] for r in own}))
        for r in own:
            key = (r["policy"], r["member"], r["scenario"], r["seed"])
            if key in seen:
                raise ValueError(f"{key} is in both {seen[key]} and {folder}")
            seen[key] = folder
        rows += own
        spec = folder / "spectra.json"
        if spec.is_file():
            spectra += json.loads(spec.read_text())
    if any(s != seed_sets[0] for s in seed_sets):
        raise ValueError(f"the inputs ran different evaluation seeds: {seed_sets}")
    scen_order = {b.name: i for i, b in enumerate(suite(suite_name))}
    pol_order = {p: i for i, p in enumerate(benchmark.POLICY_ORDER)}
    rows.sort(key=lambda r: (scen_order.get(r["scenario"], len(scen_order)), pol_order.get(r["policy"], 99),
                             r["member"], r["seed"]))
    return rows, spectra


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", type=Path, help="benchmark output folders")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--figures", type=Path, default=None, help="folder of the plots (default: <out>/figures)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--suite", default="held-out", choices=("held-out", "tiny"))
    ap.add_argument("--lyapunov-members", type=int, default=None, help="as given to the benchmark runs")
    args = ap.parse_args(argv)
    try:
        rows, spectra = combine(args.inputs, args.suite)
    except (OSError, ValueError) as exc:
        ap.error(str(exc))
    args.out.mkdir(parents=True, exist_ok=True)
    scenarios = suite(args.suite)
    seeds = sorted({r["seed"] for r in rows})
    summary = benchmark.summarize(rows)
    benchmark.write_csv(args.out / "episodes.csv", rows)
    benchmark.write_csv(args.out / "summary.csv", summary)
    (args.out / "summary.md").write_text(benchmark.markdown(summary, scenarios, seeds, args.lyapunov_members))
    (args.out / "spectra.json").write_text(json.dumps(spectra, indent=1) + "\n")
    if not args.no_plots:
        import gymnasium as gym

        figures = args.figures if args.figures is not None else args.out / "figures"
        names = list(dict.fromkeys(r["policy"] for r in rows))
        policies = [p for p in (benchmark.make_policy(n) for n in names) if p is not None]
        for bs in scenarios:
            traces = {}
            for bp in policies:
                env = gym.make(benchmark.ENV_ID, scenario=bs.scenario, episode_seconds=bs.seconds,
                               **{**bp.env_kwargs, **bs.env_kwargs})
                traces[bp.name] = benchmark.rollout(bp.members[0][1], env, seed=seeds[0])
                env.close()
            benchmark.plot(traces, f"{bs.name}: {bs.held_out}", figures / f"benchmark-{bs.name}.png")
    print(f"{len(rows)} episodes of {len(args.inputs)} runs -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
