"""Time profiles: constant + harmonics + steps, evaluated identically in numpy and in the kernels."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pneutele_gym.params import check_finite, check_in_range, check_positive

BAND_MAX_HZ = 20.0  #: [Hz] highest frequency of a random force or motion


def check_band(name: str, band: object) -> tuple[float, float]:
    """A (low, high) frequency band [Hz] with 0 < low < high <= BAND_MAX_HZ, or raise naming ``name``."""
    if isinstance(band, (str, bytes)) or not hasattr(band, "__len__") or len(band) != 2:
        raise ValueError(f"{name} must be (low, high) in Hz, two numbers, got {band!r}")
    lo = check_in_range(f"{name}[0]", band[0], 0.0, BAND_MAX_HZ, "Hz")  # type: ignore[index]
    hi = check_in_range(f"{name}[1]", band[1], 0.0, BAND_MAX_HZ, "Hz")  # type: ignore[index]
    check_positive(f"{name}[0]", lo)
    if not lo < hi:
        raise ValueError(f"{name} must be (low, high) with low < high, got {band!r}")
    return lo, hi



_F64 = np.dtype(np.float64)
_NO_STEPS = np.zeros((0, 2))
_NO_STEPS.flags.writeable = False
_NO_HARMONICS = np.zeros((0, 3))
_NO_HARMONICS.flags.writeable = False


@njit(cache=True)
def _all_finite(arr):  # pragma: no cover (compiled)
    """True if every entry of the float64 array ``arr`` is finite (compiled: a tenth of numpy's cost for the small
    arrays of a reset, which checks many)."""
    for x in arr.flat:
        if not math.isfinite(x):
            return False
    return True


def _finite(arr: np.ndarray) -> bool:
    """True if every entry of the float64 array ``arr`` is finite."""
    return arr.size == 0 or bool(_all_finite(arr))


@njit(cache=True)
def _scale_amplitudes(h, k):  # pragma: no cover (compiled)
    """A copy (C-ordered) of the harmonic rows ``h`` with their amplitudes (columns 0, 1) times ``k``."""
    out = np.empty(h.shape)
    for i in range(h.shape[0]):
        out[i, 0] = h[i, 0] * k
        out[i, 1] = h[i, 1] * k
        out[i, 2] = h[i, 2]
    return out


def _as_rows(name: str, value: object, width: int) -> np.ndarray:
    if type(value) is np.ndarray and value.dtype is _F64 and value.ndim == 2 and value.shape[1] == width:
        if _finite(value):
            return value  # what the checks below return for it, without their cost (a reset makes many)
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, width))
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (n, {width}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


@njit(cache=True, inline="always")
def _harm_value(c0, h, t):
    """c0 + sum_k (a_k sin(w_k t) + b_k cos(w_k t)) for harmonic rows (a_k, b_k, w_k)."""
    out = c0
    for k in range(h.shape[0]):
        wt = h[k, 2] * t
        out = out + h[k, 0] * math.sin(wt) + h[k, 1] * math.cos(wt)
    return out


@njit(cache=True, inline="always")
def _harm_rate(h, t):
    """The time derivative of :func:`_harm_value`."""
    out = 0.0
    for k in range(h.shape[0]):
        w = h[k, 2]
        wt = w * t
        out = out + w * (h[k, 0] * math.cos(wt) - h[k, 1] * math.sin(wt))
    return out


_EPS = float(np.finfo(np.float64).eps)
_ANCHOR = 32  #: grid points between exact evaluations of the harmonics in the rotation of harmonic_peak


@njit(cache=True, inline="always")
def _grid_exact(c0, h, dt, i, exact):
    """|p(i dt)| evaluated as :func:`_harm_value` does, p(i dt) memoized in ``exact`` (NaN: not yet evaluated)."""
    if math.isnan(exact[i]):
        exact[i] = _harm_value(c0, h, i * dt)
    return abs(exact[i])


@njit(cache=True, inline="always")
def _rate_sign(h, coef, ts, t, sgn, rate_err):
    """The sign (1, 0, -1) of ``sgn`` times :func:`_harm_rate` at ``t`` (within a grid step of ``ts``): from the
    Taylor polynomial ``coef`` about ``ts`` where it is farther from 0 than ``rate_err`` (the bound on its
    difference from the computed rate), else from the computed rate itself; the same sign either way."""
    d = t - ts
    approx = coef[_TAYLOR - 1]
    for j in range(_TAYLOR - 2, -1, -1):
        approx = approx * d + coef[j]
    if sgn * approx > rate_err:
        return 1
    if sgn * approx < -rate_err:
        return -1
    r = sgn * _harm_rate(h, t)
    return 1 if r > 0.0 else (-1 if r < 0.0 else 0)


_TAYLOR = 14  #: terms of the Taylor polynomial of the rate in harmonic_peak's bisection


@njit(cache=True)
def _rate_taylor(h, ts, coef):  # pragma: no cover (compiled)
    """``coef[j]``: the coefficient of d^j of the Taylor polynomial about ``ts`` of :func:`_harm_rate` (degree
    ``_TAYLOR - 1``): p'(ts + d) = sum_k (u_k cos(w_k d) + v_k sin(w_k d)), u_k = w_k (a_k C_k - b_k S_k),
    v_k = -w_k (a_k S_k + b_k C_k), S_k, C_k = sin, cos(w_k ts)."""
    coef[:] = 0.0
    for k in range(h.shape[0]):
        a = h[k, 0]
        b = h[k, 1]
        w = h[k, 2]
        wt = w * ts
        sk = math.sin(wt)
        ck = math.cos(wt)
        u = w * (a * ck - b * sk)
        v = -w * (a * sk + b * ck)
        term = 1.0  # w^j / j!
        for j in range(_TAYLOR):
            q = j % 4  # cos: +1, 0, -1, 0; sin: 0, +1, 0, -1 (coefficients of d^j / (w^j / j!))
            if q == 0:
                coef[j] += u * term
            elif q == 1:
                coef[j] += v * term
            elif q == 2:
                coef[j] -= u * term
            else:
                coef[j] -= v * term
            term *= w / (j + 1)


@njit(cache=True)
def harmonic_peak(c0, h, t_end):  # pragma: no cover (compiled)
    """max |c0 + sum_k (a_k sin(w_k t) + b_k cos(w_k t))| over [0, t_end] (``t_end > 0``, at least one row of
    ``h``), exact to rounding: the grid search and bisection that :meth:`Profile.peak_abs` describes.

    The grid is first scanned with each harmonic advanced from point to point by angle addition (a rotation by
    w_k dt, restarted from an exact sin and cos every 32 points), whose values lie within ``tol`` of the exact
    ones; every decision is then taken on exact values (evaluated where the rotated ones cannot tell), so the
    result is the one that exact evaluation at every grid point gives, at a fraction of its sin and cos. Likewise
    the signs of the rate p' that the refinement tests (rise then fall, then each bisection step) are read from
    p''s Taylor polynomial about the grid point where it lies farther from 0 than its error bound ``rate_err``, and
    from the exact rate only where it does not: the same decisions, most of them without sin and cos.
    """
    n_h = h.shape[0]
    w_max = 0.0
    margin = 0.0
    amp_sum = 0.0
    for k in range(n_h):
        w = abs(h[k, 2])
        w_max = max(w_max, w)
        amp = math.hypot(h[k, 0], h[k, 1])
        amp_sum += amp
        margin += amp * w * w
    n = max(2, int(math.ceil(t_end * w_max / (2.0 * math.pi) * 32.0)) + 1)
    dt = t_end / (n - 1)
    margin *= dt * dt / 8.0
    # bound on |rotated - exact|: the argument's rounding (eps |w t|) and the rotation's (a few eps per point)
    # for each harmonic, with a safety factor 8
    tol = 8.0 * 8.0 * _EPS * ((w_max * t_end + 4.0 * _ANCHOR) * amp_sum + abs(c0))
    s1 = np.empty(n_h)
    c1 = np.empty(n_h)
    sn = np.empty(n_h)
    cs = np.empty(n_h)
    for k in range(n_h):
        s1[k] = math.sin(h[k, 2] * dt)
        c1[k] = math.cos(h[k, 2] * dt)
    va = np.empty(n)
    best_a = 0.0
    for i in range(n):
        if i % _ANCHOR == 0:
            t = i * dt
            for k in range(n_h):
                wt = h[k, 2] * t
                sn[k] = math.sin(wt)
                cs[k] = math.cos(wt)
        else:
            for k in range(n_h):
                s_k = sn[k]
                c_k = cs[k]
                sn[k] = s_k * c1[k] + c_k * s1[k]
                cs[k] = c_k * c1[k] - s_k * s1[k]
        out = c0
        for k in range(n_h):
            out = out + h[k, 0] * sn[k] + h[k, 1] * cs[k]
        va[i] = abs(out)
        best_a = max(best_a, va[i])
    # bound on |Taylor polynomial of the rate - the rate as _harm_rate computes it| within dt of a grid point: the
    # rate's own rounding (its arguments', sin and cos, the sum over harmonics), the polynomial's (coefficients from
    # the grid point's sin and cos, Horner's sum) and the truncation (below 1e-20 of it: |w dt| < 0.2), safety 8
    rate_err = 0.0
    for k in range(n_h):
        w = abs(h[k, 2])
        rate_err += w * (abs(h[k, 0]) + abs(h[k, 1])) * (2.0 * w * t_end + 3.0 * n_h + 64.0)
    rate_err *= 8.0 * _EPS
    coef = np.empty(_TAYLOR)
    exact = np.full(n, np.nan)
    best = 0.0  # the largest exact grid value: at a point whose rotated value is within 2 tol of the largest
    for i in range(n):
        if va[i] >= best_a - 2.0 * tol:
            best = max(best, _grid_exact(c0, h, dt, i, exact))
    found = 0.0
    for i in range(1, n - 1):
        # a grid maximum close enough to the largest to hold the peak: refine it on its two grid intervals
        if not (va[i] >= va[i - 1] - 2.0 * tol and va[i] >= va[i + 1] - 2.0 * tol and va[i] >= best - margin - tol):
            continue  # not one even allowing for the rotation's error
        v_i = _grid_exact(c0, h, dt, i, exact)
        if not (v_i >= _grid_exact(c0, h, dt, i - 1, exact) and v_i >= _grid_exact(c0, h, dt, i + 1, exact)
                and v_i >= best - margin):
            continue
        ts = i * dt
        sgn = np.sign(exact[i])  # of p(ts), evaluated above
        lo = max(ts - dt, 0.0)
        hi = min(ts + dt, t_end)
        # every sign of the exact rate below comes from its Taylor polynomial about ts where that is farther from 0
        # than both errors can reach (the same decision, without the sin and cos), else from the exact rate itself
        _rate_taylor(h, ts, coef)
        if not (_rate_sign(h, coef, ts, lo, sgn, rate_err) >= 0 and _rate_sign(h, coef, ts, hi, sgn, rate_err) <= 0):
            continue  # |p| does not rise then fall: no maximum inside
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if mid == lo or mid == hi:
                break  # lo and hi are adjacent (or equal) numbers: the remaining bisections would change nothing
            if _rate_sign(h, coef, ts, mid, sgn, rate_err) >= 0:
                lo = mid
            else:
                hi = mid
        found = max(found, abs(_harm_value(c0, h, 0.5 * (lo + hi))))
    return max(best, found)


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

    @classmethod
    def from_arrays(cls, c0: float, harmonics: np.ndarray, steps: np.ndarray) -> Profile:
        """A profile from a float ``c0`` and float64 arrays of shapes (n, 3) and (m, 2) that the caller computed
        (a scenario's draws): only their finiteness is checked (the full checks of the constructor cost more
        than a reset's whole draw). The arrays are kept, not copied: they must not be changed afterwards."""
        if not (math.isfinite(c0) and _finite(harmonics) and _finite(steps)):
            return cls(c0, harmonics, steps)  # raises, naming what is not finite
        return cls._checked(float(c0), harmonics, steps)

    @classmethod
    def _checked(cls, c0: float, harmonics: np.ndarray, steps: np.ndarray) -> Profile:
        """The profile of values already checked (a float ``c0``, finite float64 arrays of shapes (n, 3), (m, 2))."""
        prof = object.__new__(cls)
        prof.__dict__.update(c0=c0, harmonics=harmonics, steps=steps)  # what the frozen fields hold, set at once
        return prof

    def __add__(self, other: Profile) -> Profile:
        c0 = self.c0 + other.c0
        if not math.isfinite(c0):
            return Profile(c0)  # raises, naming c0 (the tables are both profiles' own rows: finite)
        if not (len(other.harmonics) or len(other.steps)):
            return Profile._checked(c0, self.harmonics, self.steps)
        if not (len(self.harmonics) or len(self.steps)):
            return Profile._checked(c0, other.harmonics, other.steps)
        return Profile._checked(c0, np.concatenate((self.harmonics, other.harmonics)),
                                np.concatenate((self.steps, other.steps)))

    def scaled(self, k: float) -> Profile:
        h = _scale_amplitudes(self.harmonics, float(k))
        s = self.steps
        if len(s):
            s = s.copy()
            s[:, 1] *= k
        return Profile.from_arrays(self.c0 * k, h, s)

    def peak_abs(self, t_end: float) -> float:
        """max |p(t)| over [0, t_end], exact to rounding (for profiles without steps).

        A grid of 32 points per period of the fastest harmonic finds every candidate: between grid points |p|
        exceeds its grid maximum by at most max|p''| h^2 / 8, so only grid maxima within that margin can hold
        the peak; each is then refined by bisection of p'(t) = 0 in its grid interval (compiled:
        :func:`harmonic_peak`).
        """
        if len(self.steps):
            raise ValueError("peak_abs handles profiles without steps")
        t_end = float(t_end)
        if len(self.harmonics) == 0 or t_end <= 0.0:
            return abs(self.c0) if len(self.harmonics) == 0 else float(abs(self.value(0.0)))
        return float(harmonic_peak(self.c0, self.harmonics, t_end))

    def is_zero(self) -> bool:
        if not (len(self.harmonics) or len(self.steps)):
            return self.c0 == 0.0
        return self.c0 == 0.0 and not np.any(self.harmonics[:, :2]) and not np.any(self.steps[:, 1])

    def pack(self) -> np.ndarray:
        """Kernel layout: ``[c0, n_harm, n_steps, (a, b, w)*, (t_j, d_j)*]``."""
        out = np.empty(self.packed_size)
        self.pack_into(out, 0)
        return out

    @property
    def packed_size(self) -> int:
        """The length of :meth:`pack`'s array."""
        return 3 + 3 * len(self.harmonics) + 2 * len(self.steps)

    def pack_into(self, out: np.ndarray, offset: int) -> None:
        """Write :meth:`pack`'s array into ``out[offset:offset + packed_size]``."""
        n_h, n_s = len(self.harmonics), len(self.steps)
        out[offset] = self.c0
        out[offset + 1] = n_h
        out[offset + 2] = n_s
        o = offset + 3
        if n_h:
            out[o:o + 3 * n_h] = self.harmonics.ravel()
        if n_s:
            out[o + 3 * n_h:o + 3 * n_h + 2 * n_s] = self.steps.ravel()


def constant(c0: float = 0.0) -> Profile:
    """The constant profile ``p(t) = c0`` (``Profile(c0)`` without the constructor's checks of empty tables: a reset
    makes many; its empty tables are read-only)."""
    c0 = float(c0)
    if not math.isfinite(c0):
        return Profile(c0)  # raises, naming c0
    return Profile._checked(c0, _NO_HARMONICS, _NO_STEPS)


#: p(t) = 0, shared (immutable: a frozen profile whose empty tables are read-only)
ZERO = constant(0.0)


@njit(cache=True)
def _smooth_rows(f, amp, cos_ph, sin_ph, two_pi):  # pragma: no cover (compiled)
    """Harmonic rows (a / f cos(ph), a / f sin(ph), 2 pi f) of :func:`smooth_random`, the operations of numpy's
    ``amp = a / f``, ``amp * cos_ph``, ``amp * sin_ph``, ``two_pi * f`` in one loop."""
    h = np.empty((f.shape[0], 3))
    for i in range(f.shape[0]):
        a = amp[i] / f[i]
        h[i, 0] = a * cos_ph[i]
        h[i, 1] = a * sin_ph[i]
        h[i, 2] = two_pi * f[i]
    return h


def smooth_random(
    rng: np.random.Generator, duration: float, band_hz: tuple[float, float], n_harmonics: int = 8
) -> Profile:
    """A seeded random smooth signal g(t), band-limited to ``band_hz``, with max |g| = 1 on [0, duration].

    A sum of ``n_harmonics`` sinusoids at random frequencies in the band with random phases and amplitudes
    falling as 1/f (smoother than white); normalized by its exact peak over the episode
    (:meth:`Profile.peak_abs`).
    """
    lo, hi = band_hz
    f = rng.uniform(lo, hi, n_harmonics)
    amp = rng.uniform(0.5, 1.0, n_harmonics)
    ph = rng.uniform(0.0, 2.0 * np.pi, n_harmonics)
    h = _smooth_rows(f, amp, np.cos(ph), np.sin(ph), 2.0 * np.pi)
    prof = Profile.from_arrays(0.0, h, _NO_STEPS)
    return prof.scaled(1.0 / prof.peak_abs(duration))
