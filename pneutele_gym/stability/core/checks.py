"""Argument checks of the front doors: each returns the validated value or raises ValueError naming it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def as_state(x0: Any, name: str = "x0") -> FloatArray:
    """A finite float64 copy of a 1-D initial state, or ValueError."""
    try:
        arr = np.array(x0, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 1-D array of numbers: {exc}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def positive_time(value: Any, name: str) -> float:
    """A positive finite float, or ValueError."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number, got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


def nonnegative_time(value: Any, name: str) -> float:
    """A non-negative finite float, or ValueError."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a non-negative number, got {value!r}") from exc
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be non-negative and finite, got {value!r}")
    return v


def positive_int(value: Any, name: str, minimum: int = 1) -> int:
    """An integer >= ``minimum`` (bools rejected), or ValueError."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def n_exponents(k: Any, n: int) -> int:
    """Validated number of exponents (``None`` means all ``n``)."""
    if k is None:
        return n
    kk = positive_int(k, "k")
    if kk > n:
        raise ValueError(f"k = {kk} exceeds the state dimension {n}")
    return kk


def as_scale(scale: Any, x0: FloatArray) -> FloatArray:
    """Per-entry typical magnitudes for finite differences and norms; default ``max(|x0|, 1)``."""
    n = x0.size
    if scale is None:
        return np.maximum(np.abs(x0), 1.0)
    sc = np.array(scale, dtype=np.float64).reshape(-1) if np.ndim(scale) else np.full(n, float(scale))
    if sc.shape != (n,):
        raise ValueError(f"scale must have shape ({n},), got {sc.shape}")
    if not np.all(np.isfinite(sc) & (sc > 0)):
        raise ValueError(f"scale must be positive and finite, got {sc}")
    return sc


def budget_seconds(value: Any, name: str = "max_seconds") -> float:
    """A positive wall-clock budget in seconds (``math.inf`` allowed), or ValueError."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}") from exc
    if isinstance(value, bool) or math.isnan(v) or v <= 0:
        raise ValueError(f"{name} must be a positive number of seconds (or math.inf), got {value!r}")
    return v


def resolve_resolution(resolution: Any, tol: Any, default: float) -> float:
    """The verdict resolution: ``resolution``, else the old name ``tol``, else ``default``; ValueError if bad."""
    value = resolution if resolution is not None else tol
    if value is None:
        return float(default)
    name = "resolution" if resolution is not None else "tol"
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number, got {value!r}") from exc
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v

