"""Reproduction of the paper's LE results (docs/reproduction.md), checked from analytic properties.

Appendix 1: the state after the first step is one classical RK4 step; the printed psi1 and final exponents
violate Liouville's formula and are not reproduced. Table 2: the spectrum at the equilibrium of eq. 31 has the
structure the loop's design predicts (two zeros from the plane of equilibria, the master mode, the SMC's
triple root at -delta, the fast valve pair); the full 5000 s run is a slow test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability.flows import systems as S
from pneutele_gym.stability.studies.paper import (
    PAPER_A1_EXPONENTS,
    PAPER_A5_X1,
    PAPER_A6_PSI1,
    appendix1,
    equilibrium_probe,
    paper_fd_steps,
)


@pytest.fixture(scope="module")
def a1():
    return appendix1()


def test_appendix1_first_state_is_one_rk4_step(a1):
    # A.5 is printed with 4 decimals: a single RK4 step of 0.01 s matches, the exact solution does not.
    np.testing.assert_allclose(a1.x1_single_step, PAPER_A5_X1, atol=5e-5)
    assert abs(a1.x1_accurate[1] - PAPER_A5_X1[1]) > 5e-4


def test_appendix1_printed_psi1_violates_liouville(a1):
    # Any solution of the variational equation from psi0 = I has det psi(t) = exp(trace J t) = exp(-B/M t).
    liouville = math.exp(-S.MSD_B / S.MSD_M * 0.01)
    for psi in (a1.psi1_correct, a1.psi1_paper_jacobian):
        assert np.linalg.det(psi) == pytest.approx(liouville, rel=2e-4)  # to the accuracy of one RK4 step
    assert abs(np.linalg.det(np.array(PAPER_A6_PSI1)) - liouville) > 0.01
    assert np.max(np.abs(a1.psi1_correct - np.array(PAPER_A6_PSI1))) > 0.5  # not reproduced


def test_appendix1_final_exponents(a1):
    # The printed Jacobian A.4 reduces at the equilibrium (x2 = 0) to [[0, 1], [-K_p/M, -B/M]]:
    # exponents -25 +- sqrt(125). The correct Jacobian gives a complex pair with real part -B/(2M) = -25.
    paper_jac = np.sort([-25.0 + math.sqrt(125.0), -25.0 - math.sqrt(125.0)])[::-1]
    np.testing.assert_allclose(a1.result_paper_jacobian.exponents, paper_jac, atol=0.05)
    np.testing.assert_allclose(a1.result_correct.exponents, [-25.0, -25.0], atol=0.1)
    np.testing.assert_allclose(a1.equilibrium_eigenvalues_correct, [-25.0, -25.0], atol=1e-9)
    for res in (a1.result_correct, a1.result_paper_jacobian):
        assert res.sum_exponents == pytest.approx(-S.MSD_B / S.MSD_M, abs=0.01)
        assert res.verdict == "exponentially stable"
    # The printed exponents sum to -48, not to trace J = -50: reproduced by neither Jacobian.
    assert sum(PAPER_A1_EXPONENTS) == pytest.approx(-48.0)
    assert np.max(np.abs(a1.result_paper_jacobian.exponents - np.array(PAPER_A1_EXPONENTS))) > 0.5
    assert np.max(np.abs(a1.result_correct.exponents - np.array(PAPER_A1_EXPONENTS))) > 5.0


@pytest.fixture(scope="module")
def paper_system():
    from pneutele_gym.stability.studies.paper_loop import paper_closed_loop

    return paper_closed_loop()


def test_equilibrium_set_of_eq40(paper_system):
    """Points of the plane of eq. 41 (with x_1 from the corrected eq. 40) are equilibria of eq. 31."""
    x = equilibrium_probe(paper_system)
    x[1] = 0.0
    x[4] = 0.0
    rate = paper_system.rhs(x) / paper_system.state_scales
    assert np.max(np.abs(rate)) < 1e-6


def test_table2_structure_at_the_equilibrium(paper_system):
    """The spectrum at the limit point, as the design of the loop predicts it."""
    from pneutele_gym.stability.core.jacobians import fd_jacobian

    p = paper_system.params
    x = equilibrium_probe(paper_system)
    rel = paper_fd_steps(paper_system)
    ev = np.linalg.eigvals(fd_jacobian(paper_system.rhs, x, paper_system.state_scales, rel_step=rel))
    re = np.sort(ev.real)[::-1]
    # two zero exponents: the plane of equilibria (eq. 41) is two-dimensional
    assert np.all(np.abs(re[:2]) < 1e-4)
    # the master and arm (eq. 1) with the rendered spring force of a slave that tracks it (x_s = x_m):
    # m_m s^2 + b_m s + (k_m + K_fs K_ext) = 0
    k_eff = p.k_m + p.K_fs * paper_system.K_ext
    master = -p.b_m / (2 * p.m_m) + 1j * math.sqrt(k_eff / p.m_m - (p.b_m / (2 * p.m_m)) ** 2)
    assert np.min(np.abs(ev - master)) < 1e-3
    # the sliding surface (d/dt + delta)^3 int e: three roots near -delta, sum -3 delta
    near = ev[np.abs(ev + 60.0) < 5.0]
    assert near.size == 3
    assert float(np.sum(near.real)) == pytest.approx(-3 * 60.0, abs=0.5)
    # the valve lag with the robust term: a lightly damped pair near 8e4 rad/s
    fast = ev[np.abs(ev.imag) > 1e4]
    assert fast.size == 2 and np.all((fast.real < -60.0) & (fast.real > -80.0))


def test_magnitude_scaled_steps_break_the_tanh_term(paper_system):
    """Pitfall documented in docs/stability.md: steps of eps^(1/3) * |P| saturate tanh(a S)."""
    from pneutele_gym.stability.core.jacobians import fd_jacobian

    x = equilibrium_probe(paper_system)
    ev = np.linalg.eigvals(fd_jacobian(paper_system.rhs, x, paper_system.state_scales))
    assert np.max(ev.real) > 0.0  # a spurious unstable pair


@pytest.mark.slow
def test_table2_benettin_converges_to_the_limit_spectrum():
    from pneutele_gym.stability.studies.paper import table2

    t2 = table2()
    r = t2.result
    # The plane of equilibria has two zero exponents, but the paper's protocol accumulates from t = 0: the
    # 3.4 s transient adds ~63 e-folds to them, a bias of ~63 / T = 0.013 1/s at T = 5000 s that the
    # interval (a statistical one) does not remove. At the default resolution 0.01 that is not decided; at
    # 0.05 the same numbers are marginal.
    from pneutele_gym.stability.core.verdict import decide

    assert r.verdict in ("inconclusive", "marginal")
    assert decide(r.exponents, r.stderr, resolution=0.05, horizon=r.horizon,
                  growth=r.state_growth).verdict == "marginal"
    lim = np.sort(t2.limit_eigenvalues.real)[::-1]
    np.testing.assert_allclose(r.exponents[:7], lim[:7], atol=0.05)
    np.testing.assert_allclose(r.exponents[7:], lim[7:], atol=0.5)
    assert r.sum_exponents == pytest.approx(r.trace_average, abs=1.0)
    assert r.settings["fixed_point_from"] < 10.0


def test_appendix1_cli_takes_the_resolution_it_is_given(capsys):
    """``--tol`` (the resolution's old name) reaches the verdict of the paper's runs, not only of closed-loop."""
    from pneutele_gym.stability import cli as stability_cli

    assert stability_cli.main(["appendix1", "--tol", "0.5", "--out", ""]) == 0
    out = capsys.readouterr().out
    assert "at resolution 0.5 1/s" in out
