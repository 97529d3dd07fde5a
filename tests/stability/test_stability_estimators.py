"""Offset-free exponents: intervals that cover the truth when the tangent frame starts misaligned.

The exponent used to be the total log-stretch over the horizon divided by time, so the initial frame's
alignment left an O(1/T) offset that no variance-based interval saw: on the non-normal linear flow below the
sequential stop gave -0.371 (-0.490, -0.251) and 300 s gave -0.482 (-0.494, -0.470), both missing -0.5.

The truths here are analytic. For a flow integrated by RK4 at step h the computed system is the RK4 map,
whose exponents are ``ln |R(h mu_i)| / h`` with ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` and ``mu_i`` the
eigenvalues (they differ from ``Re mu_i`` by O(h^4), checked below); for the map ``x -> M x`` they are
``ln |eig M|``. Coverage is counted over several seeds of the initial frame; a noise-free system leaves no
statistical scatter, so the allowance (a binomial one at 95 %) is only for the estimator's own failures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator
from pneutele_gym.stability.core.estimators import mser_candidate, offset_free_rates
from pneutele_gym.stability.flows import systems as S

#: A fixed skewed (non-orthogonal) basis.
SKEW = np.array([[1.0, 0.9, 0.5], [0.0, 0.5, 0.8], [0.0, 0.0, 0.3]])


def nonnormal(diag: tuple[float, float, float], c12: float, c23: float) -> np.ndarray:
    """``A = S T S^-1``, ``T`` upper triangular with the diagonal ``diag`` and couplings ``c12``, ``c23``."""
    t = np.array([[diag[0], c12, 0.0], [0.0, diag[1], c23], [0.0, 0.0, diag[2]]])
    return SKEW @ t @ np.linalg.inv(SKEW)


#: The flow of the measurement: eigenvalues -0.5, -2, -7, couplings 40 and 25.
A_BRIEF = nonnormal((-0.5, -2.0, -7.0), 40.0, 25.0)
#: A second eigenvalue set with a slower leading gap (0.3 1/s): the frame needs ~100 s to align.
A_SLOW = nonnormal((-0.2, -0.5, -3.0), 30.0, 20.0)
#: A close leading pair (gap 0.3 1/s) under a strong coupling: a slowly decaying remnant after the warm-up.
A_NEAR = nonnormal((-1.0, -1.3, -5.0), 60.0, 10.0)


def rk4_truth(a: np.ndarray, h: float) -> np.ndarray:
    z = h * np.linalg.eigvals(a)
    r = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    return np.sort(np.log(np.abs(r)) / h)[::-1]


def frame(seed: int, n: int = 3) -> np.ndarray:
    return np.linalg.qr(np.random.default_rng(seed).standard_normal((n, n)))[0]


def min_covered(n_runs: int, level: float = 0.95, alpha: float = 0.01) -> int:
    """Fewest covering runs compatible with a 95 % coverage (one-sided binomial test at ``alpha``)."""
    return int(binom.ppf(alpha, n_runs, level))


def covers(res, truth: np.ndarray) -> bool:
    return bool(np.all((res.ci95[:, 0] <= truth) & (truth <= res.ci95[:, 1])))


def flow_run(a: np.ndarray, seed: int, t_final: float | None):
    f, jac = S.linear_flow(a)
    return lyapunov_spectrum(f, [1.0, 0.5, -0.3], t_final, dt=0.01, jacobian=jac, q0=frame(seed),
                             sequential=t_final is None, max_seconds=math.inf)


# ------------------------------------------------------------------------------------------- pure functions
def test_rk4_truth_is_the_eigenvalues_to_integration_accuracy():
    for a in (A_BRIEF, A_SLOW, A_NEAR):
        np.testing.assert_allclose(rk4_truth(a, 0.01), np.sort(np.linalg.eigvals(a).real)[::-1], atol=2e-6)


def test_offset_is_removed_and_stationary_runs_keep_all_chunks():
    """Synthetic chunks: iid increments of known rate, plus an offset of 5 e-folds spread over the first
    chunks (a misaligned frame). The plain average misses the rate; the warm-up estimate covers it."""
    rate, tau, m = -0.5, 0.64, 128
    cut = 0
    covered_plain = covered = 0
    n_runs = 40
    for seed in range(n_runs):
        rng = np.random.default_rng(seed)
        logs = (rate * tau + 0.05 * rng.standard_normal(m))[:, None]
        stationary = offset_free_rates(logs, np.full(m, tau))
        cut += int(stationary.warmup_chunks > 0)
        logs[:8, 0] += 5.0 * np.exp(-np.arange(8)) / np.exp(-np.arange(8)).sum()
        plain = offset_free_rates(logs, np.full(m, tau), warmup=False)
        est = offset_free_rates(logs, np.full(m, tau))
        covered_plain += int(abs(plain.rates[0] - rate) <= 1.96 * plain.stderr[0])
        covered += int(abs(est.rates[0] - rate) <= 1.96 * est.stderr[0])
        assert est.warmup_chunks >= 3 and est.warmup == pytest.approx(est.warmup_chunks * tau)
    assert covered_plain <= n_runs // 4  # the defect this replaces
    assert covered >= min_covered(n_runs)
    # the offset test is at 1 %: a stationary run is cut rarely (binomial allowance at 1 % of 40 runs)
    assert cut <= int(binom.ppf(0.99, n_runs, 0.01))


def test_mser_candidate_finds_a_step_and_respects_its_limits():
    logs = np.full((64, 1), -1.0)
    logs[:10] += 3.0
    assert mser_candidate(logs, np.ones(64)) == 10
    assert mser_candidate(logs[:20], np.ones(20)) <= 4  # at least 16 chunks kept
    assert mser_candidate(np.full((64, 1), -1.0), np.ones(64)) == 0  # no scatter: nothing to cut


def test_rates_refuse_mismatched_arrays():
    with pytest.raises(ValueError, match="do not match"):
        offset_free_rates(np.zeros((4, 2)), np.ones(3))


def test_accumulator_can_keep_the_plain_average():
    acc = SpectrumAccumulator(1, resolution=0.01, settings=AccumulatorSettings(warmup=False))
    for i in range(64):
        acc.add([-0.5 + (3.0 if i < 4 else 0.0)], 1.0)
    lam, _, _, _ = acc.estimate()
    assert lam[0] == pytest.approx(-0.5 + 12.0 / 64)
    res = acc.result(stop_reason="t_final", final_state=[0.0])
    assert res.warmup == 0.0 and res.settings["estimator"].startswith("time average")


# ------------------------------------------------------------------------------------- coverage on flows
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_nonnormal_flow_interval_covers_at_the_sequential_stop(seed):
    res = flow_run(A_BRIEF, seed, None)
    assert res.stop_reason == "decided" and res.verdict == "exponentially stable"
    assert covers(res, rk4_truth(A_BRIEF, res.settings["dt"])), (res.exponents, res.ci95)
    assert res.warmup > 0 and res.to_dict()["warmup"] == res.warmup
    assert "warm-up" in res.summary()
    # the trace check holds over the same window, to RK4's error (1.5e-6 1/s on the -7 exponent at h = 0.01)
    assert res.sum_exponents == pytest.approx(res.trace_average, abs=1e-5)


@pytest.mark.slow
def test_nonnormal_flows_cover_over_seeds_at_stop_and_full_horizon():
    """Three eigenvalue sets, 6 frame seeds, at the sequential stop and at a fixed 300 s horizon."""
    n_runs = covered = 0
    for a in (A_BRIEF, A_SLOW, A_NEAR):
        for seed in range(6):
            for t_final in (None, 300.0):
                res = flow_run(a, seed, t_final)
                n_runs += 1
                covered += int(covers(res, rk4_truth(a, res.settings["dt"])))
                if t_final is None:
                    assert res.verdict == "exponentially stable" and res.stop_reason == "decided"
    assert covered >= min_covered(n_runs)


def test_linear_map_covers_its_exponents():
    """``x -> M x`` (M = S T S^-1, T with diagonal 0.95, 0.8, 0.3 and couplings 6, 4): exponents ln |eig|."""
    m_mat = SKEW @ np.array([[0.95, 6.0, 0.0], [0.0, 0.8, 4.0], [0.0, 0.0, 0.3]]) @ np.linalg.inv(SKEW)
    truth = np.log(np.array([0.95, 0.8, 0.3]))
    n_runs, covered = 2, 0
    for seed in range(n_runs):
        for n_steps in (None, 2048):
            res = lyapunov_spectrum_map(lambda x: m_mat @ x, np.zeros(3), n_steps, jacobian=lambda x: m_mat,
                                        q0=frame(seed), chunk_steps=8, sequential=n_steps is None)
            assert res.verdict == "exponentially stable"
            covered += int(covers(res, truth))
    assert covered >= min_covered(2 * n_runs)


def test_plain_average_misses_where_the_warmup_estimate_covers():
    """The defect itself, on the flow of the measurement at a fixed 60 s horizon: the whole-horizon average
    is biased by the alignment offset far beyond its interval."""
    f, jac = S.linear_flow(A_BRIEF)
    res = lyapunov_spectrum(f, [1.0, 0.5, -0.3], 60.0, dt=0.01, jacobian=jac, q0=frame(0), sequential=False)
    truth = rk4_truth(A_BRIEF, res.settings["dt"])
    assert covers(res, truth)
    first = res.running[-1]  # the plain running average at the end of the horizon
    assert abs(first[0] - truth[0]) > 0.05
    assert math.isfinite(res.warmup) and 0 < res.warmup <= 30.0
