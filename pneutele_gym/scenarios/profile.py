"""Time profiles: constant + harmonics + steps, evaluated identically in numpy and in the kernels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pneutele_gym.params import check_finite


def _as_rows(name: str, value: object, width: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, width))
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (n, {width}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


@dataclass(frozen=True)
class Profile:
    """``p(t) = c0 + sum_k (a_k sin(w_k t) + b_k cos(w_k t)) + sum_j d_j [t >= t_j]``.

    ``harmonics`` rows are (a_k, b_k, w_k [rad/s]); ``steps`` rows are (t_j [s], d_j). Units are those of
    the quantity the profile describes (N for forces).
    """

    c0: float = 0.0
    harmonics: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    steps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "c0", check_finite("c0", self.c0))
        object.__setattr__(self, "harmonics", _as_rows("harmonics", self.harmonics, 3))
        object.__setattr__(self, "steps", _as_rows("steps", self.steps, 2))

    def value(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, self.c0)
        for a, b, w in self.harmonics:
            out = out + a * np.sin(w * t) + b * np.cos(w * t)
        for tj, dj in self.steps:
            out = out + np.where(t >= tj, dj, 0.0)
        return out

    def rate(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape)
        for a, b, w in self.harmonics:
            out = out + w * (a * np.cos(w * t) - b * np.sin(w * t))
        return out

    def __add__(self, other: Profile) -> Profile:
        return Profile(
            self.c0 + other.c0,
            np.vstack([self.harmonics, other.harmonics]),
            np.vstack([self.steps, other.steps]),
        )

    def scaled(self, k: float) -> Profile:
        h = self.harmonics.copy()
        h[:, :2] *= k
        s = self.steps.copy()
        s[:, 1] *= k
        return Profile(self.c0 * k, h, s)

    def is_zero(self) -> bool:
        return self.c0 == 0.0 and not np.any(self.harmonics[:, :2]) and not np.any(self.steps[:, 1])

    def pack(self) -> np.ndarray:
        """Kernel layout: ``[c0, n_harm, n_steps, (a, b, w)*, (t_j, d_j)*]``."""
        return np.concatenate(
            [[self.c0, len(self.harmonics), len(self.steps)], self.harmonics.ravel(), self.steps.ravel()]
        )


def smooth_random(
    rng: np.random.Generator, duration: float, band_hz: tuple[float, float], n_harmonics: int = 8
) -> Profile:
    """A seeded random smooth signal g(t), band-limited to ``band_hz``, with max |g| = 1 on [0, duration].

    A sum of ``n_harmonics`` sinusoids at random frequencies in the band with random phases and amplitudes
    falling as 1/f (smoother than white); normalized on a fine grid of the episode.
    """
    lo, hi = band_hz
    f = rng.uniform(lo, hi, n_harmonics)
    amp = rng.uniform(0.5, 1.0, n_harmonics) / f
    ph = rng.uniform(0.0, 2.0 * np.pi, n_harmonics)
    w = 2.0 * np.pi * f
    prof = Profile(0.0, np.column_stack([amp * np.cos(ph), amp * np.sin(ph), w]))
    t = np.linspace(0.0, max(duration, 1e-3), 4001)
    peak = float(np.max(np.abs(prof.value(t))))
    return prof.scaled(1.0 / peak)
