"""Stability maps: the same numbers from every backend, a real local Ray instance, clear errors."""

import numpy as np
import pytest

from pneutele_gym.stability.studies.sweep import env_point, stability_map

GRID = {"x": ("K_rb", [300.0, 3000.0]), "y": ("stiffness", [1200.0]), "scenario": "paper-step", "t_final": 0.2}


@pytest.fixture(scope="module")
def serial():
    return stability_map("env", backend="serial", **GRID)


def test_grid_points_are_the_point_function(serial):
    lam, err = env_point(K_rb=3000.0, stiffness=1200.0, scenario="paper-step", t_final=0.2)
    assert serial.lambda_max.shape == (1, 2)
    assert serial.lambda_max[0, 1] == lam and serial.stderr[0, 1] == err
    assert serial.lambda_max[0, 0] != serial.lambda_max[0, 1]  # the gain changes the closed loop


@pytest.mark.heavy
def test_processes_backend_gives_identical_numbers(serial):
    par = stability_map("env", backend="processes", n_workers=2, **GRID)
    assert np.array_equal(par.lambda_max, serial.lambda_max)
    assert np.array_equal(par.stderr, serial.stderr)


@pytest.mark.heavy
def test_ray_backend_on_a_real_local_instance(serial, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        m = stability_map("env", backend="ray", **GRID)
    finally:
        ray.shutdown()
    assert np.array_equal(m.lambda_max, serial.lambda_max)
    m.plot(str(tmp_path / "map.png"))
    m.to_csv(str(tmp_path / "map.csv"))
    assert (tmp_path / "map.png").stat().st_size > 1000
    assert len((tmp_path / "map.csv").read_text().splitlines()) == 3


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"backend": "dask"}, "backend must be one of"),
        ({"x": ("K_rb", [])}, "x values must be a non-empty"),
        ({"y": ("K_rb", [1.0])}, "different parameters"),
        ({"x": "K_rb"}, r"x must be a \(name, values\) pair"),
    ],
)
def test_bad_grids_rejected(kwargs, match):
    args = GRID | kwargs
    with pytest.raises(ValueError, match=match):
        stability_map("env", **args)


def test_unknown_system_rejected():
    with pytest.raises(ValueError, match="system must be one of"):
        stability_map("moon", **GRID)
