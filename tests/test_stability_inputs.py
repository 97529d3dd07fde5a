"""Bad input and bookkeeping of the LE evaluator: clear errors, bounded loops, result helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import NonFiniteError, kaplan_yorke, lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.result import batch_means


def lin(x):
    return -x


def lin_jac(x):
    return -np.eye(x.size)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x0": np.zeros((2, 2))}, "1-D"),
        ({"x0": [1.0, np.nan]}, "finite"),
        ({"x0": []}, "non-empty"),
        ({"t_final": 0.0}, "t_final"),
        ({"t_final": -1.0}, "t_final"),
        ({"t_final": math.inf}, "t_final"),
        ({"dt": 0.0}, "dt"),
        ({"dt": 5.0}, "dt"),
        ({"t_transient": 2.0}, "t_transient"),
        ({"t_transient": -0.1}, "t_transient"),
        ({"k": 3}, "k"),
        ({"k": 0}, "k"),
        ({"q0": np.eye(3)}, "q0"),
        ({"scale": [1.0, -1.0]}, "scale"),
        ({"fd_step": [1e-6]}, "fd_step"),
        ({"fd_scheme": "backward"}, "fd_scheme"),
        ({"jacobian": "symbolic"}, "jacobian"),
        ({"backend": "gpu"}, "backend"),
        ({"max_steps": 10}, "max_steps"),
        ({"state_names": ("a",)}, "state_names"),
        ({"qr_interval": -1.0}, "qr_interval"),
    ],
)
def test_flow_rejects_bad_arguments(kwargs, match):
    args = {"x0": [1.0, 2.0], "t_final": 1.0, "dt": 0.01, "jacobian": lin_jac}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lyapunov_spectrum(lin, args.pop("x0"), args.pop("t_final"), **args)


def test_wrong_output_shapes_are_reported():
    with pytest.raises(ValueError, match="shape"):
        lyapunov_spectrum(lambda x: np.zeros(3), [1.0, 2.0], 1.0, dt=0.1, jacobian=lin_jac)
    with pytest.raises(ValueError, match="shape"):
        lyapunov_spectrum(lin, [1.0, 2.0], 1.0, dt=0.1, jacobian=lambda x: np.eye(3))
    with pytest.raises(ValueError, match="shape"):
        lyapunov_spectrum_map(lambda x: np.zeros(1), [1.0, 2.0], 10)


def test_blow_up_names_time_and_state():
    """dx/dt = x^2 from x = 1 reaches infinity at t = 1: the error says when and where."""
    with pytest.raises(NonFiniteError) as info:
        lyapunov_spectrum(lambda x: x * x, [1.0], 3.0, dt=1e-3, jacobian=lambda x: np.array([[2 * x[0]]]),
                          state_names=("x",))
    err = info.value
    assert err.what in ("state", "jacobian")
    assert 0.9 < err.time < 1.1
    assert "t = " in str(err) and "x=" in str(err)


def test_non_finite_jacobian_is_reported():
    def jac(x):
        return np.array([[np.nan if x[0] < 0.5 else -1.0]])

    with pytest.raises(NonFiniteError, match="jacobian") as info:
        lyapunov_spectrum(lin, [1.0], 2.0, dt=1e-2, jacobian=jac)
    assert info.value.time == pytest.approx(math.log(2.0), abs=0.02)  # x = exp(-t) crosses 0.5


def test_numba_kernel_reports_blow_up():
    """RK4 with a step far beyond its stability limit diverges; the compiled kernel stops with the time."""
    from pneutele_gym.stability import systems as S

    with pytest.raises(NonFiniteError) as info:
        lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 200.0, dt=0.5, scale=[10.0] * 3)
    assert info.value.time < 200.0
    assert info.value.state.shape == (3,)


def test_map_blow_up_and_bad_arguments():
    with pytest.raises(NonFiniteError, match="t = "):
        lyapunov_spectrum_map(lambda x: 10.0 * x * x, [2.0], 100)
    with pytest.raises(ValueError, match="n_steps"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 0)
    with pytest.raises(ValueError, match="dt"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 10, dt=-1.0)
    with pytest.raises(ValueError, match="max_steps"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 100, max_steps=10)


def test_map_units_and_singular_direction():
    """A map that annihilates a direction: the exponent is at round-off level (ln eps / dt); dt gives 1/s."""
    a = np.array([[0.5, 0.0], [1.0, 0.0]])
    res = lyapunov_spectrum_map(lambda x: a @ x, [1.0, 1.0], 500, jacobian=lambda x: a, dt=0.1, n_transient=5)
    assert res.units == "1/s"
    assert res.exponents[0] == pytest.approx(math.log(0.5) / 0.1, rel=1e-9)
    assert res.exponents[1] < math.log(1e-12) / 0.1
    assert res.verdict == "exponentially stable"


def test_fixed_point_tail_matches_full_integration():
    """On a linear flow the state reaches 0; the closed-form tail gives the same exponents as RK4 all along."""
    a = np.array([[-1.0, 4.0], [-4.0, -1.0]]) + np.array([[0.0, 0.0], [0.3, -2.0]])
    full = lyapunov_spectrum(lambda x: a @ x, [1.0, 0.0], 40.0, dt=0.01, jacobian=lambda x: a)
    tail = lyapunov_spectrum(lambda x: a @ x, [1.0, 0.0], 40.0, dt=0.01, jacobian=lambda x: a,
                             fixed_point_tol=1e-14)
    assert tail.settings["fixed_point_from"] < 40.0
    np.testing.assert_allclose(tail.exponents, full.exponents, atol=1e-6)
    np.testing.assert_allclose(tail.exponents, np.sort(np.linalg.eigvals(a).real)[::-1], atol=0.02)


def test_kaplan_yorke_and_batch_means():
    assert kaplan_yorke(np.array([-1.0, -2.0])) == 0.0
    assert kaplan_yorke(np.array([0.0, -1.0])) == 1.0
    assert kaplan_yorke(np.array([0.9056, 0.0, -14.5723])) == pytest.approx(2 + 0.9056 / 14.5723)
    assert kaplan_yorke(np.array([1.0, 0.5])) == 2.0
    rng = np.random.default_rng(1)
    # i.i.d. chunk increments of variance 1 per unit time: the standard error is 1/sqrt(T).
    logs = rng.standard_normal((4000, 1))
    lam, se = batch_means(logs, np.ones(4000), 40)
    assert lam.shape == (40, 1)
    assert se[0] == pytest.approx(1 / math.sqrt(4000), rel=0.35)


def test_summary_and_dict_are_complete():
    res = lyapunov_spectrum(lin, [1.0, 2.0], 5.0, dt=0.01, jacobian=lin_jac, backend="python")
    text = res.summary()
    assert "verdict: exponentially stable" in text and "trace" in text
    d = res.to_dict()
    assert d["exponents"] == pytest.approx([-1.0, -1.0], abs=1e-6)
    assert d["verdict"] == "exponentially stable"
    assert res.running.shape == (res.times.size, 2)
