"""Start-up cost: each step in a new process, with an empty numba cache ("cold") and again with the cache it left
("warm"); seconds and peak resident memory, and numba's own compile times per function.

    .venv/bin/python -m scripts.bench_startup                       # every step
    .venv/bin/python -m scripts.bench_startup --steps import direct  # some of them
    .venv/bin/python -m scripts.bench_startup --from-scratch         # no prerequisite runs (see below)
    .venv/bin/python -m scripts.bench_startup --list

A step's "cold" run gets a new empty ``NUMBA_CACHE_DIR`` (a temporary folder). Steps that the project's targets
measure "after the single env is warm" (the vector env, the SB3 adapter, the spectrum, the benchmark episode)
first run their prerequisite step in that folder, untimed, unless ``--from-scratch``. The "warm" run is a second new
process on the cache the cold run left. Each figure is the new process's wall time (interpreter start included)
with its CPU seconds (user + system: less sensitive to other load than the wall time), and its peak resident
set size (``ru_maxrss``). The compile table lists every function numba compiled in the cold
runs (its ``numba:compile`` events), how many times (one per signature), and the seconds inclusive of the
functions it compiled inside itself. Timings on a shared machine are noisy: the script prints the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: The child's prologue: a compile-event listener that records (function, seconds, signature) per compile.
PROLOGUE = r"""
import json, os, resource, sys, time
t_start = time.perf_counter()
from numba.core import event as _ev
_compiles = []
_stack = []
class _L(_ev.Listener):
    def on_start(self, e):
        _stack.append(time.perf_counter())
    def on_end(self, e):
        t0 = _stack.pop()
        d = e.data["dispatcher"]
        name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
        _compiles.append((name, time.perf_counter() - t0, str(e.data["args"]), len(_stack)))
_ev.register("numba:compile", _L())
"""

EPILOGUE = r"""
t_end = time.perf_counter()
print("BENCH_STARTUP " + json.dumps({
    "seconds": t_end - t_start,
    "cpu": sum(resource.getrusage(resource.RUSAGE_SELF)[:2]),
    "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    "compiles": _compiles,
}))
"""

STEPS: dict[str, tuple[str, str | None]] = {
    # name: (code, prerequisite step)
    "import": ("import gymnasium as gym, pneutele_gym", None),
    "direct": ("import gymnasium as gym, pneutele_gym\n"
               "env = gym.make('PneumaticTeleop-v0', action_mode='direct')\n"
               "env.reset(seed=0); env.step(env.action_space.sample())", None),
    "residual": ("import gymnasium as gym, pneutele_gym\n"
                 "env = gym.make('PneumaticTeleop-v0', action_mode='residual')\n"
                 "env.reset(seed=0); env.step(env.action_space.sample())", None),
    "vector64": ("import gymnasium as gym, pneutele_gym\n"
                 "v = gym.make_vec('PneumaticTeleop-v0', num_envs=64, vectorization_mode='vector_entry_point')\n"
                 "v.reset(seed=0); v.step(v.action_space.sample())", "direct"),
    "sb3": ("from pneutele_gym.envs.sb3_vec import SB3VecEnv\nimport numpy as np\n"
            "v = SB3VecEnv(num_envs=64)\nv.reset(); v.step(np.zeros((64,) + v.action_space.shape, np.float32))",
            "direct"),
    "spectrum": ("import gymnasium as gym, pneutele_gym\n"
                 "from pneutele_gym.control import SMCPolicy\n"
                 "from pneutele_gym.stability import closed_loop_spectrum\n"
                 "env = gym.make('PneumaticTeleop-v0', action_mode='direct')\n"
                 "r = closed_loop_spectrum(env, SMCPolicy('direct'), t_final=10.0)\n"
                 "print('spectrum', r.exponents[:2], r.verdict)", "direct"),
    "benchmark": ("import gymnasium as gym, pneutele_gym\n"
                  "from baselines.benchmark import make_policy\nfrom baselines.suite import suite\n"
                  "from pneutele_gym.envs.rollout import rollout\n"
                  "bs = suite('held-out')[0]; bp = make_policy('smc')\n"
                  "env = gym.make('PneumaticTeleop-v0', scenario=bs.scenario, episode_seconds=bs.seconds,"
                  " **{**bp.env_kwargs, **bs.env_kwargs})\n"
                  "rollout(env, bp.members[0][1], seed=0)", "direct"),
    "lorenz": ("from pneutele_gym.stability import lyapunov_spectrum\n"
               "from pneutele_gym.stability.flows import systems as S\n"
               "lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 1010.0, dt=0.01, jacobian=S.lorenz_jacobian,"
               " t_transient=10.0)", None),
}


def run_step(code: str, cache: str, timeout: float) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PROLOGUE + code + EPILOGUE], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("BENCH_STARTUP ")), None)
    if proc.returncode != 0 or line is None:
        raise RuntimeError(f"step failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    out = json.loads(line[len("BENCH_STARTUP "):])
    out["wall"] = wall
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", nargs="+", choices=list(STEPS), default=None, help="steps to run (default: all)")
    ap.add_argument("--from-scratch", action="store_true",
                    help="cold runs start from an empty cache even for steps with a prerequisite")
    ap.add_argument("--one-cache", action="store_true",
                    help="run the steps in the order given in one cache folder: a step's cold run comes after the "
                         "runs of the steps before it (no prerequisite runs; quicker than a folder per step)")
    ap.add_argument("--no-warm", action="store_true", help="skip the warm runs")
    ap.add_argument("--signatures", action="store_true",
                    help="also list the signatures of every function compiled more than once in one process")
    ap.add_argument("--top", type=int, default=25, help="functions listed in the compile table")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds allowed per process")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure to this JSON file")
    ap.add_argument("--list", action="store_true", help="list the steps and exit")
    args = ap.parse_args(argv)
    if args.list:
        for name, (_, pre) in STEPS.items():
            print(f"{name:10s} prerequisite: {pre or '-'}")
        return 0
    steps = args.steps or list(STEPS)
    print(f"python {sys.version.split()[0]}, load average at start {os.getloadavg()}", flush=True)
    results: dict[str, dict] = {}
    compiles: dict[str, list[float]] = {}
    shared = tempfile.TemporaryDirectory(prefix="numba-cache-") if args.one_cache else None
    for i, name in enumerate(steps):
        code, pre = STEPS[name]
        if shared is not None:
            pre = steps[i - 1] if i else None  # what ran in the cache before this step
            cold = run_step(code, shared.name, args.timeout)
            warm = None if args.no_warm else run_step(code, shared.name, args.timeout)
        else:
            with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
                if pre is not None and not args.from_scratch:
                    run_step(STEPS[pre][0], cache, args.timeout)
                cold = run_step(code, cache, args.timeout)
                warm = None if args.no_warm else run_step(code, cache, args.timeout)
        results[name] = {"cold": cold, "warm": warm, "after": pre if args.one_cache or not args.from_scratch else None}
        for fn, sec, _sig, _depth in cold["compiles"]:
            compiles.setdefault(fn, []).append(sec)
        w = (f"{warm['wall']:7.2f} s ({warm['cpu']:.2f} CPU) {warm['peak_mb']:6.0f} MB {len(warm['compiles']):3d}"
             if warm else "-")
        after = f" (after {pre})" if pre and (args.one_cache or not args.from_scratch) else ""
        print(f"{name:10s} cold {cold['wall']:7.2f} s ({cold['cpu']:.1f} CPU) {cold['peak_mb']:6.0f} MB "
              f"{len(cold['compiles']):3d} compiles | warm {w}{after}   load {os.getloadavg()[0]:.2f}", flush=True)

    print("\n| step | cold: s (CPU s) | cold: peak MB | cold: compiles | warm: s (CPU s) | warm: peak MB | "
          "warm: compiles |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in results.items():
        c, w = r["cold"], r["warm"]
        label = name + (f" (after {r['after']})" if r["after"] else "")
        wcells = (f"{w['wall']:.2f} ({w['cpu']:.2f}) | {w['peak_mb']:.0f} | {len(w['compiles'])}"
                  if w else "- | - | -")
        print(f"| {label} | {c['wall']:.1f} ({c['cpu']:.1f}) | {c['peak_mb']:.0f} | {len(c['compiles'])} | {wcells} |")

    print("\nnumba compiles in the cold runs (summed over the steps; seconds include nested compiles):")
    print(f"{'function':70s} {'times':>5s} {'seconds':>8s}")
    for fn, secs in sorted(compiles.items(), key=lambda kv: -sum(kv[1]))[:args.top]:
        print(f"{fn:70s} {len(secs):5d} {sum(secs):8.1f}")
    if args.signatures:
        print("\nfunctions compiled more than once in one process, with their signatures:")
        for name, r in results.items():
            sigs: dict[str, list[str]] = {}
            for fn, _sec, sig, _depth in r["cold"]["compiles"]:
                sigs.setdefault(fn, []).append(sig)
            for fn, lst in sigs.items():
                if len(lst) > 1 and fn.startswith("pneutele_gym"):
                    print(f"  [{name}] {fn}:")
                    for sig in lst:
                        print(f"      {sig}")
    print(f"load average at end {os.getloadavg()}")
    if shared is not None:
        shared.cleanup()
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
