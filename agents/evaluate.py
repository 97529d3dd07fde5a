"""Evaluate a saved model on ``PneumaticTeleop-v0`` and print the benchmark metrics per episode.

    python -m agents.evaluate --model agents/trained/ppo-residual-mixed/seed0
    python -m agents.evaluate --model runs/ppo/mixed-residual/seed0 --scenario stiff-spring --episodes 3 --smc

The run is loaded by :func:`pneutele_gym.policies.load_policy` (the weights ``policy.pt``, the observation
statistics ``normalization.json`` and ``config.yml``; nothing in them is executed) and run deterministically in
the action mode and residual scale it was trained with. ``--trusted`` loads stable-baselines3's own pickles instead
(a checkpoint ``checkpoints/<algo>_<n>_steps.zip`` with its VecNormalize ``.pkl``), which runs any code a crafted
file holds: only for files you made yourself. Episodes are reset with
seeds ``--seed``, ``--seed + 1``, ...; the default seed base is the benchmark's evaluation base, disjoint from
every training seed (:data:`pneutele_gym.envs.metrics.EVAL_SEED_BASE`). The metrics are
:mod:`pneutele_gym.envs.metrics`'. ``--smc`` adds the SMC reference on the same episodes for comparison.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.metrics import EVAL_SEED_BASE, METRICS, evaluate
from pneutele_gym.policies import PolicyFileError, load_policy


def format_rows(name: str, rows: list[dict[str, float]], seeds: list[int]) -> str:
    """A plain-text table of per-episode metrics plus mean and standard deviation."""
    names = [m[0] for m in METRICS]
    head = f"{'policy':<22}{'seed':>8}" + "".join(f"{n + ' [' + u + ']':>22}" for n, u, _ in METRICS)
    lines = [head]
    for s, r in zip(seeds, rows, strict=True):
        lines.append(f"{name:<22}{s:>8}" + "".join(f"{r[n]:>22.4g}" for n in names))
    mean = {n: float(np.mean([r[n] for r in rows])) for n in names}
    std = {n: float(np.std([r[n] for r in rows])) for n in names}
    lines.append(f"{name:<22}{'mean':>8}" + "".join(f"{mean[n]:>22.4g}" for n in names))
    lines.append(f"{name:<22}{'std':>8}" + "".join(f"{std[n]:>22.4g}" for n in names))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, required=True, help="a run directory (or its policy.pt)")
    parser.add_argument("--algo", default=None, help="expected algorithm (checked against config.yml)")
    parser.add_argument("--trusted", action="store_true",
                        help="load SB3's pickles (model.zip / checkpoints): runs code in them; only your own files")
    parser.add_argument("--scenario", default="mixed", help="preset name (default: mixed)")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE, help="seed of the first episode")
    parser.add_argument("--episode-seconds", type=float, default=10.0)
    parser.add_argument("--smc", action="store_true", help="also run the SMC reference on the same episodes")
    args = parser.parse_args(argv)
    from pneutele_gym.envs.config import EPISODE_SECONDS_MAX
    from pneutele_gym.scenarios import PRESETS

    if args.episodes < 1:
        parser.error(f"argument --episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        parser.error(f"argument --seed: must be >= 0, got {args.seed}")
    if not (math.isfinite(args.episode_seconds) and 0.0 < args.episode_seconds <= EPISODE_SECONDS_MAX):
        parser.error(f"argument --episode-seconds: must be a finite number in (0, {EPISODE_SECONDS_MAX:g}] s, "
                     f"got {args.episode_seconds!r}")
    if args.scenario not in PRESETS:
        parser.error(f"argument --scenario: unknown scenario {args.scenario!r}; known: {', '.join(sorted(PRESETS))}")

    import torch

    torch.set_num_threads(1)
    try:
        policy = load_policy(args.model, algo=args.algo, trusted=args.trusted)
    except PolicyFileError as exc:
        parser.error(f"--model: {exc}")
    seeds = [args.seed + i for i in range(args.episodes)]
    common = {"scenario": args.scenario, "episode_seconds": args.episode_seconds}
    rows = evaluate(policy, {**common, **policy.eval_env_kwargs()}, seeds)
    print(f"{policy.name} ({policy.action_mode} mode) on {args.scenario!r}, {args.episode_seconds:g} s episodes")
    print(format_rows(policy.name, rows, seeds))
    if args.smc:
        smc_rows = evaluate(SMCPolicy("direct"), {**common, "action_mode": "direct"}, seeds)
        print(format_rows("smc", smc_rows, seeds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
