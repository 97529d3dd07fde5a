"""Robustness to model error: every policy's reward as the plant leaves the controller's (nominal) model.

    .venv/bin/python -m scripts.mismatch_sweep                                   # default sweep, runs/mismatch-sweep
    .venv/bin/python -m scripts.mismatch_sweep --points 3 --seconds 2 --seeds 1  # a small budget
    .venv/bin/python -m scripts.mismatch_sweep --policy smc-tuned --policy flagship --axis valve_gain

One plant parameter at a time (the others nominal), the controller's model and the observation's scaling nominal
throughout (``controller_params``), so the sweep measures model error alone:

* ``friction``: the LuGre parameters F_c, F_s, sigma_0, sigma_1 x0.5-2;
* ``valve_gain``: K_v x0.6-1.4;       * ``valve_tau``: tau x0.7-2;
* ``mass``: M x0.6-1.8;               * ``supply_pressure``: P_s 3.5-6 bar absolute (nominal 5).

Each point runs every policy member (:mod:`baselines.benchmark`'s policies: ``--policy``, default the paper's SMC,
the tuned classical baselines and the flagship) for ``--seeds`` evaluation seeds of one scenario, a 0.25 Hz
periodic motion of 5 cm into a 1 kN/m spring (the ``mismatch-heavy`` held-out scenario's operator and
environment), and records the mean reward over members and seeds with its 95 % Student-t interval
(:func:`baselines.score.mean_interval`). Writes ``sweep.csv`` (one row per axis, factor, policy) and
``sweep.png`` (one panel per axis, reward cost on a log scale against the factor) under ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines import benchmark
from baselines.score import mean_interval
from baselines.suite import HELD_OUT, mismatched_plant
from pneutele_gym import ENV_ID
from pneutele_gym.envs.metrics import EVAL_SEED_BASE, Trace, episode_metrics
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.params import PneumaticParams

NOMINAL = PneumaticParams()
#: axis -> (factor range, the mismatched_plant keyword)
AXES: dict[str, tuple[tuple[float, float], str]] = {
    "friction": ((0.5, 2.0), "lugre"),
    "valve_gain": ((0.6, 1.4), "K_v"),
    "valve_tau": ((0.7, 2.0), "tau"),
    "mass": ((0.6, 1.8), "M"),
    "supply_pressure": ((3.5e5 / NOMINAL.P_s, 6.0e5 / NOMINAL.P_s), "P_s"),
}
DEFAULT_POLICIES = ("smc", "smc-tuned", "bl-smc", "pid", "flagship")
SCENARIO = next(b for b in HELD_OUT if b.name == "mismatch-heavy").scenario


def factors(axis: str, points: int) -> list[float]:
    """``points`` factors spread evenly on a log scale over the axis's range, 1.0 (nominal) included."""
    (lo, hi), _ = AXES[axis]
    grid = set(np.exp(np.linspace(math.log(lo), math.log(hi), points)).round(6).tolist()) | {1.0}
    return sorted(grid)


def sweep_point(bp: benchmark.BenchPolicy, axis: str, factor: float, seeds: list[int], seconds: float
                ) -> dict[str, Any]:
    plant = mismatched_plant(**{AXES[axis][1]: factor})
    env = gym.make(ENV_ID, scenario=SCENARIO, episode_seconds=seconds,
                   **{**bp.env_kwargs, "params": plant, "controller_params": NOMINAL})
    rewards, rms = [], []
    try:
        for _, policy in bp.members:
            for seed in seeds:
                try:
                    m = episode_metrics(Trace.of(rollout(env, policy, seed=seed), env))
                except FloatingPointError as exc:  # an episode that left the physical range: said, not dropped
                    raise RuntimeError(f"{bp.name} on {axis} x{factor:g}, seed {seed}: {exc}") from exc
                rewards.append(m["mean_reward"])
                rms.append(m["rms_error"])
    finally:
        env.close()
    mean, lo, hi = mean_interval(rewards)
    return {"axis": axis, "factor": factor, "policy": bp.name, "n": len(rewards), "mean_reward": mean,
            "ci95_low": lo, "ci95_high": hi, "rms_error": float(np.mean(rms))}


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_names = list(dict.fromkeys(r["axis"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    fig, axes = plt.subplots(1, len(axes_names), figsize=(3.6 * len(axes_names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], axes_names, strict=True):
        for i, pol in enumerate(policies):
            mine = sorted((r for r in rows if r["axis"] == name and r["policy"] == pol), key=lambda r: r["factor"])
            f = [r["factor"] for r in mine]
            cost = [-r["mean_reward"] for r in mine]
            ax.plot(f, cost, marker="o", ms=3, color=f"C{i}", label=pol)
            lo = [-r["ci95_high"] for r in mine]
            hi = [-r["ci95_low"] for r in mine]
            if all(map(math.isfinite, lo + hi)):
                ax.fill_between(f, np.maximum(lo, 1e-12), hi, color=f"C{i}", alpha=0.15)
        ax.axvline(1.0, color="k", lw=0.6, ls=":")
        ax.set_yscale("log")
        costs = [-r["mean_reward"] for r in rows if r["axis"] == name and r["mean_reward"] < 0]
        if costs:  # the intervals' lower ends may reach 0 cost: keep the means in view
            ax.set_ylim(min(costs) / 10, max(costs) * 10)
        ax.set_xlabel(f"{name} (x nominal)")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("cost = -mean reward (log)")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("one plant parameter off the controller's nominal model; shaded: 95 % interval", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--axis", action="append", choices=sorted(AXES), default=None, help="default: all")
    ap.add_argument("--policy", action="append", choices=benchmark.POLICY_ORDER, default=None)
    ap.add_argument("--points", type=int, default=5, help="factors per axis (nominal added), default 5")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs") / "mismatch-sweep")
    args = ap.parse_args(argv)
    if args.points < 2 or args.seeds < 1 or not (args.seconds > 0 and math.isfinite(args.seconds)):
        ap.error("--points must be >= 2, --seeds >= 1 and --seconds > 0")
    import torch

    torch.set_num_threads(1)
    policies = [p for p in (benchmark.make_policy(n) for n in (args.policy or DEFAULT_POLICIES)) if p is not None]
    seeds = [EVAL_SEED_BASE + k for k in range(args.seeds)]
    rows = []
    t0 = time.perf_counter()
    for axis in args.axis or list(AXES):
        for f in factors(axis, args.points):
            for bp in policies:
                rows.append(sweep_point(bp, axis, f, seeds, args.seconds))
                r = rows[-1]
                print(f"{axis:>16} x{f:<7.4g} {bp.name:>10}: reward {r['mean_reward']:.5g} "
                      f"[{r['ci95_low']:.4g}, {r['ci95_high']:.4g}], RMS {r['rms_error']:.4f} mm "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "sweep.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, args.out / "sweep.png")
    print(f"{len(rows)} points in {time.perf_counter() - t0:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
