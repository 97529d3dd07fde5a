"""Calibration of the LE evaluator's standard errors over independent runs (prints a table, asserts nothing).

For each case, ``--runs`` independent fixed-horizon runs (random start on or near the attractor, random
initial tangent frame, a transient first) give one estimate per exponent each. The table compares the
spread of the estimates (sample standard deviation) with the median reported standard error: a calibrated
error has ``ratio = spread / median(stderr)`` near 1 (the target band is 0.7-1.4), and about 95 % of the
runs' ``ci95`` cover the reference value where one is known exactly.

    .venv/bin/python -m scripts.calibrate_stability                 # lozi, logistic, roessler 1000 s + 200 s, loop
    .venv/bin/python -m scripts.calibrate_stability lozi --runs 40        # one case
    .venv/bin/python -m scripts.calibrate_stability --write-docs          # also update docs/stability.md

Outputs: the table on stdout and ``runs/calibration/calibration.json`` (``--out`` to change); with
``--write-docs`` the markdown table replaces the block between the calibration markers of
docs/stability.md. The sampled closed loop joins as case ``smc-loop`` when
``pneutele_gym.stability.loop.closed_loop.calibration_run(seed, quick=False)`` or the sibling script
``scripts/calibrate_loop.py`` exists (see :func:`loop_case`); otherwise the table says that its row is not in
the run. Other cases are added through :func:`register_case`,
or by calling :func:`calibrate_case` with a function ``run_one(seed) -> LyapunovResult``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.flows import systems as S

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "stability.md"
BEGIN = "<!-- calibration table: begin (python -m scripts.calibrate_stability --write-docs) -->"
END = "<!-- calibration table: end -->"
BAND = (0.7, 1.4)


@dataclass
class Case:
    """A calibration case: ``run_one(seed)`` makes one fixed-horizon run from an independent start."""

    name: str
    run_one: Callable[[int], LyapunovResult]
    description: str
    reference: tuple[float | None, ...] = ()
    reference_source: str = ""
    labels: tuple[str, ...] = field(default_factory=tuple)


CASES: dict[str, Case] = {}


def register_case(case: Case) -> None:
    """Add a case (e.g. the sampled closed loop) to the table under ``case.name``."""
    CASES[case.name] = case


def _frame(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.standard_normal((n, k))


def lozi_run(seed: int, n_steps: int) -> LyapunovResult:
    """One Lozi-map run of the calibration from a start and a tangent frame drawn with ``seed``."""
    rng = np.random.default_rng(seed)
    x0 = np.array([0.1, 0.1]) + rng.uniform(-0.05, 0.05, 2)
    return lyapunov_spectrum_map(S.lozi, x0, n_steps, jacobian=S.lozi_jacobian, n_transient=2000,
                                 q0=_frame(rng, 2, 2), sequential=False, max_seconds=math.inf)


def _logistic(seed: int, n_steps: int) -> LyapunovResult:
    rng = np.random.default_rng(seed)
    x0 = np.array([rng.uniform(0.05, 0.95)])
    return lyapunov_spectrum_map(S.logistic4, x0, n_steps, jacobian=S.logistic4_jacobian, n_transient=100,
                                 sequential=False, max_seconds=math.inf)


def _roessler(seed: int, t_final: float) -> LyapunovResult:
    rng = np.random.default_rng(seed)
    x0 = np.array([1.0, 1.0, 1.0]) + rng.uniform(-2.0, 2.0, 3) * np.array([1.0, 1.0, 0.0])
    return lyapunov_spectrum(S.roessler, x0, t_final + 100.0, dt=0.01, jacobian=S.roessler_jacobian,
                             t_transient=100.0, q0=_frame(rng, 3, 3), sequential=False, max_seconds=math.inf)


def default_cases(quick: bool = False) -> None:
    """Register the built-in cases (horizons shortened with ``quick``)."""
    n_lozi = 20_000 if quick else 100_000
    n_log = 20_000 if quick else 100_000
    t_ro = 200.0 if quick else 1000.0
    register_case(Case(
        "lozi", lambda s: lozi_run(s, n_lozi), f"Lozi map a=1.7, b=0.5, {n_lozi} iterations",
        S.LOZI_SPECTRUM, "Sprott (2003), table A.1; the sum is ln 0.5 exactly",
        ("lambda_1", "lambda_2")))
    register_case(Case(
        "logistic", lambda s: _logistic(s, n_log), f"logistic map r=4, {n_log} iterations",
        (math.log(2.0),), "ln 2 exactly", ("lambda_1",)))
    register_case(Case(
        "roessler", lambda s: _roessler(s, t_ro), f"Roessler a=b=0.2, c=5.7, {t_ro:g} s after 100 s, dt=0.01",
        S.ROESSLER_SPECTRUM, "Sprott (2003), table A.1; lambda_2 = 0 exactly",
        ("lambda_1", "lambda_2", "lambda_3")))
    register_case(Case(
        "roessler-200", lambda s: _roessler(s, 200.0), "Roessler as above, 200 s after 100 s",
        S.ROESSLER_SPECTRUM, "Sprott (2003), table A.1; lambda_2 = 0 exactly",
        ("lambda_1", "lambda_2", "lambda_3")))


def loop_case(quick: bool = False) -> Case | None:
    """The sampled closed-loop case, if it is available (else ``None``: the table gets a labelled row).

    Either ``pneutele_gym.stability.loop.closed_loop.calibration_run(seed, quick=False) -> LyapunovResult`` (a
    fixed-horizon run of the paper-step SMC loop from an independent start, with an optional module string
    ``CALIBRATION_DESCRIPTION``), or the function ``smc_loop_run(seed, t_final, t_transient)`` of the sibling
    script ``scripts/calibrate_loop.py``.
    """
    from pneutele_gym.stability.loop import closed_loop

    run = getattr(closed_loop, "calibration_run", None)
    if callable(run):
        desc = str(getattr(closed_loop, "CALIBRATION_DESCRIPTION", "sampled closed loop, paper-step, SMC"))
        return Case("smc-loop", lambda s: run(s, quick=quick), desc, (), "no exact value", ())
    from scripts.calibrate_loop import smc_loop_run as loop_run

    t_tr, t_acc = (100.0, 50.0) if quick else (300.0, 200.0)
    return Case("smc-loop", lambda s: loop_run(s, t_final=t_tr + t_acc, t_transient=t_tr),
                f"paper-step SMC loop at 500 Hz, {t_acc:g} s after {t_tr:g} s (scripts/calibrate_loop.py)", (),
                "no exact value", ("lambda_1",))


def calibrate_case(case: Case, n_runs: int, seed0: int = 1000) -> dict[str, Any]:
    """Run ``n_runs`` independent runs of ``case`` and summarise the calibration per exponent."""
    est, se, cover, verdicts = [], [], [], []
    wall0 = time.perf_counter()
    walls = []
    for i in range(n_runs):
        t0 = time.perf_counter()
        res = case.run_one(seed0 + i)
        walls.append(time.perf_counter() - t0)
        est.append(res.exponents)
        verdicts.append(res.verdict)
        se.append(res.stderr)
        ref = np.array([np.nan if r is None else r for r in case.reference], dtype=float)
        if ref.size == res.exponents.size:
            cover.append((res.ci95[:, 0] <= ref) & (ref <= res.ci95[:, 1]))
    e = np.array(est)
    s = np.array(se)
    spread = e.std(axis=0, ddof=1)
    med = np.median(s, axis=0)
    mad = 1.4826 * np.median(np.abs(e - np.median(e, axis=0)), axis=0)
    rows = []
    for j in range(e.shape[1]):
        rows.append({
            "exponent": case.labels[j] if j < len(case.labels) else f"lambda_{j + 1}",
            "mean": float(e[:, j].mean()),
            "spread": float(spread[j]),
            "robust_spread": float(mad[j]),
            "median_stderr": float(med[j]),
            "ratio": float(spread[j] / med[j]) if med[j] > 0 else math.nan,
            "robust_ratio": float(mad[j] / med[j]) if med[j] > 0 else math.nan,
            "reference": case.reference[j] if j < len(case.reference) else None,
            "coverage": float(np.mean([c[j] for c in cover])) if cover else math.nan,
        })
    return {"case": case.name, "description": case.description, "reference_source": case.reference_source,
            "n_runs": n_runs, "rows": rows,
            "verdicts": {v: verdicts.count(v) for v in sorted(set(verdicts))},
            "wall_total": time.perf_counter() - wall0,
            "wall_per_run_median": float(np.median(walls)), "wall_first_run": float(walls[0])}


LOOP_PLACEHOLDER = ("| sampled closed loop, paper-step, SMC | - | - | - | - | not in this run (no loop case "
                    "available to the script; see the closed loop's own calibration) | - | - | - | - |")


def markdown(results: list[dict[str, Any]], command: str) -> str:
    """The calibration table as markdown."""
    lines = [f"Measured with `{command}` on {platform.machine()} ({platform.python_version()}); "
             f"target band for the ratio: {BAND[0]}-{BAND[1]}.", "",
             "| case | exponent | mean | spread (sd) | median stderr | ratio | robust ratio | ci95 covers ref. | "
             "wall/run | verdicts (default resolution) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for row in r["rows"]:
            ref = row["reference"]
            cov = "n/a" if ref is None or not math.isfinite(row["coverage"]) else f"{row['coverage']:.0%} ({ref:g})"
            lines.append(
                f"| {r['description']} ({r['n_runs']} runs) | {row['exponent']} | {row['mean']:.5g} | "
                f"{row['spread']:.3g} | {row['median_stderr']:.3g} | **{row['ratio']:.2f}** | "
                f"{row['robust_ratio']:.2f} | {cov} | {r['wall_per_run_median']:.2f} s | "
                f"{', '.join(f'{k} {n}' for k, n in r.get('verdicts', {}).items())} |")
    if not any(r["case"] == "smc-loop" for r in results):
        lines.append(LOOP_PLACEHOLDER)
    return "\n".join(lines)


def write_docs(text: str, path: Path = DOC) -> None:
    """Replace the block between the calibration markers of ``path`` with ``text``."""
    doc = path.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"{path} has no calibration markers ({BEGIN!r} ... {END!r})")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cases", nargs="*", help="cases to run (default: all registered)")
    p.add_argument("--runs", type=int, default=40, help="independent runs per case (default 40)")
    p.add_argument("--quick", action="store_true", help="shorter horizons (a smoke test)")
    p.add_argument("--out", default=str(ROOT / "runs" / "calibration" / "calibration.json"),
                   help="JSON output (default runs/calibration/calibration.json)")
    p.add_argument("--write-docs", action="store_true", help="write the table into docs/stability.md")
    args = p.parse_args(argv)
    if args.runs < 3:
        p.error("--runs must be at least 3")
    default_cases(args.quick)
    loop = loop_case(args.quick)
    if loop is not None:
        register_case(loop)
    names = args.cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        p.error(f"unknown case(s) {unknown}; known: {sorted(CASES)}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    results = []
    for name in names:
        r = calibrate_case(CASES[name], args.runs)
        results.append(r)
        for row in r["rows"]:
            flag = "" if BAND[0] <= row["ratio"] <= BAND[1] else "  (outside 0.7-1.4)"
            print(f"{name:>9} {row['exponent']:>9}: mean {row['mean']:.6g}, spread {row['spread']:.3g}, "
                  f"median stderr {row['median_stderr']:.3g}, ratio {row['ratio']:.2f} "
                  f"(robust {row['robust_ratio']:.2f}), coverage {row['coverage']:.2f}{flag}")
        print(f"{name:>9} verdicts: {r['verdicts']}")
        print(f"{name:>9} wall: {r['wall_total']:.1f} s for {r['n_runs']} runs "
              f"(first run {r['wall_first_run']:.1f} s incl. compilation)")
    command = "python -m scripts.calibrate_stability " + " ".join(sys.argv[1:] if argv is None else argv)
    out.write_text(json.dumps({"command": command, "results": results}, indent=2))
    print(f"json: {out}")
    if args.write_docs:
        write_docs(markdown(results, command.strip()))
        print(f"table written into {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
