"""SAC and TD3: a training run of the shipped entries round-trips through the safe loader to the SB3 model's own
actions, and crafted pickles beside an off-policy run stay inert (as for PPO in tests/policies/test_security.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from fixtures.sb3_runs import observations, payload_bytes, plant_payload_in_zip, sb3_run

from agents.config import load_config
from agents.train import main as train_main
from pneutele_gym.control.bases import base_gains
from pneutele_gym.policies import LoadedPolicy, PolicyFileError, TrustedSB3Policy, load_policy

torch.set_num_threads(1)
OFF_POLICY = ("sac", "td3")


@pytest.mark.parametrize("algo", OFF_POLICY)
def test_shipped_entries_are_the_flagship_problem(algo: str):
    """The residual entries train what the flagship trains: on the tuned SMC, the randomized plant of the
    training mix, the log-compressed reward, starting at the base controller (zero_init)."""
    from baselines.suite import TRAINING_SPREADS

    cfg = load_config(algo)
    assert cfg.action_mode == "residual" and cfg.scenario == "mixed" and cfg.zero_init
    assert cfg.env_kwargs["gains"] == base_gains("tuned-smc").to_dict()
    assert cfg.env_kwargs["plant_randomization"] == TRAINING_SPREADS.to_dict()
    assert cfg.reward_log_scale == 0.01 and cfg.vec_env == "native" and cfg.n_envs > 1


@pytest.mark.heavy
@pytest.mark.parametrize("algo", OFF_POLICY)
def test_off_policy_training_round_trips_through_load_policy(tmp_path: Path, algo: str, capsys):
    """A short training of the shipped residual entry (native vector env, zero_init, VecNormalize, log reward,
    validation) writes safe files whose actions are those of the final SB3 model with its statistics."""
    run_dir = tmp_path / "run"
    overrides = ["n_timesteps=600", "n_envs=4", "learning_starts=200", "batch_size=64", "buffer_size=1000",
                 "learning_rate=0.01", "env_kwargs={episode_seconds: 0.1}", "policy_kwargs={net_arch: [16, 16]}"]
    assert train_main(["--algo", algo, "--seed", "3", "--run-dir", str(run_dir), "--save-freq", "1000",
                       "--eval-freq", "300", "--eval-episodes", "1", "--eval-seconds", "0.05", "--no-progress-bar",
                       "--hyperparams", *overrides]) == 0
    evals = [line.split(":")[0].split()[1] for line in capsys.readouterr().out.splitlines()
             if line.startswith("eval ")]
    assert len(evals) == 3  # at 0, 300 and 600 steps
    # every validation reaches TensorBoard at its own step (off-policy algorithms dump their logs only every few
    # episodes, and a later validation would overwrite an unwritten one)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logged = []
    for events in (run_dir / "tb").rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        if "eval/mean_reward" in acc.Tags()["scalars"]:
            logged += [(ev.step, ev.value) for ev in acc.Scalars("eval/mean_reward")]
    assert sorted(step for step, _ in logged) == sorted(int(s) for s in evals)
    assert all(np.isfinite(v) for _, v in logged)
    ckpt = run_dir / "checkpoints" / f"{algo}_600_steps.zip"
    for path in (run_dir / "policy.pt", run_dir / "normalization.json", ckpt,
                 run_dir / "checkpoints" / f"{algo}_replay_buffer_600_steps.pkl"):
        assert path.exists(), path
    policy = load_policy(run_dir)
    assert isinstance(policy, LoadedPolicy) and not policy.trusted
    assert policy.algo == algo and policy.squash and policy.action_mode == "residual"
    assert policy.eval_env_kwargs()["gains"] == base_gains("tuned-smc").to_dict()
    reference = load_policy(ckpt, trusted=True)  # SB3's own <Algo>.load and VecNormalize pickle
    assert isinstance(reference, TrustedSB3Policy) and reference.model.num_timesteps == 600  # type: ignore[attr-defined]
    obs = observations("residual", n_episodes=1, steps=100)
    ref, _ = reference.predict(obs, deterministic=True)
    got, _ = policy.predict(obs)
    assert got.shape == ref.shape == (len(obs), 1) and got.dtype == ref.dtype
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
    # trained away from the zero residual it started at, so the comparison is not trivial
    assert np.std(ref) > 1e-3 and np.mean(np.abs(ref) < 0.999) > 0.2
    for o in obs[::40]:  # one observation at a time
        a, _ = reference.predict(o, deterministic=True)
        b, _ = policy.predict(o)
        assert a.shape == b.shape == (1,)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-6)


def _crafted(folder: Path, algo: str, marker: Path, *, safe: bool) -> Path:
    sb3_run(folder, algo, "residual", safe=safe, pickles=True, net_arch=[16, 16])
    (folder / "vecnormalize.pkl").write_bytes(payload_bytes(marker))
    plant_payload_in_zip(folder / "model.zip", marker)
    return folder


@pytest.mark.parametrize("algo", OFF_POLICY)
def test_off_policy_payloads_are_live_under_trusted(tmp_path: Path, algo: str):
    """Control: the crafted off-policy files do run their payload when SB3 unpickles them."""
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", algo, marker, safe=False)
    (run / "vecnormalize.pkl").unlink()
    with pytest.raises(Exception):  # noqa: B017  (the payload returns None where SB3 expects a space)
        load_policy(run, trusted=True)
    assert marker.exists()


@pytest.mark.parametrize("entry", ["folder", "model.zip", "policy.pt"])
@pytest.mark.parametrize("algo", OFF_POLICY)
def test_off_policy_safe_loading_runs_nothing(tmp_path: Path, algo: str, entry: str):
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", algo, marker, safe=True)
    policy = load_policy(run if entry == "folder" else run / entry)
    assert not isinstance(policy, TrustedSB3Policy) and policy.algo == algo
    a, _ = policy.predict(observations("residual", n_episodes=1, steps=5))
    assert a.shape == (len(a), 1) and np.all(np.abs(a) <= 1.0)
    assert not marker.exists()


@pytest.mark.parametrize("algo", OFF_POLICY)
def test_off_policy_pickle_folder_is_refused_and_runs_nothing(tmp_path: Path, algo: str):
    marker = tmp_path / "marker"
    run = _crafted(tmp_path / "run", algo, marker, safe=False)
    for target in (run, run / "model.zip"):
        with pytest.raises(PolicyFileError, match=r"refusing to run on raw observations"):
            load_policy(target)
    assert not marker.exists()


def test_benchmark_runs_the_shipped_off_policy_policies(tmp_path: Path):
    """``--policy sac --policy td3``: the three shipped training seeds of each, on the tuned SMC they were trained
    on, one episode per member."""
    import csv

    from baselines import benchmark

    for name in OFF_POLICY:
        bp = benchmark.make_policy(name)
        assert bp is not None and [label for label, _ in bp.members] == ["seed0", "seed1", "seed2"]
        assert all(isinstance(m, LoadedPolicy) and m.algo == name for _, m in bp.members)
        assert bp.env_kwargs == {"action_mode": "residual", "gains": base_gains("tuned-smc").to_dict()}
    out = tmp_path / "bench"
    assert benchmark.main(["--suite", "tiny", "--seeds", "1", "--policy", "sac", "--policy", "td3", "--no-lyapunov",
                           "--no-plots", "-q", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert sorted((r["policy"], r["member"]) for r in rows) == [(a, f"seed{k}") for a in OFF_POLICY for k in range(3)]
    assert all(np.isfinite(float(r["mean_reward"])) for r in rows)
