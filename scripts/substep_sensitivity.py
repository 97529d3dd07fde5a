"""The paper-step SMC loop's Lyapunov verdict at several RK4 substep counts (docs/stability.md).

    .venv/bin/python -m scripts.substep_sensitivity                      # 3 4 5 6 9 12 15 20 30, 1000 s each
    .venv/bin/python -m scripts.substep_sensitivity --substeps 3 15 --seconds 300

For each count: the compiled sampled-loop spectrum (paper-step scenario, direct mode, ``SMCPolicy``, 3 exponents,
fixed horizon, ``resolve=False``: one run at each count) with its verdict and the 95 % interval of the largest
exponent. A chattering loop's long-horizon
exponent can depend on the integrator's resolution even where every count meets the open-loop accuracy criterion
of docs/numerics.md: this prints how much.
"""

from __future__ import annotations

import argparse
import time


def main(argv: list[str] | None = None) -> list[dict[str, object]]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--substeps", type=int, nargs="+", default=[3, 4, 5, 6, 9, 12, 15, 20, 30])
    p.add_argument("--seconds", type=float, default=1000.0, help="simulated horizon of each run [s]")
    args = p.parse_args(argv)
    if any(n < 1 for n in args.substeps):
        p.error(f"--substeps must be positive integers, got {args.substeps}")
    if not args.seconds > 0:
        p.error(f"--seconds must be positive, got {args.seconds}")

    import gymnasium as gym

    import pneutele_gym  # noqa: F401  (registers the environment)
    from pneutele_gym.control import SMCPolicy
    from pneutele_gym.stability import closed_loop_spectrum

    rows = []
    print(f"paper-step SMC loop, 500 Hz, {args.seconds:g} s, k = 3")
    print(f"{'substeps':>8}  {'lambda_1 [1/s]':>14}  {'95 % interval':>22}  verdict")
    for n in args.substeps:
        env = gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct", substeps=n)
        t0 = time.perf_counter()
        # resolve=False: the study is of the env's own count (the default rebuilds the loop at the evaluator's counts)
        res = closed_loop_spectrum(env, SMCPolicy.for_env(env), t_final=args.seconds, sequential=False, k=3,
                                   max_seconds=float("inf"), resolve=False)
        lo, hi = (float(v) for v in res.ci95[0])
        print(f"{n:>8}  {res.exponents[0]:>14.4f}  ({lo:>9.4f}, {hi:>9.4f})  {res.verdict} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
        rows.append({"substeps": n, "lambda_1": float(res.exponents[0]), "ci95": [lo, hi], "verdict": res.verdict})
        env.close()
    return rows


if __name__ == "__main__":
    main()
