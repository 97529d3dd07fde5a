"""Files, outputs and trust: paths checked before computing, defaults that never overwrite, maps that keep their
good points, pickles behind a trust flag, checkpoints that load outside the repository, usage errors."""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym.outputs import OutputPathError, fresh_folder, fresh_path, prepare_file, resolve_file
from pneutele_gym.stability import cli as stability_cli
from pneutele_gym.stability.studies.sweep import StabilityMap, stability_map

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------------- output paths
def test_output_paths_resolve_and_are_checked(tmp_path: Path):
    assert resolve_file(str(tmp_path / "d") + "/", "x.png", (".png",)) == tmp_path / "d" / "x.png"
    assert resolve_file(str(tmp_path / "name"), "x.json", (".json",)) == tmp_path / "name.json"
    with pytest.raises(OutputPathError, match=r"one of \.png"):
        resolve_file("x.txt", "x.png", (".png",))
    with pytest.raises(OutputPathError, match="cannot"):
        prepare_file("/proc/nope/x.png", "x.png", (".png",))
    with pytest.raises(OutputPathError, match="cannot write"):
        prepare_file("/proc/x.png", "x.png", (".png",))  # an existing folder that takes no new file, even for root
    path = prepare_file(str(tmp_path / "new" / "deeper" / "f.png"), "x.png", (".png",))
    assert path.parent.is_dir() and not path.exists()  # checked by trying, and the probe removed


def test_fresh_paths_never_name_an_existing_file(tmp_path: Path):
    first = fresh_path("stability", "lorenz", ".png", root=tmp_path)
    assert first.parent == tmp_path / "stability" and first.name.startswith("lorenz-") and first.suffix == ".png"
    first.parent.mkdir(parents=True)
    first.write_bytes(b"old")
    second = fresh_path("stability", "lorenz", ".png", root=tmp_path)
    assert second != first and not second.exists()
    a, b = fresh_folder("", "figs", root=tmp_path), fresh_folder("", "figs", root=tmp_path)
    assert a != b and a.is_dir() and b.is_dir()


# ------------------------------------------------------------------------- pneutele stability: usage errors
@pytest.fixture
def no_compute(monkeypatch):
    """Every computation of the stability CLI raises: a test passes only if the CLI stops before computing."""
    import pneutele_gym.stability.flows.flow as flow
    import pneutele_gym.stability.loop.closed_loop as cl
    import pneutele_gym.stability.maps.iterated_map as imap
    import pneutele_gym.stability.studies.paper as paper

    def boom(*a, **k):
        raise AssertionError("computed before the arguments were checked")

    for mod, name in ((flow, "lyapunov_spectrum"), (imap, "lyapunov_spectrum_map"), (cl, "closed_loop_spectrum"),
                      (paper, "table2"), (paper, "appendix1")):
        monkeypatch.setattr(mod, name, boom)


@pytest.mark.parametrize("argv,flag", [
    (["closed-loop", "--scenario", "nope"], "--scenario"),
    (["closed-loop", "--seconds", "nan"], "--seconds"),
    (["closed-loop", "--max-seconds", "0"], "--max-seconds"),
    (["closed-loop", "--transient", "-1"], "--transient"),
    (["closed-loop", "--fd-step", "inf"], "--fd-step"),
    (["closed-loop", "-k", "-1"], "-k"),
    (["closed-loop", "--twin-renorm", "0"], "--twin-renorm"),
    (["closed-loop", "--seed", "-3"], "--seed"),
    (["table2", "--dt", "0"], "--dt"),
    (["table2", "--t-final", "-5"], "--t-final"),
    (["lorenz", "--tol", "-1"], "--tol"),
    (["lorenz", "--out", "/proc/nope/x.png"], "--out"),
    (["lorenz", "--out", "x.txt"], "--out"),
    (["henon", "--json", "/proc/nope/x.json"], "--json"),
    (["henon", "--json", "x.png"], "--json"),
])
def test_stability_bad_values_are_usage_errors_before_computing(argv, flag, tmp_path, monkeypatch, capsys,
                                                                no_compute):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        stability_cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}" in err and "Traceback" not in err, err
    assert not any(p.is_file() for p in tmp_path.rglob("*"))  # nothing written


def test_stability_default_plot_goes_to_a_new_file_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    parser = stability_cli.build_parser()
    paths = []
    for _ in range(2):
        args = parser.parse_args(["lorenz"])
        stability_cli.prepare_outputs(parser, args)
        paths.append(Path(args.out))
        Path(args.out).write_bytes(b"plot")  # as the run would
    assert paths[0] != paths[1]
    assert all(p.parent == Path("runs/stability") and p.name.startswith("lorenz-") for p in paths)
    assert [p.name for p in tmp_path.iterdir()] == ["runs"]  # nothing in the working directory itself
    args = parser.parse_args(["lorenz", "--out", "figs/", "--json", "res"])
    stability_cli.prepare_outputs(parser, args)
    assert (args.out, args.json) == ("figs/lorenz.png", "res.json")  # a folder gets the target's name
    args = parser.parse_args(["lorenz", "--out", ""])
    stability_cli.prepare_outputs(parser, args)
    assert args.out == ""  # no plot


def test_progress_prints_a_start_a_heartbeat_and_an_end():
    import io
    import time

    buf = io.StringIO()
    with stability_cli.progress("work", every=0.05, stream=buf):
        time.sleep(0.3)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "work ..." and lines[-1].startswith("work: done in ")
    assert any("still running" in ln for ln in lines[1:-1])


# ------------------------------------------------------------------------------ stability maps: failed points
def failing_point(*, a: float, b: float) -> tuple[float, float]:
    """A point function that fails at a = 2 (an exception) and at b = 20, a = 3 (NaN); elsewhere -a * b."""
    if a == 2.0:
        raise FloatingPointError(f"non-finite state at a = {a}")
    if a == 3.0 and b == 20.0:
        return math.nan, math.nan
    return -a * b, 0.1


def test_one_bad_point_keeps_the_rest_of_the_map(tmp_path: Path):
    m = stability_map(failing_point, x=("a", [1.0, 2.0, 3.0]), y=("b", [10.0, 20.0]), backend="serial")
    assert m.failed.tolist() == [[False, True, False], [False, True, True]]
    np.testing.assert_array_equal(m.lambda_max[~m.failed], [-10.0, -30.0, -20.0])
    reasons = {(y, x): r for y, x, r in m.failures()}
    assert "FloatingPointError: non-finite state at a = 2.0" == reasons[(10.0, 2.0)]
    assert "nan" in reasons[(20.0, 3.0)]
    text = m.summary()
    assert text.count("failed") >= 3 and "3 of 6 grid points failed" in text
    m.to_csv(str(tmp_path / "m.csv"))
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert rows[0].endswith("status,reason") and sum(",failed," in r for r in rows) == 3
    m.to_json(str(tmp_path / "m.json"))
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["n_failed"] == 3 and [p["status"] for p in data["points"]].count("ok") == 3
    assert all(p["lambda_max"] is None for p in data["points"] if p["status"] == "failed")
    m.plot(str(tmp_path / "m.png"))
    assert (tmp_path / "m.png").stat().st_size > 1000


def test_map_cli_keeps_good_points_and_writes_csv_json_and_plot(tmp_path, monkeypatch, capsys):
    from pneutele_gym import cli
    from pneutele_gym.stability.studies import sweep

    def point(*, K_rb: float, stiffness: float, **fixed) -> tuple[float, float]:  # noqa: N803
        if stiffness > 1e6:
            raise FloatingPointError("the state left the physical range at step 3")
        return -K_rb / 1e3, 0.01

    monkeypatch.setitem(sweep.POINT_FUNCTIONS, "env", point)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["map", "--x", "K_rb", "300,1000", "--y", "stiffness", "1200,1e7", "--backend", "serial",
                     "--out", "m.png"]) == 0
    out = capsys.readouterr().out
    assert "2 of 4 grid points failed" in out and "left the physical range" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.json", "m.png"]
    assert json.loads((tmp_path / "m.json").read_text())["n_failed"] == 2


def test_an_out_of_range_grid_value_is_refused_before_the_sweep(monkeypatch):
    from pneutele_gym.stability.studies import sweep

    def never(**kw):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(sweep, "_run", lambda *a, **k: never())
    with pytest.raises(ValueError, match="K_rb"):
        stability_map("env", x=("K_rb", [300.0, -5.0]), y=("stiffness", [1200.0]), backend="serial")


def test_a_map_without_errors_reads_as_before():
    m = StabilityMap("a", np.array([1.0]), "b", np.array([2.0]), np.array([[0.5]]), np.array([[0.1]]), "serial", 0.0)
    assert not m.failed.any() and m.failures() == []


# ---------------------------------------------------------------------------------- pickles behind --trusted
class _Marker:
    """Unpickling this writes a marker file: what a crafted checkpoint could do."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.write_text, (Path(self.path), "ran"))


def test_resume_and_load_vecnormalize_refuse_pickles_without_trusted(tmp_path: Path, capsys):
    from agents.policy import load_vecnormalize
    from agents.train import main as train_main

    marker = tmp_path / "marker"
    ckpt_dir = tmp_path / "run" / "checkpoints"
    ckpt_dir.mkdir(parents=True)
    for name in ("ppo_128_steps.zip", "ppo_vecnormalize_128_steps.pkl"):
        (ckpt_dir / name).write_bytes(pickle.dumps(_Marker(str(marker))))
    with pytest.raises(SystemExit) as exc:
        train_main(["--resume", str(ckpt_dir / "ppo_128_steps.zip"), "--no-progress-bar"])
    assert exc.value.code == 2 and "--trusted" in capsys.readouterr().err
    with pytest.raises(PermissionError, match="trusted=True"):
        load_vecnormalize(ckpt_dir / "ppo_vecnormalize_128_steps.pkl")
    assert not marker.exists()
    with pytest.raises(TypeError):  # trusted: it is unpickled (and this one is no VecNormalize)
        load_vecnormalize(ckpt_dir / "ppo_vecnormalize_128_steps.pkl", trusted=True)
    assert marker.read_text() == "ran"


def test_the_vector_env_pickles_and_steps_on_identically():
    from pneutele_gym.envs.sb3_vec import SB3VecEnv
    from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv

    kw = {"scenario": "mixed", "action_mode": "residual", "plant_randomization": {"mass": 0.1, "discharge": 0.1}}
    env = PneumaticTeleopVectorEnv(num_envs=3, **kw)
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, (3, 1)).astype(np.float32))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(60):  # past the end of no episode, but through fresh draws of the scenario's randomness
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        o1, r1, te1, tr1, i1 = env.step(a)
        o2, r2, te2, tr2, i2 = copy.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        assert (te1 == te2).all() and (tr1 == tr2).all()
        for key in i1:
            np.testing.assert_array_equal(np.asarray(i1[key]), np.asarray(i2[key]), err_msg=key)
    o1, _ = env.reset(seed=11)
    o2, _ = copy.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    sb3 = SB3VecEnv(num_envs=2, **kw)
    sb3.seed(3)
    sb3.reset()
    sb3.step(np.full((2, 1), 0.3, np.float32))
    again = pickle.loads(pickle.dumps(sb3))
    for _ in range(5):
        a = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        np.testing.assert_array_equal(sb3.step(a)[0], again.step(a)[0])


# ---------------------------------------------------------------------- checkpoints load outside the repository
def test_a_saved_model_loads_where_only_sb3_is_installed(tmp_path: Path):
    from agents.config import load_config
    from agents.envs import make_train_env
    from agents.train import build_model

    cfg = load_config("ppo", overrides={"n_envs": 2, "n_steps": 64, "batch_size": 64,
                                        "env_kwargs": {"episode_seconds": 0.1}})
    assert "learning_rate" in cfg.raw and str(cfg.raw["learning_rate"]).startswith("lin_")
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    model.save(tmp_path / "model.zip")
    venv.close()
    code = ("import importlib.util, sys\n"
            "assert importlib.util.find_spec('agents') is None, 'the repository is importable here'\n"
            "from stable_baselines3 import PPO\n"
            "m = PPO.load('model.zip', device='cpu')\n"
            "print(m.lr_schedule(1.0), m.lr_schedule(0.5), m.lr_schedule(0.0))\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    start, half, end = (float(v) for v in out.stdout.split())
    initial = float(str(cfg.raw["learning_rate"])[4:])
    assert (start, half, end) == pytest.approx((initial, initial / 2, 0.0))  # lin_<x>: x at the start, 0 at the end


# ---------------------------------------------------------------------------------------- CLI usage errors
@pytest.mark.parametrize("argv", [["--episode-seconds", "nan"], ["--episode-seconds", "0"], ["--seed", "-1"],
                                  ["--scenario", "lunar"], ["--episodes", "0"]])
def test_evaluate_bad_values_are_usage_errors(argv, capsys):
    from agents.evaluate import main as evaluate_main

    with pytest.raises(SystemExit) as exc:
        evaluate_main(["--model", str(REPO / "agents/trained/ppo-residual-mixed/seed0"), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert argv[0] in err and "Traceback" not in err, err


@pytest.mark.parametrize("arch", ["[-1]", "[0, 16]", "[16.5]", "{pi: [16], vf: [-2]}", "{pie: [16]}", "16"])
def test_a_bad_net_arch_is_a_usage_error(arch, tmp_path, capsys):
    from agents.train import main as train_main

    with pytest.raises(SystemExit) as exc:
        train_main(["--log-folder", str(tmp_path / "runs"), "--no-progress-bar", "--hyperparams",
                    f"policy_kwargs={{net_arch: {arch}}}"])
    assert exc.value.code == 2 and "net_arch" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_plant_randomization_errors_name_the_entry():
    import gymnasium as gym

    from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv

    # C = 0.7 and its range ends at 1.0: a spread of 0.5 could draw 1.05 at some reset, mid-training
    with pytest.raises(ValueError, match=r"plant_randomization\.discharge = 0\.5"):
        gym.make("PneumaticTeleop-v0", plant_randomization={"discharge": 0.5})
    with pytest.raises(ValueError, match=r"plant_randomization\.discharge"):
        PneumaticTeleopVectorEnv(num_envs=2, plant_randomization={"discharge": 0.5})
    gym.make("PneumaticTeleop-v0", plant_randomization={"discharge": 0.4}).close()  # up to 0.98: allowed


# ------------------------------------------------------------------------------- progress and what it says
def test_the_benchmark_says_not_computed_instead_of_nan_under_no_lyapunov():
    from baselines.benchmark import make_policy, run
    from baselines.suite import BenchScenario
    from pneutele_gym.scenarios import make_scenario

    lines: list[str] = []
    policy = make_policy("smc")
    assert policy is not None
    run((BenchScenario("tiny", make_scenario("soft-spring"), "-", seconds=0.05),), [policy], [900000],
        lyapunov_seeds=0, log=lines.append)
    assert len(lines) == 1 and "LE not computed" in lines[0] and "nan" not in lines[0], lines


def test_a_budget_is_rounded_to_whole_rollouts_and_said_so():
    from agents.config import load_config
    from agents.train import collection_size, whole_collections

    cfg = load_config("ppo")  # 256 copies x 64 steps
    assert collection_size(cfg) == 16384
    assert whole_collections(cfg, 20000) == 32768 and whole_collections(cfg, 32768) == 32768
    off = load_config("sac")  # 16 copies, one step each per collection
    assert collection_size(off) == 16 and whole_collections(off, 100) == 112


@pytest.mark.heavy
def test_a_training_budget_ends_where_the_note_and_the_bar_say(tmp_path, capsys):
    from agents.train import main as train_main

    assert train_main(["--seed", "0", "--run-dir", str(tmp_path / "run"), "--no-progress-bar", "--no-tensorboard",
                       "--eval-freq", "0", "--hyperparams", "n_timesteps=200", "n_envs=2", "n_steps=64",
                       "batch_size=64", "n_epochs=1", "env_kwargs={episode_seconds: 0.1}"]) == 0
    err = capsys.readouterr().err
    assert "200 steps round up to whole collections of 128 samples" in err and "trains 256 steps" in err
    timing = json.loads((tmp_path / "run" / "timing.json").read_text())
    assert timing["total"]["timesteps"] == 256
