"""The sampled closed loop's row of the standard-error calibration (prints a table, asserts nothing).

    .venv/bin/python -m scripts.calibrate_loop                  # 40 runs of the paper-step SMC loop
    .venv/bin/python -m scripts.calibrate_loop --runs 10 --quick

Each run: the paper-step scenario under the paper's SMC at 500 Hz (``action_mode="direct"``), started from the
scenario's rest state moved by 1e-6 of ``state_scales()`` along a random direction (seeded per run), so that the
chaotic chattering decorrelates the runs; a random initial tangent vector; ``t_transient`` skipped (the loop's
exponent settles over its first ~300 s, docs/reproduction.md), then a fixed horizon (no sequential stop) of the
compiled backend, one exponent. The table and its JSON are those of ``scripts/calibrate_stability.py``
(``calibrate_case``): spread of the estimates over the runs / median reported standard error, target 0.7-1.4.
``scripts/calibrate_stability.py`` takes its loop row from :func:`smc_loop_run` here.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from pneutele_gym.stability.core.record import LyapunovResult


def smc_loop_run(seed: int, t_final: float = 500.0, t_transient: float = 300.0) -> LyapunovResult:
    """One independent fixed-horizon run of the paper-step SMC loop (see the module docstring)."""
    import gymnasium as gym

    import pneutele_gym.envs  # noqa: F401
    from pneutele_gym.control import SMCPolicy
    from pneutele_gym.stability import closed_loop_spectrum

    env = gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct")
    env.reset(seed=0)
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    s = base.get_state()
    v = rng.standard_normal(s.size)
    base.set_state(s + 1e-6 * base.state_scales() * v / np.linalg.norm(v))
    q0 = rng.standard_normal((s.size, 1))
    return closed_loop_spectrum(env, SMCPolicy("direct"), t_final=t_final, t_transient=t_transient, k=1,
                                reset=False, sequential=False, max_seconds=math.inf, q0=q0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--quick", action="store_true", help="100 s after a 50 s transient (a smoke test)")
    p.add_argument("--out", default="runs/calibration/calibration-loop.json")
    args = p.parse_args(argv)
    from scripts import calibrate_stability as cal

    t_final, t_tr = (150.0, 50.0) if args.quick else (500.0, 300.0)
    case = cal.Case("smc-loop", lambda seed: smc_loop_run(seed, t_final, t_tr),
                    f"paper-step SMC loop at 500 Hz, {t_final - t_tr:g} s after {t_tr:g} s", (None,), "",
                    ("lambda_1",))
    r = cal.calibrate_case(case, args.runs)
    print(cal.markdown([r], "python -m scripts.calibrate_loop" + (" --quick" if args.quick else "")))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
