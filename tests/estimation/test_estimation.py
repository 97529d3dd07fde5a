"""Sensors and the state estimator: the compiled filter equals filterpy's, and its error on a known trajectory."""

import numpy as np
import pytest

from pneutele_gym.estimation import EST, EstimatorSettings, SensorModel, StateEstimator

DT = 0.002


def known_trajectory(seconds=10.0):
    t = np.arange(0.0, seconds, DT)
    w = 2 * np.pi * 0.25
    x = 0.15 - 0.05 * np.cos(w * t)
    return t, x, 0.05 * w * np.sin(w * t), 0.05 * w * w * np.cos(w * t), -0.05 * w**3 * np.sin(w * t)


SMOOTH = EstimatorSettings(q_position=1.0e4)  # tuned for a slow, smooth signal (the default suits the rig's chatter)


def run(backend, z, settings=SMOOTH):
    est = StateEstimator(DT, settings, backend=backend)
    out = [est.reset(z[0])]
    out += [est.update(zk) for zk in z[1:]]
    return np.array(out), est


def measurements(seed=0):
    t, x, v, a, j = known_trajectory()
    rng = np.random.default_rng(seed)
    f = 40.0 * np.sin(2 * np.pi * 0.5 * t)
    true = np.column_stack([x, x[::-1], np.full_like(t, 3e5), np.full_like(t, 2.5e5), f])
    sensors = SensorModel()
    return np.array([sensors.measure(row, rng) for row in true]), (t, x, v, a, j, f)


def test_compiled_filter_equals_filterpy_on_the_same_data():
    z, _ = measurements()
    fast, e1 = run("numba", z, EstimatorSettings())
    ref, e2 = run("filterpy", z, EstimatorSettings())
    fast_s, _ = run("numba", z)
    ref_s, _ = run("filterpy", z)
    assert np.all(np.abs(fast_s - ref_s) <= 1e-8 * np.abs(ref_s).max(axis=0))
    # same operations, different summation order (numpy's BLAS vs loops): agreement to rounding, judged
    # against each signal's own magnitude because the signals cross zero
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(fast - ref) <= 1e-8 * scale)
    np.testing.assert_allclose(e1.Ps, e2.Ps, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(e1.Pf, e2.Pf, rtol=1e-9, atol=1e-15)


def test_estimate_error_on_a_known_trajectory():
    z, (t, x, v, a, j, f) = measurements()
    est, e = run("numba", z)
    late = slice(500, None)  # after the first second
    err_v = np.sqrt(np.mean((est[late, EST["v_s"]] - v[late]) ** 2))
    err_a = np.sqrt(np.mean((est[late, EST["a_s"]] - a[late]) ** 2))
    err_x = np.sqrt(np.mean((est[late, EST["x_s"]] - x[late]) ** 2))
    # the filter's own steady-state uncertainty bounds its error on a smooth signal
    sd = np.sqrt(np.diag(e.Ps))
    assert err_x <= 1.5 * sd[0] and err_v <= 1.5 * sd[1] and err_a <= 1.5 * sd[2]
    # and it beats differencing the same measurements (noise 2 um / 2 ms -> ~1.4 mm/s)
    fd = np.diff(z[:, 0]) / DT
    err_fd = np.sqrt(np.mean((fd[late] - v[1:][late]) ** 2))
    assert err_v < err_fd / 2
    # the force rate: the truth is 40 N * pi rad/s * cos(.)
    df = 40.0 * np.pi * np.cos(np.pi * t)
    assert np.sqrt(np.mean((est[late, EST["dF_ext"]] - df[late]) ** 2)) < 1.5 * np.sqrt(e.Pf[1, 1])


def test_sensor_model_noise_and_quantization():
    s = SensorModel(position_noise=0.0, position_resolution=1e-3, pressure_noise=0.0, pressure_resolution=0.0,
                    force_noise=0.0, force_resolution=0.0)
    z = s.measure(np.array([0.12345, 0.2, 3e5 + 7.0, 2e5, 1.5]), np.random.default_rng(0))
    assert z[0] == pytest.approx(0.123) and z[2] == 3e5 + 7.0 and z[4] == 1.5
    noisy = SensorModel(pressure_noise=500.0, pressure_resolution=0.0)
    rng = np.random.default_rng(1)
    p = np.array([noisy.measure(np.array([0.1, 0.1, 3e5, 3e5, 0.0]), rng)[2] for _ in range(4000)])
    assert np.std(p) == pytest.approx(500.0, rel=0.05)


def test_bad_settings_rejected():
    with pytest.raises(ValueError, match="q_position must be > 0"):
        EstimatorSettings(q_position=0.0)
    with pytest.raises(ValueError, match="force_noise must be >= 0"):
        SensorModel(force_noise=-1.0)
    with pytest.raises(ValueError, match="backend"):
        StateEstimator(DT, backend="scipy")
    with pytest.raises(ValueError, match="shape"):
        SensorModel().measure(np.zeros(3), np.random.default_rng(0))
