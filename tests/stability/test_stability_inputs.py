"""Bad input and bookkeeping of the LE evaluator: clear errors, bounded loops, result helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import NonFiniteError, kaplan_yorke, lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.core.verdict import batch_means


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
        ({"jacobian": 5}, "jacobian"),
        ({"backend": "gpu"}, "backend"),
        ({"max_steps": 10}, "max_steps"),
        ({"state_names": ("a",)}, "state_names"),
        ({"qr_interval": -1.0}, "qr_interval"),
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": math.nan}, "resolution"),
        ({"tol": -1.0}, "tol"),
        ({"max_seconds": 0.0}, "max_seconds"),
        ({"max_seconds": "soon"}, "max_seconds"),
        ({"sequential": "yes"}, "sequential"),
        ({"chunk_steps": 0}, "chunk_steps"),
        ({"n_records": 1}, "n_records"),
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
        lyapunov_spectrum(lin, [1.0], 2.0, dt=1e-2, jacobian=jac, sequential=False)
    assert info.value.time == pytest.approx(math.log(2.0), abs=0.02)  # x = exp(-t) crosses 0.5


def test_numba_kernel_reports_blow_up():
    """RK4 with a step far beyond its stability limit diverges; the compiled kernel stops with the time."""
    from pneutele_gym.stability.flows import systems as S

    with pytest.raises(NonFiniteError) as info:
        lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 200.0, dt=0.5, scale=[10.0] * 3)
    assert info.value.time < 200.0
    assert info.value.state.shape == (3,)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x0": np.zeros((2, 2))}, "1-D"),
        ({"x0": [1.0, np.nan]}, "finite"),
        ({"k": 3}, "k"),
        ({"q0": np.eye(3)}, "q0"),
        ({"scale": [1.0, -1.0]}, "scale"),
        ({"fd_step": [1e-6]}, "fd_step"),
        ({"fd_scheme": "backward"}, "fd_scheme"),
        ({"jacobian": "symbolic"}, "jacobian"),
        ({"jacobian": 5}, "jacobian"),
        ({"backend": "gpu"}, "backend"),
        ({"state_names": ("a",)}, "state_names"),
        ({"tol": -1.0}, "tol"),
        ({"sequential": "yes"}, "sequential"),
        ({"chunk_steps": 0}, "chunk_steps"),
        ({"n_records": 1}, "n_records"),
        ({"n_transient": -1}, "n_transient"),
        ({"qr_interval": 0}, "qr_interval"),
    ],
)
def test_map_rejects_bad_arguments_like_the_flow(kwargs, match):
    """Flows and iterated maps share one validation of their common options."""
    args = {"x0": [1.0, 2.0], "n_steps": 100, "jacobian": lambda x: 0.5 * np.eye(2)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lyapunov_spectrum_map(lambda x: 0.5 * x, args.pop("x0"), args.pop("n_steps"), **args)


def test_map_blow_up_and_bad_arguments():
    with pytest.raises(NonFiniteError, match="t = "):
        lyapunov_spectrum_map(lambda x: 10.0 * x * x, [2.0], 100)
    with pytest.raises(ValueError, match="n_steps"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 0)
    with pytest.raises(ValueError, match="dt"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 10, dt=-1.0)
    with pytest.raises(ValueError, match="max_steps"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 100, max_steps=10)
    with pytest.raises(ValueError, match="resolution"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 100, resolution=-1.0)
    with pytest.raises(ValueError, match="max_seconds"):
        lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 100, max_seconds=-1.0)


def test_map_without_horizon_stops_on_max_steps_or_decides():
    """No n_steps: a contraction is decided; an undecidable resolution stops at max_steps and says so."""
    res = lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], None, jacobian=lambda x: np.array([[0.5]]))
    assert res.verdict == "exponentially stable" and res.stop_reason == "decided"
    assert res.exponents[0] == pytest.approx(math.log(0.5), abs=1e-12)
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])  # a rotation: both exponents exactly 0, never "positive"
    res = lyapunov_spectrum_map(lambda x: rot @ x, [1.0, 0.0], None, jacobian=lambda x: rot, max_steps=5000,
                                chunk_steps=16)
    assert res.verdict == "marginal" and res.stop_reason == "decided"
    # a resolution below round-off is raised to the round-off floor: still marginal, never "stable"
    res = lyapunov_spectrum_map(lambda x: rot @ x, [1.0, 0.0], None, jacobian=lambda x: rot, max_steps=5000,
                                chunk_steps=16, resolution=1e-30)
    assert res.verdict == "marginal"
    # 5 chunks of 1024 iterations are too few for a standard error: inconclusive at the step ceiling
    res = lyapunov_spectrum_map(lambda x: rot @ x, [1.0, 0.0], None, jacobian=lambda x: rot, max_steps=5000)
    assert res.stop_reason == "max_steps" and res.verdict == "inconclusive"
    assert res.settings["n_steps"] == 5000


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
    full = lyapunov_spectrum(lambda x: a @ x, [1.0, 0.0], 40.0, dt=0.01, jacobian=lambda x: a, sequential=False)
    tail = lyapunov_spectrum(lambda x: a @ x, [1.0, 0.0], 40.0, dt=0.01, jacobian=lambda x: a,
                             fixed_point_tol=1e-14, sequential=False)
    assert tail.settings["fixed_point_from"] < 40.0
    np.testing.assert_allclose(tail.exponents, full.exponents, atol=1e-6)
    np.testing.assert_allclose(tail.exponents, np.sort(np.linalg.eigvals(a).real)[::-1], atol=0.02)


def test_fixed_point_tail_in_a_sequential_run():
    """Without a horizon the tail carries on chunk by chunk until the verdict is decided."""
    a = np.array([[-1.0, 4.0], [-4.0, -1.0]])
    res = lyapunov_spectrum(lambda x: a @ x, [1.0, 0.0], None, dt=0.01, jacobian=lambda x: a,
                            fixed_point_tol=1e-14, fixed_point_check=1.0)
    assert "fixed_point_from" in res.settings
    assert res.verdict == "exponentially stable" and res.stop_reason == "decided"
    np.testing.assert_allclose(res.exponents, [-1.0, -1.0], atol=1e-6)


def test_variogram_standard_error_is_calibrated_on_synthetic_sums():
    """i.i.d. increments (diffusive) and pure end terms (a coboundary): spread / median stderr ~ 1 for both.

    Batch means overstate the error of the second by sqrt(number of batches): its sum telescopes.
    """
    from pneutele_gym.stability.core.estimators import variogram_stderr

    rng = np.random.default_rng(5)
    m = 1024
    est, ses, bm = [], [], []
    for _ in range(120):
        g = 5.0 * rng.standard_normal(m + 1)
        logs = np.column_stack([1.0 + rng.standard_normal(m), np.diff(g)])
        se, _, _ = variogram_stderr(logs, np.ones(m))
        est.append(logs.sum(axis=0) / m)
        ses.append(se)
        bm.append(batch_means(logs, np.ones(m), 32)[1])
    ratio = np.std(est, axis=0, ddof=1) / np.median(ses, axis=0)
    assert np.all((ratio > 0.75) & (ratio < 1.3))
    assert np.std(np.array(est)[:, 1], ddof=1) / np.median(np.array(bm)[:, 1]) < 0.3


def test_decision_rules():
    from pneutele_gym.stability.core.verdict import decide

    d = decide(np.array([-1.0, -2.0]), np.array([0.1, 0.1]), resolution=0.05)
    assert d.verdict == "exponentially stable"
    d = decide(np.array([-1.0, -2.0]), np.array([1.0, 0.1]), resolution=0.05)
    assert d.verdict == "inconclusive"  # wide: never "stable" because the interval is wide
    d = decide(np.array([0.001, -2.0]), np.array([0.001, 0.1]), resolution=0.05)
    assert d.verdict == "marginal"
    d = decide(np.array([0.2, -2.0]), np.array([0.01, 0.1]), resolution=0.05, horizon=10.0)
    assert d.verdict == "inconclusive"  # positive, but 10 s cannot tell bounded from growing at 0.2 1/s
    d = decide(np.array([0.2, -2.0]), np.array([0.01, 0.1]), resolution=0.05, horizon=1e4, growth=0.0)
    assert d.verdict == "chaotic"
    d = decide(np.array([0.2, -2.0]), np.array([0.01, 0.1]), resolution=0.05, horizon=1e4, growth=1e3)
    assert d.verdict == "unstable"
    # significantly positive but inside the resolution: zero at this resolution (symmetric rule)
    d = decide(np.array([1e-5, -2.0]), np.array([1e-9, 0.1]), resolution=0.01, horizon=1e4)
    assert d.verdict == "marginal"
    d = decide(np.array([0.04, -2.0]), np.array([0.01, 0.1]), resolution=0.05, horizon=1e4)
    assert d.verdict == "inconclusive"  # the interval straddles +resolution
    # two exponents that could be the largest: the interval for the maximum covers both (Bonferroni)
    one = decide(np.array([-0.1, -0.5]), np.array([0.02, 0.02]), resolution=0.05)
    two = decide(np.array([-0.1, -0.11]), np.array([0.02, 0.02]), resolution=0.05)
    assert one.n_competing == 1 and two.n_competing == 2 and two.z > one.z
    assert two.interval[1] >= -0.11 + two.z * 0.02 - 1e-12


def test_accumulator_merges_and_keeps_totals():
    from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator

    # warmup=False: the plain average over every chunk, so that the merged totals can be compared exactly
    acc = SpectrumAccumulator(2, resolution=0.1,
                              settings=AccumulatorSettings(max_chunks=32, min_chunks=8, warmup=False))
    rng = np.random.default_rng(0)
    total = np.zeros(2)
    duration = 0.0
    for _ in range(100):
        lg = np.array([0.5, -1.0]) * (1 + 0.1 * rng.standard_normal(2))
        total += lg
        duration += acc.chunk_factor
        acc.add(lg, 1.0 * acc.chunk_factor, lognorm=0.0, trace=float(lg.sum()))
    assert acc.n_chunks <= 32 and acc.chunk_factor >= 4
    lam, se, ci, _ = acc.estimate()
    assert acc.horizon == pytest.approx(duration)
    np.testing.assert_allclose(lam, total / duration, rtol=1e-12)  # merging loses nothing
    res = acc.result(stop_reason="t_final", final_state=[0.0])
    assert res.trace_average == pytest.approx(res.sum_exponents, rel=1e-12)
    assert np.all(ci[:, 0] <= lam) and np.all(lam <= ci[:, 1])
    with pytest.raises(ValueError, match="logs"):
        acc.add([1.0], 1.0)
    with pytest.raises(ValueError, match="duration"):
        acc.add([1.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="logs"):
        acc.add([np.nan, 1.0], 1.0)
    with pytest.raises(ValueError, match="resolution"):
        SpectrumAccumulator(2, resolution=0.0)
    with pytest.raises(ValueError, match="stop_reason"):
        acc.result(stop_reason="tired", final_state=[0.0])
    # two records are allowed, but too few for a standard error: nothing is decided
    few = lyapunov_spectrum(lin, [1.0, 2.0], 5.0, dt=0.01, jacobian=lin_jac, n_records=2, sequential=False)
    assert few.times.size <= 2 and np.all(np.isnan(few.stderr)) and few.verdict == "inconclusive"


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
    assert "verdict: exponentially stable" in text and "trace" in text and "95% interval" in text
    assert "stopped: decided" in text
    d = res.to_dict()
    assert d["exponents"] == pytest.approx([-1.0, -1.0], abs=1e-6)
    assert d["verdict"] == "exponentially stable"
    assert np.array(d["ci95"]).shape == (2, 2) and d["stop_reason"] == "decided"
    assert d["resolution"] == pytest.approx(0.01) and d["horizon"] <= 5.0
    assert res.running.shape == (res.times.size, 2)
    import json

    json.dumps(d)


def test_convergence_plot_legends(tmp_path, monkeypatch):
    """The reference lines have a legend entry; the interval panel's legend sits outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pneutele_gym.stability import convergence_plot

    res = lyapunov_spectrum(lin, [1.0, 2.0], 5.0, dt=0.01, jacobian=lin_jac, backend="python")
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    out = convergence_plot(res, tmp_path / "p.png", reference=[-1.0, -1.0], reference_label="analytic")
    assert out.exists() and out.stat().st_size > 0
    ax, ax2 = figs[0].axes
    assert "analytic" in [t.get_text() for t in ax.get_legend().get_texts()]
    labels2 = [t.get_text() for t in ax2.get_legend().get_texts()]
    assert any("resolution" in t for t in labels2) and "95 % interval" in labels2
    # the legend of the interval panel is below the axes, so it covers no exponent's marker
    figs[0].canvas.draw()
    leg = ax2.get_legend().get_window_extent()
    assert leg.y1 <= ax2.get_window_extent().y0 + 1.0
    monkeypatch.undo()
    plt.close("all")


def test_repeated_looks_keep_the_error_rate():
    """A zero exponent with i.i.d. noise, looked at every 1.5x of horizon until decided at resolution 0.05.

    With the spent error rate (0.05 / (j (j + 1)) at look j) fewer than 5 % of the runs should end on a
    wrong verdict (chaotic or exponentially stable; each needs the interval beyond +-resolution); looking at
    a plain 95 % interval every time is wrong more often (the reason for the spending).
    """
    from pneutele_gym.stability.core.accumulator import SpectrumAccumulator

    rng = np.random.default_rng(3)

    def wrong_share(sequential: bool, n: int = 100) -> float:
        bad = 0
        for _ in range(n):
            acc = SpectrumAccumulator(1, resolution=0.05, sequential=sequential)
            for _ in range(200_000):
                acc.add([rng.standard_normal()], 1.0)
                if acc.should_look() and acc.look().decided:
                    break
            assert acc.last_decision is not None and acc.last_decision.decided
            bad += acc.last_decision.verdict != "marginal"
        return bad / n

    spent = wrong_share(True)
    assert spent <= 0.08  # at most 5 % by design; binomial(100, 0.05) exceeds 8 with probability ~7 %
    assert wrong_share(False) > spent


def test_non_finite_error_survives_pickling():
    """A map's worker processes send errors back by pickle: the error must arrive whole, not break the pool."""
    import pickle

    from pneutele_gym.stability import NonFiniteError

    err = NonFiniteError("state", 1.5, np.array([1.0, np.nan]), ("x", "y"))
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is NonFiniteError and str(back) == str(err)
    assert back.what == "state" and back.time == 1.5 and np.array_equal(back.state, err.state, equal_nan=True)
