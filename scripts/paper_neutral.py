"""The neutral directions of the paper's continuous loop (eq. 31) against its plane of equilibria (eq. 41).

Runs Table 2's protocol (:func:`pneutele_gym.stability.studies.paper.table2`: RK4 with the tangent, the fixed-point tail
to 5000 s), takes the neutral subspace the result reports (the leading columns of the final frame whose
exponents are zero at the resolution) and prints its principal angles to

* the tangent of the plane of eq. 41, ``A (dP1 - dP2) - sigma_0 dz = 0`` with every other state fixed, and
* the null space of the central-difference Jacobian at the final state.

Usage: ``.venv/bin/python -m scripts.paper_neutral [--dt 1e-5] [--resolution 0.05]
[--out runs/paper_neutral.json]`` (writes only the JSON file it is given).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from pneutele_gym.stability.core.jacobians import fd_jacobian
from pneutele_gym.stability.core.neutral import subspace_angles
from pneutele_gym.stability.studies.paper import table2
from pneutele_gym.stability.studies.paper_loop import paper_closed_loop


def plane_tangent(A: float, sigma_0: float) -> np.ndarray:
    """(9, 2) basis of the tangent of eq. 41's plane: (dP1, dP2, dz) with A (dP1 - dP2) = sigma_0 dz."""
    basis = np.zeros((9, 2))
    basis[2, 0] = basis[3, 0] = 1.0  # equal pressure change
    basis[2, 1] = sigma_0 / A  # a bristle deflection balanced by a pressure difference
    basis[5, 1] = 1.0
    return basis


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--t-final", type=float, default=5000.0)
    ap.add_argument("--out", default="runs/paper_neutral.json")
    a = ap.parse_args(argv)
    wall0 = time.perf_counter()
    system = paper_closed_loop()
    t2 = table2(dt=a.dt, t_final=a.t_final, resolution=a.resolution, one_sided=False, system=system)
    res = t2.result
    print(res.summary())
    scales = np.asarray(system.state_scales, dtype=np.float64)
    plane = plane_tangent(system.params.A, system.params.sigma_0)
    jac = fd_jacobian(system.rhs, res.final_state, scales, rel_step=t2.fd_steps, scheme="central")
    # J in scaled coordinates w = x / scale: D^-1 J D; its null vectors w map back to v = D w
    _, sv, vt = np.linalg.svd(jac * scales[None, :] / scales[:, None])
    null = vt[-2:].T * scales[:, None]
    out: dict[str, object] = {"dt": a.dt, "resolution": a.resolution, "exponents": res.exponents.tolist(),
                              "ci95": res.ci95.tolist(), "verdict": res.verdict, "warmup": res.warmup,
                              "neutral_summary": res.neutral_summary,
                              "smallest_singular_values_scaled_J": sv[-3:].tolist()}
    if res.neutral_direction is not None:
        nd = res.neutral_direction
        ang_plane = subspace_angles(nd, plane, scales)
        ang_null = subspace_angles(nd, null, scales)
        ang_plane_null = subspace_angles(plane, null, scales)
        print(f"neutral subspace: {nd.shape[1]} direction(s)")
        print("principal angles (scaled coordinates) to the plane of eq. 41 [rad]:", ang_plane)
        print("principal angles to the null space of J(x_final) [rad]:", ang_null)
        print("plane of eq. 41 vs null space of J(x_final) [rad]:", ang_plane_null)
        out.update({"neutral_direction": nd.tolist(), "angles_to_plane_eq41": ang_plane.tolist(),
                    "angles_to_null_space": ang_null.tolist(), "plane_vs_null_space": ang_plane_null.tolist()})
    out["wall_time"] = time.perf_counter() - wall0
    print(f"wall time {out['wall_time']:.1f} s")
    if a.out:
        path = Path(a.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1, default=lambda v: None if isinstance(v, float) and
                                   not math.isfinite(v) else v))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
