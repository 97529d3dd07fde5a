"""Benchmark of the LE evaluator against its performance targets (prints ratios measured in one run, asserts nothing).

    .venv/bin/python -m scripts.bench_stability                 # every target
    .venv/bin/python -m scripts.bench_stability table2          # Table 2 of the paper: target <= 60 s
    .venv/bin/python -m scripts.bench_stability closed-loop     # both sampled-loop targets below
    .venv/bin/python -m scripts.bench_stability smc             # 1000 s, paper-step SMC loop, 3 exponents: <= 10 s
    .venv/bin/python -m scripts.bench_stability ppo             # 300 s under the shipped residual PPO: <= 30 s
    .venv/bin/python -m scripts.bench_stability resolved        # both resolution-checked targets below
    .venv/bin/python -m scripts.bench_stability default-call    # default call, paper-step SMC, envs at 3, 4, 6
                                                                # substeps: "marginal" in <= 30 s each
    .venv/bin/python -m scripts.bench_stability resolved-1000   # 1000 s resolved loop + check, k = 3: <= 20 s
    .venv/bin/python -m scripts.bench_stability table2 --dt 4e-6 --json out.json

The ``smc`` and ``ppo`` runs measure the single-count speed (``resolve=False``, the env's own substeps) so that
they compare with earlier releases; the ``resolved`` runs measure the resolution-checked evaluator (the loop rebuilt
at 12 and 24 substeps, docs/stability.md). The closed-loop runs use the compiled backend (fixed horizon, no
sequential stop) and print, beside the wall time,
the samples per second, the cost per sample of the reference (environment) path measured on a 2 s run, the
verdict with lambda_1's 95 % interval and the renormalised twin's estimate (``--no-twin`` to skip it).

Wall times include numba compilation unless noted; the compile time of the Lyapunov kernel for eq. 31 is
measured separately (a first call on a 2 ms run), because numba cannot cache a kernel specialised on a
compiled right-hand side across processes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from typing import Any

import numpy as np

TARGET_S = 60.0


def bench_table2(dt: float, t_final: float) -> dict[str, Any]:
    from pneutele_gym.stability import lyapunov_spectrum
    from pneutele_gym.stability.studies.paper import (
        Table2Numerics,
        format_table2,
        paper_fd_steps,
        paper_numba_system,
        table2,
    )
    from pneutele_gym.stability.studies.paper_loop import paper_closed_loop

    t0 = time.perf_counter()
    system = paper_closed_loop()
    rel = paper_fd_steps(system)
    t_steps = time.perf_counter() - t0
    ns = paper_numba_system(system)
    t1 = time.perf_counter()
    lyapunov_spectrum(ns if ns is not None else system.rhs, system.x0, 2e-3, dt=dt, scale=system.state_scales,
                      fd_step=rel, fd_scheme="forward", n_records=2)
    t_compile = time.perf_counter() - t1
    t2 = time.perf_counter()
    res = table2(t_final=t_final, dt=dt, system=system, one_sided=True, numerics=Table2Numerics(fd_steps=rel))
    t_run = time.perf_counter() - t2
    total = time.perf_counter() - t0
    print(format_table2(res))
    print(res.result.summary())
    for key, val in res.one_sided.items():
        print(f"  one-sided Jacobian {key}: {np.round(val, 4)}")
    n_steps = int(res.result.settings["n_steps"])
    return {
        "what": "Table 2 (eq. 31, all nine exponents)",
        "dt": dt,
        "t_final": t_final,
        "fixed_point_from": res.result.settings.get("fixed_point_from"),
        "rk4_steps": n_steps,
        "us_per_rk4_step_with_tangent": 1e6 * t_run / max(n_steps, 1),
        "fd_step_selection_s": t_steps,
        "kernel_compile_s": t_compile,
        "run_s": t_run,
        "total_s": total,
        "ratio_to_target": total / TARGET_S,
        "exponents": res.result.exponents.tolist(),
        "stderr": res.result.stderr.tolist(),
        "limit_point_real_eigenvalues": np.sort(res.limit_eigenvalues.real)[::-1].tolist(),
    }


#: Targets of the sampled closed loop [s of wall time]: (simulated seconds, target).
SMC_TARGET = (1000.0, 10.0)
PPO_TARGET = (300.0, 30.0)
PPO_RUN = "agents/trained/ppo-residual-mixed/seed0"


def _loop_env(policy_kind: str) -> tuple[Any, Any]:
    import gymnasium as gym

    import pneutele_gym.envs  # noqa: F401
    from pneutele_gym.control import SMCPolicy

    if policy_kind == "smc":
        env = gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct")
        return env, SMCPolicy.for_env(env)
    from pneutele_gym.policies import load_policy

    policy = load_policy(PPO_RUN)
    env = gym.make("PneumaticTeleop-v0", scenario="paper-step", **policy.eval_env_kwargs())
    return env, policy


def bench_closed_loop(policy_kind: str, seconds: float, target: float, k: int, twin: bool) -> dict[str, Any]:
    """``seconds`` of the paper-step loop (fixed horizon, ``k`` exponents, compiled backend), and its twin."""
    from pneutele_gym.stability import closed_loop_spectrum, twin_divergence

    env, policy = _loop_env(policy_kind)
    t_w = time.perf_counter()  # compile the kernels outside the measurement
    closed_loop_spectrum(env, policy, t_final=0.2, sequential=False, k=k, resolve=False)
    twin_divergence(env, policy, t_final=0.2, t_transient=0.0, renorm_interval=1, resolve=False)
    warm = time.perf_counter() - t_w
    t0, c0 = time.perf_counter(), time.process_time()
    res = closed_loop_spectrum(env, policy, t_final=seconds, sequential=False, k=k, max_seconds=math.inf,
                               resolve=False)
    run = time.perf_counter() - t0
    run_cpu = time.process_time() - c0
    # the reference path on a short run, for the speed-up
    t1 = time.perf_counter()
    ref_seconds = 2.0
    closed_loop_spectrum(env, policy, t_final=ref_seconds, sequential=False, backend="environment", resolve=False)
    ref = time.perf_counter() - t1
    samples = int(round(seconds / 0.002))
    print(res.summary())
    out: dict[str, Any] = {
        "what": f"sampled closed loop, paper-step, {type(policy).__name__}, {seconds:g} s simulated, k = {k}",
        "compile_s": warm,
        "run_s": run,
        "samples_per_s": samples / run,
        "samples_per_cpu_s": samples / run_cpu,
        "env_steps": res.settings["env_steps"],
        "reference_us_per_sample": 1e6 * ref / (ref_seconds / 0.002),
        "compiled_us_per_sample": 1e6 * run / samples,
        "target_s": target,
        "ratio_to_target": run / target,
        "exponents": res.exponents.tolist(),
        "ci95": res.ci95.tolist(),
        "verdict": res.verdict,
        "kink_samples": res.settings.get("kink_samples"),
    }
    if twin:
        t2 = time.perf_counter()
        tw = twin_divergence(env, policy, t_final=seconds, t_transient=10.0, resolve=False, max_seconds=math.inf)
        out["twin_s"] = time.perf_counter() - t2
        out["twin"] = [tw.exponent, tw.ci95.tolist()]
        print(tw.summary())
    return out


#: Targets of the resolution-checked evaluator [s of wall time].
DEFAULT_CALL_TARGET = 30.0
RESOLVED_1000_TARGET = (1000.0, 20.0)


def _paper_smc(substeps: int | None) -> tuple[Any, Any]:
    import gymnasium as gym

    import pneutele_gym.envs  # noqa: F401
    from pneutele_gym.control import SMCPolicy

    env = gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct", substeps=substeps)
    return env, SMCPolicy.for_env(env)


def _row(res: Any, wall: float) -> dict[str, Any]:
    return {"wall_s": wall, "verdict": res.verdict, "stop_reason": res.stop_reason,
            "lambda_1": float(res.exponents[0]), "ci95_1": [float(v) for v in res.ci95[0]],
            "k": int(res.exponents.size), "horizon_s": res.horizon,
            "counts": [(r["substeps"], r["verdict"], round(r["exponents"][0], 4), round(r["wall_time"], 1))
                       for r in res.resolutions]}


def bench_default_call(k: int | None) -> dict[str, Any]:
    """``closed_loop_spectrum(env, SMCPolicy("direct"))`` (its defaults: sequential, 60 s budget, resolution-checked)
    on paper-step from envs made at 3, 4 and 6 substeps (``k`` exponents; None: the default, all)."""
    from pneutele_gym.stability import closed_loop_spectrum

    env, policy = _paper_smc(3)
    closed_loop_spectrum(env, policy, t_final=0.2, sequential=False, k=k)  # compile outside the measurement
    out: dict[str, Any] = {"what": f"default call, paper-step SMC, k = {k or 'all'}", "target_s": DEFAULT_CALL_TARGET}
    for n in (3, 4, 6):
        env, policy = _paper_smc(n)
        t0 = time.perf_counter()
        res = closed_loop_spectrum(env, policy, k=k)
        out[f"substeps_{n}"] = _row(res, time.perf_counter() - t0)
        print(f"env made at {n} substeps:\n{res.summary()}", flush=True)
    return out


def bench_resolved_1000(k: int) -> dict[str, Any]:
    """1000 s of the resolution-checked loop (fixed horizon, 12 and 24 substeps or finer), ``k`` exponents."""
    from pneutele_gym.stability import closed_loop_spectrum

    seconds, target = RESOLVED_1000_TARGET
    env, policy = _paper_smc(None)
    closed_loop_spectrum(env, policy, t_final=0.2, sequential=False, k=k)
    t0 = time.perf_counter()
    res = closed_loop_spectrum(env, policy, t_final=seconds, sequential=False, k=k, max_seconds=math.inf)
    wall = time.perf_counter() - t0
    print(res.summary(), flush=True)
    return {"what": f"resolved loop, paper-step SMC, {seconds:g} s, k = {k}", "target_s": target,
            "ratio_to_target": wall / target, **_row(res, wall)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    targets = ("all", "table2", "closed-loop", "smc", "ppo", "resolved", "default-call", "resolved-1000")
    p.add_argument("which", nargs="?", default="all", choices=targets)
    p.add_argument("--dt", type=float, default=1e-5, help="RK4 step of the Table 2 run [s]")
    p.add_argument("--t-final", type=float, default=5000.0, help="end time of the Table 2 run [s]")
    p.add_argument("--k", type=int, default=3, help="exponents of the closed-loop runs (default 3)")
    p.add_argument("--no-twin", action="store_true", help="skip the twin runs of the closed loop")
    p.add_argument("--default-k", type=int, default=None,
                   help="exponents of the default-call runs (default: the call's own default, all)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    out: dict[str, Any] = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus",
                           "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None}
    if args.which in ("all", "table2"):
        out["table2"] = bench_table2(args.dt, args.t_final)
    if args.which in ("all", "closed-loop", "smc"):
        out["smc"] = bench_closed_loop("smc", *SMC_TARGET, args.k, not args.no_twin)
    if args.which in ("all", "closed-loop", "ppo"):
        out["ppo"] = bench_closed_loop("ppo", *PPO_TARGET, args.k, not args.no_twin)
    if args.which in ("all", "resolved", "default-call"):
        out["default_call"] = bench_default_call(args.default_k)
    if args.which in ("all", "resolved", "resolved-1000"):
        out["resolved_1000"] = bench_resolved_1000(args.k)
    print()
    if "table2" in out:
        r = out["table2"]
        print(f"{r['what']}: {r['total_s']:.1f} s wall, {r['ratio_to_target']:.2f} x the {TARGET_S:.0f} s target")
    for key in ("smc", "ppo"):
        if key in out:
            r = out[key]
            print(f"{r['what']}: {r['run_s']:.1f} s wall ({r['samples_per_s']:.0f} samples/s, "
                  f"{r['compiled_us_per_sample']:.0f} us per sample vs {r['reference_us_per_sample']:.0f} us on the "
                  f"reference path), {r['ratio_to_target']:.2f} x the {r['target_s']:.0f} s target; "
                  f"verdict {r['verdict']}, lambda_1 {r['exponents'][0]:.3g} in "
                  f"[{r['ci95'][0][0]:.3g}, {r['ci95'][0][1]:.3g}]"
                  + (f"; twin {r['twin'][0]:.3g} in [{r['twin'][1][0]:.3g}, {r['twin'][1][1]:.3g}]"
                     if "twin" in r else ""))
    if "default_call" in out:
        r = out["default_call"]
        for n in (3, 4, 6):
            c = r[f"substeps_{n}"]
            lo, hi = c["ci95_1"]
            print(f"{r['what']}, env at {n} substeps: {c['wall_s']:.1f} s wall ({c['wall_s'] / r['target_s']:.2f} "
                  f"x the {r['target_s']:.0f} s target); {c['verdict']} ({c['stop_reason']}), lambda_1 "
                  f"{c['lambda_1']:.3g} in [{lo:.3g}, {hi:.3g}] over {c['horizon_s']:.0f} s; counts {c['counts']}")
    if "resolved_1000" in out:
        r = out["resolved_1000"]
        print(f"{r['what']}: {r['wall_s']:.1f} s wall, {r['ratio_to_target']:.2f} x the {r['target_s']:.0f} s target; "
              f"{r['verdict']}, lambda_1 {r['lambda_1']:.3g} in [{r['ci95_1'][0]:.3g}, {r['ci95_1'][1]:.3g}]; counts "
              f"{r['counts']}")
    print(f"load average during the run: {os.getloadavg() if hasattr(os, 'getloadavg') else 'n/a'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2, default=float)


if __name__ == "__main__":
    main()
