"""The order of the sampled map: the 2 ms map's one-period (and multi-period) error against substeps (docs/numerics.md).

For each scenario: record the valve commands of an SMC episode (direct mode), replay them at
``--reference`` substeps per period (the reference map), then from every reference state integrate ``--periods``
periods at each substep count and compare with the reference state that many periods later. Prints, per scenario
and horizon, the largest error over the starts (positions, velocities, pressures) with the fitted order (slope of
log error against log substeps), the RK4 steps per period, and for the starts with the largest errors the
non-smooth points their periods contain (``--diagnose``). Writes ``order_study.json`` and ``order_study.png``
(log-log, with the fitted slopes) under ``--out``.

    .venv/bin/python -m scripts.order_study                       # paper-step, mixed, stiff-spring; 4 s each
    .venv/bin/python -m scripts.order_study --scenarios stiff-spring --seconds 10 --diagnose 20

``lyapunov``: the resolution study of lambda_1 (closed_loop_spectrum, 1000 s, k = 3, fixed horizon) of four loops
(paper SMC on paper-step, tuned SMC on stiff-spring, PID on human-force, the flagship on mixed) at substep counts
n and 4n; prints the table and the smallest n within ``--tol`` (0.02 1/s) of 4n. Results are appended to
``runs/order_study/lyapunov.jsonl`` and not recomputed when the script is run again.

    .venv/bin/python -m scripts.order_study lyapunov [--counts 3 4 6 8 12 16] [--loops ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

GROUPS = ("position", "velocity", "pressure")
UNITS = {"position": "m", "velocity": "m/s", "pressure": "Pa"}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["paper-step", "mixed", "stiff-spring"])
    ap.add_argument("--seconds", type=float, default=4.0, help="episode length [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--counts", type=int, nargs="+", default=[2, 3, 4, 6, 8, 12, 16, 24, 32])
    ap.add_argument("--fit-from", type=int, default=4, help="smallest count in the fitted slope")
    ap.add_argument("--periods", type=int, nargs="+", default=[1, 50], help="map horizons [periods]")
    ap.add_argument("--reference", type=int, default=None, help="substeps per period of the reference map")
    ap.add_argument("--skip", type=float, default=None,
                    help="take the reference states from the SMC closed loop itself (run at the reference count), "
                    "from this many seconds into the episode on, instead of replaying recorded commands")
    ap.add_argument("--diagnose", type=int, default=10, help="worst starts whose events are listed (1-period map)")
    ap.add_argument("--diagnose-count", type=int, default=8, help="substep count at which the worst are ranked")
    ap.add_argument("--out", type=Path, default=Path("runs/order_study"))
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--replot", type=Path, default=None, help="only redraw the plot of a written order_study.json")
    args = ap.parse_args(argv)
    if args.replot is not None:
        data = json.loads(args.replot.read_text())
        plot(data, args.replot.with_suffix(".png"))
        return data
    if any(n < 1 for n in args.counts) or any(p < 1 for p in args.periods):
        ap.error("--counts and --periods must be positive integers")
    if not args.seconds > 0:
        ap.error(f"--seconds must be positive, got {args.seconds}")

    from pneutele_gym.stability.studies.convergence import (
        ORDER_REFERENCE_SUBSTEPS,
        closed_loop_reference,
        fitted_order,
        map_errors,
        period_events,
        reference_trajectory,
    )

    ref_n = args.reference or ORDER_REFERENCE_SUBSTEPS
    counts = sorted(set(args.counts))
    fit_counts = [n for n in counts if n >= args.fit_from]
    out: dict = {"reference_substeps": ref_n, "seconds": args.seconds, "seed": args.seed, "counts": counts,
                 "skip": args.skip,
                 "fit_from": args.fit_from, "results": []}
    source = (f"SMC (direct) commands of a {args.seconds:g} s episode replayed" if args.skip is None else
              f"the SMC (direct) closed loop at the reference count, {args.skip:g} s to {args.skip + args.seconds:g} s")
    print(f"reference map: {ref_n} substeps per 2 ms; {source}; seed {args.seed}; slopes fitted over counts >= "
          f"{args.fit_from}")
    for name in args.scenarios:
        t0 = time.perf_counter()
        if args.skip is None:
            env, real, ref, cmds = reference_trajectory(name, args.seconds, args.seed, ref_n)
        else:
            env, real, ref, cmds = closed_loop_reference(name, args.seconds, args.skip, args.seed, ref_n)
        for periods in args.periods:
            t_start = 0.0 if args.skip is None else round(args.skip / env.dt) * env.dt
            rows, per_start = map_errors(env, real, ref, cmds, counts, periods, t_start)
            slopes = {g: fitted_order(fit_counts, [getattr(r, g) for r in rows if r.substeps in fit_counts])
                      for g in GROUPS}
            print(f"\n{name}, {periods}-period map ({periods * env.dt * 1e3:g} ms), "
                  f"{len(per_start[counts[0]])} starts")
            print("| substeps | position [m] | velocity [m/s] | pressure [Pa] | RK4 steps / period |")
            print("|---|---|---|---|---|")
            for r in rows:
                print(f"| {r.substeps} | {r.position:.2e} | {r.velocity:.2e} | {r.pressure:.2e} | "
                      f"{r.rk4_steps:.2f} |")
            print("fitted order: " + ", ".join(f"{g} {slopes[g]:.2f}" for g in GROUPS))
            entry = {"scenario": name, "periods": periods, "slopes": slopes,
                     "rows": [r.__dict__ for r in rows]}
            if periods == 1 and args.diagnose > 0:
                nd = args.diagnose_count if args.diagnose_count in per_start else counts[len(counts) // 2]
                comb = per_start[nd]
                order = comb.argsort()[::-1]
                tally: Counter[str] = Counter()
                worst = []
                for k in order[: args.diagnose]:
                    t_k = (k + (0 if args.skip is None else round(args.skip / env.dt))) * env.dt
                    ev = period_events(env, real, ref[k], float(cmds[k]), t_k)
                    tally.update(ev or {"none"})
                    worst.append({"period": int(k), "combined_error": float(comb[k]), "events": sorted(ev)})
                # how often each event occurs among all periods (sampled) and the error there
                print(f"worst {args.diagnose} one-period errors at {nd} substeps (combined, scaled by 1e-6 m, "
                      "1e-5 m/s, 10 Pa):")
                for w in worst:
                    print(f"  period {w['period']:5d}: {w['combined_error']:.2e}  {', '.join(w['events']) or '-'}")
                entry["worst"] = worst
                entry["diagnose_count"] = nd
            out["results"].append(entry)
        print(f"({name}: {time.perf_counter() - t0:.1f} s)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "order_study.json").write_text(json.dumps(out, indent=1))
    if not args.no_plot:
        plot(out, args.out / "order_study.png")
    print(f"\nwrote {args.out / 'order_study.json'}" + ("" if args.no_plot else f" and {args.out / 'order_study.png'}"))
    return out


def plot(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    periods = sorted({r["periods"] for r in out["results"]})
    fig, axes = plt.subplots(len(periods), len(GROUPS), figsize=(4.2 * len(GROUPS), 3.4 * len(periods)),
                             squeeze=False)
    for i, p in enumerate(periods):
        for j, g in enumerate(GROUPS):
            ax = axes[i][j]
            for res in (r for r in out["results"] if r["periods"] == p):
                n = [row["substeps"] for row in res["rows"]]
                e = [row[g] for row in res["rows"]]
                ax.loglog(n, e, "o-", label=f"{res['scenario']} (slope -{res['slopes'][g]:.2f})")
            n0 = out["counts"]
            first = next(r for r in out["results"] if r["periods"] == p)["rows"][0][g]
            ax.loglog(n0, [first * (n0[0] / m) ** 4 for m in n0], "k:", lw=0.8, label="slope -4")
            ax.set_xticks(n0)
            ax.set_xticklabels([str(m) for m in n0], fontsize=7)
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("RK4 substeps per 2 ms")
            ax.set_ylabel(f"max {g} error [{UNITS[g]}]")
            ax.set_title(f"{p}-period map, {g}", fontsize=9)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- the Lyapunov resolution study ------------------------------------------------------------------------------

LOOPS = {  # name -> (benchmark policy, scenario)
    "smc/paper-step": ("smc", "paper-step"),
    "smc-tuned/stiff-spring": ("smc-tuned", "stiff-spring"),
    "pid/human-force": ("pid", "human-force"),
    "flagship/mixed": ("flagship", "mixed"),
}


def lyapunov_run(loop: str, n: int, seconds: float) -> dict:
    """lambda_1..3 of ``loop`` (a key of :data:`LOOPS`) on an env made with ``substeps=n``, fixed horizon."""
    import gymnasium as gym

    import pneutele_gym  # noqa: F401  (registers the environment)
    from baselines.benchmark import make_policy
    from pneutele_gym.stability import closed_loop_spectrum

    name, scenario = LOOPS[loop]
    bp = make_policy(name)
    if bp is None:
        raise ValueError(f"no shipped model for {name!r}")
    _label, policy = bp.members[0]
    env = gym.make("PneumaticTeleop-v0", scenario=scenario, substeps=n, **bp.env_kwargs)
    t0 = time.perf_counter()
    res = closed_loop_spectrum(env, policy, t_final=seconds, sequential=False, k=3, max_seconds=float("inf"))
    wall = time.perf_counter() - t0
    env.close()
    ci = [[float(v) for v in row] for row in res.ci95]
    return {"loop": loop, "substeps": n, "member": _label, "exponents": [float(v) for v in res.exponents],
            "ci95": ci, "verdict": res.verdict, "wall_s": wall}


def lyapunov_study(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="lambda_1 of four loops at substep counts n and 4n "
                                 "(the smallest n that agrees with 4n within --tol)")
    ap.add_argument("--loops", nargs="+", default=list(LOOPS), choices=list(LOOPS), metavar="LOOP")
    ap.add_argument("--counts", type=int, nargs="+", default=[3, 4, 6, 8, 12, 16])
    ap.add_argument("--seconds", type=float, default=1000.0)
    ap.add_argument("--tol", type=float, default=0.02, help="agreement of lambda_1 at n and 4n [1/s]")
    ap.add_argument("--out", type=Path, default=Path("runs/order_study/lyapunov.jsonl"))
    args = ap.parse_args(argv)
    if any(n < 1 for n in args.counts) or not args.seconds > 0 or not args.tol > 0:
        ap.error("--counts must be positive integers, --seconds and --tol positive")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done: dict[tuple[str, int], dict] = {}
    if args.out.exists():  # resume: runs already written are not repeated
        for line in args.out.read_text().splitlines():
            r = json.loads(line)
            if r.get("seconds") == args.seconds:
                done[(r["loop"], r["substeps"])] = r
    needed = sorted({m for n in args.counts for m in (n, 4 * n)})
    for m in needed:  # the cheap counts of every loop first
        for loop in args.loops:
            if (loop, m) in done:
                continue
            r = lyapunov_run(loop, m, args.seconds)
            r["seconds"] = args.seconds
            done[(loop, m)] = r
            with args.out.open("a") as f:
                f.write(json.dumps(r) + "\n")
            print(f"{loop}, {m} substeps: lambda_1 {r['exponents'][0]:+.4f} ({r['ci95'][0][0]:+.4f}, "
                  f"{r['ci95'][0][1]:+.4f}) {r['verdict']} ({r['wall_s']:.0f} s)", flush=True)
    print(f"\n| loop | n | lambda_1(n) [1/s] | lambda_1(4n) [1/s] | difference | within {args.tol:g} |")
    print("|---|---|---|---|---|---|")
    smallest: dict[str, int | None] = {}
    for loop in args.loops:
        smallest[loop] = None
        for n in sorted(args.counts):
            a, b = done[(loop, n)], done[(loop, 4 * n)]
            d = a["exponents"][0] - b["exponents"][0]
            ok = abs(d) <= args.tol
            if ok and smallest[loop] is None:
                smallest[loop] = n
            print(f"| {loop} | {n} | {a['exponents'][0]:+.4f} {a['verdict']} | {b['exponents'][0]:+.4f} "
                  f"{b['verdict']} | {d:+.4f} | {'yes' if ok else 'no'} |")
    print("\nsmallest n whose lambda_1 agrees with 4n's within "
          f"{args.tol:g} 1/s: " + "; ".join(f"{k}: {v}" for k, v in smallest.items()))
    found = [v for v in smallest.values() if v is not None]
    if len(found) == len(smallest):
        which = "all four loops" if len(smallest) == len(LOOPS) else "the loops run (" + ", ".join(smallest) + ")"
        print(f"starting count for {which}: {max(found)}")
    else:
        print("no count among --counts agrees for every loop")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "lyapunov":
        lyapunov_study(sys.argv[2:])
    else:
        main()
