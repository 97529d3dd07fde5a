"""Tracking and chattering of the sampled SMC on every preset scenario (docs/environment.md).

    python -m scripts.smc_report [--seconds 10] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from pneutele_gym.cli import run_smc_episode
from pneutele_gym.scenarios.presets import PRESETS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"SMC, paper gains, 500 Hz, {args.seconds} s, seed {args.seed}")
    print("| scenario | RMS e [mm] | peak e [mm] | mean abs du [V/sample] | u range [V] | F_ext range [N] "
          "| stop hits |")
    print("|---|---|---|---|---|---|---|")
    for name in PRESETS:
        s = run_smc_episode(name, args.seconds, args.seed)
        e, u = s["e"], s["u_applied"][1:]
        print(f"| {name} | {1e3 * np.sqrt(np.mean(e**2)):.3f} | {1e3 * np.abs(e).max():.3f} | "
              f"{np.mean(np.abs(np.diff(u))):.2f} | {u.min():.2f} .. {u.max():.2f} | "
              f"{s['F_ext'].min():.1f} .. {s['F_ext'].max():.1f} | {int(np.sum(s['stop_hits']))} |")


if __name__ == "__main__":
    main()
