"""The result builder: one run's chunks in, the estimated exponents, their intervals, the verdict and the
:class:`LyapunovResult` out.

Every driver (flows, maps, the sampled closed loop) feeds the same :class:`SpectrumAccumulator` one chunk
at a time: the chunk's sums of ``ln |R_ii|`` (one per tangent direction), its duration, the state's
log-norm at its end and its contribution to the trace check. The accumulator estimates the exponents (the
slope of the cumulative log-stretch after an automatic warm-up, :mod:`.estimators`), their standard errors
(:func:`variogram_stderr`) and 95 % intervals, decides the verdict at a resolution (:func:`decide`), and
builds the final :class:`LyapunovResult` (with the neutral directions of a marginal result when the driver
passes its final frame, :mod:`.neutral`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.estimators import RateEstimate, half_window_drift, offset_free_rates
from pneutele_gym.stability.core.neutral import neutral_report
from pneutele_gym.stability.core.record import LyapunovResult, kaplan_yorke
from pneutele_gym.stability.core.verdict import (
    STOP_REASONS,
    VERDICT_INCONCLUSIVE,
    Z95,
    Decision,
    decide,
    look_alpha,
)

FloatArray = npt.NDArray[np.float64]

@dataclass(frozen=True)
class AccumulatorSettings:
    """How a :class:`SpectrumAccumulator` keeps its chunks, when it looks and how it estimates.

    Args:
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

    max_chunks: int = 2048
    min_chunks: int = 64
    look_factor: float = 1.5
    min_horizon: float = 0.0
    roundoff: float = 0.0
    warmup: bool = True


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
        settings: how chunks are kept, when the accumulator looks, and how it estimates
            (:class:`AccumulatorSettings`; its defaults unless given).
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
        settings: AccumulatorSettings | None = None,
    ) -> None:
        st = AccumulatorSettings() if settings is None else settings
        max_chunks, min_chunks, look_factor = st.max_chunks, st.min_chunks, st.look_factor
        min_horizon, roundoff, warmup = st.min_horizon, st.roundoff, st.warmup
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
        dec = self._final_decision(stop_reason, final_look)
        logs, times, _ = self._arrays()
        lam, se, ci, order = self.estimate()
        est = self.rates()
        s2, off = est.long_run_variance[order], est.end_variance[order]
        d = est.warmup_chunks
        t_end, running = _running_estimates(logs, times, order)
        finite = np.isfinite(lam)
        drift = half_window_drift(logs[d:, order], times[d:], lam) if self._m - d >= 2 else np.full(lam.size, np.nan)
        trace_window = float(self._trace[d: self._m].sum())
        with np.errstate(invalid="ignore"):
            contains_zero = (ci[:, 0] <= 0.0) & (ci[:, 1] >= 0.0)
        ky = kaplan_yorke(np.where(contains_zero, 0.0, lam))
        st = self._result_settings(settings, est, order)
        report = None
        if frame is not None:
            report = neutral_report(lam, ci, frame, resolution=max(self.resolution, self.roundoff), scale=scale,
                                    names=state_names)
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

    def _final_decision(self, stop_reason: str, final_look: bool) -> Decision:
        """The decision a result reports: one more look at the end unless the last look was at this horizon."""
        if self._m == 0:
            raise ValueError("no chunk added: the run accumulated nothing")
        if stop_reason not in STOP_REASONS:
            raise ValueError(f"stop_reason must be one of {STOP_REASONS}, got {stop_reason!r}")
        if final_look and (self.last_decision is None or self._last_look != self.horizon):
            return self.look()
        return self.last_decision if self.last_decision is not None else self.look()

    def _result_settings(self, settings: dict[str, Any] | None, est: RateEstimate,
                         order: npt.NDArray[np.intp]) -> dict[str, Any]:
        """The run's settings (copied) with what the estimate and the verdict used added."""
        st = dict(settings or {})
        st["resolution"] = self.resolution
        st["se_method"] = "variogram of the cumulative log-stretch (sigma^2 T + c), lags T/32..T/4"
        st["estimator"] = ("slope of the cumulative log-stretch after the warm-up" if self.warmup
                           else "time average over the whole accumulation")
        st["warmup"] = est.warmup
        st["warmup_chunks"] = est.warmup_chunks
        st["warmup_candidate_chunks"] = est.candidate_chunks
        st["warmup_offset"] = est.offset[order].tolist()
        st["warmup_converged"] = est.converged
        st["sequential"] = self.sequential
        st["roundoff"] = self.roundoff
        return st



def _running_estimates(logs: FloatArray, times: FloatArray,
                       order: npt.NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
    """``(end time of every record, running estimates there)``, the exponents in ``order``."""
    t_end = np.cumsum(times)
    cum = np.cumsum(logs[:, order], axis=0)
    with np.errstate(invalid="ignore"):
        running = cum / t_end[:, None]
    return t_end, running
