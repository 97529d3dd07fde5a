"""Baselines and benchmark: the PID baseline, its tuning, the held-out suite and the benchmark command."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import pneutele_gym  # noqa: F401
from agents.config import load_config
from agents.envs import make_train_env
from agents.train import build_model
from baselines import benchmark, tune
from baselines.suite import HELD_OUT, TRAINING_SPREADS, suite, training_env_kwargs
from pneutele_gym._indices import N_OBS
from pneutele_gym.control.bases import BL_SMC_GAINS_FILE, SMC_GAINS_FILE, base_gains, load_smc_gains
from pneutele_gym.control.pid import PIDGains, PIDPolicy, load_pid_gains
from pneutele_gym.envs.metrics import EVAL_SEED_BASE, Trace, episode_metrics
from pneutele_gym.envs.observation import OBS_INDEX
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.params import RANDOMIZED_FIELDS, PneumaticParams, SMCGains
from pneutele_gym.policies import save_policy
from pneutele_gym.scenarios import ConstantForce, FreeSpace, Scenario

torch.set_num_threads(1)


def test_pid_is_the_documented_linear_law():
    g = PIDGains(k_p=120.0, k_d=3.0, k_i=50.0, k_v=1.5)
    pol = PIDPolicy(g)
    obs = np.zeros(N_OBS, np.float32)
    obs[OBS_INDEX["e"]] = 0.1  # e = 1 mm (scale 1 cm)
    obs[OBS_INDEX["e_dot"]] = -0.5  # -0.05 m/s (scale 0.1 m/s)
    obs[OBS_INDEX["int_e"]] = 2.0  # 2e-4 m s (scale 1e-4)
    obs[OBS_INDEX["v_m"]] = 0.4  # 0.2 m/s (scale 0.5)
    u = -(120.0 * 1e-3 + 3.0 * -0.05 + 50.0 * 2e-4) + 1.5 * 0.2
    action, _ = pol.predict(obs)
    assert action.shape == (1,) and action.dtype == np.float32
    assert action[0] == pytest.approx(u / 5.0, rel=1e-6)
    big = obs.copy()
    big[OBS_INDEX["e"]] = -100.0  # a 1 m error saturates the valve
    assert pol.predict(big)[0][0] == 1.0
    batch, _ = pol.predict(np.stack([obs, big]))
    assert batch.shape == (2, 1)


def test_pid_holds_rest_at_rest(make_env):
    """The hand holds the master against its spring (F_h = k_m x_m, eq. 1), nothing touches the slave, equal
    chamber pressures: an equilibrium with e = 0, so the PID commands neutral and nothing moves."""
    scen = Scenario(ConstantForce(PneumaticParams().k_m * 0.2), FreeSpace(), start=0.2)
    env = make_env(scenario=scen, action_mode="direct", episode_seconds=0.1)
    trace = Trace.of(rollout(env, PIDPolicy(PIDGains(k_p=100.0, k_d=1.0, k_i=100.0, k_v=1.4)), seed=0), env)
    assert np.all(trace["u_applied"] == 5.0)
    assert np.all(trace["e"] == 0.0) and np.all(trace["x_s"] == 0.2)


@pytest.mark.parametrize("controller", sorted(tune.TUNABLES))
def test_tuning_writes_loadable_gains_of_its_best_point(tmp_path: Path, monkeypatch, controller):
    pytest.importorskip("optuna")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "gains.yml"
    assert tune.main(["--controller", controller, "--budget", "3", "--episodes", "1", "--seconds", "0.05",
                      "--out", str(out), "-q"]) == 0
    assert (tmp_path / "runs" / "tune" / f"{controller}.db").is_file()  # the study's SQLite file, by default
    record = yaml.safe_load(out.read_text())
    points = record["points"]
    assert len(points) == record["evaluations"] == record["complete"] == 3
    assert points[0]["stage"] == "start" and {k: points[0][k] for k in record["start"]} == record["start"]
    best = max(points, key=lambda p: p["objective"])
    assert record["best_objective"] == best["objective"] >= record["start_objective"]
    assert record["gains"] == {k: best[k] for k in record["gains"]}
    for p in points:  # every point inside its controller's bounds
        for name, (lo, hi) in tune.TUNABLES[controller].bounds.items():
            assert lo <= p[name] <= hi
    if controller == "pid":
        assert load_pid_gains(out) == PIDGains(**record["gains"])
    else:
        g = load_smc_gains(out)
        assert g.boundary_layer == (controller == "bl-smc")


def test_study_resumes_and_its_trials_are_direct_evaluations(tmp_path: Path, capsys):
    """The same name continues the stored study; each trial's value is the objective of its gains."""
    pytest.importorskip("optuna")
    url = f"sqlite:///{tmp_path / 's.db'}"
    common = ["--controller", "smc", "--episodes", "2", "--seconds", "0.05", "--block", "1",
              "--storage", url, "--name", "s"]
    assert tune.main([*common, "--budget", "2", "--out", str(tmp_path / "a.yml")]) == 0
    assert capsys.readouterr().out.count("s trial ") == 2  # a progress line per trial
    first = yaml.safe_load((tmp_path / "a.yml").read_text())["points"]
    assert tune.main([*common, "--budget", "3", "--out", str(tmp_path / "b.yml"), "-q"]) == 0
    second = yaml.safe_load((tmp_path / "b.yml").read_text())["points"]
    assert len(second) == 3 and second[:2] == first  # continued, not restarted
    for p in second:
        gains = {n: p[n] for n in tune.TUNABLES["smc"].bounds}
        assert p["objective"] == pytest.approx(tune.objective(tune.TUNABLES["smc"], gains, 2, 0.05), rel=1e-12)
    with pytest.raises(SystemExit):  # other settings under the same name are refused, not mixed in
        tune.main([*common[:2], "--episodes", "3", *common[4:], "--budget", "4"])
    assert "was made with" in capsys.readouterr().err


def test_median_pruner_stops_a_worse_trial_early(tmp_path: Path):
    """Episode by episode: a PID at its smallest gains falls below the starting point's running mean after
    its first episode and is pruned there; its recorded value is that partial mean."""
    pytest.importorskip("optuna")
    url = f"sqlite:///{tmp_path / 'p.db'}"
    spec = tune.StudySpec("pid", 2, 0.1, tune.TUNE_SEED_BASE, 1, "tpe")
    study = tune.open_study(spec, "p", url, pruning=tune.Pruning(startup=1, warmup=0))
    weak = {n: lo for n, (lo, _) in tune.TUNABLES["pid"].bounds.items()}
    study.enqueue_trial(weak)
    assert tune.optimize(spec, "p", url, budget=2, pruning=tune.Pruning(startup=1, warmup=0), log=lambda s: None) == 2
    rec = tune.record(spec, "p", url, 2, 0.0)
    start, pruned = rec["points"]
    assert start["state"] == "complete" and pruned["state"] == "pruned" and pruned["episodes_run"] == 1
    first = next(tune.running_means(tune.TUNABLES["pid"], weak, 1, 0.1, block=1))[1]
    assert pruned["objective"] == pytest.approx(first, rel=1e-12)
    assert rec["gains"] == {n: start[n] for n in weak} and rec["pruned"] == 1


def test_tuning_objective_is_the_mean_reward_of_single_env_episodes():
    """The tuner runs its episodes as vector-env copies; the definition is the single env's mean reward."""
    gains = {"k_p": 60.0, "k_d": 3.0, "k_i": 100.0, "k_v": 1.4}
    j = tune.objective(tune.TUNABLES["pid"], gains, episodes=2, seconds=0.1)
    rewards = []
    for k in range(2):
        env = gym.make("PneumaticTeleop-v0", action_mode="direct", episode_seconds=0.1, **training_env_kwargs())
        rewards.extend(rollout(env, PIDPolicy(PIDGains(**gains)), seed=tune.TUNE_SEED_BASE + k).rewards)
    assert j == pytest.approx(float(np.mean(rewards)), rel=1e-12)


def test_tune_refuses_bad_arguments(tmp_path: Path):
    for bad in (["--budget", "0"], ["--episodes", "0"], ["--seconds", "0"], ["--workers", "0"], ["--block", "0"]):
        with pytest.raises(SystemExit):
            tune.main(["--controller", "smc", *bad, "--out", str(tmp_path / "x.yml")])
    assert not (tmp_path / "x.yml").exists()


def test_shipped_tuned_gains_and_the_training_mix():
    """The shipped tuned SMCs load; the PPO entry trains on the same plant spreads the tuner used."""
    assert SMC_GAINS_FILE.exists() and BL_SMC_GAINS_FILE.exists()
    assert not base_gains("tuned-smc").boundary_layer and base_gains("bl-smc").boundary_layer
    assert base_gains("paper-smc") == SMCGains()
    for f in (SMC_GAINS_FILE, BL_SMC_GAINS_FILE):
        assert yaml.safe_load(f.read_text())["training_env_kwargs"] == training_env_kwargs()
    assert load_config("ppo").env_kwargs["plant_randomization"] == TRAINING_SPREADS.to_dict()
    for name in ("smc-tuned", "bl-smc"):
        bp = benchmark.make_policy(name)
        assert bp is not None and bp.env_kwargs["gains"] == base_gains(benchmark.TUNED_SMC[name])


def test_mismatch_scenarios_lie_outside_the_training_spreads():
    nominal = PneumaticParams()
    mismatch = [b for b in HELD_OUT if b.name.startswith("mismatch-")]
    assert len(mismatch) >= 3
    for b in mismatch:
        plant, model = b.env_kwargs["params"], b.env_kwargs["controller_params"]
        assert model == nominal
        outside = [entry for entry, names in RANDOMIZED_FIELDS.items()
                   if abs(getattr(plant, names[0]) / getattr(nominal, names[0]) - 1.0)
                   > getattr(TRAINING_SPREADS, entry) + 0.04]
        assert outside, b.name  # at least one parameter beyond the training spread (by > 4 points)
        env = gym.make("PneumaticTeleop-v0", scenario=b.scenario, episode_seconds=0.1, **b.env_kwargs)
        env.reset(seed=EVAL_SEED_BASE)
        assert env.unwrapped.plant_params == plant and env.unwrapped.controller_params == nominal


def test_held_out_suite_leaves_the_training_ranges(make_env):
    """The mix draws springs of 300 N/m - 5 kN/m and human forces of 20-60 N (presets.py)."""
    names = [b.name for b in HELD_OUT]
    assert len(names) == len(set(names)) >= 5
    for b in HELD_OUT:  # every scenario realizes inside the stroke and steps
        env = make_env(scenario=b.scenario, episode_seconds=b.seconds)
        env.reset(seed=EVAL_SEED_BASE)
        env.step(np.zeros(1, np.float32))
        assert b.held_out
    stiff = {b.name: b for b in HELD_OUT}
    assert stiff["stiff-10k"].scenario.environment.stiffness > 5000.0
    assert stiff["soft-100"].scenario.environment.stiffness < 300.0
    assert stiff["human-70"].scenario.environment.peak > 60.0


def _zero_ppo(tmp_path: Path) -> Path:
    """A freshly zero-initialized residual PPO saved as a run directory (no training)."""
    cfg = load_config("ppo", overrides={"n_timesteps": 64, "n_envs": 1, "n_steps": 64, "batch_size": 64,
                                        "env_kwargs": {"episode_seconds": 0.1}, "policy_kwargs": {"net_arch": [8]}})
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    run = tmp_path / "zero" / "seed0"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "env_kwargs": cfg.env_kwargs,
                                                   "hyperparams": cfg.raw}))
    save_policy(run, model, venv)  # the safe files agents.train writes
    venv.close()
    return run.parent


def test_benchmark_tiny_suite(tmp_path: Path):
    """The benchmark command on the tiny suite; a zero-initialized residual PPO must score exactly as SMC."""
    zero = _zero_ppo(tmp_path)
    out, figs = tmp_path / "bench", tmp_path / "figs"
    assert benchmark.main(["--suite", "tiny", "--seeds", "2", "--policy", "smc", "--policy", "pid",
                           "--model", f"zero={zero}", "--out", str(out), "--figures", str(figs), "-q"]) == 0
    with (out / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 2
    assert {r["policy"] for r in rows} == {"smc", "pid", "zero"}
    by = {(r["policy"], r["seed"]): r for r in rows}
    stability = ("lyapunov_max", "lyapunov_ci_low", "lyapunov_ci_high", "lyapunov_twin", "verdict")
    metrics = [m for m in rows[0] if m not in ("policy", "member", "scenario", "seed", *stability)]
    for seed in ("900000", "900001"):
        for m in [*metrics, *stability]:  # the same closed loop, so the same spectrum too
            assert by[("zero", seed)][m] == by[("smc", seed)][m], m
        for m in metrics:
            assert np.isfinite(float(by[("pid", seed)][m]))
    table = (out / "summary.md").read_text()
    assert "| stiff-10k | smc | 2 |" in table and "λ_max" in table
    assert (figs / "benchmark-stiff-10k.png").stat().st_size > 10_000
    assert (out / "spectra.json").exists()
    scored = (out / "score.md").read_text()  # the score beside the tables: pid is the one classical baseline here
    assert "Best classical baseline: `pid`." in scored and "| zero | 2 |" in scored
    assert (figs / "pareto-stiff-10k.png").exists() and (figs / "pareto.png").exists()


def test_benchmark_rows_match_a_direct_rollout(make_env):
    """The benchmark's numbers for SMC are those of an independent rollout of the same episode."""
    bs = suite("tiny")
    policy = benchmark.make_policy("smc")
    assert policy is not None
    rows, traces = benchmark.run(bs, [policy], [900_123], lyapunov_seeds=0, log=lambda s: None)
    env = make_env(scenario=bs[0].scenario, episode_seconds=bs[0].seconds,
                   action_mode="direct")
    ref = episode_metrics(Trace.of(rollout(env, policy.members[0][1], seed=900_123), env))
    assert {k: rows[0][k] for k in ref} == ref
    assert set(traces[bs[0].name]) == {"smc"}


def test_pid_predict_checks_the_observation_as_the_smc_does():
    """Both decode the observation through ObservationPolicy.predict: one shape and finiteness check."""
    from pneutele_gym.control import SMCPolicy

    for policy in (PIDPolicy(), SMCPolicy()):
        with pytest.raises(ValueError, match=r"observation must be finite, got non-finite entries at indices \[3\]"):
            policy.predict(np.where(np.arange(15) == 3, np.nan, 0.0))
        with pytest.raises(ValueError, match=r"observation must have shape \(15,\) or \(n, 15\)"):
            policy.predict(np.zeros((2, 3)))
        one, _ = policy.predict(np.zeros(15, dtype=np.float32))
        batch, _ = policy.predict(np.zeros((4, 15)))
        assert one.shape == (1,) and batch.shape == (4, 1) and one.dtype == batch.dtype == np.float32


def test_steps_bound_lies_below_what_real_controllers_pay_in_the_same_window():
    """scripts/steps_bound.py: the bound's share of the largest step (0.22 -> 0.12 m) is a lower bound on the
    squared error that the tuned and the paper's SMC pay in the same 0.25 s window of the same episode."""
    from pneutele_gym.control import SMCPolicy
    from scripts import steps_bound as sb

    seed, i = 900_000, 2
    env = sb.make_env(base_gains("tuned-smc"))
    share = sb.step_bound(env, seed, i, check=False)["share"]
    t_step = sb.BENCH.scenario.operator.times[i]
    assert share > 0.0
    for gains in (base_gains("tuned-smc"), None):  # None: the paper's gains
        e = sb.make_env(gains)
        trace = Trace.of(rollout(e, SMCPolicy("direct"), seed=seed), e)
        t = trace["t"]
        window = (t > t_step) & (t <= t_step + sb.WINDOW + 1e-9)
        paid = float(np.sum((1e3 * trace["e"][window]) ** 2))
        assert share <= paid, (gains, share, paid)


def test_pruner_judges_the_latest_running_mean_not_the_best():
    """A trial ahead on the smooth first episodes but behind once a step sequence is in its running mean is pruned
    (Optuna's MedianPruner would keep it: its best value, the first block's, is above the median)."""
    optuna = pytest.importorskip("optuna")
    pruner = tune.running_median_pruner(optuna, tune.Pruning(startup=3, warmup=1))
    study = optuna.create_study(direction="maximize", pruner=pruner)
    for first, second in ((-1.0, -20.0), (-1.2, -19.0), (-0.9, -21.0)):
        study.add_trial(optuna.trial.create_trial(value=second, intermediate_values={0: first, 1: second}))
    trial = study.ask()
    trial.report(-0.5, 0)
    assert not trial.should_prune()  # step 0 is inside the warm-up
    trial.report(-30.0, 1)
    assert trial.should_prune()
    kept = study.ask()
    kept.report(-0.5, 0)
    kept.report(-19.5, 1)
    assert not kept.should_prune()
    median = optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=1)
    assert not median.prune(study, study.trials[3])  # what the stock pruner misses
