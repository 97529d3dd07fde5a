"""Speed of PneumaticTeleop-v0 side by side with Gymnasium's own environments, in one run.

Measures

* steps/s of ``gym.make(id)`` with random actions through the default wrappers, resetting at episode ends, for
  ``PneumaticTeleop-v0`` (defaults: ``mixed`` scenario, default substeps), ``Pendulum-v1`` and ``CartPole-v1``;
* env-steps/s of the natively vectorized environment (``gym.make_vec(..., vectorization_mode=
  "vector_entry_point")``) at N = 1, 16, 256, 4096 copies, random actions, and the cost of a reset per copy;
* the SMC policy's cost per step: ``SMCPolicy.predict`` on one observation, and the compiled law itself
  (:func:`pneutele_gym.control.smc.smc_law`: the plant's right-hand side at the sample and the command);
* numba's cache: a fresh process that imports the package and takes its first step, twice (the second must
  find everything compiled; target < 2 s);
* the reset of 4096 copies (drawing and normalizing every copy's scenario; target <= 0.5 s);
* end-to-end training: stable-baselines3 PPO steps/s on ``SB3VecEnv`` at 16, 64 and 256 copies next to SB3's
  ``DummyVecEnv`` of 16 single envs (measured by ``scripts/bench_training.py``'s ``measure``);
* the Lyapunov tangent path: samples/s of the compiled sampled-loop spectrum (paper-step SMC loop, 3 exponents,
  measured by ``scripts/bench_stability.py``'s ``bench_closed_loop``) against its target of 1000 s simulated in
  10 s;

and prints a table with the ratios PneumaticTeleop/Pendulum and vector@4096 against the 1,000,000 env-steps/s
target. Each rate is the best of ``--repeats`` interleaved rounds of about ``--seconds`` each (the best round is
the one least disturbed by other processes), in wall-clock time and in CPU time of this process (CPU time is
what the machine's other users cannot take away; for the threaded vector env it sums over the threads).

    .venv/bin/python -m scripts.bench            # full run, a few minutes
    .venv/bin/python -m scripts.bench --quick    # a rough run in a minute or two

Run from the repository's root as a module, it measures that repository's package (the root comes first on the path).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import pneutele_gym  # noqa: F401  (registers PneumaticTeleop-v0)
from pneutele_gym.envs.vector_env import PARALLEL_MIN_COPIES

TARGET_VECTOR = 1_000_000.0  #: env-steps/s at N = 4096 (the project's speed target, docs/performance.md)
TARGET_FIRST_STEP = 2.0  #: [s] second fresh process: import and first step
TARGET_RESET = 0.5  #: [s] reset of RESET_COPIES copies
RESET_COPIES = 4096
VECTOR_SIZES = (1, 16, 256, 4096)
PPO_COPIES = (16, 64, 256)  #: SB3VecEnv sizes of the end-to-end PPO measurement
PPO_DUMMY_COPIES = 16  #: DummyVecEnv of this many single envs: the reference


@dataclass
class Rate:
    name: str
    wall: float  #: steps/s, wall clock
    cpu: float  #: steps/s, CPU time of this process
    note: str = ""


def best_of(rounds: list[tuple[float, float, int]]) -> tuple[float, float]:
    """(best wall rate, best CPU rate) over rounds of (wall seconds, CPU seconds, steps)."""
    return max(n / w for w, _, n in rounds), max(n / c for _, c, n in rounds)


def timed(run: Callable[[], int]) -> tuple[float, float, int]:
    w0, c0 = time.perf_counter(), time.process_time()
    n = run()
    return time.perf_counter() - w0, time.process_time() - c0, n


def single_env_runner(env_id: str, seconds: float, **kwargs: Any) -> Callable[[], int]:
    """A round of random steps through ``gym.make``'s default wrappers, resetting at episode ends."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(100):  # warm-up (compilation, caches)
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()

    def run() -> int:
        n = 0
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            for _ in range(200):
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                if term or trunc:
                    env.reset()
            n += 200
        return n

    return run


def vector_env_runner(num_envs: int, seconds: float) -> Callable[[], int]:
    """A round of random steps of the native vector env (autoreset as it comes)."""
    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.action_space.seed(0)
    venv.step(venv.action_space.sample())

    def run() -> int:
        n = 0
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            venv.step(venv.action_space.sample())
            n += num_envs
        return n

    return run


def reset_cost(num_envs: int, repeats: int) -> dict[str, float]:
    """Seconds (best of ``repeats``, wall and CPU) of a full reset of the vector env: every copy's scenario drawn
    and normalized, its first signals computed."""
    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    wall = cpu = float("inf")
    for r in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        venv.reset(seed=1 + r)
        wall, cpu = min(wall, time.perf_counter() - w0), min(cpu, time.process_time() - c0)
    return {"copies": num_envs, "wall_s": wall, "cpu_s": cpu}


def step_breakdown(num_envs: int, seconds: float) -> dict[str, float]:
    """Where a vector step's CPU time goes: the whole ``step`` (random actions) against its compiled kernel called
    alone, in numba's threads and in the calling thread (microseconds of CPU per call, best of 5 rounds)."""
    from pneutele_gym.envs.vector_env import vector_step, vector_step_serial

    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    base: Any = venv.unwrapped
    venv.reset(seed=0)
    venv.action_space.seed(0)
    actions = [venv.action_space.sample() for _ in range(16)]
    venv.step(actions[0])
    # the kernels as the step calls them, on the env's own buffers (its private attributes: a measurement only)
    args = (base._all_copies, base._actions, base._ks, base._bufs, base._drives, base.template.model, base._out)
    calls: dict[str, Callable[[int], Any]] = {
        "step": lambda j: venv.step(actions[j % 16]),
        "kernel": lambda j: base._step_fns[vector_step](*args),
        "kernel_serial": lambda j: base._step_fns[vector_step_serial](*args),
    }
    best = dict.fromkeys(calls, float("inf"))
    best_wall = dict.fromkeys(calls, float("inf"))
    for _ in range(5):  # interleaved rounds, so that a change of the machine's load hits all three alike
        for name, call in calls.items():
            n, c0, w0 = 0, time.process_time(), time.perf_counter()
            while n < 3 or time.process_time() - c0 < seconds / 10:
                call(n)
                n += 1
            best[name] = min(best[name], (time.process_time() - c0) / n)
            best_wall[name] = min(best_wall[name], (time.perf_counter() - w0) / n)
    out = {name + "_cpu_us": v * 1e6 for name, v in best.items()}
    out.update({name + "_wall_us": v * 1e6 for name, v in best_wall.items()})
    return out


def thread_scaling(seconds: float) -> dict[str, float]:
    """How much two of numba's threads give over one on this machine for independent floating-point work (a
    chain of square roots, exponentials and divisions per element, nothing shared): wall time in one thread over
    wall time in all threads, best of 3 rounds each. Virtual CPUs that share a physical core, or a busy host,
    give less than the number of threads. Code that keeps the cores' execution units busier (the vector env's
    kernel) can scale less than this latency-bound chain: the kernel's own scaling is printed beside it."""
    from numba import get_num_threads, njit, prange, set_num_threads

    @njit(parallel=True, cache=False)
    def work(a, reps, out):  # pragma: no cover (compiled)
        for i in prange(a.shape[0]):
            x = a[i]
            for _ in range(reps):
                x = math.sqrt(x + 1.0) + math.exp(-x) / (x + 0.5)
            out[i] = x

    a = np.linspace(0.0, 1.0, 4096)
    out = np.empty_like(a)
    work(a, 1, out)
    threads = get_num_threads()
    reps = 10
    while True:  # a size that takes at least 20 ms in all threads (launch costs negligible)
        w0 = time.perf_counter()
        work(a, reps, out)
        if time.perf_counter() - w0 > 0.02 or reps > 10**6:
            break
        reps *= 4
    best = {1: float("inf"), threads: float("inf")}
    try:
        for _ in range(3):
            for nt in best:
                set_num_threads(nt)
                w0 = time.perf_counter()
                work(a, reps, out)
                best[nt] = min(best[nt], time.perf_counter() - w0)
    finally:
        set_num_threads(threads)
    return {"threads": float(threads), "speedup": best[1] / best[threads]}


def ppo_rates(steps: int, rollout: int) -> list[dict[str, Any]]:
    """End-to-end PPO steps/s (``scripts/bench_training.py``'s measurement, torch on one thread): SB3's
    DummyVecEnv of ``PPO_DUMMY_COPIES`` single envs, then ``SB3VecEnv`` at each of ``PPO_COPIES``."""
    import torch

    from scripts.bench_training import measure

    torch.set_num_threads(1)
    rows = [measure("dummy", PPO_DUMMY_COPIES, steps, rollout, 5, 4096)]
    rows += [measure("native", c, steps, rollout, 5, 4096) for c in PPO_COPIES]
    return rows


def tangent_rate(seconds: float) -> dict[str, Any]:
    """Samples/s of the Lyapunov tangent path (``scripts/bench_stability.py``'s ``bench_closed_loop``: the
    compiled sampled-loop spectrum of the paper-step SMC loop, 3 exponents, no twin), ``seconds`` simulated."""
    from scripts.bench_stability import SMC_TARGET, bench_closed_loop

    sim, target_s = SMC_TARGET
    with contextlib.redirect_stdout(io.StringIO()):  # its own report of the spectrum: not what is measured here
        out = bench_closed_loop("smc", seconds, target_s * seconds / sim, 3, False)
    out["target_samples_per_s"] = sim / 0.002 / target_s
    return out


def smc_costs(seconds: float) -> dict[str, float]:
    """Microseconds per ``SMCPolicy.predict`` call and per compiled SMC law evaluation, and of an env step."""
    from numba import njit

    from pneutele_gym.control.smc import SMCLaw, SMCPolicy, smc_law

    env = gym.make("PneumaticTeleop-v0", scenario="soft-spring", action_mode="direct")
    obs, _ = env.reset(seed=0)
    policy = SMCPolicy("direct")
    for _ in range(500):  # a state in motion, in contact with the spring
        obs, *_ = env.step(policy.predict(obs)[0])
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            policy.predict(obs)
        n += 1000
    predict_us = (time.perf_counter() - t0) / n * 1e6

    base: Any = env.unwrapped
    x = base.get_state()[:8].copy()

    @njit
    def law_loop(x, int_e, par, law, scen, dx, n):  # pragma: no cover (compiled)
        acc = 0.0
        for i in range(n):
            u, s = smc_law(base_t + i * 1e-9, x, int_e, par, scen, law, (0.0, 0.0, 0.0, 0.0), dx)
            acc += u
        return acc

    base_t = float(base.time)
    args = (x, float(base.get_state()[8]), base.drive.par, SMCLaw(base.model.gains, 0, True), base.realization.packed,
            np.zeros(8))
    law_loop(*args, 10)
    reps = 200_000
    c0 = time.process_time()
    law_loop(*args, reps)
    law_us = (time.process_time() - c0) / reps * 1e6
    n = 0
    a = policy.predict(obs)[0]
    c0 = time.process_time()
    while time.process_time() - c0 < seconds:
        for _ in range(200):
            env.step(a)
        n += 200
    step_us = (time.process_time() - c0) / n * 1e6
    return {"predict_us": predict_us, "law_us": law_us, "env_step_us": step_us}


_FIRST_STEP_CODE = """
import time
t0, c0 = time.perf_counter(), time.process_time()
import gymnasium as gym
import numpy as np
import pneutele_gym
env = gym.make("PneumaticTeleop-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
t1 = time.perf_counter()
venv = gym.make_vec("PneumaticTeleop-v0", num_envs=16, vectorization_mode="vector_entry_point")
venv.reset(seed=0)
venv.step(venv.action_space.sample())
print(t1 - t0, time.perf_counter() - t0, time.process_time() - c0)
"""


def first_step_times() -> list[dict[str, float]]:
    """Two fresh processes in a row: seconds to import and take a first single step and vector step (the first
    process compiles whatever is not yet in numba's cache; the second must find everything there)."""
    out = []
    for _ in range(2):
        w0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", _FIRST_STEP_CODE], capture_output=True, text=True, check=True)
        total = time.perf_counter() - w0
        single, vector, cpu = (float(v) for v in res.stdout.split())
        out.append({"process_s": total, "single_first_step_s": single, "vector_first_step_s": vector,
                    "vector_first_step_cpu_s": cpu})
    return out


def cpu_times() -> list[int] | None:
    """The machine's aggregate CPU time counters (/proc/stat: user nice system idle iowait irq softirq steal)."""
    try:
        with open("/proc/stat") as fh:
            return [int(v) for v in fh.readline().split()[1:9]]
    except OSError:
        return None


def busy_fractions(before: list[int] | None, after: list[int] | None) -> dict[str, float]:
    """Fractions of the machine's CPU time between two :func:`cpu_times` readings: used by processes (all of
    them, ours included), idle, and stolen by the hypervisor (a virtual machine's cores shared with others)."""
    if before is None or after is None:
        return {}
    d = [a - b for a, b in zip(after, before, strict=True)]
    total = max(sum(d), 1)
    return {"busy": (d[0] + d[1] + d[2] + d[5] + d[6]) / total, "idle": (d[3] + d[4]) / total, "steal": d[7] / total}


def unit_costs() -> dict[str, float]:
    """Nanoseconds of throughput per scalar operation on this machine (8 independent chains, so that latency
    hides): division, square root, and the kernels' own exp, sin and cos of one angle (what a harmonic costs) and
    tanh (``physics/elementary.py``, ``physics/trig.py``)."""
    from numba import njit

    from pneutele_gym.physics.elementary import exp, tanh
    from pneutele_gym.physics.trig import sin_cos

    def chains(op: Callable[[float], float]) -> Callable[[int], float]:
        @njit
        def run(n: int) -> float:  # pragma: no cover (compiled)
            a0, a1, a2, a3, a4, a5, a6, a7 = 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8
            for _ in range(n):
                a0, a1, a2, a3 = op(a0), op(a1), op(a2), op(a3)
                a4, a5, a6, a7 = op(a4), op(a5), op(a6), op(a7)
            return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7

        return run

    ops = {
        "flop": njit(lambda a: a * 0.999 + 0.001),  # one multiplication and one addition: halved below
        "div": njit(lambda a: 1.0 / (a + 1.0)),  # the add keeps the chain from settling; counted as free
        "sqrt": njit(lambda a: math.sqrt(a + 1.0)),
        "exp": njit(lambda a: exp(-a)),
        # angles of the size the profiles see (w t of tens to hundreds of radians), not the chain's values near 1
        "sincos": njit(lambda a: sum(sin_cos(40.0 * a + 100.0))),
        "tanh": njit(lambda a: tanh(a + 1.0)),
    }
    out = {}
    for name, op in ops.items():
        run = chains(op)
        run(10)
        n = 200_000
        best = float("inf")
        for _ in range(3):
            c0 = time.process_time()
            run(n)
            best = min(best, time.process_time() - c0)
        out[name] = best / (8 * n) * 1e9 / (2.0 if name == "flop" else 1.0)
    return out


def harmonics(packed: np.ndarray) -> tuple[int, int, int]:
    """Numbers of harmonics of a packed scenario's profiles A(t), H(t), R(t) (one sin and cos each)."""
    from pneutele_gym.physics.loads import S_OFF_A, S_OFF_H, S_OFF_R

    return tuple(int(packed[int(packed[off]) + 1]) for off in (S_OFF_A, S_OFF_H, S_OFF_R))  # type: ignore[return-value]


def cost_model(num_envs: int, units: dict[str, float]) -> dict[str, Any]:
    """Floating-point work of one env-step, counted from the code, at the machine's measured unit costs.

    Per step: 4 n + 1 right-hand sides (n RK4 substeps, and one for the SMC and the signals), each with 2 divisions
    (1 / (V1 V2) and LuGre's bristle rate; a third in tanh's argument where a resistive force acts), one exp
    (the Stribeck curve) and about 90 additions and multiplications (valve, friction, chambers, piston, master,
    loads and the RK4 update); per harmonic of the time profiles one sin and cos at the period's start, its step
    angle's polynomials (about 25 flops) and 2 n rotations to the stage times (about 10 flops each, values and the
    sample's rates included); the intended position's harmonics at the sample (one sin and cos each, for the info
    row); the SMC's own >= 12 divisions. Averaged over the copies of a vector env (default ``mixed`` scenario).
    Not counted, so that the result is a floor: the RK4 steps of split substeps (4 right-hand sides each, with the
    profiles at their off-grid times), square roots (subsonic flow only), the pressure projection's check, and
    everything that is not arithmetic (loads, stores, branches, calls).

    Two floors: ``sum``, every operation one after another at its throughput; ``ports``, the divider running in
    parallel with everything else, so the larger of the divisions and of the rest (exp, sin, cos and tanh are
    sequences of multiplications and additions on the same floating-point ports as the arithmetic).
    """
    from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS

    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    base: Any = venv.unwrapped
    hs = np.array([harmonics(r.packed) for r in base.realizations])
    xd_harmonics = np.array([0 if np.isnan(row[0]) else int(row[1]) for row in base.drives.xd])
    n = DEFAULT_SUBSTEPS
    n_rhs = 4 * n + 1
    h_total = hs.sum(axis=1).mean()
    resistive = (hs[:, 2] > 0).mean()
    sincos = h_total + xd_harmonics.mean()
    counts = {
        "flop": n_rhs * 90 + h_total * (25 + 10 * 2 * n) + 5 * sincos,
        "div": n_rhs * (2 + resistive) + 12,
        "exp": float(n_rhs),
        "sincos": sincos,
        "tanh": n_rhs * resistive + 1,
    }
    work = {k: counts[k] * units[k] / 1e3 for k in counts}  # microseconds per env-step
    return {
        "harmonics_per_copy_mean": float(h_total), "harmonics_per_copy_max": int(hs.sum(axis=1).max()),
        "counts_per_step": counts, "us_per_step": work, "floor_sum_us": sum(work.values()),
        "floor_ports_us": max(work["div"], sum(v for k, v in work.items() if k != "div")),
    }


def machine() -> dict[str, Any]:
    from numba import get_num_threads

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "numba_threads": get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__, "gymnasium": gym.__version__, "load_average_before": [round(x, 2) for x in load],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="length of one measuring round [s]")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved rounds per measurement (best is kept)")
    ap.add_argument("--quick", action="store_true", help="short rounds, one repeat, no fresh-process check")
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--ppo-steps", type=int, default=32768, help="timed PPO steps per configuration")
    ap.add_argument("--ppo-rollout", type=int, default=8192, help="PPO samples per rollout, all copies together")
    ap.add_argument("--tangent-seconds", type=float, default=200.0, help="simulated seconds of the tangent path")
    ap.add_argument("--no-training", action="store_true", help="skip the PPO and the tangent-path measurements")
    args = ap.parse_args(argv)
    if args.quick:
        args.seconds, args.repeats = 0.5, 1
        args.ppo_steps, args.ppo_rollout, args.tangent_seconds = 8192, 4096, 20.0
    for name in ("ppo_steps", "ppo_rollout", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if not (args.seconds > 0 and args.tangent_seconds > 0):
        ap.error("--seconds and --tangent-seconds must be > 0")
    info = machine()
    print(f"machine: {info}")

    t_start = time.perf_counter()

    def progress(what: str) -> None:  # the results are printed at the end: say what is being measured meanwhile
        print(f"[{time.perf_counter() - t_start:6.0f} s] {what} ...", file=sys.stderr, flush=True)

    progress("fresh processes: import + first step (compiles on a cold cache)")
    cached = [] if args.quick else first_step_times()

    runners: dict[str, Callable[[], int]] = {
        "PneumaticTeleop-v0": single_env_runner("PneumaticTeleop-v0", args.seconds),
        "Pendulum-v1": single_env_runner("Pendulum-v1", args.seconds),
        "CartPole-v1": single_env_runner("CartPole-v1", args.seconds),
    }
    for n in VECTOR_SIZES:
        runners[f"vector N={n}"] = vector_env_runner(n, args.seconds)
    rounds: dict[str, list[tuple[float, float, int]]] = {k: [] for k in runners}
    stat0 = cpu_times()
    for rep in range(args.repeats):  # interleaved, so that a disturbance hits every entry alike
        progress(f"steps/s, round {rep + 1} of {args.repeats} ({len(runners)} environments, {args.seconds:g} s each)")
        for name, run in runners.items():
            rounds[name].append(timed(run))
    load = busy_fractions(stat0, cpu_times())
    rates = {name: Rate(name, *best_of(r)) for name, r in rounds.items()}
    threads = info["numba_threads"]
    import numba

    info["numba_threading_layer"] = numba.threading_layer()
    progress("SMC costs, vector-env resets, the step's breakdown")
    smc = smc_costs(0.5 if args.quick else 1.0)
    reset = reset_cost(RESET_COPIES, args.repeats)
    breakdown = step_breakdown(VECTOR_SIZES[-1], args.seconds)
    reset_us = reset["cpu_s"] / RESET_COPIES * 1e6

    progress("unit costs, the cost model, two-thread scaling")
    units = unit_costs()
    model = cost_model(256, units)
    scaling = thread_scaling(args.seconds)
    ppo: list[dict[str, Any]] = []
    tangent: dict[str, Any] = {}
    if not args.no_training:  # last: torch is imported here
        progress(f"the Lyapunov tangent path ({args.tangent_seconds:g} s simulated), then PPO end to end")
        tangent = tangent_rate(args.tangent_seconds)
        ppo = ppo_rates(args.ppo_steps, args.ppo_rollout)

    print()
    print(f"while measuring, the machine's CPU time was {100 * load.get('busy', float('nan')):.0f} % busy, "
          f"{100 * load.get('idle', float('nan')):.0f} % idle, {100 * load.get('steal', float('nan')):.0f} % "
          "stolen by the hypervisor")
    print(f"{'environment':<24}{'steps/s (wall)':>18}{'per CPU-second':>18}{'idle machine':>16}")
    for r in rates.values():
        parallel = r.name.startswith("vector") and int(r.name.split("=")[1]) >= PARALLEL_MIN_COPIES
        idle = r.cpu * (threads if parallel else 1)
        print(f"{r.name:<24}{r.wall:>18,.0f}{r.cpu:>18,.0f}{idle:>16,.0f}")
    print("(per CPU-second: steps per second of CPU time this process got; idle machine: that rate times the")
    print(f" threads that would run, {threads} for the vector env above N = {PARALLEL_MIN_COPIES - 1}, "
          "i.e. perfect scaling)")
    tele, pend = rates["PneumaticTeleop-v0"], rates["Pendulum-v1"]
    vec = rates[f"vector N={VECTOR_SIZES[-1]}"]
    ratios = {
        "teleop_over_pendulum_wall": tele.wall / pend.wall,
        "teleop_over_pendulum_cpu": tele.cpu / pend.cpu,
        "vector4096_over_target_wall": vec.wall / TARGET_VECTOR,
        "vector4096_over_target_idle": vec.cpu * threads / TARGET_VECTOR,
        "vector4096_over_single_wall": vec.wall / tele.wall,
    }
    print()
    print(f"PneumaticTeleop-v0 / Pendulum-v1:   {ratios['teleop_over_pendulum_wall']:.2f} (wall), "
          f"{ratios['teleop_over_pendulum_cpu']:.2f} (CPU)   target >= 1.0")
    print(f"vector N=4096 / {TARGET_VECTOR:,.0f} env-steps/s: {ratios['vector4096_over_target_wall']:.2f} (wall), "
          f"{ratios['vector4096_over_target_idle']:.2f} (idle machine)   target >= 1.0")
    print(f"vector N=4096 / single env:          {ratios['vector4096_over_single_wall']:.1f} (wall)")
    print(f"vector env reset of {RESET_COPIES} copies: {reset['wall_s']:.3f} s wall, {reset['cpu_s']:.3f} s CPU "
          f"({reset_us:.0f} us of CPU per copy); target <= {TARGET_RESET} s: "
          f"{reset['cpu_s'] / TARGET_RESET:.2f} x the target in CPU time")
    print(f"SMC: SMCPolicy.predict {smc['predict_us']:.1f} us per call; compiled law {smc['law_us']:.2f} us per "
          f"evaluation ({100 * smc['law_us'] / smc['env_step_us']:.1f} % of an env step of {smc['env_step_us']:.1f} us "
          "CPU)")
    w = model["us_per_step"]
    print(f"work of one env-step (mixed, {model['harmonics_per_copy_mean']:.1f} harmonics per copy on average) at "
          f"this machine's throughput per operation ({', '.join(f'{k} {v:.2f} ns' for k, v in units.items())}):")
    print("  " + ", ".join(f"{model['counts_per_step'][k]:,.0f} {k} = {w[k]:.2f} us" for k in w))
    for key, what in (("floor_sum_us", "one after another"), ("floor_ports_us", "divider in parallel")):
        print(f"  floor ({what}): {model[key]:.2f} us per env-step -> at most "
              f"{threads * 1e6 / model[key]:,.0f} env-steps/s on {threads} cores")
    print(f"  measured: {1e6 / vec.cpu:.2f} us of CPU per env-step at N=4096")
    b = breakdown
    side = b["step_cpu_us"] - b["kernel_cpu_us"]
    side_txt = (f"{side:,.0f} us ({100 * side / b['step_cpu_us']:.1f} %)" if side > 0 else
                f"below this measurement's noise ({side:,.0f} us)")
    print(f"vector step at N={VECTOR_SIZES[-1]}: {b['step_cpu_us']:,.0f} us of CPU per call, the compiled kernel alone "
          f"{b['kernel_cpu_us']:,.0f} us in {threads} threads, {b['kernel_serial_cpu_us']:,.0f} us in one; the Python "
          f"side (action checks, bounds, info dict) {side_txt}")
    side_wall = b["step_wall_us"] - b["kernel_wall_us"]
    print(f"  in wall time: step {b['step_wall_us']:,.0f} us, kernel {b['kernel_wall_us']:,.0f} us in {threads} "
          f"threads, {b['kernel_serial_wall_us']:,.0f} us in one "
          f"({b['kernel_serial_wall_us'] / b['kernel_wall_us']:.2f}x from {threads} threads), the rest of the step "
          f"{side_wall:,.0f} us; independent arithmetic on this machine: {scaling['speedup']:.2f}x from "
          f"{scaling['threads']:.0f} threads")
    for i, c in enumerate(cached):
        print(f"fresh process {i + 1}: import + first step {c['single_first_step_s']:.2f} s (single), "
              f"{c['vector_first_step_s']:.2f} s (+ vector env, N=16; {c['vector_first_step_cpu_s']:.2f} s CPU); "
              f"whole process {c['process_s']:.2f} s")
    if cached:
        ok = cached[-1]["vector_first_step_s"] < TARGET_FIRST_STEP
        print(f"numba cache: second process steps within {cached[-1]['vector_first_step_s']:.2f} s "
              f"({'meets' if ok else 'misses'} the {TARGET_FIRST_STEP:.0f} s target)")
    if tangent:
        print(f"Lyapunov tangent path ({tangent['what']}): {tangent['samples_per_s']:,.0f} samples/s wall, "
              f"{tangent['samples_per_cpu_s']:,.0f} per CPU-second; target {tangent['target_samples_per_s']:,.0f} "
              f"samples/s: {tangent['samples_per_s'] / tangent['target_samples_per_s']:.2f} (wall)")
    if ppo:
        ref = ppo[0]
        print(f"PPO end to end (MLP 64x64, 5 epochs, batch 4096, rollouts of {args.ppo_rollout} samples, torch on 1 "
              f"thread, {args.ppo_steps} timed steps each):")
        print(f"  {'vec env':<22}{'steps/s (wall)':>16}{'per CPU-second':>16}{'x DummyVecEnv':>15}{'env share':>11}")
        for r in ppo:
            name = f"{'DummyVecEnv' if r['vec_env'] == 'dummy' else 'SB3VecEnv'} x {r['copies']}"
            print(f"  {name:<22}{r['steps_per_s']:>16,.0f}{r['steps_per_cpu_s']:>16,.0f}"
                  f"{r['steps_per_s'] / ref['steps_per_s']:>15.2f}{100 * r['env_share']:>10.0f}%")
    result = {
        "machine": info, "rates": {k: asdict(v) for k, v in rates.items()}, "ratios": ratios, "smc": smc,
        "vector_reset": reset, "vector_step_breakdown": breakdown, "vector_reset_us_per_copy": reset_us,
        "thread_scaling": scaling,
        "fresh_processes": cached, "ppo": ppo,
        "tangent_path": tangent, "seconds": args.seconds,
        "repeats": args.repeats, "machine_load_while_measuring": load, "unit_costs_ns": units, "cost_model": model,
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return result


if __name__ == "__main__":
    main()
