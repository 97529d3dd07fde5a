"""Offset-free Lyapunov rates: the slope of the cumulative log-stretch after an automatic warm-up.

The cumulative log-stretch of tangent direction ``i`` after a time ``t`` is ``S_i(t) = lambda_i t + a_i +
G_i(t) + W_i(t)``: a rate, an offset ``a_i`` left by the initial frame's alignment (and by a start off the
attractor), bounded end terms ``G_i`` and a diffusive part ``W_i``. The plain time average ``S_i(T) / T``
carries the offset as an ``a_i / T`` bias that no variance-based interval sees: on a non-normal linear flow the
frame's first seconds add several e-folds, and the interval misses the eigenvalue at every horizon.

This module estimates the rate without the offset. The run is cut into chunks (the accumulator's); the
warm-up is chosen from the chunk rates, which is where a frame that has not yet converged shows:

1. *Candidate* (MSER, White 1997): the number ``d`` of leading chunks that minimises the marginal standard
   error ``sum_{j >= d} (r_j - rbar_d)^2 / (M - d)^2`` of the chunk rates ``r_j`` (summed over exponents,
   each normalised by its value at ``d = 0``), with ``d <= M / 2`` and at least :data:`MIN_CHUNKS_SE` chunks
   left. It cuts the start while its rates lie further from the rest than the rest's own scatter.
2. *Test*: the candidate is used only if the offset it removes is significant: ``Delta_i = S_i(t_d) -
   lambda_i t_d`` (``lambda_i`` from the chunks after ``d``) exceeds ``z`` times its standard deviation under
   stationarity, ``sqrt(sigma_i^2 t_d + c_i + (t_d se_i)^2)`` (``sigma^2``, ``c`` from the variogram of the
   retained chunks, see :func:`variogram_stderr`), for some exponent, with ``z`` the normal quantile
   of ``1 - 0.01 / (2 k)``, and exceeds the round-off floor ``roundoff * t_d``. A stationary run therefore
   keeps all its data (its intervals are those of the plain average) in all but ~1 % of runs.

The rate is then ``(S_i(T) - S_i(t_d)) / (T - t_d)``: the slope of the cumulative log-stretch over the
retained chunks with the offset as a free intercept (the mean of the retained chunk increments, the least
squares drift of a process with serially correlated increments). Its standard error comes from the same
chunks: the variogram estimate ``sqrt(sigma^2 T' + c) / T'`` over the retained duration ``T'``, which accounts
for the serial correlation of the increments and for the end terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Fewest chunks for a standard error (fewer: ``nan``, nothing decided).
MIN_CHUNKS_SE = 16
#: Largest share of the chunks a warm-up may remove.
MAX_WARMUP_FRACTION = 0.5
#: Two-sided error rate of the offset test (split over the exponents).
OFFSET_TEST_ALPHA = 0.01


def _wls_line(x: FloatArray, y: FloatArray, w: FloatArray) -> tuple[float, float]:
    """Weighted least squares ``y = a x + c`` with ``a, c >= 0`` (a constrained coefficient is refitted)."""
    sw = float(w.sum())
    sx = float((w * x).sum())
    sy = float((w * y).sum())
    sxx = float((w * x * x).sum())
    sxy = float((w * x * y).sum())
    det = sw * sxx - sx * sx
    if det > 0:
        a = (sw * sxy - sx * sy) / det
        c = (sy - a * sx) / sw
    else:
        a, c = -1.0, -1.0
    if a < 0 or c < 0 or not (math.isfinite(a) and math.isfinite(c)):
        # the better of the two one-parameter fits
        c_only = sy / sw
        a_only = sxy / sxx if sxx > 0 else 0.0
        r_c = float((w * (y - c_only) ** 2).sum())
        r_a = float((w * (y - a_only * x) ** 2).sum())
        a, c = (0.0, max(c_only, 0.0)) if r_c <= r_a else (max(a_only, 0.0), 0.0)
    return a, c


def variogram_stderr(chunk_logs: FloatArray, chunk_times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Standard error of the time-averaged exponents from the variogram of the cumulative log-stretch.

    With ``W(t)`` the cumulative ``ln R_ii`` minus ``lambda_hat t``, the variogram ``D(s) = <(W(t + s) -
    W(t))^2>`` of a stationary run is, for lags beyond the correlation time, ``D(s) = sigma^2 s + c``:
    ``sigma^2`` is the long-run (diffusive) variance of a genuine time average, ``c = 2 var(G)`` the
    contribution of end terms ``G(x_T) - G(x_0)`` (for the zero exponent of a flow, ``G = ln |f(x)|`` plus
    the frame's angle; for the logistic map, the log-derivative of its conjugacy to the tent map, which is
    all of it). The variance of the whole sum over the run length ``T`` is then ``sigma^2 T + c``, and the
    standard error of ``lambda_hat`` is ``sqrt(sigma^2 T + c) / T``.

    ``D`` is measured with overlapping windows at about 12 lags spaced geometrically from ``T/32`` to
    ``T/4`` (at least one chunk), the diffusive part scaled by the Brownian-bridge factor ``(1 - s/T)``
    (``lambda_hat`` is estimated from the same run), and the line is fitted by weighted least squares with
    ``a, c >= 0`` (weights: inverse variance of an overlapping-window estimate, ``~ (s/T) D(s)^2``).

    Args:
        chunk_logs: (M, k) finite sums of ``ln |R_ii|`` per chunk (nearly equal chunk durations).
        chunk_times: (M,) chunk durations.

    Returns:
        ``(stderr, sigma2, offset)``, each of shape (k,); ``nan`` with fewer than :data:`MIN_CHUNKS_SE` chunks.
    """
    m, k = chunk_logs.shape
    nan = np.full(k, np.nan)
    if m < MIN_CHUNKS_SE:
        return nan, nan.copy(), nan.copy()
    total = float(chunk_times.sum())
    mu = chunk_logs.sum(axis=0) / total
    w = np.vstack([np.zeros((1, k)), np.cumsum(chunk_logs - chunk_times[:, None] * mu[None, :], axis=0)])
    tau = total / m
    lo = max(1, m // 32)
    hi = max(lo + 1, m // 4)
    lags = np.unique(np.round(np.geomspace(lo, hi, 12)).astype(int))
    x = lags * tau * (1.0 - lags / m)
    d = np.array([np.mean((w[lag:] - w[:-lag]) ** 2, axis=0) for lag in lags])  # (n_lags, k)
    se = np.empty(k)
    s2 = np.empty(k)
    off = np.empty(k)
    for i in range(k):
        dmax = float(np.max(d[:, i]))
        if not (math.isfinite(dmax) and dmax > 0):  # no fluctuation at all (e.g. a linear flow)
            se[i] = 0.0 if dmax == 0 else np.nan
            s2[i] = off[i] = se[i]
            continue
        di = d[:, i] / dmax  # fit in units of the largest value (no under- or overflow in the weights)
        model = np.maximum(di, 1e-12)
        a = c = 0.0
        for _ in range(2):  # weights from the data first, then from the fitted line
            wt = (m - lags + 1) / (lags * model**2)
            a, c = _wls_line(x, di, wt / wt.max())
            model = np.maximum(a * x + c, 1e-12)
        s2[i], off[i] = a * dmax, c * dmax
        se[i] = math.sqrt(max(s2[i] * total + off[i], 0.0)) / total
    return se, s2, off


@dataclass(frozen=True)
class RateEstimate:
    """Offset-free rates of the tangent directions (columns in the order given, not sorted).

    Attributes:
        rates: (k,) the rate of each direction after the warm-up (``-inf`` for an annihilated direction).
        stderr: (k,) standard errors (variogram of the retained chunks; ``nan`` with too few chunks).
        warmup_chunks: leading chunks removed (0: none).
        warmup: their duration (time units of the rates).
        offset: (k,) ``S_i(t_d) - rate_i t_d``, the log-stretch the warm-up removed beyond the rate (e-folds).
        offset_z: (k,) ``offset`` in units of its standard deviation under stationarity (``nan`` if 0 chunks
            were tested).
        candidate_chunks: the MSER candidate (used only if the offset test rejects stationarity).
        long_run_variance, end_variance: (k,) ``sigma^2`` and ``c`` of the retained chunks' variogram.
        retained_time: ``T - t_d``.
        remnant: (k,) a transient left in the retained chunks: ``|rate - rate of their second half|`` where
            that drift exceeds ``z`` times its standard deviation (from the second half's variogram), else 0.
            It is added to the interval's half-width (a deterministic error no variance sees).
        converged: False when the warm-up reached its cap (half the chunks) and the start of the retained
            chunks still carries a significant offset: the frame has not converged within the run.
    """

    rates: FloatArray
    stderr: FloatArray
    warmup_chunks: int
    warmup: float
    offset: FloatArray
    offset_z: FloatArray
    candidate_chunks: int
    long_run_variance: FloatArray
    end_variance: FloatArray
    retained_time: float
    converged: bool = True
    remnant: FloatArray | None = None
    unconverged_shift: FloatArray | None = None


def mser_candidate(chunk_logs: FloatArray, chunk_times: FloatArray, *, min_keep: int = MIN_CHUNKS_SE,
                   max_fraction: float = MAX_WARMUP_FRACTION) -> int:
    """The MSER truncation point ``d`` of the chunk rates (summed over the finite columns, each normalised).

    Args:
        chunk_logs: (M, k) log-stretch per chunk.
        chunk_times: (M,) chunk durations.
        min_keep: fewest chunks left after the truncation.
        max_fraction: largest share of the chunks removed.

    Returns:
        ``d`` in ``[0, min(max_fraction M, M - min_keep)]`` (0 when the run is too short or has no scatter).
    """
    logs = np.asarray(chunk_logs, dtype=np.float64)
    times = np.asarray(chunk_times, dtype=np.float64)
    m = logs.shape[0]
    d_max = min(int(max_fraction * m), m - int(min_keep))
    if d_max <= 0:
        return 0
    cols = np.all(np.isfinite(logs), axis=0)
    if not np.any(cols):
        return 0
    r = logs[:, cols] / times[:, None]
    # tail sums from index d to the end, d = 0..m-1
    s1 = np.cumsum(r[::-1], axis=0)[::-1]
    s2 = np.cumsum((r * r)[::-1], axis=0)[::-1]
    cnt = (m - np.arange(m))[:, None].astype(np.float64)
    ss = np.maximum(s2 - s1 * s1 / cnt, 0.0)  # sum of squared deviations of the tail
    mser = ss / cnt**2
    base = mser[0]
    use = base > 0
    if not np.any(use):
        return 0
    obj = (mser[: d_max + 1, use] / base[use]).sum(axis=1)
    return int(np.argmin(obj))


def _offset_test(clean: FloatArray, times: FloatArray, finite_cols: npt.NDArray[np.bool_],
                 thresholds: tuple[float, float], span: tuple[int, int],
                 after: tuple[FloatArray, FloatArray, FloatArray, FloatArray]) -> tuple[bool, FloatArray, FloatArray]:
    """Is the offset of chunks ``d0:d1`` (``span``) beyond the rate of the chunks after ``d1`` significant?

    ``thresholds`` is ``(z_crit, roundoff)``; ``after`` the ``(rates, se, s2, off)`` of the chunks after ``d1``.
    The scatter expected under stationarity is the larger of the estimates from all the chunks after ``d1`` and
    from their second half (a noisier estimate alone would cut stationary runs too often).
    """
    (z_crit, roundoff), (d0, d1), (rates, se, s2, off) = thresholds, span, after
    m = clean.shape[0]
    t_d = float(times[d0:d1].sum())
    with np.errstate(invalid="ignore"):
        var = s2 * t_d + off
        tail = d1 + (m - d1) // 2
        if m - tail >= MIN_CHUNKS_SE:
            _, s2_t, off_t = variogram_stderr(clean[tail:], times[tail:])
            var = np.fmax(var, s2_t * t_d + off_t)
        delta = np.where(finite_cols, clean[d0:d1].sum(axis=0) - np.where(finite_cols, rates, 0.0) * t_d, 0.0)
        sd = np.sqrt(np.maximum(var + (t_d * se) ** 2, 0.0))
        zval = np.where(sd > 0, np.abs(delta) / np.where(sd > 0, sd, 1.0), np.where(delta != 0, np.inf, 0.0))
    zval = np.where(finite_cols & np.isfinite(se), zval, 0.0)
    return bool(np.any((zval > z_crit) & (np.abs(delta) > roundoff * t_d))), delta, zval


def offset_free_rates(chunk_logs: FloatArray, chunk_times: FloatArray, *, roundoff: float = 0.0,
                      warmup: bool = True) -> RateEstimate:
    """Rates of the cumulative log-stretch after an automatic warm-up, with their standard errors.

    See the module docstring for the rule. ``warmup=False`` keeps every chunk (the plain time average).

    Args:
        chunk_logs: (M, k) sums of ``ln |R_ii|`` per chunk (``-inf`` allowed for an annihilated direction).
        chunk_times: (M,) chunk durations (nearly equal).
        roundoff: the round-off floor of the rates (an offset below ``roundoff * t_d`` is not significant).
        warmup: whether to look for a warm-up at all.
    """
    logs = np.asarray(chunk_logs, dtype=np.float64)
    times = np.asarray(chunk_times, dtype=np.float64)
    if logs.ndim != 2 or times.shape != (logs.shape[0],) or logs.shape[0] == 0:
        raise ValueError(f"chunk_logs (M, k) and chunk_times (M,) do not match: {logs.shape}, {times.shape}")
    m, k = logs.shape
    finite_cols = np.all(np.isfinite(logs), axis=0)
    clean = np.where(np.isfinite(logs), logs, 0.0)

    def window(d: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
        t_keep = float(times[d:].sum())
        raw = logs[d:].sum(axis=0) / t_keep
        se, s2, off = variogram_stderr(clean[d:], times[d:])
        return raw, se, s2, off, t_keep

    rates0, se0, s20, off0, t0 = window(0)
    nan_k = np.full(k, np.nan)
    z_crit = NormalDist().inv_cdf(1.0 - OFFSET_TEST_ALPHA / (2.0 * max(int(finite_cols.sum()), 1)))
    d_cap = min(int(MAX_WARMUP_FRACTION * m), m - MIN_CHUNKS_SE)

    def test(d0: int, d1: int, rates: FloatArray, se: FloatArray, s2: FloatArray, off: FloatArray
             ) -> tuple[bool, FloatArray, FloatArray]:
        return _offset_test(clean, times, finite_cols, (z_crit, float(roundoff)), (d0, d1), (rates, se, s2, off))

    d = 0
    first = 0
    cur = (rates0, se0, s20, off0, t0)
    delta_total = np.zeros(k)
    z_first = nan_k
    converged = True
    shift = np.zeros(k)
    while warmup and d < d_cap:
        # the next candidate within the retained chunks (so that a slow transient is cut in steps)
        cand = mser_candidate(logs[d:], times[d:], max_fraction=1.0)
        cand = min(cand, d_cap - d)
        if cand == 0:
            break
        nxt = window(d + cand)
        sig, delta, zval = test(d, d + cand, nxt[0], nxt[1], nxt[2], nxt[3])
        if first == 0:
            first, z_first = cand, zval
        if not sig:
            break
        d += cand
        cur = nxt
        delta_total = delta_total + delta
    if warmup and d >= d_cap and d_cap > 0:
        # at the cap: is the start of what is left still off the rate of the rest? then not converged
        cand = mser_candidate(logs[d:], times[d:], max_fraction=MAX_WARMUP_FRACTION)
        if cand > 0:
            nxt = window(d + cand)
            sig, left, _ = test(d, d + cand, nxt[0], nxt[1], nxt[2], nxt[3])
            converged = not sig
            shift = np.abs(left) / max(float(times[d:].sum()), 1e-300)
    rates, se, s2, off, t_keep = cur
    remnant = _remnant(clean[d:], times[d:], rates, finite_cols, z_crit) if warmup else np.zeros(k)
    return RateEstimate(rates, se, d, float(times[:d].sum()), delta_total, z_first, first, s2, off, t_keep,
                        converged, remnant, shift)


def _remnant(logs: FloatArray, times: FloatArray, rates: FloatArray, finite_cols: npt.NDArray[np.bool_],
             z_crit: float) -> FloatArray:
    """``|rate - rate of the second half|`` where that drift is significant, else 0 (see the module doc)."""
    m, k = logs.shape
    h = m // 2
    if m - h < MIN_CHUNKS_SE:
        return np.zeros(k)
    t_h = float(times[h:].sum())
    second = logs[h:].sum(axis=0) / t_h
    _, s2, off = variogram_stderr(logs[h:], times[h:])
    # var(rate_half) from the second half's own variogram; the drift of nested estimates has half of it
    with np.errstate(invalid="ignore"):
        sd = np.sqrt(np.maximum(s2 * t_h + off, 0.0)) / t_h / math.sqrt(2.0)
        drift = np.abs(np.where(finite_cols, rates - second, 0.0))
        sig = finite_cols & np.isfinite(sd) & (drift > z_crit * sd)
    return np.where(sig, drift, 0.0)


def half_window_drift(chunk_logs: FloatArray, chunk_times: FloatArray, rates: FloatArray) -> FloatArray:
    """``|rate - rate over the second half of the chunks|``: the convergence left in the retained window."""
    logs = np.asarray(chunk_logs, dtype=np.float64)
    times = np.asarray(chunk_times, dtype=np.float64)
    m = logs.shape[0]
    if m < 2:
        return np.full(logs.shape[1], np.nan)
    h = m // 2
    with np.errstate(invalid="ignore"):
        second = logs[h:].sum(axis=0) / float(times[h:].sum())
        fin = np.isfinite(rates) & np.isfinite(second)
        return np.where(fin, np.abs(np.where(fin, rates, 0.0) - np.where(fin, second, 0.0)), 0.0)
