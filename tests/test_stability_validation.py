"""Validation of the LE evaluator against spectra nobody here computed.

References:
* Lorenz (sigma=10, rho=28, beta=8/3): (0.9056, 0, -14.5723), Sprott, Chaos and Time-Series Analysis (2003),
  table A.1; the sum is -(sigma + 1 + beta) exactly (the divergence of the flow is constant).
* Henon (a=1.4, b=0.3): (0.41922, -1.62319), Sprott (2003); the sum is ln b exactly (det DF = -b).
* Linear flows dx/dt = A x: the exponents are the real parts of the eigenvalues of A.

The tolerances are a few standard errors of runs of this length, and far tighter than the errors of the
wrong implementations checked below (Jacobian frozen over a step, no re-orthonormalisation).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability import systems as S
from pneutele_gym.stability.flow import _flow_chunk, _inplace_rhs, rk4_tangent_matrix


def _np(fn):
    return lambda x: np.asarray(fn(x))


@pytest.fixture(scope="module")
def lorenz_result():
    # compiled kernel, Jacobian by scaled central differences inside the kernel
    return lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 210.0, dt=0.01, t_transient=10.0, scale=[10.0] * 3)


def test_lorenz_published_spectrum(lorenz_result):
    lam = lorenz_result.exponents
    ref = S.LORENZ_SPECTRUM
    assert abs(lam[0] - ref[0]) < 0.05
    assert abs(lam[1] - ref[1]) < 0.03
    assert abs(lam[2] - ref[2]) < 0.05
    # Liouville: the sum of the exponents is the (constant) divergence, to integration accuracy.
    assert lorenz_result.sum_exponents == pytest.approx(-(10.0 + 1.0 + 8.0 / 3.0), abs=1e-3)
    assert lorenz_result.trace_average == pytest.approx(-(10.0 + 1.0 + 8.0 / 3.0), rel=1e-12)
    assert lorenz_result.verdict == "chaotic"
    assert lorenz_result.n_zero == 1
    # Kaplan-Yorke dimension of the Lorenz attractor: 2 + 0.9056 / 14.5723 = 2.062.
    assert lorenz_result.kaplan_yorke_dimension == pytest.approx(2.0621, abs=0.005)
    # The standard errors are honest: the published values lie within a few of them.
    assert abs(lam[0] - ref[0]) < 4 * lorenz_result.stderr[0] + 0.01


def test_lorenz_python_backend_analytic_jacobian(lorenz_result):
    res = lyapunov_spectrum(_np(S.lorenz), [1.0, 1.0, 20.0], 110.0, dt=0.01, jacobian=_np(S.lorenz_jacobian),
                            t_transient=10.0)
    assert res.settings["backend"] == "python" and res.settings["jacobian"] == "analytic"
    assert lorenz_result.settings["backend"] == "numba"
    assert lorenz_result.settings["jacobian"].startswith("finite differences")
    np.testing.assert_allclose(res.exponents, S.LORENZ_SPECTRUM, atol=0.1)
    assert res.sum_exponents == pytest.approx(-(10.0 + 1.0 + 8.0 / 3.0), abs=1e-3)


def test_partial_spectrum_matches_leading_exponents(lorenz_result):
    res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 210.0, dt=0.01, t_transient=10.0, scale=[10.0] * 3, k=1)
    assert res.exponents.shape == (1,)
    assert not res.full_spectrum and math.isnan(res.trace_mismatch)
    assert abs(res.exponents[0] - S.LORENZ_SPECTRUM[0]) < 0.05


def test_tangent_step_is_the_derivative_of_the_rk4_step():
    """The tangent is advanced by the same RK4 stages: Q+ equals d(RK4 step)/dx to difference accuracy.

    A Jacobian frozen at the start of the step would be off by O(h^2 |dJ/dt|), here ~1e-3.
    """
    x0 = np.array([-3.0, 2.0, 25.0])
    h = 0.01

    def rk4(x):
        f = lambda y: np.asarray(S.lorenz(y))  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    eps = 1e-6
    dphi = np.column_stack([(rk4(x0 + eps * e) - rk4(x0 - eps * e)) / (2 * eps) for e in np.eye(3)])
    x = x0.copy()
    q = np.eye(3)
    logs = np.zeros(3)
    # One step, no QR effect on Q other than normalisation: compare Q R with dphi.
    qq = q.copy()
    # the kernel as the fixture compiled it: Jacobian by central differences at every stage state
    st, _, _ = _flow_chunk(_inplace_rhs(S.lorenz), (), None, (), np.full(3, 10.0), np.full(3, 6e-6), 0, x, qq, h,
                           1, 1, logs, np.empty(3))
    assert st == 0
    np.testing.assert_allclose(x, rk4(x0), rtol=1e-14)
    # Rebuild the un-orthonormalised tangent from Q and the accumulated log-norms (R is upper triangular
    # with R_ii = exp(logs)); compare column spaces via the first column and the determinant.
    first = dphi[:, 0] / np.linalg.norm(dphi[:, 0])
    np.testing.assert_allclose(qq[:, 0], first, atol=1e-7)
    assert np.sum(logs) == pytest.approx(math.log(abs(np.linalg.det(dphi))), abs=1e-7)
    assert logs[0] == pytest.approx(math.log(np.linalg.norm(dphi[:, 0])), abs=1e-7)
    # The same RK4 formula with the Jacobian frozen at the start of the step is measurably different.
    frozen = rk4_tangent_matrix(np.asarray(S.lorenz_jacobian(x0)), h, 1)
    assert np.max(np.abs(frozen - dphi)) > 1e3 * np.max(np.abs(qq[:, 0] * np.exp(logs[0]) - dphi[:, 0]))


def test_henon_published_spectrum():
    res = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 100_000, n_transient=1000)  # compiled, differences
    ref = S.HENON_SPECTRUM
    assert abs(res.exponents[0] - ref[0]) < 0.004
    assert abs(res.exponents[1] - ref[1]) < 0.004
    assert res.settings["backend"] == "numba"
    assert res.sum_exponents == pytest.approx(math.log(0.3), abs=1e-8)  # det DF = -b at every point
    assert res.trace_average == pytest.approx(math.log(0.3), abs=1e-8)
    assert res.verdict == "chaotic"
    assert res.kaplan_yorke_dimension == pytest.approx(1 + ref[0] / abs(ref[1]), abs=0.005)


def test_henon_python_backend_analytic():
    res = lyapunov_spectrum_map(_np(S.henon), [0.1, 0.1], 10_000, jacobian=_np(S.henon_jacobian), n_transient=100)
    assert res.settings["backend"] == "python"
    assert abs(res.exponents[0] - S.HENON_SPECTRUM[0]) < 0.02
    assert res.sum_exponents == pytest.approx(math.log(0.3), abs=1e-6)


def test_henon_without_reorthonormalisation_is_wrong():
    """Control: QR only every 60 iterations lets both vectors collapse onto the unstable direction."""
    good = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 6_000, n_transient=100)
    assert abs(good.exponents[1] - S.HENON_SPECTRUM[1]) < 0.03
    bad = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 6_000, n_transient=100, qr_interval=60)
    assert abs(bad.exponents[1] - S.HENON_SPECTRUM[1]) > 0.1


LINEAR_CASES = [
    # complex pair and a real eigenvalue, non-normal coupling
    np.array([[-1.0, 5.0, 2.0], [-5.0, -1.0, 0.0], [0.0, 0.0, -3.0]]),
    # distinct real eigenvalues in a non-orthogonal basis
    np.array([[-0.5, 10.0, 0.0], [0.0, -2.0, 3.0], [0.0, 0.0, -4.0]]),
]


@pytest.mark.parametrize("a", LINEAR_CASES)
def test_linear_flow_exponents_are_real_parts_of_eigenvalues(a):
    f, jac = S.linear_flow(a)
    res = lyapunov_spectrum(f, [1.0, 0.5, -0.3], 60.0, dt=0.01, jacobian=jac, t_transient=10.0)
    expected = np.sort(np.linalg.eigvals(a).real)[::-1]
    np.testing.assert_allclose(res.exponents, expected, atol=0.02)
    assert res.sum_exponents == pytest.approx(np.trace(a), abs=1e-6)
    assert res.verdict == "exponentially stable"


def test_unstable_linear_flow_is_called_unstable():
    a = np.array([[0.5, 1.0], [0.0, -1.0]])
    f, jac = S.linear_flow(a)
    res = lyapunov_spectrum(f, [1.0, 1.0], 40.0, dt=0.01, jacobian=jac)
    np.testing.assert_allclose(res.exponents, [0.5, -1.0], atol=0.05)
    assert res.verdict == "unstable"


def test_limit_cycle_has_one_zero_exponent():
    """Van der Pol (mu = 1): a stable limit cycle, spectrum (0, negative); verdict: attractor of dimension 1."""

    def vdp(x):
        return np.array([x[1], (1 - x[0] ** 2) * x[1] - x[0]])

    res = lyapunov_spectrum(vdp, [2.0, 0.0], 130.0, dt=0.02, t_transient=10.0)
    assert abs(res.exponents[0]) < 0.02
    assert res.exponents[1] < -0.5
    assert res.verdict == "stable, attractor of dimension 1"


def test_torch_autodiff_jacobian_matches_analytic():
    torch = pytest.importorskip("torch")

    def lorenz_t(x):
        return torch.stack([10.0 * (x[1] - x[0]), x[0] * (28.0 - x[2]) - x[1], x[0] * x[1] - 8.0 / 3.0 * x[2]])

    res_t = lyapunov_spectrum(lorenz_t, [1.0, 1.0, 20.0], 2.0, dt=0.01, jacobian="torch", t_transient=0.5)
    res_a = lyapunov_spectrum(_np(S.lorenz), [1.0, 1.0, 20.0], 2.0, dt=0.01, jacobian=_np(S.lorenz_jacobian),
                              t_transient=0.5, backend="python")
    np.testing.assert_allclose(res_t.exponents, res_a.exponents, atol=1e-8)
    assert res_t.settings["jacobian"] == "torch autodiff"


def test_fd_steps_follow_state_scaling():
    """Entries of very different magnitude (1e5 Pa next to 1e-3 m) are each perturbed relatively."""
    from pneutele_gym.stability.jacobians import fd_jacobian

    def f(x):  # a pressure-like and a position-like state with a cross term
        return np.array([-(x[0] - 1e5) * 3.0 + 1e7 * x[1], -200.0 * x[1] + 1e-6 * (x[0] - 1e5) ** 2 / 1e5])

    x = np.array([1.2e5, 2e-3])
    exact = np.array([[-3.0, 1e7], [2e-6 * (x[0] - 1e5) / 1e5, -200.0]])
    jac = fd_jacobian(f, x, np.array([1e5, 1e-3]))
    np.testing.assert_allclose(jac, exact, rtol=1e-6)


@pytest.mark.slow
def test_lorenz_long_run_tight():
    res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 2010.0, dt=0.005, jacobian=S.lorenz_jacobian,
                            t_transient=10.0)
    np.testing.assert_allclose(res.exponents, S.LORENZ_SPECTRUM, atol=0.015)
