"""Stability while learning (agents.callbacks): the Lyapunov line, its TensorBoard tags, and exact checks of the
number it reports against the library evaluator run directly."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import pneutele_gym  # noqa: F401
from agents.callbacks import VERDICT_CODES, LyapunovCallback, format_line, live_policy, loop_env_kwargs
from agents.config import load_config
from agents.envs import make_train_env
from agents.train import build_model
from agents.train import main as train_main
from pneutele_gym.control import SMCPolicy
from pneutele_gym.control.bases import base_gains
from pneutele_gym.policies import load_policy
from pneutele_gym.stability import NonFiniteError, closed_loop_spectrum

torch.set_num_threads(1)
TINY = {"n_timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
        "env_kwargs": {"episode_seconds": 0.1}, "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -2.3}}
TINY_ARGS = ["--no-progress-bar", "--save-freq", "128", "--eval-freq", "0", "--hyperparams", "n_timesteps=256",
             "n_envs=2", "n_steps=64", "batch_size=64", "n_epochs=2", "env_kwargs={episode_seconds: 0.1}",
             "policy_kwargs={net_arch: [16, 16]}"]
LINE = re.compile(r"^lyapunov (\d+): lambda_1 = ([-+]\d+\.\d+) \[([-+]\d+\.\d+), ([-+]\d+\.\d+)\] 1/s, "
                  r"([a-z ]+), horizon (\d+\.\d) s")


def _direct(scenario: str, env_kwargs: dict, policy, t_final: float):
    """closed_loop_spectrum with the callback's settings, run directly."""
    env = gym.make("PneumaticTeleop-v0", **loop_env_kwargs(env_kwargs, scenario))
    return closed_loop_spectrum(env, policy, t_final=t_final, k=1, seed=0, max_seconds=60.0, backend="compiled")


@pytest.mark.parametrize("mode", ["residual", "direct"])
def test_lines_at_the_expected_steps_and_tensorboard_tags(tmp_path: Path, capsys, mode):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    assert train_main(["--seed", "0", "--run-dir", str(run_dir), "--action-mode", mode, "--lyapunov-freq", "128",
                       "--lyapunov-seconds", "1", "--lyapunov-max-seconds", "60", *TINY_ARGS]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("lyapunov ")]
    matches = [LINE.match(ln) for ln in lines]
    assert all(matches), lines
    # the start, each multiple of 128 steps (two 128-step rollouts), and the final policy at 256
    assert [int(m.group(1)) for m in matches] == [0, 128, 256]
    for m in matches:
        lam, lo, hi = (float(m.group(i)) for i in (2, 3, 4))
        assert lo <= lam <= hi
        assert m.group(5) in VERDICT_CODES and float(m.group(6)) <= 1.0  # a verdict, over at most the 1 s asked
    events = EventAccumulator(str(next((run_dir / "tb").rglob("events.out.tfevents.*")).parent))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"stability/lambda_1", "stability/ci_low", "stability/ci_high", "stability/horizon_s",
            "stability/verdict_code"} <= tags
    lam = events.Scalars("stability/lambda_1")
    assert [e.step for e in lam] == [0, 128, 256]  # at the steps evaluated, the final one included
    assert all(abs(e.value - float(m.group(2))) <= 5.1e-4 for e, m in zip(lam, matches, strict=True))  # printed %.3f
    codes = [VERDICT_CODES[m.group(5)] for m in matches]
    assert [e.value for e in events.Scalars("stability/verdict_code")] == codes
    assert "stability/verdict/text_summary" in events.Tags()["tensors"]  # the verdict as text
    # the last line is the saved run's loop (in the run's action mode), computed directly from its files with the
    # same settings
    saved = load_policy(run_dir)
    assert saved.action_mode == mode
    res = _direct("paper-step", saved.env_kwargs, saved, 1.0)
    assert format_line(256, res).split(" (stopped")[0] == lines[-1].split(" (stopped")[0]
    if res.decided:  # a verdict decided after 1 s must not be contradicted by a ten times longer run
        assert _direct("paper-step", saved.env_kwargs, saved, 10.0).verdict in (res.verdict, "inconclusive")


@pytest.mark.parametrize(("base", "scenario"), [("paper-smc", "paper-step"), ("bl-smc", "soft-spring")])
def test_zero_initialized_residual_reports_its_base_smc_exponent_exactly(base, scenario):
    """A zero residual is its base controller bit for bit, so the exponent (and interval, verdict, horizon) the
    callback reports at the start of training is the base SMC's, computed directly with closed_loop_spectrum."""
    cfg = load_config("ppo", overrides={**TINY, "base": base})
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    lines: list[str] = []
    cb = LyapunovCallback(cfg.env_kwargs, cfg.policy_kwargs, "ppo", every=10**9, scenario=scenario, t_final=2.0,
                          max_seconds=60.0, log=lines.append)
    model.learn(total_timesteps=256, callback=cb)  # two updates (the second at a learning rate of 0: lin_1e-3)
    start = cb.history[0]
    assert start["timesteps"] == 0 and lines[0].startswith("lyapunov 0: ")
    # the reference loop, built by hand: the base SMC's gains, the residual mode with nothing added
    env = gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode="residual", gains=base_gains(base))
    smc = closed_loop_spectrum(env, SMCPolicy("residual"), t_final=2.0, k=1, seed=0, max_seconds=60.0,
                               backend="compiled")
    assert smc.settings["policy_compiled"]  # the reference is the kernel's own SMC, not a Python policy
    assert start["lambda_1"] == float(smc.exponents[0])
    assert (start["ci_low"], start["ci_high"]) == tuple(float(v) for v in smc.ci95[0])
    assert start["verdict"] == smc.verdict
    if smc.decided:  # a verdict decided after 2 s must be the one a ten times longer run gives
        longer = closed_loop_spectrum(env, SMCPolicy("residual"), t_final=20.0, k=1, seed=0, max_seconds=60.0,
                                      backend="compiled")
        assert longer.verdict == smc.verdict
    assert start["horizon"] == smc.horizon
    # the base is the run's own: the tuned boundary-layer gains reach the evaluated loop
    assert cb._env.unwrapped.gains == base_gains(base)
    if base == "bl-smc":
        assert base_gains(base).phi > 0  # a genuinely different law from the paper's tanh
    # and after an update the policy is no longer zero: the final evaluation is a different loop
    assert [h["timesteps"] for h in cb.history] == [0, 256] and cb.history[-1]["lambda_1"] != start["lambda_1"]
    venv.close()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_live_policy_acts_as_the_model_and_is_a_frozen_copy(algo):
    overrides = {"n_timesteps": 64, "n_envs": 1, "zero_init": False, "env_kwargs": {"episode_seconds": 0.05},
                 "policy_kwargs": {"net_arch": [8, 8]}, "normalize": {"norm_obs": True, "norm_reward": False}}
    if algo == "ppo":
        overrides.update(n_steps=64, batch_size=64)
    else:
        overrides.update(buffer_size=100, learning_starts=10)
    cfg = load_config(algo, overrides=overrides)
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    venv.reset()
    for _ in range(30):  # statistics away from their initial values
        venv.step(np.random.default_rng(0).uniform(-1, 1, size=(1, 1)).astype(np.float32))
    with torch.no_grad():
        for p in model.policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
    obs = np.random.default_rng(2).normal(size=(40, 15)).astype(np.float32) * 2.0
    policy = live_policy(model, venv, cfg.env_kwargs, cfg.policy_kwargs, algo)
    expected, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    got, _ = policy.predict(obs)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    before = got.copy()
    with torch.no_grad():  # later training must not change an evaluated policy
        for p in model.policy.parameters():
            p.mul_(0.5)
    venv.step(np.zeros((1, 1), np.float32))
    assert np.array_equal(policy.predict(obs)[0], before)
    venv.close()


def test_loop_keeps_the_runs_controller_and_drops_training_draws():
    kw = {"scenario": "mixed", "action_mode": "residual", "residual_scale": 0.5, "episode_seconds": 0.1,
          "gains": {"delta": 50.0, "K_rb": 1000.0, "a": 1e4, "phi": 0.0},
          "plant_randomization": {"mass": 0.1}}
    out = loop_env_kwargs(kw, "soft-spring")
    assert out == {"scenario": "soft-spring", "action_mode": "residual", "residual_scale": 0.5,
                   "gains": kw["gains"]}
    cb = LyapunovCallback(kw, {}, "ppo", every=10, scenario="soft-spring")
    env = cb._env.unwrapped
    assert env.residual_scale == 0.5 and env.gains.K_rb == 1000.0 and env.action_mode == "residual"
    assert loop_env_kwargs({"action_mode": "direct"}, "paper-step")["action_mode"] == "direct"


@pytest.mark.parametrize(("kwargs", "name"), [({"every": 0}, "lyapunov_freq"), ({"every": -5}, "lyapunov_freq"),
                                              ({"scenario": "nope"}, "lyapunov_scenario"),
                                              ({"t_final": 0.0}, "lyapunov_t_final"),
                                              ({"max_seconds": float("nan")}, "lyapunov_max_seconds")])
def test_bad_settings_name_the_argument(kwargs, name):
    args = {"every": 10, **kwargs}
    with pytest.raises(ValueError, match=name):
        LyapunovCallback({"action_mode": "residual"}, {}, "ppo", **args)


@pytest.mark.parametrize("bad", [["--lyapunov-freq", "-1"], ["--lyapunov-scenario", "nope"],
                                 ["--lyapunov-seconds", "0"], ["--lyapunov-max-seconds", "-2"]])
def test_bad_lyapunov_flags_are_usage_errors_before_any_folder(tmp_path: Path, bad, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(["--log-folder", str(tmp_path / "runs"), "--no-progress-bar", *bad])
    assert exc.value.code == 2
    assert not (tmp_path / "runs").exists()
    assert bad[0] in capsys.readouterr().err


def test_a_loop_that_leaves_the_physical_range_is_reported_and_training_goes_on(monkeypatch):
    cfg = load_config("ppo", overrides=dict(TINY))
    venv = make_train_env(cfg, seed=0)
    model = build_model(cfg, venv, seed=0, tensorboard_log=None, verbose=0)
    lines: list[str] = []
    cb = LyapunovCallback(cfg.env_kwargs, cfg.policy_kwargs, "ppo", every=128, t_final=1.0, log=lines.append)

    def blow_up(policy):
        raise NonFiniteError("state", 0.5, np.full(3, np.nan))

    monkeypatch.setattr(cb, "evaluate", blow_up)
    model.learn(total_timesteps=256, callback=cb)
    assert model.num_timesteps == 256
    assert [ln.split(":")[0] for ln in lines] == ["lyapunov 0", "lyapunov 128", "lyapunov 256"]
    assert all("left the physical range" in ln and "non-finite state at t = 0.5" in ln for ln in lines)
    assert all("lambda_1" not in h for h in cb.history)  # no number is made up for it
    venv.close()
