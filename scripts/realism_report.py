"""Tracking and chattering of the SMC with sensors, a Kalman filter and channel delays (docs/estimation.md).

    python -m scripts.realism_report [--seconds 10] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from pneutele_gym.cli import run_episode
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.channel import Channel
from pneutele_gym.estimation import SensorModel

CONFIGS = {
    "ideal sensing, ideal channel": {},
    "sensors + Kalman filter": {"sensors": SensorModel()},
    "delay 4 ms both ways": {"channel": Channel(0.004, 0.004)},
    "delay 10 ms both ways": {"channel": Channel(0.01, 0.01)},
    "delay 20 ms both ways": {"channel": Channel(0.02, 0.02)},
    "delay 4 ms + 4 ms jitter + 10 % loss": {"channel": Channel(0.004, 0.004, 0.004, 0.1)},
    "sensors + 10 ms delay": {"sensors": SensorModel(), "channel": Channel(0.01, 0.01)},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.seed < 0 or not args.seconds > 0:
        ap.error("--seed must be >= 0 and --seconds > 0")
    # every random draw (sensor noise, jitter, loss) comes from the environment's generator, seeded here
    print(f"{args.seconds:g} s episodes under SMC, every environment reset with seed {args.seed}")
    print("| configuration | RMS e [mm] | peak e [mm] | mean abs du [V] |")
    print("|---|---|---|---|")
    for name, kw in CONFIGS.items():
        for scen in ("soft-spring", "stiff-spring"):
            s = run_episode({"scenario": scen, "episode_seconds": args.seconds, "action_mode": "direct", **kw},
                            SMCPolicy("direct"), args.seed)
            e, u = s["e"][1:], s["u_applied"][1:]
            print(f"| {name}, {scen} | {1e3 * np.sqrt(np.mean(e**2)):.3f} | {1e3 * np.abs(e).max():.2f} | "
                  f"{np.mean(np.abs(np.diff(u))):.2f} |")


if __name__ == "__main__":
    main()
