"""Learning on PneumaticTeleop-v0: the zero-residual identity, training, resuming, saving and loading."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import pneutele_gym  # noqa: F401
from agents.config import LinearSchedule, TrainSpec, load_config, parse_override
from agents.envs import env_seconds, make_train_env
from agents.evaluate import main as evaluate_main
from agents.policy import LearnedPolicy, load_vecnormalize, read_run_config
from agents.train import build_model, train
from agents.train import main as train_main
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.metrics import Trace, batch_metrics, episode_metrics
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.params import SMCGains
from pneutele_gym.policies import PolicyFileError, load_policy, save_policy
from pneutele_gym.scenarios.presets import PRESETS

torch.set_num_threads(1)
# A tiny PPO run: 2 sub-environments of 0.1 s episodes, 64-step rollouts.
TINY = {"n_timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
        "env_kwargs": {"episode_seconds": 0.1}, "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -2.3}}


def _episode(env: gym.Env, act, seed: int, steps: int):
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(act(obs))
        out.append((obs, r, term, trunc, info))
    return out


@pytest.mark.parametrize("scenario", ["soft-spring", "human-force", "mixed"])
def test_zero_residual_reproduces_smc_bit_for_bit(make_env, scenario):
    """Residual mode with a zero action and direct mode under SMCPolicy are the same closed loop, exactly."""
    res = make_env(scenario=scenario, action_mode="residual", episode_seconds=0.4)
    dirc = make_env(scenario=scenario, action_mode="direct", episode_seconds=0.4)
    smc = SMCPolicy("direct")
    a = _episode(res, lambda o: np.zeros(1, np.float32), seed=7, steps=200)
    b = _episode(dirc, lambda o: smc.predict(o)[0], seed=7, steps=200)
    for (oa, ra, *_, ia), (ob, rb, *_, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa, ob)
        assert ra == rb
        assert ia == ib  # every raw signal, u_applied included
    # and the command applied over each step is the SMC command of the sample that starts it (up to its float32
    # rounding in the observation, at most half an ulp of 1 times 5 V)
    for (_, _, _, _, prev), (_, _, _, _, now) in zip(a[:-1], a[1:], strict=True):
        assert abs(now["u_applied"] - prev["u_smc"]) <= 5.0 * 2.0**-25


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_zero_initialized_policy_acts_zero(algo):
    cfg = load_config(algo, overrides={"n_timesteps": 100, "env_kwargs": {"episode_seconds": 0.1},
                                       "policy_kwargs": {"net_arch": [8, 8]}, "learning_starts": 10}
                      if algo != "ppo" else {**TINY})
    assert cfg.zero_init
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    obs = np.random.default_rng(0).normal(size=(32, 15)).astype(np.float32) * 3.0
    action, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(action, np.zeros_like(action))
    venv.close()


def test_zero_initialized_ppo_is_smc_in_closed_loop(make_env):
    """A freshly zero-initialized residual PPO, VecNormalize and all, drives exactly the SMC closed loop."""
    cfg = load_config("ppo", overrides=dict(TINY))
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    policy = LearnedPolicy(model, venv, cfg.env_kwargs)
    kw = {"scenario": "stiff-spring", "episode_seconds": 0.2}
    env_learned, env_smc = make_env(action_mode="residual", **kw), make_env(action_mode="direct", **kw)
    learned = Trace.of(rollout(env_learned, policy, seed=1), env_learned)
    smc = Trace.of(rollout(env_smc, SMCPolicy("direct"), seed=1), env_smc)
    for k in learned.signals:
        assert np.array_equal(learned[k], smc[k]), k
    venv.close()


@pytest.mark.heavy
def test_train_smoke_writes_run_and_evaluates(tmp_path: Path, capsys):
    overrides = ["n_timesteps=256", "n_envs=2", "n_steps=64", "batch_size=64", "n_epochs=2",
                 "env_kwargs={episode_seconds: 0.1}", "policy_kwargs={net_arch: [16, 16], log_std_init: -2.3}"]
    run_dir = tmp_path / "run"
    assert train_main(["--seed", "5", "--run-dir", str(run_dir), "--save-freq", "128", "--no-progress-bar",
                       "--hyperparams", *overrides]) == 0
    for name in ("policy.pt", "normalization.json", "config.yml", "timing.json", "checkpoints/ppo_128_steps.zip",
                 "checkpoints/ppo_vecnormalize_128_steps.pkl", "checkpoints/ppo_256_steps.zip",
                 "checkpoints/ppo_vecnormalize_256_steps.pkl"):
        assert (run_dir / name).exists(), name
    assert not (run_dir / "model.zip").exists() and not (run_dir / "vecnormalize.pkl").exists()  # pickles: ckpts only
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    policy = LearnedPolicy.load(run_dir)
    assert policy.action_mode == "residual" and policy.normalization is not None
    final = LearnedPolicy.load(run_dir / "checkpoints" / "ppo_256_steps.zip", trusted=True)  # SB3's own files
    assert final.model.num_timesteps == 256  # type: ignore[attr-defined]
    obs = np.random.default_rng(0).normal(size=(50, 15)).astype(np.float32)
    assert np.array_equal(final.predict(obs)[0], policy.predict(obs)[0])  # the safe files are the final model
    ckpt = LearnedPolicy.load(run_dir / "checkpoints" / "ppo_128_steps.zip", trusted=True)  # its own statistics
    assert ckpt.model.num_timesteps == 128 and ckpt.env_kwargs == policy.env_kwargs  # type: ignore[attr-defined]
    count = float(json.loads((run_dir / "normalization.json").read_text())["count"])
    assert ckpt.vecnormalize.obs_rms.count < count  # type: ignore[attr-defined]
    with pytest.raises(PolicyFileError, match="statistics exist only as a pickle"):
        load_policy(run_dir / "checkpoints" / "ppo_128_steps.zip")
    assert evaluate_main(["--model", str(run_dir), "--scenario", "soft-spring", "--episodes", "1",
                          "--episode-seconds", "0.05", "--smc"]) == 0
    out = capsys.readouterr().out
    assert "rms_error" in out and "smc" in out


@pytest.mark.heavy
def test_resume_continues_timesteps_and_vecnormalize(tmp_path: Path):
    spec = TrainSpec.from_hyperparams("ppo", overrides=dict(TINY), seeds=(1,), run_dir=tmp_path / "run",
                                      save_every=128, progress_bar=False, tensorboard=False)
    cfg = spec.config
    run_dir = train(spec).path
    ckpt = run_dir / "checkpoints" / "ppo_128_steps.zip"
    saved = load_vecnormalize(run_dir / "checkpoints" / "ppo_vecnormalize_128_steps.pkl", trusted=True)
    (run_dir / "policy.pt").unlink()
    train(TrainSpec.resuming(ckpt, save_every=128, progress_bar=False, tensorboard=False, trusted=True))
    assert load_policy(run_dir).normalization is not None
    timing = json.loads((run_dir / "timing.json").read_text())
    assert timing["segments"][-1]["start_timesteps"] == 128  # continued from 128, stopped at the budget
    assert timing["total"]["timesteps"] == cfg.n_timesteps
    # the statistics continued from the checkpoint's: 128 more steps of samples on top of its count
    count = float(json.loads((run_dir / "normalization.json").read_text())["count"])
    assert count >= saved.obs_rms.count + 128


@pytest.mark.heavy
def test_save_load_round_trip_gives_identical_actions(make_env, tmp_path: Path):
    cfg = load_config("ppo", overrides={**TINY, "zero_init": False})
    venv = make_train_env(cfg, seed=2)
    model = build_model(cfg, venv, seed=2, tensorboard_log=None, verbose=0)
    model.learn(128)
    (tmp_path / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "env_kwargs": cfg.env_kwargs,
                                                         "hyperparams": cfg.raw}))
    save_policy(tmp_path, model, venv)  # what agents.train writes
    venv.training = False
    env = make_env(scenario="soft-spring", episode_seconds=0.1)
    trace_obs = [env.reset(seed=3)[0]]
    for _ in range(40):
        trace_obs.append(env.step(np.array([0.1], np.float32))[0])
    obs = np.array(trace_obs)
    before, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    loaded = LearnedPolicy.load(tmp_path, algo="ppo")
    after, _ = loaded.predict(obs)
    assert np.array_equal(before, after)
    assert np.any(before != 0)  # a trained, non-zero-initialized policy: the comparison is not trivial
    venv.close()


def test_step_timer_counts_every_env_step():
    cfg = load_config("ppo", overrides=dict(TINY))
    venv = make_train_env(cfg, seed=0)
    venv.reset()
    for _ in range(10):
        venv.step(np.zeros((2, 1), np.float32))
    seconds, steps = env_seconds(venv)
    assert steps == 20 and seconds > 0.0
    venv.close()


def test_episode_metrics_from_definitions():
    """A command alternating 4 V / 6 V after the 5 V neutral: total variation 1 + 2 (n - 1) V."""
    n, dt = 100, 0.002
    u = np.where(np.arange(n) % 2 == 0, 4.0, 6.0)
    e = np.full(n, 2e-3)
    sig = {"t": dt * np.arange(1, n + 1), "e": e, "u_applied": u, "F_m": np.full(n, 4.0),
           "F_env_master": np.full(n, 1.0), "stop_hits": np.r_[np.zeros(n - 3), [1, 0, 2]]}
    m = episode_metrics(Trace(sig, rewards=-np.ones(n), K_fs=2.0, dt=dt))
    assert m["rms_error"] == pytest.approx(2.0) and m["peak_error"] == pytest.approx(2.0)
    assert m["chattering"] == pytest.approx((1.0 + 2.0 * (n - 1)) / (n * dt))
    assert m["effort"] == pytest.approx(1.0)
    assert m["transparency"] == pytest.approx(1.0)  # 4 N / 2 - 1 N
    assert m["stop_hits"] == 2 and m["mean_reward"] == -1.0


def test_config_layout_and_errors():
    cfg = load_config("ppo")
    assert cfg.key == "PneumaticTeleop-v0/mixed/residual" and cfg.action_mode == "residual"
    schedule = cfg.algo_kwargs["learning_rate"]
    # stable-baselines3's own schedule (a checkpoint pickles it: it must load where only SB3 is installed)
    assert schedule.__module__.startswith("stable_baselines3") and not isinstance(schedule, LinearSchedule)
    lr0 = float(str(cfg.raw["learning_rate"]).removeprefix("lin_"))
    assert schedule(1.0) == lr0 and schedule(0.5) == pytest.approx(0.5 * lr0) and schedule(0.0) == 0.0
    assert load_config("ppo", action_mode="direct").zero_init is False
    for algo in ("sac", "td3"):
        assert load_config(algo).zero_init
    with pytest.raises(KeyError, match="no entry"):
        load_config("ppo", scenario="no-such-scenario")
    with pytest.raises(ValueError, match="env_kwargs must not set"):
        load_config("ppo", overrides={"env_kwargs": {"action_mode": "direct"}})
    assert parse_override("policy_kwargs={net_arch: [8]}") == ("policy_kwargs", {"net_arch": [8]})
    # YAML 1.1 reads these as strings (a float needs a dot and a signed exponent there); they are numbers
    for text, value in (("1e-4", 1e-4), ("2e6", 2e6), ("1.5e7", 1.5e7), ("-3E+2", -300.0), ("1.0e-3", 1e-3)):
        name, parsed = parse_override(f"learning_rate={text}")
        assert name == "learning_rate" and isinstance(parsed, float) and parsed == value
    assert parse_override("activation_fn=tanh") == ("activation_fn", "tanh")
    assert parse_override("seed=e5") == ("seed", "e5")  # not a number: stays what YAML says
    with pytest.raises(ValueError, match="name=value"):
        parse_override("n_timesteps")


# ---------------------------------------------------------------- residual on any base

BASE_NAMES = ("paper-smc", "tuned-smc", "bl-smc")


@pytest.mark.parametrize("base", BASE_NAMES)
@pytest.mark.parametrize("scenario", sorted(PRESETS))
def test_zero_residual_reproduces_every_base_bit_for_bit(base, scenario):
    """On top of any base SMC, a zero residual drives exactly that SMC's direct-mode closed loop."""
    cfg = load_config("ppo", scenario="mixed", overrides={"base": base})
    gains = cfg.env_kwargs.get("gains")
    assert (gains is None) == (base == "paper-smc")
    kw = {"scenario": scenario, "episode_seconds": 0.3, "gains": gains}
    res = gym.make("PneumaticTeleop-v0", action_mode="residual", **kw)
    dirc = gym.make("PneumaticTeleop-v0", action_mode="direct", **kw)
    smc = SMCPolicy("direct")
    a = _episode(res, lambda o: np.zeros(1, np.float32), seed=5, steps=150)
    b = _episode(dirc, lambda o: smc.predict(o)[0], seed=5, steps=150)
    for (oa, ra, *_, ia), (ob, rb, *_, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa, ob) and ra == rb
        assert ia.keys() == ib.keys() and all(ia[k] == ib[k] or (ia[k] != ia[k] and ib[k] != ib[k]) for k in ia)
    if base != "paper-smc":  # and it is another controller than the paper's
        paper = _episode(gym.make("PneumaticTeleop-v0", action_mode="residual", scenario=scenario,
                                  episode_seconds=0.3), lambda o: np.zeros(1, np.float32), seed=5, steps=150)
        assert any(ia["u_smc"] != ip["u_smc"] for (*_, ia), (*_, ip) in zip(a, paper, strict=True))


def test_zero_initialized_ppo_on_the_tuned_base_is_the_tuned_smc():
    cfg = load_config("ppo", overrides={**TINY, "base": "tuned-smc"})
    assert cfg.base == "tuned-smc" and cfg.env_kwargs["gains"]["K_rb"] != SMCGains().K_rb
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    policy = LearnedPolicy(model, venv, cfg.env_kwargs)
    kw = {"scenario": "soft-spring", "episode_seconds": 0.2, "gains": cfg.env_kwargs["gains"]}
    env_learned = gym.make("PneumaticTeleop-v0", **policy.eval_env_kwargs(), **{
        k: v for k, v in kw.items() if k != "gains"})
    env_smc = gym.make("PneumaticTeleop-v0", action_mode="direct", **kw)
    learned = Trace.of(rollout(env_learned, policy, seed=1), env_learned)
    smc = Trace.of(rollout(env_smc, SMCPolicy("direct"), seed=1), env_smc)
    for k in learned.signals:
        assert np.array_equal(learned[k], smc[k]), k
    venv.close()
    with pytest.raises(ValueError, match="either base"):
        load_config("ppo", overrides={"base": "bl-smc", "env_kwargs": {"gains": {"K_rb": 100.0}}})
    with pytest.raises(ValueError, match="unknown SMC base"):
        load_config("ppo", overrides={"base": "nope"})


# ---------------------------------------------------------------- training a user can trust

TINY_ARGS = ["--no-progress-bar", "--save-freq", "128", "--eval-freq", "0", "--hyperparams", "n_timesteps=256",
             "n_envs=2", "n_steps=64", "batch_size=64", "n_epochs=2", "env_kwargs={episode_seconds: 0.1}",
             "policy_kwargs={net_arch: [16, 16]}"]


def test_overrides_merge_into_the_entry_mappings():
    cfg = load_config("ppo", overrides={"policy_kwargs": {"net_arch": [32, 32]}, "env_kwargs": {"episode_seconds": 2}})
    base = load_config("ppo")
    assert cfg.policy_kwargs == {**base.policy_kwargs, "net_arch": [32, 32]}  # log_std_init kept
    assert cfg.env_kwargs == {**base.env_kwargs, "episode_seconds": 2}  # plant randomization kept
    venv = make_train_env(load_config("ppo", overrides={**TINY, "policy_kwargs": {"net_arch": [32, 32]}}), seed=0)
    model = build_model(load_config("ppo", overrides={**TINY, "policy_kwargs": {"net_arch": [32, 32]}}), venv, 0,
                        None, 0)
    assert torch.exp(model.policy.log_std).item() == pytest.approx(np.exp(base.policy_kwargs["log_std_init"]))
    venv.close()


def test_fresh_run_refuses_an_existing_run_unless_overwrite(tmp_path: Path, capsys):
    run_dir = tmp_path / "run"
    assert train_main(["--seed", "1", "--run-dir", str(run_dir), "--no-tensorboard", *TINY_ARGS]) == 0
    first = (run_dir / "policy.pt").stat().st_mtime_ns
    with pytest.raises(SystemExit):
        train_main(["--seed", "2", "--run-dir", str(run_dir), "--no-tensorboard", *TINY_ARGS])
    assert "already holds a run" in capsys.readouterr().err
    assert (run_dir / "policy.pt").stat().st_mtime_ns == first
    assert read_run_config(run_dir)["seed"] == 1
    assert train_main(["--seed", "2", "--run-dir", str(run_dir), "--no-tensorboard", "--overwrite", *TINY_ARGS]) == 0
    record = read_run_config(run_dir)
    assert record["seed"] == 2 and "--overwrite" in record["command"]
    assert len(json.loads((run_dir / "timing.json").read_text())["segments"]) == 1  # the old run's timing is gone


def test_resume_extends_the_budget_and_warns_about_ignored_overrides(tmp_path: Path, capsys):
    run_dir = tmp_path / "run"
    assert train_main(["--seed", "0", "--run-dir", str(run_dir), "--no-tensorboard", *TINY_ARGS]) == 0
    ckpt = run_dir / "checkpoints" / "ppo_256_steps.zip"
    assert train_main(["--resume", str(ckpt), "--trusted", "--no-progress-bar", "--no-tensorboard",
                       "--eval-freq", "0", "--seed", "3", "--hyperparams", "n_timesteps=512", "n_epochs=7"]) == 0
    err = capsys.readouterr().err
    assert "ignoring" in err and "--seed" in err and "n_epochs" in err and "n_timesteps" not in err.split("ignoring")[1]
    from stable_baselines3 import PPO  # our own checkpoint: SB3's loader is fine here

    resumed = PPO.load(run_dir / "checkpoints" / "ppo_512_steps.zip")
    assert resumed.num_timesteps == 512 and resumed.n_epochs == 2
    record = read_run_config(run_dir)
    assert record["n_timesteps"] == 512 and record["seed"] == 0 and record["resume_count"] == 1


@pytest.mark.parametrize("bad", [["--save-freq", "0"], ["--save-freq", "-5"], ["--seed", "-1"],
                                 ["--eval-freq", "-1"], ["--hyperparams", "n_timesteps"]])
def test_bad_arguments_are_usage_errors_before_any_folder(tmp_path: Path, bad, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(["--log-folder", str(tmp_path / "runs"), "--no-progress-bar", *bad])
    assert exc.value.code == 2
    assert not (tmp_path / "runs").exists()
    assert "error" in capsys.readouterr().err


def test_validation_line_and_tensorboard_scalars(tmp_path: Path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    args = [a if a != "0" or i == 0 or TINY_ARGS[i - 1] != "--eval-freq" else "128" for i, a in enumerate(TINY_ARGS)]
    assert train_main(["--seed", "0", "--run-dir", str(run_dir), "--eval-episodes", "2", "--eval-seconds", "0.05",
                       *args]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("eval ")]
    assert [ln.split(":")[0] for ln in lines] == ["eval 0", "eval 128", "eval 256"]
    assert all("RMS error" in ln and "chattering" in ln and "reward" in ln for ln in lines)
    events = EventAccumulator(str(next((run_dir / "tb").rglob("events.out.tfevents.*")).parent))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"eval/mean_reward", "eval/rms_error_mm", "eval/chattering_V_per_s", "rollout/step_reward_mean"} <= tags
    first = events.Scalars("rollout/step_reward_mean")[0]
    assert first.step <= 128 and first.value < 0.0  # from the first rollout, before any 10 s episode could end


def test_validation_metrics_equal_the_episode_metrics():
    """The validation's batched metrics are episode_metrics of single-env rollouts, averaged."""
    kw = {"scenario": "mixed", "action_mode": "direct"}
    m = batch_metrics(SMCPolicy("direct"), kw, [800_000, 800_001], 0.1)
    envs = [gym.make("PneumaticTeleop-v0", episode_seconds=0.1, **kw) for _ in range(2)]
    singles = [episode_metrics(Trace.of(rollout(e, SMCPolicy("direct"), seed=s), e))
               for e, s in zip(envs, (800_000, 800_001), strict=True)]
    for key in ("mean_reward", "rms_error", "chattering"):
        assert m[key] == pytest.approx(np.mean([s[key] for s in singles]), rel=1e-9), key


def test_native_and_dummy_training_envs_give_the_same_samples():
    cfgs = [load_config("ppo", overrides={**TINY, "vec_env": kind, "normalize": False}) for kind in ("native", "dummy")]
    venvs = [make_train_env(c, seed=4) for c in cfgs]
    obs = [v.reset() for v in venvs]
    assert np.array_equal(obs[0], obs[1])
    rng = np.random.default_rng(0)
    for _ in range(80):  # 0.1 s episodes: across an episode end
        a = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        out = [v.step(a) for v in venvs]
        assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
        assert np.array_equal(out[0][2], out[1][2])
    assert env_seconds(venvs[0])[1] == env_seconds(venvs[1])[1] == 160
    for v in venvs:
        v.close()


def test_log_reward_is_the_documented_monotone_transform():
    plain = make_train_env(load_config("ppo", overrides={**TINY, "normalize": False}), seed=6)
    logged = make_train_env(load_config("ppo", overrides={**TINY, "normalize": False, "reward_log_scale": 0.01}),
                            seed=6)
    plain.reset()
    logged.reset()
    a = np.full((2, 1), 0.5, np.float32)
    for _ in range(20):
        r = plain.step(a)[1].astype(np.float64)
        r_log = logged.step(a)[1]
        assert np.allclose(r_log, -np.log1p(-r / 0.01), rtol=1e-6)
        assert np.all(r_log <= 0.0)
    plain.close()
    logged.close()


def test_validation_scores_the_policy_after_each_update_and_the_final_one():
    """Each look scores the policy the last update produced (at a rollout's start), the last one the final policy:
    the same numbers as batch_metrics of the trained model. Scoring inside a rollout's steps scored the policy before
    the last update instead."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.callbacks import ValidationCallback
    from pneutele_gym.envs.metrics import batch_metrics

    cfg = load_config("ppo", overrides=dict(TINY))
    venv = make_train_env(cfg, seed=3)
    model = build_model(cfg, venv, seed=3, tensorboard_log=None, verbose=0)
    cb = ValidationCallback(cfg.env_kwargs, every=128, episodes=2, seconds=0.05, log=lambda s: None)
    model.learn(total_timesteps=cfg.n_timesteps, callback=cb)
    assert [h["timesteps"] for h in cb.history] == [0, 128, 256]
    assert isinstance(venv, VecNormalize)
    final = batch_metrics(LearnedPolicy(model, venv, cfg.env_kwargs), {k: v for k, v in cfg.env_kwargs.items()
                                                                       if k != "episode_seconds"},
                          cb.seeds, 0.05)
    for key in ("mean_reward", "rms_error", "chattering"):
        assert cb.history[-1][key] == final[key], key


def test_init_from_starts_a_fresh_run_at_the_given_runs_policy(tmp_path: Path):
    from agents.train import init_from_run

    spec = TrainSpec.from_hyperparams("ppo", overrides=dict(TINY), seeds=(4,), run_dir=tmp_path / "a",
                                      save_every=256, progress_bar=False, tensorboard=False)
    cfg = spec.config
    source = train(spec).path
    venv = make_train_env(cfg, seed=9)
    model = build_model(cfg, venv, seed=9, tensorboard_log=None, verbose=0)
    init_from_run(model, venv, source)
    loaded = load_policy(source)
    obs = np.random.default_rng(1).normal(size=(40, 15)).astype(np.float32)
    assert np.array_equal(LearnedPolicy(model, venv, cfg.env_kwargs).predict(obs)[0], loaded.predict(obs)[0])
    stats = json.loads((source / "normalization.json").read_text())
    assert np.array_equal(venv.obs_rms.mean, np.asarray(stats["obs_mean"]))  # type: ignore[attr-defined]
    other = load_config("ppo", overrides={**TINY, "policy_kwargs": {"net_arch": [8]}})
    venv2 = make_train_env(other, seed=9)
    with pytest.raises(ValueError, match="init_from"):
        init_from_run(build_model(other, venv2, seed=9, tensorboard_log=None, verbose=0), venv2, source)
    with pytest.raises(FileNotFoundError, match="init_from"):
        init_from_run(model, venv, tmp_path / "nothing")


def test_init_from_is_refused_with_resume_and_without_weights(tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(["--init-from", str(tmp_path), "--log-folder", str(tmp_path / "runs"), *TINY_ARGS])
    assert exc.value.code == 2 and "--init-from" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_learning_curves_read_a_training_logs_validation_lines():
    from scripts import learning_curves as lc

    text = "\n".join(["noise", "eval 0: reward -2.5, RMS error 1.25 mm, chattering 100.0 V/s (2 validation episodes)",
                      "eval 128: reward -1.5, RMS error 1.0 mm, chattering 50.0 V/s (2 validation episodes)",
                      "eval 0: reward -3.0, RMS error 2.0 mm, chattering 10.0 V/s (2 validation episodes)"])
    runs = lc.from_log(text, ["a", "b"])
    assert runs["a"]["eval/mean_reward"] == ([0, 128], [-2.5, -1.5])
    assert runs["a"]["eval/chattering_V_per_s"] == ([0, 128], [100.0, 50.0])
    assert runs["b"]["eval/rms_error_mm"] == ([0], [2.0])
    with pytest.raises(ValueError, match="--log-names"):
        lc.from_log(text, ["only-one"])
