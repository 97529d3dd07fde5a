"""Validation of the LE evaluator against spectra nobody here computed.

References:
* Lozi (a=1.7, b=0.5): (0.4703, -1.1634), Sprott (2003), table A.1; the sum is ln b exactly (det DF = -b).
* Logistic map r = 4: ln 2 exactly (conjugate to the tent map).
* Roessler (a=b=0.2, c=5.7): (0.0714, 0, -5.3943), Sprott (2003), table A.1; the middle one is 0 exactly.
* Hopf normal form: a limit cycle with exponents 0 and -2 mu exactly.
* Lorenz (sigma=10, rho=28, beta=8/3): (0.9056, 0, -14.5723), Sprott, Chaos and Time-Series Analysis (2003),
  table A.1; the sum is -(sigma + 1 + beta) exactly (the divergence of the flow is constant).
* Henon (a=1.4, b=0.3): (0.41922, -1.62319), Sprott (2003); the sum is ln b exactly (det DF = -b).
* Linear flows dx/dt = A x: the exponents are the real parts of the eigenvalues of A.

Where a value is exact (analytic), the test asks that the reported 95 % interval contains it; where it is a
published number, that most of several independent runs' intervals do (about 95 % should). Fixed-horizon
comparisons run with ``sequential=False``; the default, sequential, runs are checked for their verdicts.
A deterministic error of the integrator (RK4 at step h) is not in the interval: for linear flows the exact
exponent of the RK4 tangent map, ``ln |R(h mu)| / h``, is the analytic value of what is computed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.backend import inplace_rhs
from pneutele_gym.stability.core.jacobians import CompiledSystem
from pneutele_gym.stability.flows import systems as S
from pneutele_gym.stability.flows.flow_kernel import FlowSteps, flow_chunk


def frozen_jacobian_rk4_tangent(jac, h):
    """One RK4 step of dQ/dt = J Q with J frozen at the start of the step: Q -> R(hJ) Q.

    R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24. This is *not* what the evaluator integrates (it evaluates the
    Jacobian at every stage state); the test below shows the two differ measurably off a fixed point.
    """
    z = h * np.asarray(jac, dtype=np.float64)
    z2 = z @ z
    return np.eye(z.shape[0]) + z + z2 / 2.0 + z2 @ z / 6.0 + z2 @ z2 / 24.0


def _np(fn):
    return lambda x: np.asarray(fn(x))


@pytest.fixture(scope="module")
def lorenz_result():
    # compiled kernel, Jacobian by scaled central differences inside the kernel
    return lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 210.0, dt=0.01, t_transient=10.0, scale=[10.0] * 3,
                             sequential=False)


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
    assert lorenz_result.stop_reason == "t_final" and lorenz_result.horizon == pytest.approx(200.0)
    # the zero exponent (along the flow) is zero within its interval; the first is positive
    ci = lorenz_result.ci95
    assert ci[1, 0] <= 0.0 <= ci[1, 1]
    assert ci[0, 0] > 0.0
    # Kaplan-Yorke dimension of the Lorenz attractor: 2 + 0.9056 / 14.5723 = 2.062.
    assert lorenz_result.kaplan_yorke_dimension == pytest.approx(2.0621, abs=0.005)
    # The intervals are honest: the published values lie within them.
    assert ci[0, 0] <= ref[0] <= ci[0, 1]
    assert ci[2, 0] <= ref[2] <= ci[2, 1]


def test_lorenz_python_backend_analytic_jacobian(lorenz_result):
    res = lyapunov_spectrum(_np(S.lorenz), [1.0, 1.0, 20.0], 110.0, dt=0.01, jacobian=_np(S.lorenz_jacobian),
                            t_transient=10.0, sequential=False)
    assert res.settings["backend"] == "python" and res.settings["jacobian"] == "analytic"
    assert lorenz_result.settings["backend"] == "numba"
    assert lorenz_result.settings["jacobian"].startswith("finite differences")
    np.testing.assert_allclose(res.exponents, S.LORENZ_SPECTRUM, atol=0.1)
    assert res.sum_exponents == pytest.approx(-(10.0 + 1.0 + 8.0 / 3.0), abs=1e-3)


def test_partial_spectrum_matches_leading_exponents(lorenz_result):
    res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 210.0, dt=0.01, t_transient=10.0, scale=[10.0] * 3, k=1,
                            sequential=False)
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
    system = CompiledSystem(inplace_rhs(S.lorenz), (), (), np.full(3, 10.0), np.full(3, 6e-6), 0)
    st, _, _ = flow_chunk(system, None, x, qq, FlowSteps(h, 1, 1), logs, np.empty(3))
    assert st == 0
    np.testing.assert_allclose(x, rk4(x0), rtol=1e-14)
    # Rebuild the un-orthonormalised tangent from Q and the accumulated log-norms (R is upper triangular
    # with R_ii = exp(logs)); compare column spaces via the first column and the determinant.
    first = dphi[:, 0] / np.linalg.norm(dphi[:, 0])
    np.testing.assert_allclose(qq[:, 0], first, atol=1e-7)
    assert np.sum(logs) == pytest.approx(math.log(abs(np.linalg.det(dphi))), abs=1e-7)
    assert logs[0] == pytest.approx(math.log(np.linalg.norm(dphi[:, 0])), abs=1e-7)
    # The same RK4 formula with the Jacobian frozen at the start of the step is measurably different.
    frozen = frozen_jacobian_rk4_tangent(S.lorenz_jacobian(x0), h)
    assert np.max(np.abs(frozen - dphi)) > 1e3 * np.max(np.abs(qq[:, 0] * np.exp(logs[0]) - dphi[:, 0]))


def test_henon_published_spectrum():
    res = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 100_000, n_transient=1000, sequential=False)  # compiled, FD
    ref = S.HENON_SPECTRUM
    assert abs(res.exponents[0] - ref[0]) < 0.004
    assert abs(res.exponents[1] - ref[1]) < 0.004
    assert res.settings["backend"] == "numba"
    assert res.sum_exponents == pytest.approx(math.log(0.3), abs=1e-8)  # det DF = -b at every point
    assert res.trace_average == pytest.approx(math.log(0.3), abs=1e-8)
    assert res.verdict == "chaotic"
    assert res.kaplan_yorke_dimension == pytest.approx(1 + ref[0] / abs(ref[1]), abs=0.005)


def test_henon_python_backend_analytic():
    res = lyapunov_spectrum_map(_np(S.henon), [0.1, 0.1], 10_000, jacobian=_np(S.henon_jacobian), n_transient=100,
                                sequential=False)
    assert res.settings["backend"] == "python"
    assert abs(res.exponents[0] - S.HENON_SPECTRUM[0]) < 0.02
    assert res.sum_exponents == pytest.approx(math.log(0.3), abs=1e-6)


def test_henon_without_reorthonormalisation_is_wrong():
    """Control: QR only every 60 iterations lets both vectors collapse onto the unstable direction."""
    good = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 6_000, n_transient=100, sequential=False)
    assert abs(good.exponents[1] - S.HENON_SPECTRUM[1]) < 0.03
    bad = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 6_000, n_transient=100, qr_interval=60, sequential=False)
    assert abs(bad.exponents[1] - S.HENON_SPECTRUM[1]) > 0.1


LINEAR_CASES = [
    # complex pair and a real eigenvalue, non-normal coupling
    np.array([[-1.0, 5.0, 2.0], [-5.0, -1.0, 0.0], [0.0, 0.0, -3.0]]),
    # distinct real eigenvalues in a non-orthogonal basis
    np.array([[-0.5, 10.0, 0.0], [0.0, -2.0, 3.0], [0.0, 0.0, -4.0]]),
]


def _rk4_exponents(a, h):
    """Exact exponents of the RK4 tangent map for dx/dt = A x: ln |R(h mu)| / h, mu the eigenvalues of A."""
    mu = np.linalg.eigvals(a)
    z = h * mu
    r = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    return np.sort(np.log(np.abs(r)) / h)[::-1]


@pytest.mark.parametrize("a", LINEAR_CASES)
def test_damped_linear_flow_is_exponentially_stable(a):
    """A damped linear flow: exponents = real parts of the eigenvalues; verdict decided, sequentially."""
    f, jac = S.linear_flow(a)
    res = lyapunov_spectrum(f, [1.0, 0.5, -0.3], None, dt=0.01, jacobian=jac, t_transient=10.0)
    assert res.verdict == "exponentially stable" and res.stop_reason == "decided"
    assert res.decision_interval[1] < -res.resolution
    exact = _rk4_exponents(a, res.settings["dt"])
    # A linear flow has no fluctuation left: the interval shrinks to the deterministic residue of the
    # frame's alignment (e^(-gap * t_transient)) and round-off, here ~1e-11; allow 1e-9 of it.
    assert np.all((res.ci95[:, 0] - 1e-9 <= exact) & (exact <= res.ci95[:, 1] + 1e-9))
    # the integrator's own error is far below the resolution
    np.testing.assert_allclose(exact, np.sort(np.linalg.eigvals(a).real)[::-1], atol=1e-5)
    assert res.sum_exponents == pytest.approx(np.trace(a), abs=1e-5)


def test_unstable_linear_flow_is_called_unstable():
    a = np.array([[0.5, 1.0], [0.0, -1.0]])
    f, jac = S.linear_flow(a)
    res = lyapunov_spectrum(f, [1.0, 1.0], None, dt=0.01, jacobian=jac)
    assert res.verdict == "unstable" and res.stop_reason == "decided"
    exact = _rk4_exponents(a, res.settings["dt"])
    assert np.all((res.ci95[:, 0] - 1e-9 <= exact) & (exact <= res.ci95[:, 1] + 1e-9))


def test_limit_cycle_is_marginal_with_the_analytic_second_exponent():
    """Hopf normal form (mu = 1): a stable limit cycle with exponents 0 and -2 mu exactly."""
    mu = 1.0
    f, jac = S.hopf_flow(mu=mu, omega=2.0, beta=1.0)
    res = lyapunov_spectrum(f, [0.6, 0.0], None, dt=0.01, jacobian=jac, t_transient=20.0)
    assert res.verdict == "marginal" and res.stop_reason == "decided"
    # on the exact cycle the zero exponent is at round-off level (~1e-15), within the run's round-off floor
    ro = res.settings["roundoff"]
    assert res.ci95[0, 0] - ro <= 0.0 <= res.ci95[0, 1] + ro
    # The contraction carries no fluctuation on the exact cycle (interval ~1e-16 wide): what remains is the
    # integrator's error, O(h^4 |J|^5 / 120) ~ 1e-7 at h = 0.01 with |J| ~ 4 (rotation 3, contraction 2).
    assert res.exponents[1] == pytest.approx(-2 * mu, abs=1e-6)
    assert -res.resolution <= res.decision_interval[0] and res.decision_interval[1] <= res.resolution


def test_van_der_pol_limit_cycle_is_marginal():
    def vdp(x):
        return np.array([x[1], (1 - x[0] ** 2) * x[1] - x[0]])

    res = lyapunov_spectrum(vdp, [2.0, 0.0], None, dt=0.02, t_transient=10.0)
    assert res.verdict == "marginal"
    assert res.ci95[0, 0] <= 0.0 <= res.ci95[0, 1]
    assert res.exponents[1] < -0.5
    # the full spectrum sums to the time average of the divergence (Liouville)
    assert res.sum_exponents == pytest.approx(res.trace_average, abs=1e-6)


def test_lozi_intervals_cover_the_published_spectrum():
    """Eight independent starts: ~95 % of the intervals should cover the published values (>= 6 of 8)."""
    covered = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        res = lyapunov_spectrum_map(S.lozi, np.array([0.1, 0.1]) + rng.uniform(-0.05, 0.05, 2), None,
                                    jacobian=S.lozi_jacobian, n_transient=1000, q0=rng.standard_normal((2, 2)))
        assert res.verdict == "chaotic" and res.stop_reason == "decided"
        assert res.sum_exponents == pytest.approx(math.log(S.LOZI_B), abs=1e-9)
        covered += int(res.ci95[0, 0] <= S.LOZI_SPECTRUM[0] <= res.ci95[0, 1])
    assert covered >= 6


def test_logistic_map_exponent_is_ln2():
    res = lyapunov_spectrum_map(S.logistic4, [0.3], 200_000, jacobian=S.logistic4_jacobian, n_transient=100,
                                sequential=False)
    assert res.ci95[0, 0] <= math.log(2.0) <= res.ci95[0, 1]
    assert res.verdict == "chaotic"
    seq = lyapunov_spectrum_map(S.logistic4, [0.3], None, jacobian=S.logistic4_jacobian, n_transient=100)
    assert seq.verdict == "chaotic" and seq.stop_reason == "decided" and seq.horizon < 200_000


def test_roessler_spectrum_and_verdict():
    """Roessler: lambda_2 = 0 exactly lies in its interval; the published lambda_1, lambda_3 in theirs."""
    res = lyapunov_spectrum(S.roessler, [1.0, 1.0, 1.0], 600.0, dt=0.01, jacobian=S.roessler_jacobian,
                            t_transient=100.0, sequential=False)
    ref = S.ROESSLER_SPECTRUM
    ci = res.ci95
    assert ci[1, 0] <= 0.0 <= ci[1, 1]
    assert ci[0, 0] <= ref[0] <= ci[0, 1]
    assert ci[2, 0] <= ref[2] <= ci[2, 1]
    assert res.verdict == "chaotic"
    assert res.sum_exponents == pytest.approx(res.trace_average, abs=1e-3)


def test_short_run_is_inconclusive():
    res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 2.0, dt=0.01, jacobian=S.lorenz_jacobian)
    assert res.verdict == "inconclusive" and res.stop_reason == "t_final"
    assert res.horizon == pytest.approx(2.0)
    res_map = lyapunov_spectrum_map(S.lozi, [0.1, 0.1], 10, jacobian=S.lozi_jacobian)
    assert res_map.verdict == "inconclusive" and res_map.stop_reason == "t_final"


def test_wall_clock_budget_stops_an_undecidable_run():
    """Van der Pol's zero exponent at a resolution of 1e-9: its end-term fluctuation falls like 1/T, so deciding
    needs T ~ 1e9 s; the run stops on max_seconds, undecided. (The exact Hopf cycle used before is decidable at
    its round-off floor once the frame's alignment offset is removed: it carries no fluctuation at all.)"""

    def vdp(x):
        return np.array([x[1], (1 - x[0] ** 2) * x[1] - x[0]])

    res = lyapunov_spectrum(vdp, [2.0, 0.0], None, dt=0.02, resolution=1e-9, max_seconds=1.0)
    assert res.stop_reason == "max_seconds" and res.verdict == "inconclusive"
    assert 1.0 <= res.wall_time < 3.0
    f, jac = S.hopf_flow()
    with pytest.raises(ValueError, match="max_seconds"):
        lyapunov_spectrum(f, [1.0, 0.0], None, dt=0.01, jacobian=jac, t_transient=1e6, max_seconds=0.2)


def test_compiled_rhs_of_the_wrong_size_is_refused():
    """Compiled code does not check indices: the evaluator checks the shapes before running."""
    from numba import njit

    @njit
    def short(x):  # returns 2 entries for a 3-entry state
        return np.array([x[0], x[1]])

    with pytest.raises(ValueError, match="shape"):
        lyapunov_spectrum(short, [1.0, 2.0, 3.0], 1.0, dt=0.01)
    with pytest.raises(ValueError, match="x0"):
        lyapunov_spectrum(S.lorenz, [1.0, 2.0], 1.0, dt=0.01)  # Lorenz reads x[2]
    with pytest.raises(ValueError, match="x0"):
        lyapunov_spectrum(S.lorenz, [1.0, 2.0], 1.0, dt=0.01, jacobian=S.lorenz_jacobian)
    with pytest.raises(ValueError, match="x0"):
        lyapunov_spectrum_map(S.henon, [1.0, 2.0, 3.0], 10)  # Henon returns 2 entries

    @njit
    def inplace_short(x, out):  # writes only the first entry
        out[0] = -x[0]

    from pneutele_gym.stability import NumbaSystem

    with pytest.raises(ValueError, match="unwritten"):
        lyapunov_spectrum(NumbaSystem(inplace_short), [1.0, 2.0], 1.0, dt=0.01)


@pytest.mark.slow
def test_repeated_runs_add_no_compiled_cache_files():
    """Two identical runs in fresh processes: the second adds no file to the stability package's caches (one
    ``__pycache__`` per room; the reference system's compiled right-hand side among them)."""
    import subprocess
    import sys
    from pathlib import Path

    import pneutele_gym.stability as stab

    package = Path(stab.__file__).parent
    code = ("from pneutele_gym.stability import lyapunov_spectrum; "
            "from pneutele_gym.stability.flows import systems as S; "
            "lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 1.0, dt=0.01, jacobian=S.lorenz_jacobian)")
    root = package.parents[1]

    def run() -> None:
        subprocess.run([sys.executable, "-c", code], check=True, cwd=root, timeout=300)

    def cached() -> list[str]:
        return sorted(str(p.relative_to(package)) for p in package.rglob("__pycache__/*"))

    run()
    before = cached()
    assert any(name.startswith("flows/__pycache__/systems.lorenz") and name.endswith(".nbi") for name in before)
    run()
    after = cached()
    assert after == before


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
    from pneutele_gym.stability.core.jacobians import fd_jacobian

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
