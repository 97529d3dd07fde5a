"""The paper's continuous-time step task (eq. 31) and its analytic steady state (eq. 40)."""

import numpy as np
import pytest

from pneutele_gym.stability.studies.paper_loop import paper_closed_loop


def test_step_task_converges_to_eq40_steady_state():
    sys = paper_closed_loop()
    t, xs = sys.simulate(2.5, h=1e-5, every=1000)
    x_ss = 1.0 / (1000.0 + 0.01 * 100.0)  # F_h / (k_m + K_fs K_ext), eq. 40 corrected
    assert sys.steady_position() == pytest.approx(x_ss, rel=1e-15)
    final = xs[-1]
    assert final[0] == pytest.approx(x_ss, rel=1e-5)  # x_s
    assert abs(final[7]) < 1e-9 and abs(final[8]) < 1e-7  # e -> 0, edot -> 0
    assert abs(final[1]) < 1e-6 and abs(final[4]) < 1e-9  # v_s -> 0, spool closed
    # third line of eq. 40: the pneumatic force balances spring and bristle force at rest
    p = sys.params
    balance = p.A * (final[2] - final[3]) - sys.K_ext * final[0] - p.sigma_0 * final[5]
    assert abs(balance) < 1e-3 * p.A * final[2]
    assert np.all(np.isfinite(xs))


def test_other_parameters_move_the_steady_state_as_eq40_says():
    sys = paper_closed_loop(K_ext=1000.0, F_h=2.0, K_fs=0.05)
    t, xs = sys.simulate(2.5, h=1e-5, every=1000)
    assert xs[-1, 0] == pytest.approx(2.0 / (1000.0 + 0.05 * 1000.0), rel=1e-4)


def test_state_order_and_initial_state():
    sys = paper_closed_loop()
    assert sys.state_names == ("x_s", "v_s", "P1", "P2", "x_v", "z", "int_e", "e", "e_dot")
    np.testing.assert_array_equal(sys.x0, [0, 0, 3e5, 3e5, 0, 0, 0, 0, 0])
    f = sys.rhs(sys.x0)
    # at rest with F_h = 1 N: only the master accelerates, edd = -F_h / m_m (eq. 35); spool starts to move
    assert f[8] == pytest.approx(-1.0 / 0.4)
    assert f[0] == 0 and f[1] == 0 and f[6] == 0 and f[7] == 0
    # eq. 31 lines 7, 8: d(int e)/dt = e, de/dt = edot
    x = sys.x0.copy()
    x[7], x[8] = 1e-3, 2e-2
    f = sys.rhs(x)
    assert f[6] == 1e-3 and f[7] == 2e-2


def test_jacobian_matches_rhs_differences_where_smooth():
    sys = paper_closed_loop()
    x = np.array([1e-3, 1e-2, 3.1e5, 2.9e5, 1e-4, 1e-4, 1e-6, 1e-4, 1e-3])
    J = sys.jacobian(x)
    d = np.zeros(9)
    d[1] = 1e-7
    lin = J @ d
    fd = (sys.rhs(x + d) - sys.rhs(x - d)) / 2
    np.testing.assert_allclose(lin, fd, rtol=1e-4, atol=1e-9 * np.abs(sys.rhs(x)).max())


def test_bad_overrides_rejected():
    with pytest.raises(ValueError, match="unknown"):
        paper_closed_loop(mass=1.0)
    with pytest.raises(ValueError, match="delta"):
        paper_closed_loop(delta=-1.0)
    with pytest.raises(ValueError, match="shape"):
        paper_closed_loop().rhs(np.zeros(8))
    with pytest.raises(ValueError, match="t_final"):
        paper_closed_loop().simulate(0.0)


def test_jacobian_is_right_in_the_steep_range_of_tanh():
    # at an equilibrium of eq. 40, S = 0 and tanh(a S) is steepest: a tiny pressure perturbation (1e-5 Pa moves
    # a S by ~5e-6, well inside tanh's linear range) must agree with the Jacobian's pressure column
    from pneutele_gym.stability.studies.paper import equilibrium_probe

    sys = paper_closed_loop()
    x = equilibrium_probe(sys)
    J = sys.jacobian(x)
    d = np.zeros(9)
    d[2] = 1e-5
    fd = (sys.rhs(x + d) - sys.rhs(x - d)) / (2 * d[2])
    np.testing.assert_allclose(J[:, 2], fd, rtol=1e-3, atol=1e-6 * np.abs(fd).max())


def test_numba_system_matches_rhs():
    sys = paper_closed_loop()
    fn, args = sys.numba_system()
    out = np.empty(9)
    x = sys.x0 + np.array([1e-3, 0.01, 1e3, -1e3, 1e-5, 1e-6, 1e-7, 1e-4, 1e-3])
    fn(x, *args, out)
    np.testing.assert_array_equal(out, sys.rhs(x))
