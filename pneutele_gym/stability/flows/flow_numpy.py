"""The numpy counterpart of the compiled kernel: RK4 + tangent for any Python right-hand side and Jacobian."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.frames import qr_update

FloatArray = npt.NDArray[np.float64]


def python_chunk(
    f: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    q: FloatArray,
    h: float,
    steps_per_qr: int,
    n_qr: int,
    logs: FloatArray,
) -> tuple[int, int, float, FloatArray, FloatArray, FloatArray | None]:
    """The numpy counterpart of :func:`~.flow_kernel.flow_chunk`; returns (status, step, trace, x, q, bad_state)."""
    n = x.size
    trace_int = 0.0
    step = 0

    def stage(xs: FloatArray, qs: FloatArray) -> tuple[int, FloatArray, FloatArray, float]:
        kx = np.asarray(f(xs), dtype=np.float64)
        if kx.shape != (n,):
            raise ValueError(f"f(x) must return shape ({n},), got {kx.shape}")
        if not np.all(np.isfinite(kx)):
            return 1, kx, qs, 0.0
        jm = np.asarray(jac(xs), dtype=np.float64)
        if jm.shape != (n, n):
            raise ValueError(f"the Jacobian must have shape ({n}, {n}), got {jm.shape}")
        if not np.all(np.isfinite(jm)):
            return 2, kx, qs, 0.0
        return 0, kx, jm @ qs, float(np.trace(jm))

    for _ in range(n_qr):
        for _s in range(steps_per_qr):
            st, k1, q1, t1 = stage(x, q)
            if st:
                return st, step, trace_int, x, q, x
            xs = x + 0.5 * h * k1
            st, k2, q2, t2 = stage(xs, q + 0.5 * h * q1)
            if st:
                return st, step, trace_int, x, q, xs
            xs = x + 0.5 * h * k2
            st, k3, q3, t3 = stage(xs, q + 0.5 * h * q2)
            if st:
                return st, step, trace_int, x, q, xs
            xs = x + h * k3
            st, k4, q4, t4 = stage(xs, q + h * q3)
            if st:
                return st, step, trace_int, x, q, xs
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            q = q + h / 6.0 * (q1 + 2.0 * q2 + 2.0 * q3 + q4)
            trace_int += h / 6.0 * (t1 + 2.0 * t2 + 2.0 * t3 + t4)
            if not np.all(np.isfinite(x)):
                return 1, step, trace_int, x, q, x
            step += 1
        try:
            q = qr_update(q, logs)
        except (FloatingPointError, np.linalg.LinAlgError):
            return 3, step, trace_int, x, q, x
    return 0, step, trace_int, x, q, None
