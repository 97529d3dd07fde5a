"""Tune the PID + feedforward baseline honestly: a staged grid search on training-distribution episodes.

    python -m baselines.tune_pid                 # writes baselines/pid_gains.yml (the shipped gains)
    python -m baselines.tune_pid --episodes 2 --seconds 1 --out /tmp/g.yml   # a quick look

Objective: the mean per-step reward of ``PneumaticTeleop-v0`` with its default weights (tracking error and
command changes, the objective the learned policies are trained on), over ``--episodes`` episodes of the
``mixed`` training preset (seeds ``TUNE_SEED_BASE``, ``TUNE_SEED_BASE + 1``, ...: draws of the training
distribution, never the benchmark's held-out suite). An episode that leaves the physical range scores -inf.

Stages (each grid is the product of its lists; later stages keep the best of the earlier ones):

1. k_p x k_d, with the physical feedforward k_v = 1.4 V s/m and k_i = 0;
2. k_v x k_i around the stage-1 optimum;
3. coordinate search: each gain in turn times {0.5, 0.7, 1.4, 2} (a zero gain tries small positive values),
   keeping any improvement, repeated until a round improves nothing (at most ``MAX_ROUNDS``), so that the
   winner does not sit on the edge of a grid.

The SMC reference is scored on the same episodes for comparison (``smc_objective``).

The grids, the objective of every point and the winner are written to the output YAML, so the tuning can be
checked and rerun.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import pneutele_gym  # noqa: F401  (registers PneumaticTeleop-v0)
from baselines.pid import GAINS_FILE, PIDGains, PIDPolicy

TUNE_SEED_BASE = 500  #: seeds of the tuning episodes (the mixed preset's draws)
STAGE1 = {"k_p": [10.0, 20.0, 40.0, 80.0, 160.0, 320.0], "k_d": [0.0, 0.5, 1.0, 2.0, 4.0, 8.0]}
STAGE2 = {"k_v": [0.0, 0.7, 1.4, 2.1, 2.8], "k_i": [0.0, 300.0, 1000.0, 3000.0]}
REFINE = (0.5, 0.7, 1.4, 2.0)
MAX_ROUNDS = 6


def objective(gains: PIDGains, episodes: int, seconds: float) -> float:
    """Mean reward per step of the PID with ``gains`` over the tuning episodes (-inf if the run fails)."""
    env = gym.make("PneumaticTeleop-v0", scenario="mixed", action_mode="direct", episode_seconds=seconds)
    policy = PIDPolicy(gains)
    total, n = 0.0, 0
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=TUNE_SEED_BASE + k)
            done = False
            while not done:
                action, _ = policy.predict(obs)
                obs, r, term, trunc, _ = env.step(action)
                total += float(r)
                n += 1
                done = term or trunc
    except FloatingPointError:
        return -np.inf
    finally:
        env.close()
    return total / n


def _grid(base: PIDGains, axes: dict[str, list[float]]) -> list[PIDGains]:
    names = list(axes)
    out = []
    for values in itertools.product(*(axes[n] for n in names)):
        d = base.to_dict()
        d.update(dict(zip(names, values, strict=True)))
        out.append(PIDGains(**d))
    return out


def _smc_objective(episodes: int, seconds: float) -> float:
    """The same objective for the SMC reference (for the record, not used in the search)."""
    from pneutele_gym.control import SMCPolicy

    env = gym.make("PneumaticTeleop-v0", scenario="mixed", action_mode="direct", episode_seconds=seconds)
    policy = SMCPolicy("direct")
    total, n = 0.0, 0
    for k in range(episodes):
        obs, _ = env.reset(seed=TUNE_SEED_BASE + k)
        done = False
        while not done:
            obs, r, term, trunc, _ = env.step(policy.predict(obs)[0])
            total += float(r)
            n += 1
            done = term or trunc
    return total / n


def tune(episodes: int = 8, seconds: float = 4.0, verbose: bool = True) -> dict[str, Any]:
    """Run the stages; returns the record written to ``pid_gains.yml``."""
    record: dict[str, Any] = {"objective": "mean per-step reward, default weights, mixed preset",
                              "episodes": episodes, "episode_seconds": seconds, "seeds_from": TUNE_SEED_BASE,
                              "stages": []}
    t0 = time.perf_counter()
    cache: dict[tuple[float, ...], float] = {}

    def score(g: PIDGains) -> float:
        key = tuple(round(v, 9) for v in g.to_dict().values())
        if key not in cache:
            cache[key] = objective(g, episodes, seconds)
        return cache[key]

    best = PIDGains(k_i=0.0)
    best_j = -np.inf
    for name, axes in (("1: k_p x k_d", STAGE1), ("2: k_v x k_i", STAGE2)):
        points = []
        for g in _grid(best, axes):
            j = score(g)
            points.append({**g.to_dict(), "objective": float(j)})
            if verbose:
                print(f"stage {name}: {g} -> {j:.5f}", flush=True)
            if j > best_j:
                best, best_j = g, j
        record["stages"].append({"stage": name, "grid": {k: list(map(float, v)) for k, v in axes.items()},
                                 "points": points, "best": best.to_dict(), "best_objective": float(best_j)})
    # 3: coordinate search, so that the winner is not an artefact of the grids' edges
    for rnd in range(1, MAX_ROUNDS + 1):
        points = []
        improved = False
        for gain in ("k_p", "k_d", "k_i", "k_v"):
            for f in REFINE:
                d = best.to_dict()
                d[gain] = d[gain] * f if d[gain] > 0 else (100.0 * f if gain == "k_i" else 0.1 * f)
                g = PIDGains(**d)
                j = score(g)
                points.append({**g.to_dict(), "objective": float(j)})
                if verbose:
                    print(f"stage 3.{rnd}: {g} -> {j:.5f}", flush=True)
                if j > best_j:
                    best, best_j, improved = g, j, True
        record["stages"].append({"stage": f"3.{rnd}: coordinate search x {list(REFINE)}", "points": points,
                                 "best": best.to_dict(), "best_objective": float(best_j)})
        if not improved:
            break
    record["gains"] = best.to_dict()
    record["best_objective"] = float(best_j)
    record["smc_objective"] = _smc_objective(episodes, seconds)
    record["evaluations"] = len(cache)
    record["wall_seconds"] = time.perf_counter() - t0
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.tune_pid", description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=4.0, help="episode length [s]")
    parser.add_argument("--out", type=Path, default=GAINS_FILE)
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    record = tune(args.episodes, args.seconds, verbose=not args.quiet)
    header = ("# PID + velocity feedforward gains, written by `python -m baselines.tune_pid"
              f" --episodes {args.episodes} --seconds {args.seconds:g}` (see baselines/tune_pid.py).\n")
    with args.out.open("w") as fh:
        fh.write(header)
        yaml.safe_dump({"gains": record.pop("gains"), **record}, fh, sort_keys=False)
    print(f"best {record['best_objective']:.5f} -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
