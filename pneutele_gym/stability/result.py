"""The result of a Lyapunov-spectrum computation: exponents, their uncertainty, and the stability verdict.

The verdict follows section 4 of the paper, with an explicit tolerance for "zero":

* every exponent significantly negative -> ``"exponentially stable"`` (the attractor is a fixed point);
* the largest ``k`` exponents zero within tolerance, the rest negative -> ``"stable, attractor of dimension k"``;
* a significantly positive exponent on a bounded trajectory -> ``"chaotic"``;
* a significantly positive exponent while the state grows without bound -> ``"unstable"``.

Exponent ``i`` counts as zero when ``|lambda_i| <= tol_i``. Unless the caller fixes ``tol``, the tolerance
is computed from the data, ``tol_i = max(1/T, 3 * stderr_i + 2 * drift_i)``: ``1/T`` (T the accumulation
time) because an exponent whose effect over the run is less than one e-fold cannot be told from zero,
``stderr`` is the batch-means
standard error (it covers the correlated fluctuation of the finite-time estimate) and ``drift`` is
``|lambda_i(T) - lambda_i(T/2)|``, which for the ``C/T`` convergence of a zero exponent equals the remaining
finite-time bias ``C/T`` (factor 2 for margin). See docs/stability.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Number of standard errors and of drifts in the automatic zero tolerance.
N_SIGMA = 3.0
N_DRIFT = 2.0

VERDICT_EXP_STABLE = "exponentially stable"
VERDICT_CHAOTIC = "chaotic"
VERDICT_UNSTABLE = "unstable"


def verdict_attractor(dim: int) -> str:
    """Verdict text for a stable system whose spectrum has ``dim`` zero exponents."""
    return f"stable, attractor of dimension {dim}"


def batch_means(chunk_logs: FloatArray, chunk_times: FloatArray, n_batches: int) -> tuple[FloatArray, FloatArray]:
    """Batch-means estimate of the standard error of time-averaged exponents.

    Args:
        chunk_logs: (R, k) sums of ``ln |R_ii|`` over consecutive chunks of the accumulation period.
        chunk_times: (R,) durations of the chunks (time units of the exponents).
        n_batches: number of contiguous batches the chunks are grouped into (clipped to ``[2, R]``).

    Returns:
        ``(batch_exponents, stderr)``: the (B, k) exponent estimate of each batch and the (k,) standard error
        of the overall estimate, ``std(batch, ddof=1) / sqrt(B)`` weighted by batch duration. With fewer
        than two chunks the standard error is ``nan``.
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
    # Weighted variance of the batch estimates; for equal batches this is the usual batch-means formula.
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


@dataclass(frozen=True)
class LyapunovResult:
    """Lyapunov spectrum with convergence diagnostics and a stability verdict.

    Attributes:
        exponents: (k,) the exponents, largest first, in ``units`` (1/s for flows and for maps given a
            time step; 1/step for maps without one).
        stderr: (k,) batch-means standard error of each exponent (accounts for serial correlation).
        drift: (k,) ``|lambda(T) - lambda(T/2)|``, the change over the second half of the run; an
            estimate of the remaining finite-time bias.
        zero_tolerance: (k,) the tolerance used to call an exponent zero (see the module docstring).
        times: (R,) elapsed accumulation time at each record (after the transient).
        running: (R, k) running estimates of the exponents at ``times``.
        batch_exponents: (B, k) the exponent estimate of each batch of the batch-means error.
        trace_average: time average of the Jacobian's trace over the accumulation period (flows), or of
            ``ln |det DF|`` per unit time (maps); equals ``sum(exponents)`` when the full spectrum is computed.
        kaplan_yorke_dimension: from the exponents with those within tolerance of zero set to zero.
        verdict: plain-language classification (``"exponentially stable"``,
            ``"stable, attractor of dimension k"``, ``"chaotic"``, ``"unstable"``).
        n_zero: number of exponents within tolerance of zero.
        full_spectrum: whether all ``n`` exponents were computed (the trace check needs the full spectrum).
        kind: ``"flow"`` or ``"map"``.
        units: unit string of the exponents.
        final_state: the state at the end of the run.
        state_growth: growth of ``ln ||x||`` (max over the second half of the run minus max over the first)
            used to tell "unstable" from "chaotic".
        settings: the integration settings actually used (step, QR interval, transient, Jacobian method...).
        wall_time: seconds spent in the computation.
        state_names: optional names of the state entries.
    """

    exponents: FloatArray
    stderr: FloatArray
    drift: FloatArray
    zero_tolerance: FloatArray
    times: FloatArray
    running: FloatArray
    batch_exponents: FloatArray
    trace_average: float
    kaplan_yorke_dimension: float
    verdict: str
    n_zero: int
    full_spectrum: bool
    kind: str
    units: str
    final_state: FloatArray
    state_growth: float
    settings: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    state_names: tuple[str, ...] | None = None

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
        """True when no exponent is significantly positive."""
        return self.verdict not in (VERDICT_CHAOTIC, VERDICT_UNSTABLE)

    def summary(self) -> str:
        """A plain-text table of the exponents with errors, the checks and the verdict."""
        lines = [f"Lyapunov spectrum ({self.kind}, {len(self.exponents)} exponents, units {self.units})"]
        lines.append(f"{'i':>3} {'lambda_i':>14} {'stderr':>11} {'drift':>11} {'zero tol':>11}")
        for i, (lam, se, dr, tol) in enumerate(
            zip(self.exponents, self.stderr, self.drift, self.zero_tolerance, strict=True)
        ):
            lines.append(f"{i + 1:>3} {lam:>14.6g} {se:>11.3g} {dr:>11.3g} {tol:>11.3g}")
        tr = f"{self.trace_average:.6g}" if math.isfinite(self.trace_average) else "n/a"
        lines.append(f"sum of exponents {self.sum_exponents:.6g}; time average of trace(J) {tr}"
                     + ("" if self.full_spectrum else " (partial spectrum: not comparable)"))
        lines.append(f"Kaplan-Yorke dimension {self.kaplan_yorke_dimension:.4g}")
        lines.append(f"verdict: {self.verdict} (zero means |lambda_i| <= tol_i; {self.settings.get('tol_rule', '')})")
        keys = ("dt", "t_final", "t_transient", "qr_interval", "n_steps", "jacobian", "backend")
        shown = ", ".join(f"{k}={self.settings[k]}" for k in keys if k in self.settings)
        lines.append(f"settings: {shown}; wall time {self.wall_time:.2f} s")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable summary (arrays as lists)."""
        return {
            "exponents": self.exponents.tolist(),
            "stderr": self.stderr.tolist(),
            "drift": self.drift.tolist(),
            "zero_tolerance": self.zero_tolerance.tolist(),
            "trace_average": self.trace_average,
            "sum_exponents": self.sum_exponents,
            "kaplan_yorke_dimension": self.kaplan_yorke_dimension,
            "verdict": self.verdict,
            "n_zero": self.n_zero,
            "units": self.units,
            "kind": self.kind,
            "settings": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.settings.items()},
            "wall_time": self.wall_time,
        }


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
    tol: float | None,
    n_batches: int,
    settings: dict[str, Any],
    wall_time: float,
    state_names: tuple[str, ...] | None = None,
) -> LyapunovResult:
    """Build a :class:`LyapunovResult` from per-chunk accumulations (shared by flows, maps, closed loops).

    Args:
        chunk_logs: (R, k) sums of ``ln |R_ii|`` per chunk (columns in QR order, i.e. not yet sorted).
        chunk_times: (R,) chunk durations in the exponent's time unit.
        chunk_lognorm: (R,) ``ln ||x / scale||`` at the end of each chunk (for the boundedness check).
        trace_integral: integral of ``trace(J)`` (or sum of ``ln |det DF|``) over the accumulation period.
    """
    if not np.all(np.isfinite(chunk_times)) or np.any(chunk_times <= 0):
        raise ValueError("chunk durations must be positive")
    times = np.cumsum(chunk_times)
    total = float(times[-1])
    cum = np.cumsum(chunk_logs, axis=0)
    running_raw = cum / times[:, None]
    raw = running_raw[-1]
    order = np.argsort(-raw, kind="stable")
    running = running_raw[:, order]
    lam = raw[order]
    finite = np.isfinite(lam)  # -inf: a direction annihilated by a singular map
    with np.errstate(invalid="ignore"):
        batch, se = batch_means(np.where(np.isfinite(chunk_logs), chunk_logs, 0.0)[:, order], chunk_times,
                                n_batches)
    se = np.where(finite, se, 0.0)
    # Estimate at half time, interpolated on the records.
    half = 0.5 * total
    if times.size >= 2 and times[0] <= half:
        lam_half = np.array([np.interp(half, times, running[:, i]) if finite[i] else 0.0
                             for i in range(lam.size)])
        drift = np.abs(np.where(finite, lam, 0.0) - lam_half)
    else:
        drift = np.full(lam.size, np.nan)
    # An exponent whose cumulative effect over the run is below one e-fold cannot be told from zero.
    floor = 1.0 / total
    if tol is not None:
        ztol = np.full(lam.size, float(tol))
        rule = f"fixed tol = {tol:g} {units}"
    else:
        se0 = np.where(np.isfinite(se), se, 0.0)
        dr0 = np.where(np.isfinite(drift), drift, 0.0)
        ztol = np.maximum(floor, N_SIGMA * se0 + N_DRIFT * dr0)
        rule = f"tol_i = max(1/T = {floor:.2g}, {N_SIGMA:g} stderr_i + {N_DRIFT:g} drift_i)"
    positive = lam > ztol
    zero = np.abs(lam) <= ztol
    n_zero = int(zero.sum())
    # Boundedness: growth of ln||x|| from the first half of the run to the second.
    r = chunk_lognorm.size
    if r >= 2:
        growth = float(np.max(chunk_lognorm[r // 2:]) - np.max(chunk_lognorm[: max(r // 2, 1)]))
    else:
        growth = 0.0
    snapped = np.where(zero, 0.0, lam)
    ky = kaplan_yorke(snapped)
    if positive.any():
        # A state whose log-norm keeps growing at a sizable fraction of lambda_1 is diverging, not chaotic.
        threshold = max(math.log(10.0), 0.25 * float(lam[0]) * 0.5 * total)
        verdict = VERDICT_UNSTABLE if growth > threshold else VERDICT_CHAOTIC
    elif n_zero == 0:
        verdict = VERDICT_EXP_STABLE
    else:
        verdict = verdict_attractor(n_zero)
    settings = dict(settings)
    settings["tol_rule"] = rule
    return LyapunovResult(
        exponents=lam,
        stderr=se,
        drift=drift,
        zero_tolerance=ztol,
        times=times,
        running=running,
        batch_exponents=batch,
        trace_average=trace_integral / total if total > 0 else float("nan"),
        kaplan_yorke_dimension=ky,
        verdict=verdict,
        n_zero=n_zero,
        full_spectrum=lam.size == n_state,
        kind=kind,
        units=units,
        final_state=np.asarray(final_state, dtype=np.float64).copy(),
        state_growth=growth,
        settings=settings,
        wall_time=wall_time,
        state_names=state_names,
    )
