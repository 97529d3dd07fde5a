"""What a marginal verdict means: the neutral directions and the largest exponent transverse to them.

A "marginal" verdict says that the largest exponent is zero at the resolution. That alone does not tell a loop
that settles onto a family of rest states (a line or plane of equilibria: neutral along the family, attracting
across it) from one that drifts. The Lyapunov vectors do:

* the exponents that are zero at the resolution (``-delta <= lo_i`` and ``hi_i <= delta`` for their 95 %
  intervals), ``n0`` of them, are the leading ones (a marginal verdict has none positive beyond ``delta``);
* the first ``n0`` columns of the final orthonormal frame ``Q`` of the forward (Benettin) run span the
  neutral subspace at the final state: the span of the first ``j`` columns converges to the span of the first
  ``j`` covariant Lyapunov vectors there (the backward Oseledets subspace), so for a flow at an equilibrium it
  is the eigenspace of the ``n0`` eigenvalues nearest zero, the tangent of the set of equilibria. (A single
  column beyond the first is a *backward* Lyapunov vector, not covariant; only the span is reported, so no
  backward pass is needed for it.)
* the largest exponent transverse to them is ``lambda_{n0+1}`` with its interval: when it is negative beyond
  the resolution, every perturbation off the neutral subspace decays (attracting transversally).

The frame lives in the coordinates the driver integrated (the state's own units for flows). Directions are
named by their largest components measured in the state's typical magnitudes (``scale``), so that a pressure
in Pa and a position in m are compared as relative changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class NeutralReport:
    """The neutral subspace of a marginal result and the largest exponent transverse to it.

    Attributes:
        n_neutral: number of exponents zero at the resolution (the leading ones).
        basis: (n, n_neutral) orthonormal basis of the neutral subspace (state coordinates).
        components: for each basis vector, its largest components ``(name, weight)`` in scaled coordinates
            (weights: entries of the unit vector ``v_j / scale_j``, normalised; sign kept).
        transverse_exponent: ``lambda_{n0+1}`` (``nan`` when every computed exponent is neutral).
        transverse_ci95: its 95 % interval (``[nan, nan]`` likewise).
        attracting: whether the transverse interval lies below ``-resolution``.
    """

    n_neutral: int
    basis: FloatArray
    components: tuple[tuple[tuple[str, float], ...], ...]
    transverse_exponent: float
    transverse_ci95: FloatArray
    attracting: bool

    def describe(self, units: str = "1/s") -> str:
        """One line: ``marginal: one neutral direction (...); attracting transversally at lambda_2 = ...``."""
        words = {1: "one neutral direction", 2: "two neutral directions", 3: "three neutral directions"}
        head = words.get(self.n_neutral, f"{self.n_neutral} neutral directions")
        named = "; ".join(", ".join(f"{name} {w:+.2f}" for name, w in comp) for comp in self.components)
        text = f"marginal: {head} ({named})"
        if not math.isfinite(self.transverse_exponent):
            return text + "; no transverse exponent computed (raise k)"
        lo, hi = self.transverse_ci95
        j = self.n_neutral + 1
        how = "attracting transversally" if self.attracting else "not decided transversally"
        return (f"{text}; {how} at lambda_{j} = {self.transverse_exponent:.4g} {units} "
                f"[{lo:.4g}, {hi:.4g}]")


def neutral_count(ci95: Any, resolution: float) -> int:
    """Leading exponents whose 95 % interval lies within ``+-resolution`` (stops at the first that does not)."""
    ci = np.asarray(ci95, dtype=np.float64)
    res = float(resolution)
    n0 = 0
    for lo, hi in ci:
        if math.isfinite(lo) and math.isfinite(hi) and lo >= -res and hi <= res:
            n0 += 1
        else:
            break
    return n0


def name_components(vector: Any, scale: Any = None, names: tuple[str, ...] | None = None,
                    n_top: int = 3, min_weight: float = 0.1) -> tuple[tuple[str, float], ...]:
    """The largest components of ``vector`` in scaled coordinates ``v_j / scale_j`` (unit norm, sign of the
    largest made positive): up to ``n_top`` entries with ``|weight| >= min_weight``, largest first."""
    v = np.asarray(vector, dtype=np.float64).reshape(-1)
    sc = np.ones_like(v) if scale is None else np.broadcast_to(np.asarray(scale, dtype=np.float64), v.shape)
    if np.any(~np.isfinite(sc)) or np.any(sc <= 0):
        raise ValueError(f"scale must be positive and finite, got {scale!r}")
    w = v / sc
    norm = float(np.linalg.norm(w))
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError("the direction is zero or not finite")
    w = w / norm
    idx = np.argsort(-np.abs(w), kind="stable")
    if w[idx[0]] < 0:
        w = -w
    labels = names if names is not None and len(names) == v.size else tuple(f"x{i + 1}" for i in range(v.size))
    out = [(labels[i], float(w[i])) for i in idx[:n_top] if abs(w[i]) >= min_weight]
    return tuple(out) if out else ((labels[idx[0]], float(w[idx[0]])),)


def neutral_report(exponents: Any, ci95: Any, frame: Any, *, resolution: float, order: Any = None,
                   scale: Any = None, names: tuple[str, ...] | None = None) -> NeutralReport | None:
    """The neutral subspace and transverse exponent, or ``None`` when the leading exponent is not neutral.

    Args:
        exponents: (k,) exponents, largest first; ci95: (k, 2) their 95 % intervals.
        frame: (n, k) the final orthonormal frame in QR column order.
        resolution: the verdict's resolution.
        order: the sorting permutation (sorted index -> QR column), unused for the span (the span of the
            leading QR columns is the leading subspace whatever the order of nearly equal estimates).
        scale, names: typical magnitudes and names of the state entries (for naming the directions).
    """
    del order
    lam = np.asarray(exponents, dtype=np.float64)
    ci = np.asarray(ci95, dtype=np.float64)
    q = np.asarray(frame, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != lam.size:
        raise ValueError(f"frame must have shape (n, {lam.size}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("frame is not finite")
    n0 = neutral_count(ci, resolution)
    if n0 == 0:
        return None
    basis, _ = np.linalg.qr(q[:, :n0])
    comps = tuple(name_components(basis[:, j], scale, names) for j in range(n0))
    if n0 < lam.size:
        t_lam = float(lam[n0])
        t_ci = ci[n0].copy()
        attracting = bool(t_ci[1] < -float(resolution))
    else:
        t_lam, t_ci, attracting = math.nan, np.array([math.nan, math.nan]), False
    return NeutralReport(n0, basis, comps, t_lam, t_ci, attracting)


def subspace_angles(a: Any, b: Any, scale: Any = None) -> FloatArray:
    """Principal angles [rad] between the column spans of ``a`` and ``b`` (in scaled coordinates
    ``v / scale`` when ``scale`` is given), smallest first."""
    ma = np.asarray(a, dtype=np.float64)
    mb = np.asarray(b, dtype=np.float64)
    if ma.ndim == 1:
        ma = ma[:, None]
    if mb.ndim == 1:
        mb = mb[:, None]
    if ma.shape[0] != mb.shape[0]:
        raise ValueError(f"a and b must have the same number of rows, got {ma.shape} and {mb.shape}")
    if scale is not None:
        sc = np.asarray(scale, dtype=np.float64).reshape(-1, 1)
        ma, mb = ma / sc, mb / sc
    qa, _ = np.linalg.qr(ma)
    qb, _ = np.linalg.qr(mb)
    s = np.clip(np.linalg.svd(qa.T @ qb, compute_uv=False), -1.0, 1.0)
    return np.sort(np.arccos(s))
