"""Coverage of the exponents' 95 % intervals on transient-start linear systems (analytic truths).

Cases: non-normal linear flows ``A = S T S^-1`` (``T`` upper triangular, a fixed skewed basis ``S``) and a
map ``x -> M x`` built the same way; truths are the exponents of the system actually computed (``ln |R(h mu)|
/ h`` for RK4 at step h, ``ln |eig M|`` for the map). Each case runs from several random initial frames, once
sequentially (to its stop) and once to a fixed horizon, and counts how many runs' intervals cover every
exponent, for the estimator (rates after the warm-up) and for the plain time average over the whole horizon
it replaced (rebuilt from the same run's chunks).

Usage: ``.venv/bin/python -m scripts.coverage_linear [--seeds 6] [--out runs/coverage.json]``
(writes only the JSON file it is given).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.estimators import offset_free_rates
from pneutele_gym.stability.core.verdict import Z95
from pneutele_gym.stability.flows import systems as S

SKEW = np.array([[1.0, 0.9, 0.5], [0.0, 0.5, 0.8], [0.0, 0.0, 0.3]])


def conj(diag: tuple[float, float, float], c12: float, c23: float) -> np.ndarray:
    t = np.array([[diag[0], c12, 0.0], [0.0, diag[1], c23], [0.0, 0.0, diag[2]]])
    return SKEW @ t @ np.linalg.inv(SKEW)


FLOWS = {
    "flow eig (-0.5, -2, -7), couplings 40, 25": conj((-0.5, -2.0, -7.0), 40.0, 25.0),
    "flow eig (-0.2, -0.5, -3), couplings 30, 20": conj((-0.2, -0.5, -3.0), 30.0, 20.0),
    "flow eig (-1, -1.3, -5), couplings 60, 10": conj((-1.0, -1.3, -5.0), 60.0, 10.0),
}
MAP = conj((0.95, 0.8, 0.3), 6.0, 4.0)


def rk4_truth(a: np.ndarray, h: float) -> np.ndarray:
    z = h * np.linalg.eigvals(a)
    return np.sort(np.log(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)) / h)[::-1]


def plain(res) -> tuple[np.ndarray, np.ndarray]:
    """The whole-horizon average and its interval half-width, from the run's own chunks."""
    cum = res.running * res.times[:, None]
    logs = np.diff(np.vstack([np.zeros((1, cum.shape[1])), cum]), axis=0)
    times = np.diff(np.concatenate([[0.0], res.times]))
    est = offset_free_rates(logs, times, warmup=False)
    return est.rates, Z95 * est.stderr + res.settings["roundoff"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--horizon", type=float, default=300.0, help="fixed horizon of the flows [s]")
    ap.add_argument("--out", default="runs/coverage.json")
    a = ap.parse_args(argv)
    rows = []
    for name, system in [*FLOWS.items(), ("map eig (0.95, 0.8, 0.3), couplings 6, 4", MAP)]:
        for mode in ("sequential stop", "fixed horizon"):
            cov = cov_plain = 0
            horizons, errs, errs_plain, warm = [], [], [], []
            t0 = time.perf_counter()
            for seed in range(a.seeds):
                q0 = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))[0]
                if system is MAP:
                    n = None if mode == "sequential stop" else 8192
                    res = lyapunov_spectrum_map(lambda x: MAP @ x, np.zeros(3), n, jacobian=lambda x: MAP, q0=q0,
                                                chunk_steps=8, sequential=n is None, max_seconds=math.inf)
                    truth = np.log(np.array([0.95, 0.8, 0.3]))
                else:
                    f, jac = S.linear_flow(system)
                    tf = None if mode == "sequential stop" else a.horizon
                    res = lyapunov_spectrum(f, [1.0, 0.5, -0.3], tf, dt=0.01, jacobian=jac, q0=q0,
                                            sequential=tf is None, max_seconds=math.inf)
                    truth = rk4_truth(system, res.settings["dt"])
                cov += int(np.all((res.ci95[:, 0] <= truth) & (truth <= res.ci95[:, 1])))
                pl, half = plain(res)
                cov_plain += int(np.all(np.abs(pl - truth) <= half))
                horizons.append(res.horizon)
                errs.append(float(np.max(np.abs(res.exponents - truth))))
                errs_plain.append(float(np.max(np.abs(pl - truth))))
                warm.append(res.warmup)
            row = {"case": name, "mode": mode, "runs": a.seeds, "covered": cov, "covered_plain": cov_plain,
                   "horizon_median": float(np.median(horizons)), "warmup_median": float(np.median(warm)),
                   "max_error": max(errs), "max_error_plain": max(errs_plain),
                   "wall": time.perf_counter() - t0}
            rows.append(row)
            print(f"{name:44s} {mode:16s} covered {cov}/{a.seeds} (plain average {cov_plain}/{a.seeds}); "
                  f"horizon {row['horizon_median']:.4g}, warm-up {row['warmup_median']:.4g}, "
                  f"max |error| {row['max_error']:.2g} (plain {row['max_error_plain']:.2g}); "
                  f"{row['wall']:.1f} s", flush=True)
    if a.out:
        path = Path(a.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
