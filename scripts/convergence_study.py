"""Convergence study of the RK4 substep count (docs/numerics.md).

For every preset scenario: record the valve commands of a 10 s SMC episode, replay them open loop at
several substep counts, and compare with a reference of 1500 substeps per period (h = 1.33 us, over 100 x finer
than any count tested). Prints a table and the smallest count that keeps positions within 1e-6 m and pressures
within 10 Pa in every scenario. With ``--seeds`` the study runs on each seed's episode (the table is the first
seed's; a summary gives the worst errors over every seed and preset at each count, and the smallest count is the
one that meets the tolerances on all of them).

    python -m scripts.convergence_study [--seconds 10] [--seeds 0 1 2 3]
"""

from __future__ import annotations

import argparse

import numpy as np

from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS
from pneutele_gym.scenarios.presets import PRESETS
from pneutele_gym.stability.studies.convergence import REFERENCE_SUBSTEPS, convergence_rows

POS_TOL = 1e-6  # m
PRES_TOL = 10.0  # Pa


def observed_order(rows, field: str) -> float:
    """-slope of log(error) against log(substeps) over the counts >= 4 (the asymptotic range)."""
    pts = [(r.substeps, getattr(r, field)) for r in rows if r.substeps >= 4]
    n = np.log([p[0] for p in pts])
    e = np.log([p[1] for p in pts])
    return float(-np.polyfit(n, e, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--counts", type=int, nargs="+", default=[2, 3, 4, 5, 6, 8, 9, 10, 12, 15, 20])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = ap.parse_args()
    ok_counts = set(args.counts)
    worst: dict[int, list] = {n: [0.0, "", 0.0, ""] for n in args.counts}  # position, where; pressure, where
    print(f"reference: {REFERENCE_SUBSTEPS} substeps per 2 ms; episode {args.seconds} s; seed {args.seeds[0]}")
    print("| scenario | substeps | max position error [m] | max pressure error [Pa] |")
    print("|---|---|---|---|")
    orders = []
    for seed in args.seeds:
        for name in PRESETS:
            rows = convergence_rows(name, args.seconds, tuple(args.counts), seed=seed)
            for r in rows:
                pos_ok = r.max_position_error <= POS_TOL
                prs_ok = r.max_pressure_error <= PRES_TOL
                if not (pos_ok and prs_ok):
                    ok_counts.discard(r.substeps)
                w = worst[r.substeps]
                if r.max_position_error > w[0]:
                    w[0], w[1] = r.max_position_error, f"{name}, seed {seed}"
                if r.max_pressure_error > w[2]:
                    w[2], w[3] = r.max_pressure_error, f"{name}, seed {seed}"
                if seed == args.seeds[0]:
                    pos = f"{r.max_position_error:.2e}" + ("" if pos_ok else " (fails)")
                    prs = f"{r.max_pressure_error:.2e}" + ("" if prs_ok else " (fails)")
                    print(f"| {name} | {r.substeps} | {pos} | {prs} |", flush=True)
            if seed == args.seeds[0]:
                orders.append((name, observed_order(rows, "max_position_error"),
                               observed_order(rows, "max_pressure_error")))
    print("\nobserved order (least-squares slope of log error against log substeps, counts >= 4):")
    for name, p_pos, p_prs in orders:
        print(f"  {name}: positions {p_pos:.2f}, pressures {p_prs:.2f}")
    if len(args.seeds) > 1:
        print(f"\nworst over every preset, seeds {' '.join(map(str, args.seeds))}:")
        for n, (pos, where_pos, prs, where_prs) in worst.items():
            print(f"  {n} substeps: position {pos:.2e} m ({where_pos}), pressure {prs:.2e} Pa ({where_prs})")
    best = min(ok_counts) if ok_counts else None
    print(f"\nsmallest substep count meeting 1e-6 m / 10 Pa in every scenario: {best} (default: {DEFAULT_SUBSTEPS})")


if __name__ == "__main__":
    main()
