"""The result record of a Lyapunov-spectrum computation: exponents, their 95 % intervals, the verdict and
the diagnostics it was read from (built by :mod:`.accumulator`, decided by :mod:`.verdict`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.verdict import VERDICT_EXP_STABLE, VERDICT_INCONCLUSIVE, VERDICT_MARGINAL

FloatArray = npt.NDArray[np.float64]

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


