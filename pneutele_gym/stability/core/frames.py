"""Tangent frames: the initial orthonormal frame, its QR re-orthonormalisation, and the state's log-norm."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def initial_frame(n: int, k: int, q0: Any = None, seed: int = 0) -> FloatArray:
    """The initial orthonormal tangent frame (n x k): ``q0`` orthonormalized, or a fixed-seed random frame.

    A random frame avoids starting exactly inside an invariant subspace (where, without round-off, a
    vector would never see a more unstable direction).
    """
    if q0 is None:
        rng = np.random.default_rng(seed)
        m = rng.standard_normal((n, k))
    else:
        m = np.array(q0, dtype=np.float64)
        if m.shape != (n, k):
            raise ValueError(f"q0 must have shape ({n}, {k}), got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError("q0 must be finite")
    q, r = np.linalg.qr(m)
    d = np.diag(r)
    if np.any(np.abs(d) <= 1e-12 * max(1.0, float(np.max(np.abs(d))))):
        raise ValueError("q0 must have linearly independent columns")
    return np.ascontiguousarray(q * np.sign(d))


def qr_update(q: FloatArray, logs: FloatArray, allow_zero: bool = False) -> FloatArray:
    """Re-orthonormalize the tangent frame (Householder QR) and add ``ln |R_ii|`` to ``logs``.

    Returns the new frame with columns signed so that ``R_ii >= 0`` (the frame then evolves continuously).
    A column annihilated by a singular map (``R_ii = 0``) adds ``-inf`` when ``allow_zero`` (the QR still
    supplies an orthonormal replacement column); otherwise it raises ``FloatingPointError``.
    """
    qn, r = np.linalg.qr(q)
    d = np.diag(r).copy()
    if not np.all(np.isfinite(d)):
        raise FloatingPointError("tangent frame became non-finite")
    zero = d == 0.0
    if zero.any() and not allow_zero:
        raise FloatingPointError("tangent frame collapsed (R_ii = 0)")
    with np.errstate(divide="ignore"):
        logs += np.log(np.abs(d))
    return np.ascontiguousarray(qn * np.where(d < 0, -1.0, 1.0))


def log_norm(x: FloatArray, scale: FloatArray) -> float:
    """``ln ||x / scale||`` (floored at ln 1e-300) for the boundedness check."""
    return math.log(max(float(np.linalg.norm(x / scale)), 1e-300))
