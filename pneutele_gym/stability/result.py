"""The result of a Lyapunov-spectrum computation: exponents, their 95 % intervals and the stability verdict.

Every driver (flows, maps, the sampled closed loop) feeds the same :class:`SpectrumAccumulator` one chunk
at a time: the chunk's sums of ``ln |R_ii|`` (one per tangent direction), its duration, the state's
log-norm at its end and its contribution to the trace check. The accumulator estimates the exponents (the
slope of the cumulative log-stretch after an automatic warm-up, :mod:`.estimators`), their standard errors
(:func:`variogram_stderr`) and 95 % intervals, decides the verdict at a resolution (:func:`decide`), and
builds the final :class:`LyapunovResult` (with the neutral directions of a marginal result when the driver
passes its final frame, :mod:`.neutral`).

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
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability._common import resolve_resolution
from pneutele_gym.stability.estimators import (  # variogram_stderr, _wls_line: kept importable from here
    MIN_CHUNKS_SE,
    RateEstimate,
    _wls_line,  # noqa: F401
    half_window_drift,
    offset_free_rates,
    variogram_stderr,  # noqa: F401
)
from pneutele_gym.stability.neutral import neutral_report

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
#: A resolution-checked run whose substep counts did not agree before its budget ended (``stability.resolution``).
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


def kaplan_yorke(exponents: FloatArray) -> float:
    """Kaplan-Yorke (Lyapunov) dimension of a spectrum sorted largest first.

    ``D = j + (lambda_1 + ... + lambda_j) / |lambda_{j+1}|`` with ``j`` the largest index whose partial sum is
    non-negative; 0 if ``lambda_1 < 0`` and ``len(exponents)`` if every partial sum is non-negative.
    """
    lam = np.sort(np.asarray(exponents, dtype=np.float64))[::-1]
    with np.errstate(invalid="ignore"):
        csum = np.cumsum(lam)
    if lam.size == 0 or csum[0] < 0:
        return 0.0
    j = int(np.nonzero(csum >= 0)[0].max()) + 1  # number of exponents in the non-negative partial sum
    if j >= lam.size:
        return float(lam.size)
    return float(j + csum[j - 1] / abs(lam[j]))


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


@dataclass(frozen=True)
class LyapunovResult:
    """Lyapunov spectrum with 95 % intervals, convergence diagnostics and a stability verdict.

    Attributes:
        exponents: (k,) the exponents, largest first, in ``units`` (1/s for flows and for maps given a
            time step; 1/step for maps without one).
        stderr: (k,) standard error of each exponent (:func:`variogram_stderr`).
        ci95: (k, 2) the 95 % interval of each exponent, ``exponents +- 1.96 stderr``.
        verdict: one of :data:`VERDICTS`.
        resolution: the resolution the verdict was decided at (exponents' units).
        stop_reason: why the run stopped: ``"decided"``, ``"max_seconds"``, ``"t_final"`` or ``"max_steps"``.
        horizon: accumulation time used (after the transient), in the exponents' time unit.
        decision_interval: (2,) the interval for the largest exponent the verdict was read from (wider than
            ``ci95[0]`` when several exponents could be the largest or after several looks).
        decision_z: the normal quantile behind ``decision_interval``.
        n_looks: number of decision looks taken.
        decision_reason: a short explanation of the verdict.
        drift: (k,) ``|lambda(T) - lambda(T/2)|``, the change over the second half of the run (diagnostic).
        times: (R,) elapsed accumulation time at the end of each chunk.
        running: (R, k) running estimates of the exponents at ``times``.
        trace_average: time average of the Jacobian's trace over the accumulation period (flows), or of
            ``ln |det DF|`` per unit time (maps); equals ``sum(exponents)`` when the full spectrum is computed.
        kaplan_yorke_dimension: from the exponents, those whose 95 % interval contains zero set to zero.
        full_spectrum: whether all ``n`` exponents were computed (the trace check needs the full spectrum).
        kind: ``"flow"`` or ``"map"``.
        units: unit string of the exponents.
        final_state: the state at the end of the run.
        state_growth: growth of ``ln ||x / scale||`` (max over the second half of the run minus max over the
            first) used to tell "unstable" from "chaotic".
        long_run_variance: (k,) ``sigma^2`` of :func:`variogram_stderr`.
        end_variance: (k,) ``c`` of :func:`variogram_stderr`.
        settings: the settings actually used (step, QR interval, transient, Jacobian method...).
        wall_time: seconds spent in the computation.
        state_names: optional names of the state entries.
        resolutions: a resolution-checked sampled loop's runs, one per RK4 substep count (``substeps``,
            ``exponents``, ``ci95``, ``verdict``, ``stop_reason``, ``horizon``, ``wall_time``); empty otherwise.
    """

    exponents: FloatArray
    stderr: FloatArray
    ci95: FloatArray
    verdict: str
    resolution: float
    stop_reason: str
    horizon: float
    decision_interval: FloatArray
    decision_z: float
    n_looks: int
    decision_reason: str
    drift: FloatArray
    times: FloatArray
    running: FloatArray
    trace_average: float
    kaplan_yorke_dimension: float
    full_spectrum: bool
    kind: str
    units: str
    final_state: FloatArray
    state_growth: float
    long_run_variance: FloatArray
    end_variance: FloatArray
    settings: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    state_names: tuple[str, ...] | None = None
    resolutions: tuple[dict[str, Any], ...] = ()
    warmup: float = 0.0
    neutral_direction: FloatArray | None = None
    transverse_exponent: float = math.nan
    transverse_ci95: FloatArray | None = None
    neutral_summary: str = ""

    @property
    def decided(self) -> bool:
        """Whether the verdict is decided (not ``"inconclusive"``)."""
        return self.verdict != VERDICT_INCONCLUSIVE

    @property
    def sum_exponents(self) -> float:
        """Sum of the computed exponents (compare with ``trace_average`` when ``full_spectrum``)."""
        return float(np.sum(self.exponents))

    @property
    def trace_mismatch(self) -> float:
        """``sum(exponents) - trace_average`` (``nan`` unless the full spectrum was computed)."""
        if not self.full_spectrum:
            return float("nan")
        return self.sum_exponents - self.trace_average

    @property
    def stable(self) -> bool:
        """True when decided ``"exponentially stable"`` or ``"marginal"`` (False when inconclusive)."""
        return self.verdict in (VERDICT_EXP_STABLE, VERDICT_MARGINAL)

    def summary(self) -> str:
        """A plain-text table of the exponents with 95 % intervals, the checks and the verdict."""
        lines = [f"Lyapunov spectrum ({self.kind}, {len(self.exponents)} exponents, units {self.units})"]
        lines.append(f"{'i':>3} {'lambda_i':>14} {'stderr':>11} {'95% interval':>27}")
        for i, (lam, se, ci) in enumerate(zip(self.exponents, self.stderr, self.ci95, strict=True)):
            lines.append(f"{i + 1:>3} {lam:>14.6g} {se:>11.3g}   [{ci[0]:>11.5g}, {ci[1]:>11.5g}]")
        tr = f"{self.trace_average:.6g}" if math.isfinite(self.trace_average) else "n/a"
        lines.append(f"sum of exponents {self.sum_exponents:.6g}; time average of trace(J) {tr}"
                     + ("" if self.full_spectrum else " (partial spectrum: not comparable)"))
        lines.append(f"Kaplan-Yorke dimension {self.kaplan_yorke_dimension:.4g}")
        di = self.decision_interval
        lines.append(f"verdict: {self.verdict} at resolution {self.resolution:g} {self.units} "
                     f"(largest exponent in [{di[0]:.4g}, {di[1]:.4g}], z = {self.decision_z:.3g}, "
                     f"{self.n_looks} look(s); {self.decision_reason})")
        unit_t = " s" if self.units == "1/s" else (" steps" if self.units == "1/step" else "")
        lines.append(f"stopped: {self.stop_reason} after a horizon of {self.horizon:.6g}{unit_t}")
        if self.neutral_summary:
            lines.append(self.neutral_summary)
        if self.warmup > 0:
            lines.append(f"rates after a warm-up of {self.warmup:.4g}{unit_t} (offset of the frame's alignment "
                         "removed; see docs/stability.md)")
        else:
            lines.append("rates over the whole horizon (no significant warm-up offset)")
        keys = ("dt", "substeps", "t_final", "t_transient", "qr_interval", "n_steps", "jacobian", "backend")
        shown = ", ".join(f"{k}={self.settings[k]}" for k in keys if k in self.settings)
        lines.append(f"settings: {shown}; wall time {self.wall_time:.2f} s")
        for r in self.resolutions:
            lo, hi = r["ci95"][0]
            lines.append(f"  at {r['substeps']:>3} substeps: lambda_1 {r['exponents'][0]:.4g} [{lo:.4g}, {hi:.4g}] "
                         f"{r['verdict']} ({r['stop_reason']}, horizon {r['horizon']:.4g}, {r['wall_time']:.1f} s)")
        if "resolution_check" in self.settings:
            lines.append(f"resolution check: {self.settings['resolution_check']}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable summary (arrays as lists)."""
        return {
            "exponents": self.exponents.tolist(),
            "stderr": self.stderr.tolist(),
            "ci95": self.ci95.tolist(),
            "verdict": self.verdict,
            "resolution": self.resolution,
            "stop_reason": self.stop_reason,
            "horizon": self.horizon,
            "warmup": self.warmup,
            "neutral_direction": None if self.neutral_direction is None else self.neutral_direction.tolist(),
            "transverse_exponent": self.transverse_exponent,
            "transverse_ci95": None if self.transverse_ci95 is None else self.transverse_ci95.tolist(),
            "neutral_summary": self.neutral_summary,
            "decision_interval": self.decision_interval.tolist(),
            "decision_z": self.decision_z,
            "n_looks": self.n_looks,
            "drift": self.drift.tolist(),
            "trace_average": self.trace_average,
            "sum_exponents": self.sum_exponents,
            "kaplan_yorke_dimension": self.kaplan_yorke_dimension,
            "units": self.units,
            "kind": self.kind,
            "settings": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.settings.items()},
            "wall_time": self.wall_time,
            "resolutions": [dict(r) for r in self.resolutions],
        }


class SpectrumAccumulator:
    """Collects a Lyapunov run chunk by chunk, decides its verdict, and builds the :class:`LyapunovResult`.

    A driver advances its tangent frame over a chunk (any number of QR intervals), adds the chunk's
    ``ln |R_ii|`` sums with :meth:`add`, and asks :meth:`should_look` / :meth:`look` whether the verdict is
    decided. Chunks should have (nearly) equal durations: when ``max_chunks`` are stored, adjacent pairs are
    merged and :attr:`chunk_factor` doubles; a driver keeps chunks uniform by making its next chunks
    ``chunk_factor`` times its base chunk.

    Args:
        k: number of exponents (tangent directions), in QR order.
        resolution: the verdict's resolution (> 0, exponents' units).
        sequential: whether looks are repeated (error rate spent per look, :func:`look_alpha`); False for a
            single look at the end of a fixed horizon.
        kind: ``"flow"`` or ``"map"``; units: the exponents' unit string; n_state: state dimension (for
            ``full_spectrum``).
        max_chunks: chunks kept before merging (even, >= 2; with fewer than :data:`MIN_CHUNKS_SE` there is no
            standard error and nothing is decided).
        min_chunks: fewest base chunks before the first look.
        look_factor: a new look once the horizon grew by this factor since the last one.
        min_horizon: no look before this accumulation time.
        roundoff: exponents within ``+-roundoff`` cannot be told from zero in floating point (see
            :func:`decide`); default 0.
        warmup: estimate the rates after an automatic warm-up (default; see :mod:`.estimators`); False
            keeps the plain time average over every chunk.
    """

    def __init__(
        self,
        k: int,
        *,
        resolution: float,
        sequential: bool = True,
        kind: str = "map",
        units: str = "1/s",
        n_state: int | None = None,
        max_chunks: int = 2048,
        min_chunks: int = 64,
        look_factor: float = 1.5,
        min_horizon: float = 0.0,
        roundoff: float = 0.0,
        warmup: bool = True,
    ) -> None:
        if not (isinstance(k, int | np.integer) and int(k) >= 1):
            raise ValueError(f"k must be a positive integer, got {k!r}")
        res = float(resolution)
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"resolution must be positive and finite, got {resolution!r}")
        if max_chunks < 2 or max_chunks % 2:
            raise ValueError(f"max_chunks must be even and >= 2, got {max_chunks}")
        if not look_factor > 1.0:
            raise ValueError(f"look_factor must be > 1, got {look_factor}")
        self.k = int(k)
        self.resolution = res
        self.sequential = bool(sequential)
        self.kind = kind
        self.units = units
        self.n_state = self.k if n_state is None else int(n_state)
        self.max_chunks = int(max_chunks)
        self.min_chunks = int(min_chunks)
        self.look_factor = float(look_factor)
        self.min_horizon = float(min_horizon)
        self.roundoff = float(roundoff)
        if not (math.isfinite(self.roundoff) and self.roundoff >= 0):
            raise ValueError(f"roundoff must be >= 0 and finite, got {roundoff!r}")
        self._logs = np.zeros((self.max_chunks, self.k))
        self._times = np.zeros(self.max_chunks)
        self._lognorm = np.zeros(self.max_chunks)
        self._trace = np.zeros(self.max_chunks)
        self._m = 0
        self.chunk_factor = 1
        self.n_added = 0
        self.horizon = 0.0
        self.trace_integral = 0.0
        self.n_looks = 0
        self._last_look = 0.0
        self.last_decision: Decision | None = None
        self.warmup = bool(warmup)
        self._rates: RateEstimate | None = None
        self._rates_key: tuple[int, int] | None = None

    # ------------------------------------------------------------------------------------------ feeding
    @property
    def n_chunks(self) -> int:
        """Chunks stored now (after merges)."""
        return self._m

    def add(self, logs: Any, duration: float, lognorm: float = 0.0, trace: float = 0.0) -> None:
        """Add one chunk.

        Args:
            logs: (k,) sums of ``ln |R_ii|`` over the chunk, in QR column order (``-inf`` allowed for a
                direction a singular map annihilated).
            duration: the chunk's duration (> 0) in the exponents' time unit (seconds, or iterations).
            lognorm: ``ln ||x / scale||`` at the end of the chunk (boundedness check).
            trace: the chunk's integral of ``trace J`` (flows) or sum of ``ln |det DF|`` (maps).
        """
        lg = np.asarray(logs, dtype=np.float64).reshape(-1)
        if lg.shape != (self.k,):
            raise ValueError(f"logs must have shape ({self.k},), got {lg.shape}")
        if np.any(np.isnan(lg)) or np.any(lg == np.inf):
            raise ValueError(f"logs must be finite or -inf, got {lg}")
        d = float(duration)
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f"duration must be positive and finite, got {duration!r}")
        if self._m == self.max_chunks:
            self._merge()
        i = self._m
        self._logs[i] = lg
        self._times[i] = d
        self._lognorm[i] = float(lognorm)
        self._trace[i] = float(trace)
        self._m += 1
        self.n_added += 1
        self.horizon += d
        self.trace_integral += float(trace)

    def _merge(self) -> None:
        h = self._m // 2
        self._logs[:h] = self._logs[0:2 * h:2] + self._logs[1:2 * h:2]
        self._times[:h] = self._times[0:2 * h:2] + self._times[1:2 * h:2]
        self._lognorm[:h] = np.maximum(self._lognorm[0:2 * h:2], self._lognorm[1:2 * h:2])
        self._trace[:h] = self._trace[0:2 * h:2] + self._trace[1:2 * h:2]
        self._m = h
        self._logs[h:] = 0.0
        self._trace[h:] = 0.0
        self.chunk_factor *= 2

    # --------------------------------------------------------------------------------------- estimates
    def _arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self._logs[: self._m], self._times[: self._m], self._lognorm[: self._m]

    def rates(self) -> RateEstimate:
        """The offset-free rates of the QR columns now (:func:`~.estimators.offset_free_rates`), cached."""
        if self._m == 0:
            raise ValueError("no chunk added yet")
        key = (self.n_added, self._m)
        if self._rates is None or self._rates_key != key:
            logs, times, _ = self._arrays()
            self._rates = offset_free_rates(logs, times, roundoff=self.roundoff, warmup=self.warmup)
            self._rates_key = key
        return self._rates

    def bias(self) -> FloatArray:
        """(k,) deterministic error bound of each rate (QR column order): the transient left after the
        warm-up (:attr:`~.estimators.RateEstimate.remnant`), added to the intervals' half-widths."""
        rem = self.rates().remnant
        return np.zeros(self.k) if rem is None else rem

    def estimate(self) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.intp]]:
        """``(exponents, stderr, ci95, order)``: sorted largest first; ``order`` maps to QR columns.

        The exponents are the slopes of the cumulative log-stretch after the warm-up
        (:func:`~.estimators.offset_free_rates`); ``ci95`` is ``exponent +- (1.96 stderr + roundoff)``.
        """
        est = self.rates()
        order = np.argsort(-est.rates, kind="stable")
        lam = est.rates[order]
        finite = np.isfinite(lam)
        se = np.where(finite, est.stderr[order], 0.0)
        half = Z95 * se + np.where(finite, self.roundoff + self.bias()[order], 0.0)
        ci = np.column_stack([lam - half, lam + half])
        return lam, se, ci, order

    def state_growth(self) -> float:
        """Growth of ``ln ||x / scale||``: max over the second half of the chunks minus max over the first."""
        _, _, ln = self._arrays()
        r = ln.size
        if r < 2:
            return 0.0
        return float(np.max(ln[r // 2:]) - np.max(ln[: max(r // 2, 1)]))

    def decision(self, alpha: float | None = None) -> Decision:
        """The verdict on the data so far (without counting a look)."""
        lam, se, _, order = self.estimate()
        a = look_alpha(max(self.n_looks, 1), self.sequential) if alpha is None else alpha
        return self._unless_converging(decide(lam, se, resolution=self.resolution, alpha=a,
                                              growth=self.state_growth(), horizon=self.horizon,
                                              roundoff=self.roundoff, bias=self.bias()[order]))

    def _unless_converging(self, dec: Decision) -> Decision:
        """No decided verdict while the frame is still converging (warm-up at its cap, offset left)."""
        est = self.rates()
        shift = 0.0 if est.unconverged_shift is None else float(np.max(est.unconverged_shift, initial=0.0))
        # an offset left that moves the rates by less than a tenth of the resolution cannot change the verdict
        if dec.decided and not est.converged and shift > 0.1 * max(self.resolution, self.roundoff):
            return Decision(VERDICT_INCONCLUSIVE, False, dec.interval, dec.z, dec.n_competing,
                            "the tangent frame is still converging (warm-up at half the run, offset left)")
        return dec

    def should_look(self) -> bool:
        """Whether enough data came in since the last look (``min_chunks``, ``min_horizon``, ``look_factor``)."""
        if self.n_added < self.min_chunks or self.horizon < self.min_horizon:
            return False
        return self.horizon >= self._last_look * self.look_factor

    def look(self) -> Decision:
        """Take a decision look (counted; error rate :func:`look_alpha`) and return its decision."""
        self.n_looks += 1
        self._last_look = self.horizon
        lam, se, _, order = self.estimate()
        d = self._unless_converging(decide(lam, se, resolution=self.resolution,
                                           alpha=look_alpha(self.n_looks, self.sequential),
                                           growth=self.state_growth(), horizon=self.horizon,
                                           roundoff=self.roundoff, bias=self.bias()[order]))
        self.last_decision = d
        return d

    # ------------------------------------------------------------------------------------------ result
    def result(
        self,
        *,
        stop_reason: str,
        final_state: Any,
        settings: dict[str, Any] | None = None,
        wall_time: float = 0.0,
        state_names: tuple[str, ...] | None = None,
        final_look: bool = True,
        frame: Any = None,
        scale: Any = None,
    ) -> LyapunovResult:
        """Build the :class:`LyapunovResult`.

        Args:
            stop_reason: ``"decided"``, ``"max_seconds"``, ``"t_final"`` or ``"max_steps"``.
            final_state: the state at the end of the run.
            settings: settings of the run (copied; ``resolution``, ``se_method`` and ``n_looks`` are added).
            wall_time: seconds spent.
            state_names: names of the state entries.
            final_look: take one more look at the end unless the last look was at this horizon (a run that
                stopped on a budget between looks is judged on all its data).
            frame: the final orthonormal tangent frame ``Q`` (n x k, QR column order), optional. When given and
                the leading exponent is zero at the resolution, the result names the neutral directions and
                the largest exponent transverse to them (:func:`~.neutral.neutral_report`).
            scale: typical magnitudes of the state entries (for naming the neutral directions).
        """
        if self._m == 0:
            raise ValueError("no chunk added: the run accumulated nothing")
        if stop_reason not in STOP_REASONS:
            raise ValueError(f"stop_reason must be one of {STOP_REASONS}, got {stop_reason!r}")
        if final_look and (self.last_decision is None or self._last_look != self.horizon):
            dec = self.look()
        else:
            dec = self.last_decision if self.last_decision is not None else self.look()
        logs, times, _ = self._arrays()
        lam, se, ci, order = self.estimate()
        est = self.rates()
        s2, off = est.long_run_variance[order], est.end_variance[order]
        d = est.warmup_chunks
        t_end = np.cumsum(times)
        cum = np.cumsum(logs[:, order], axis=0)
        with np.errstate(invalid="ignore"):
            running = cum / t_end[:, None]
        finite = np.isfinite(lam)
        drift = half_window_drift(logs[d:, order], times[d:], lam) if self._m - d >= 2 else np.full(lam.size, np.nan)
        trace_window = float(self._trace[d: self._m].sum())
        with np.errstate(invalid="ignore"):
            contains_zero = (ci[:, 0] <= 0.0) & (ci[:, 1] >= 0.0)
        ky = kaplan_yorke(np.where(contains_zero, 0.0, lam))
        st = dict(settings or {})
        st["resolution"] = self.resolution
        st["se_method"] = "variogram of the cumulative log-stretch (sigma^2 T + c), lags T/32..T/4"
        st["estimator"] = ("slope of the cumulative log-stretch after the warm-up" if self.warmup
                           else "time average over the whole accumulation")
        st["warmup"] = est.warmup
        st["warmup_chunks"] = d
        st["warmup_candidate_chunks"] = est.candidate_chunks
        st["warmup_offset"] = est.offset[order].tolist()
        st["warmup_converged"] = est.converged
        report = None
        if frame is not None:
            report = neutral_report(lam, ci, frame, resolution=max(self.resolution, self.roundoff), scale=scale,
                                    names=state_names)
        st["sequential"] = self.sequential
        st["roundoff"] = self.roundoff
        return LyapunovResult(
            exponents=lam,
            stderr=se,
            ci95=ci,
            verdict=dec.verdict,
            resolution=self.resolution,
            stop_reason=stop_reason,
            horizon=self.horizon,
            decision_interval=dec.interval,
            decision_z=dec.z,
            n_looks=self.n_looks,
            decision_reason=dec.reason,
            drift=drift,
            times=t_end,
            running=running,
            trace_average=trace_window / est.retained_time if est.retained_time > 0 else float("nan"),
            kaplan_yorke_dimension=ky,
            full_spectrum=lam.size == self.n_state,
            kind=self.kind,
            units=self.units,
            final_state=np.asarray(final_state, dtype=np.float64).copy(),
            state_growth=self.state_growth(),
            long_run_variance=np.where(finite, s2, 0.0),
            end_variance=np.where(finite, off, 0.0),
            settings=st,
            wall_time=wall_time,
            state_names=state_names,
            warmup=est.warmup,
            neutral_direction=None if report is None else report.basis,
            transverse_exponent=math.nan if report is None else report.transverse_exponent,
            transverse_ci95=None if report is None else report.transverse_ci95,
            neutral_summary="" if report is None else report.describe(self.units),
        )


#: Default resolution of a flow's verdict (1/time unit) and of a map's (1/iteration).
DEFAULT_RESOLUTION_FLOW = 1e-2
DEFAULT_RESOLUTION_MAP = 1e-2


def assemble_result(
    *,
    chunk_logs: FloatArray,
    chunk_times: FloatArray,
    chunk_lognorm: FloatArray,
    trace_integral: float,
    n_state: int,
    kind: str,
    units: str,
    final_state: FloatArray,
    settings: dict[str, Any],
    wall_time: float,
    resolution: float | None = None,
    stop_reason: str = STOP_T_FINAL,
    state_names: tuple[str, ...] | None = None,
    tol: float | None = None,
    n_batches: int | None = None,
) -> LyapunovResult:
    """A :class:`LyapunovResult` from whole per-chunk arrays of a fixed-horizon run (one look at the end).

    For drivers that collect all chunks first; sequential drivers use :class:`SpectrumAccumulator` directly.
    ``resolution`` defaults to :data:`DEFAULT_RESOLUTION_MAP` / ``DEFAULT_RESOLUTION_FLOW``; ``tol`` is an old
    name of ``resolution`` (used when ``resolution`` is not given); ``n_batches`` is ignored (kept so that
    old callers run).

    Args:
        chunk_logs: (R, k) sums of ``ln |R_ii|`` per chunk (columns in QR order, i.e. not yet sorted).
        chunk_times: (R,) chunk durations in the exponent's time unit.
        chunk_lognorm: (R,) ``ln ||x / scale||`` at the end of each chunk (for the boundedness check).
        trace_integral: integral of ``trace(J)`` (or sum of ``ln |det DF|``) over the accumulation period.
    """
    del n_batches
    logs = np.asarray(chunk_logs, dtype=np.float64)
    times = np.asarray(chunk_times, dtype=np.float64)
    if logs.ndim != 2 or times.shape != (logs.shape[0],) or logs.shape[0] == 0:
        raise ValueError(f"chunk_logs (R, k) and chunk_times (R,) do not match: {logs.shape}, {times.shape}")
    if not np.all(np.isfinite(times)) or np.any(times <= 0):
        raise ValueError("chunk durations must be positive")
    if resolution is None:
        default = DEFAULT_RESOLUTION_FLOW if kind == "flow" else DEFAULT_RESOLUTION_MAP
        resolution = resolve_resolution(None, tol, default)
    else:
        resolution = resolve_resolution(resolution, None, DEFAULT_RESOLUTION_MAP)
    r = logs.shape[0]
    acc = SpectrumAccumulator(logs.shape[1], resolution=float(resolution), sequential=False, kind=kind,
                              units=units, n_state=n_state, max_chunks=max(2 * MIN_CHUNKS_SE, r + r % 2))
    norms = np.asarray(chunk_lognorm, dtype=np.float64)
    for i in range(r):
        # the trace is known only as a total: spread it over the chunks in proportion to their durations
        acc.add(logs[i], float(times[i]), float(norms[i]) if norms.size == r else 0.0,
                trace_integral * float(times[i]) / float(times.sum()))
    return acc.result(stop_reason=stop_reason, final_state=final_state, settings=settings, wall_time=wall_time,
                      state_names=state_names)
