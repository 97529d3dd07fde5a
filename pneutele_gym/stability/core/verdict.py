"""The verdict rules: the verdicts and stop reasons, the error rate spent per look and the decision itself.

Verdicts (``resolution`` = delta > 0, in the exponents' units), decided on an interval ``[L, H]`` for the
*largest* exponent (see :func:`decide` for how it accounts for several exponents and for repeated looks):

* ``"exponentially stable"``: ``H < -delta`` (negative beyond the resolution);
* ``"chaotic"``: ``L > delta`` (positive beyond the resolution) and the state stayed bounded; ``"unstable"``:
  ``L > delta`` and ``ln ||x||`` grew;
* ``"marginal"``: ``-delta <= L`` and ``H <= delta``: zero at this resolution, none positive beyond it;
* ``"inconclusive"``: none of these (the interval is too wide, or it straddles ``-delta`` or ``+delta``).

The rule is symmetric: an exponent within ``+-delta`` is zero at resolution ``delta`` whatever its sign (a
zero exponent estimated with a finite-difference Jacobian is +-1e-5, not zero). A wide interval is never
called stable. See docs/stability.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

VERDICT_EXP_STABLE = "exponentially stable"
VERDICT_MARGINAL = "marginal"
VERDICT_CHAOTIC = "chaotic"
VERDICT_UNSTABLE = "unstable"
VERDICT_INCONCLUSIVE = "inconclusive"
#: Every verdict string a result can carry.
VERDICTS = (VERDICT_EXP_STABLE, VERDICT_MARGINAL, VERDICT_CHAOTIC, VERDICT_UNSTABLE, VERDICT_INCONCLUSIVE)

#: Stop reasons of a run.
STOP_DECIDED = "decided"
STOP_MAX_SECONDS = "max_seconds"
STOP_T_FINAL = "t_final"
STOP_MAX_STEPS = "max_steps"
#: A resolution-checked run whose substep counts did not agree before its budget ended (``stability.loop.resolution``).
STOP_RESOLUTION = "resolution"
STOP_REASONS = (STOP_DECIDED, STOP_MAX_SECONDS, STOP_T_FINAL, STOP_MAX_STEPS, STOP_RESOLUTION)

#: Two-sided level of the reported intervals.
CONFIDENCE = 0.95
Z95 = NormalDist().inv_cdf(0.5 + CONFIDENCE / 2.0)

def roundoff_floor(n: int, qr_time: float) -> float:
    """``16 n eps / qr_time``: the exponent size a QR every ``qr_time`` cannot resolve in float64."""
    return 16.0 * n * float(np.finfo(np.float64).eps) / qr_time




def batch_means(chunk_logs: FloatArray, chunk_times: FloatArray, n_batches: int) -> tuple[FloatArray, FloatArray]:
    """Plain (non-overlapping) batch-means standard error of time-averaged exponents.

    Kept as a reference estimator; the results use :func:`variogram_stderr`, which is calibrated also
    when the finite-time fluctuation is dominated by end effects (a zero exponent of a flow, the logistic
    map), where batch means overstate the error by ``sqrt(n_batches)``.

    Args:
        chunk_logs: (R, k) sums of ``ln |R_ii|`` over consecutive chunks of the accumulation period.
        chunk_times: (R,) durations of the chunks (time units of the exponents).
        n_batches: number of contiguous batches the chunks are grouped into (clipped to ``[2, R]``).

    Returns:
        ``(batch_exponents, stderr)``: the (B, k) exponent estimate of each batch and the (k,) standard error
        of the overall estimate. With fewer than two chunks the standard error is ``nan``.
    """
    r = chunk_logs.shape[0]
    if r < 2:
        return chunk_logs / np.maximum(chunk_times[:, None], 1e-300), np.full(chunk_logs.shape[1], np.nan)
    b = int(min(max(n_batches, 2), r))
    groups = np.array_split(np.arange(r), b)
    logs = np.array([chunk_logs[g].sum(axis=0) for g in groups])
    times = np.array([chunk_times[g].sum() for g in groups])
    lam = logs / times[:, None]
    w = times / times.sum()
    mean = (w[:, None] * lam).sum(axis=0)
    var = (w[:, None] * (lam - mean) ** 2).sum(axis=0) * b / (b - 1)
    return lam, np.sqrt(var / b)


def look_alpha(look: int, sequential: bool, alpha: float = 1.0 - CONFIDENCE) -> float:
    """The error rate spent at decision look ``look`` (1, 2, ...).

    A single (fixed-horizon) look uses ``alpha``; a sequential run spends ``alpha / (j (j + 1))`` at look
    ``j``, which sums to ``alpha`` over any number of looks, so the chance that *any* look decides wrongly
    stays below ``alpha`` (a Bonferroni confidence sequence).
    """
    if not sequential:
        return alpha
    j = max(int(look), 1)
    return alpha / (j * (j + 1))


@dataclass(frozen=True)
class Decision:
    """A verdict at one look.

    Attributes:
        verdict: one of :data:`VERDICTS` (``"inconclusive"`` while nothing is decided).
        decided: whether the verdict is one of the four decided ones.
        interval: ``[L, H]``, the interval for the largest exponent the verdict was read from.
        z: the normal quantile used for each exponent's half-width.
        n_competing: exponents that could be the largest (their 95 % interval reaches the leader's).
        reason: a short explanation (e.g. why it is not decided).
    """

    verdict: str
    decided: bool
    interval: FloatArray
    z: float
    n_competing: int
    reason: str


def decide(
    exponents: FloatArray,
    stderr: FloatArray,
    *,
    resolution: float,
    alpha: float = 1.0 - CONFIDENCE,
    growth: float = 0.0,
    horizon: float = math.inf,
    roundoff: float = 0.0,
    bias: Any = None,
) -> Decision:
    """The verdict for exponents (largest first) with standard errors, at ``resolution``.

    The largest exponent is ``max_i lambda_i``; any exponent whose 95 % interval reaches the lower end of the
    leader's could be it (``m`` such exponents). Each of these gets the interval ``lambda_i +- z se_i`` with
    ``z`` the normal quantile of ``1 - alpha / (2 m)`` (Bonferroni), and the interval for the largest exponent
    is ``[max_i lo_i, max_i hi_i]`` (it covers the maximum whenever every individual interval covers its
    exponent). Verdicts as in the module docstring; a positive exponent is "unstable" when ``ln ||x||``
    grew by more than ``max(ln 10, lambda_1 T / 8)`` from the first half of the run to the second
    (``growth``), "chaotic" when it did not although ``lambda_1 T / 8 >= ln 10`` (a growth at a quarter of the
    rate lambda_1 would have shown), and undecided before that.

    ``roundoff`` (>= 0) is the size below which an exponent cannot be told from zero in floating point (the
    drivers pass ``16 n eps / QR interval``: each re-orthonormalisation changes ``ln R_ii`` by a few ``eps``);
    the resolution used is ``max(resolution, roundoff)``.

    ``bias`` (optional, (k,) >= 0, same order as ``exponents``) is a deterministic error bound added to each
    half-width (the transient left after the warm-up, :mod:`.estimators`).
    """
    lam = np.asarray(exponents, dtype=np.float64)
    se = np.asarray(stderr, dtype=np.float64)
    res = max(float(resolution), float(roundoff))  # below round-off nothing is resolved
    nan2 = np.array([np.nan, np.nan])
    if lam.size == 0 or not math.isfinite(float(lam[0])) and float(lam[0]) > 0:
        return Decision(VERDICT_INCONCLUSIVE, False, nan2, math.nan, 0, "no finite leading exponent")
    if not math.isfinite(float(lam[0])):  # every direction annihilated: -inf
        return Decision(VERDICT_EXP_STABLE, True, np.array([-np.inf, -np.inf]), math.nan, 1, "all exponents -inf")
    se_f = np.where(np.isfinite(lam), se, 0.0)
    b = np.zeros(lam.size) if bias is None else np.where(np.isfinite(lam), np.asarray(bias, dtype=np.float64), 0.0)
    if not math.isfinite(float(se_f[0])):
        return Decision(VERDICT_INCONCLUSIVE, False, nan2, math.nan, 0, "too few chunks for a standard error")
    lo95 = lam - Z95 * se_f - b
    hi95 = lam + Z95 * se_f + b
    with np.errstate(invalid="ignore"):
        comp = np.isfinite(lam) & (hi95 >= lo95[0])
    comp[0] = True
    if not np.all(np.isfinite(se_f[comp])):
        return Decision(VERDICT_INCONCLUSIVE, False, nan2, math.nan, 0, "standard error missing")
    m = int(comp.sum())
    z = NormalDist().inv_cdf(1.0 - alpha / (2.0 * m))
    lo = float(np.max(lam[comp] - z * se_f[comp] - b[comp]))
    hi = float(np.max(lam[comp] + z * se_f[comp] + b[comp]))
    interval = np.array([lo, hi])
    if hi < -res:
        return Decision(VERDICT_EXP_STABLE, True, interval, z, m, f"interval below -{res:g}")
    if lo > res:
        lam1 = float(lam[0])
        threshold = max(math.log(10.0), 0.25 * lam1 * 0.5 * horizon)
        if growth > threshold:
            return Decision(VERDICT_UNSTABLE, True, interval, z, m, f"ln||x|| grew by {growth:.3g}")
        if 0.25 * lam1 * 0.5 * horizon >= math.log(10.0):
            return Decision(VERDICT_CHAOTIC, True, interval, z, m, f"ln||x|| grew by {growth:.3g} only")
        return Decision(VERDICT_INCONCLUSIVE, False, interval, z, m, "positive, boundedness not yet decided")
    if lo >= -res and hi <= res:
        return Decision(VERDICT_MARGINAL, True, interval, z, m, f"interval within +-{res:g}")
    return Decision(VERDICT_INCONCLUSIVE, False, interval, z, m,
                    f"interval [{lo:.3g}, {hi:.3g}] not decided at {res:g}")


#: Default resolution of a flow's verdict (1/time unit) and of a map's (1/iteration).
DEFAULT_RESOLUTION_FLOW = 1e-2
DEFAULT_RESOLUTION_MAP = 1e-2

