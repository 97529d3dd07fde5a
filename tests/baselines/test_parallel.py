"""Ray for scale-out: the benchmark, the tuning and the seed trainings give the local run's results as Ray tasks.

The Ray tests start a real local instance (``ray.init(num_cpus=2)``) and are marked ``heavy``; the import test is
part of the default run.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]


def test_ray_is_not_imported_by_the_default_path():
    code = ("import sys, pneutele_gym, agents, agents.train, agents.ray_runner, baselines, baselines.benchmark, "
            "baselines.tune, baselines.score; import gymnasium as gym; gym.make('PneumaticTeleop-v0'); "
            "print('ray' in sys.modules, 'optuna' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.fixture
def ray_instance():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": {"PYTHONPATH": str(REPO)}})
    yield ray
    ray.shutdown()


@pytest.mark.heavy
def test_benchmark_on_ray_equals_the_serial_run(tmp_path: Path, ray_instance):
    from baselines import benchmark

    common = ["--suite", "tiny", "--seeds", "2", "--policy", "smc", "--policy", "smc-tuned", "--policy", "pid",
              "--no-plots", "-q"]
    assert benchmark.main([*common, "--out", str(tmp_path / "serial")]) == 0
    assert benchmark.main([*common, "--ray", "--out", str(tmp_path / "ray")]) == 0
    for name in ("episodes.csv", "summary.csv", "summary.md", "score.csv"):
        assert (tmp_path / "ray" / name).read_text() == (tmp_path / "serial" / name).read_text(), name
    spectra = [json.loads((tmp_path / run / "spectra.json").read_text()) for run in ("serial", "ray")]
    assert spectra[0] and _no_wall_time(spectra[0]) == _no_wall_time(spectra[1])  # all but the time each took


def _no_wall_time(o):
    """``o`` without what depends on the clock (each run's wall and compile seconds), NaN made comparable
    (``nan != nan``: an absent transverse exponent would make two equal results unequal)."""
    if isinstance(o, dict):
        return {k: _no_wall_time(v) for k, v in o.items() if k not in ("wall_time", "compile_s")}
    if isinstance(o, float) and math.isnan(o):
        return "nan"
    return [_no_wall_time(v) for v in o] if isinstance(o, list) else o


@pytest.mark.heavy
def test_tuning_worker_on_ray_equals_the_local_study(tmp_path: Path, ray_instance):
    pytest.importorskip("optuna")
    from baselines import tune

    common = ["--controller", "pid", "--budget", "3", "--episodes", "1", "--seconds", "0.05", "-q"]
    assert tune.main([*common, "--storage", f"sqlite:///{tmp_path / 'a.db'}", "--name", "a",
                      "--out", str(tmp_path / "a.yml")]) == 0
    assert tune.main([*common, "--ray", "--storage", f"sqlite:///{tmp_path / 'b.db'}", "--name", "b",
                      "--out", str(tmp_path / "b.yml")]) == 0
    a, b = (yaml.safe_load((tmp_path / f"{n}.yml").read_text())["points"] for n in "ab")
    assert a == b and len(a) == 3


@pytest.mark.heavy
def test_seed_trainings_on_ray_equal_the_local_ones(tmp_path: Path, ray_instance):
    import torch

    from agents import train

    args = ["--seed", "0", "1", "--hyperparams", "n_timesteps=64", "n_envs=1", "n_steps=64", "batch_size=64",
            "env_kwargs={episode_seconds: 0.1}", "--eval-freq", "0", "--no-progress-bar", "--no-tensorboard"]
    assert train.main([*args, "--log-folder", str(tmp_path / "local")]) == 0
    assert train.main([*args, "--ray", "--log-folder", str(tmp_path / "ray")]) == 0
    for seed in (0, 1):
        runs = [next((tmp_path / where).glob(f"ppo/*/seed{seed}")) for where in ("local", "ray")]
        w = [torch.load(r / "policy.pt", weights_only=True) for r in runs]
        assert w[0].keys() == w[1].keys()
        for k in w[0]:
            assert torch.equal(w[0][k], w[1][k]), (seed, k)
