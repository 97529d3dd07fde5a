"""End-to-end training speed: PPO steps per second on the native vector env against DummyVecEnv, in one run.

    nice -n 10 .venv/bin/python -m scripts.bench_training                 # the figures of docs/learning.md
    .venv/bin/python -m scripts.bench_training --steps 20000 --copies 8 64   # a quick look

Every configuration trains the same PPO (the residual entry's network and normalization, ``n_epochs`` and
``batch_size`` as given, rollouts of ``--rollout`` samples in all, i.e. ``n_steps = rollout / copies``) on the
``mixed`` training preset for ``--steps`` environment steps, with torch on one thread, and reports wall-clock
steps per second (model construction excluded, one warm-up rollout excluded so that numba compilation and torch
start-up do not count), the share of the time spent inside the environment, and the machine's load average
before and after: the machine is shared, so read the figures with the load beside them. The ratios to the
DummyVecEnv figure are measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any


def _env(kind: str, copies: int, env_kwargs: dict[str, Any]) -> Any:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.envs import VecStepTimer, make_env
    from pneutele_gym.envs.sb3_vec import SB3VecEnv

    if kind == "native":
        from stable_baselines3.common.vec_env import VecMonitor

        raw: Any = VecStepTimer(VecMonitor(SB3VecEnv(num_envs=copies, **env_kwargs)))
    else:
        raw = DummyVecEnv([lambda: make_env(dict(env_kwargs)) for _ in range(copies)])
    raw.seed(0)
    return VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=0.9)


def measure(kind: str, copies: int, steps: int, rollout: int, n_epochs: int, batch_size: int) -> dict[str, Any]:
    from stable_baselines3 import PPO

    from agents.envs import env_seconds

    env_kwargs = {"scenario": "mixed", "action_mode": "residual"}
    venv = _env(kind, copies, env_kwargs)
    n_steps = max(1, rollout // copies)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(batch_size, n_steps * copies), n_epochs=n_epochs,
                gamma=0.9, gae_lambda=0.8, learning_rate=1e-3, device="cpu", seed=0, verbose=0,
                policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.2})
    model.learn(n_steps * copies)  # warm-up: compilation, first rollout
    env_s0, _ = env_seconds(venv)
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0  # of this process, all its threads
    env_s = env_seconds(venv)[0] - env_s0
    done = int(model.num_timesteps) - n_steps * copies
    venv.close()
    return {"vec_env": kind, "copies": copies, "n_steps": n_steps, "steps": done, "wall_s": wall,
            "steps_per_s": done / wall, "cpu_s": cpu,
            "steps_per_cpu_s": done / cpu, "env_share": env_s / wall, "load_before": load0[0],
            "load_after": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400_000, help="timed environment steps per native configuration")
    ap.add_argument("--dummy-steps", type=int, default=100_000, help="timed steps of the DummyVecEnv configuration")
    ap.add_argument("--copies", type=int, nargs="+", default=[8, 64, 256], help="native vector env sizes")
    ap.add_argument("--dummy-copies", type=int, default=8)
    ap.add_argument("--rollout", type=int, default=16384, help="samples per rollout, all copies together")
    ap.add_argument("--n-epochs", type=int, default=5)
    ap.add_argument("--batch-size", type=int, default=4096)
    args = ap.parse_args(argv)
    for name in ("steps", "dummy_steps", "rollout", "n_epochs", "batch_size", "dummy_copies"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if any(c < 1 for c in args.copies):
        ap.error("--copies must be >= 1")

    import torch

    torch.set_num_threads(1)
    print(f"PPO, n_epochs {args.n_epochs}, batch {args.batch_size}, rollout {args.rollout} samples, MLP 64x64, "
          f"torch 1 thread, {os.cpu_count()} CPUs, load average at start {os.getloadavg()}")
    rows = [measure("dummy", args.dummy_copies, args.dummy_steps, args.rollout, args.n_epochs, args.batch_size)]
    rows += [measure("native", c, args.steps, args.rollout, args.n_epochs, args.batch_size) for c in args.copies]
    ref = rows[0]["steps_per_s"]
    print(f"{'vec env':>8} {'copies':>6} {'n_steps':>7} {'steps':>8} {'wall s':>7} {'steps/s':>9} {'x dummy':>8} "
          f"{'env share':>9} {'load before/after':>18}")
    for r in rows:
        print(f"{r['vec_env']:>8} {r['copies']:>6} {r['n_steps']:>7} {r['steps']:>8} {r['wall_s']:>7.1f} "
              f"{r['steps_per_s']:>9.0f} {r['steps_per_s'] / ref:>8.2f} {100 * r['env_share']:>8.1f}% "
              f"{r['load_before']:>8.2f} / {r['load_after']:<8.2f}")
    best = max(rows[1:], key=lambda r: r["steps_per_s"])
    print(f"best: native x {best['copies']}: {best['steps_per_s']:.0f} steps/s "
          f"({best['steps_per_s'] / ref:.1f}x DummyVecEnv x {args.dummy_copies}); goal >= 30000: "
          f"{'met' if best['steps_per_s'] >= 30000 else 'not met'} at this load")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
