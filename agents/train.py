"""Train a controller on ``PneumaticTeleop-v0`` with stable-baselines3 (PPO by default; SAC and TD3 alike).

    python -m agents.train --algo ppo --scenario mixed --seed 0            # the shipped residual policy
    python -m agents.train --algo ppo --scenario mixed --seed 0 1 2        # several seeds, one after another
    python -m agents.train --algo ppo --scenario mixed --seed 0 1 2 --ray  # the seeds as parallel Ray tasks
    python -m agents.train --algo ppo --action-mode direct --seed 0        # pure PPO, no SMC underneath
    python -m agents.train --algo sac --seed 0 --hyperparams n_timesteps=20000
    python -m agents.train --resume runs/ppo/mixed-residual/seed0/checkpoints/ppo_200000_steps.zip --trusted
    python -m agents.train --resume <checkpoint> --trusted --hyperparams n_timesteps=2e6   # with a larger budget
    python -m agents.train --base tuned-smc --seed 0        # the residual on top of the tuned SMC
    python -m agents.train --seed 0 --lyapunov-freq 2000000 # + lambda_1 of the policy's loop every 2M steps

Settings come from ``agents/hyperparams/<algo>.yml`` (rl-zoo3's format plus the project's section, see
:mod:`agents.config`);
``--hyperparams name=value`` overrides entries (values read as YAML; a mapping merges into the entry's mapping).
Training runs on the native vector environment (``SB3VecEnv``, ``vec_env: native``) unless the config says
``vec_env: dummy``. Each run writes to ``<log-folder>/<algo>/<scenario>-<mode>[-<base>][-finetuned]/seed<k>/`` (the
base unless it is the paper's SMC; ``-finetuned`` with ``--init-from``), or, if that folder holds a run already, to
the next free ``seed<k>-2``, ``seed<k>-3``, ... (``--overwrite`` replaces the run in ``seed<k>`` instead, deleting
that run's files first); an explicit ``--run-dir`` that holds a run is refused unless ``--overwrite``. The files of
a run folder are named by :class:`pneutele_gym.runs.RunFolder`::

    policy.pt, normalization.json the final policy's weights and observation statistics (the safe format that
                                  pneutele_gym.policies.load_policy reads without executing anything)
    config.yml                    the resolved settings, the exact command, the seed, library versions
    checkpoints/                  <algo>_<n>_steps.zip + <algo>_vecnormalize_<n>_steps.pkl (+ replay buffer),
                                  the final model's among them: SB3's own pickles, read only by --resume
    tb/                           TensorBoard logs (``tensorboard --logdir runs``)
    timing.json                   wall time, time inside the environments, their share, machine load

Every ``--eval-freq`` steps (and at the start) the deterministic policy runs on ``--eval-episodes`` fixed
validation episodes of the training configuration (seeds from ``agents.envs.VALIDATION_SEED_BASE``, disjoint from
training, tuning and benchmark seeds): a line ``eval <steps>: reward ..., RMS error ... mm, chattering ... V/s`` is
printed and the same numbers go to TensorBoard (``eval/mean_reward``, ``eval/rms_error_mm``,
``eval/chattering_V_per_s``). ``rollout/step_reward_mean``, the mean per-step training reward of each rollout
(before VecNormalize; after ``reward_log_scale`` if set), is logged from the first rollout on (an episode's return,
``rollout/ep_rew_mean``, only once episodes end).

``--lyapunov-freq N`` (default 0: off) adds stability while learning (:mod:`agents.callbacks`): at the start, every
N steps (after an update) and at the end, the largest Lyapunov exponent of the current deterministic policy's closed
loop on the fixed scenario ``--lyapunov-scenario`` (default ``paper-step``; the run's action mode, residual scale
and base controller), computed by ``pneutele_gym.stability.closed_loop_spectrum`` within ``--lyapunov-seconds`` of
simulated time and ``--lyapunov-max-seconds`` of wall time (defaults 300 and 20): a line ``lyapunov <steps>:
lambda_1 = ... [lo, hi] 1/s, <verdict>, horizon ... s`` and the TensorBoard scalars ``stability/lambda_1``,
``stability/ci_low``, ``stability/ci_high``, ``stability/horizon_s``, ``stability/verdict_code`` (and the text
``stability/verdict``). A run that a budget ends is judged once on all its data, and says "inconclusive" unless its
interval decides.

``--resume CHECKPOINT`` continues that run where the checkpoint stopped: the model (with its optimizer state,
and the replay buffer for SAC/TD3) and the VecNormalize statistics are restored, ``num_timesteps`` continues
(``reset_num_timesteps=False``; learning-rate schedules and TensorBoard curves continue too) and training stops at
the configured ``n_timesteps`` in total, or at ``--hyperparams n_timesteps=N`` to extend the budget (the one
override a resume takes; others, and ``--algo``, ``--scenario``, ``--action-mode``, ``--base``, ``--seed``, are
ignored with a warning: the run's config.yml decides). The sub-environments start new episodes from fresh seeds
(``TRAIN_SEED_STRIDE * seed + 100 * resume_count + i``), as an interrupted run on a rig would.
A checkpoint is stable-baselines3's own zip and VecNormalize pickle, and unpickling runs any code a crafted file
holds: ``--resume`` needs ``--trusted``, your statement that the files are from your own runs (evaluating a run
never reads them). A budget is trained in whole collections (a PPO rollout is ``n_envs x n_steps`` samples): a
note says when ``n_timesteps`` rounds up, and the progress bar counts to the rounded number.

From Python, a run is data: :class:`agents.config.TrainSpec` holds what the flags say (:func:`parse_spec` reads
them), and :func:`train` trains one spec's run and returns its :class:`~pneutele_gym.runs.RunFolder`::

    spec = TrainSpec.from_hyperparams("ppo", overrides={"n_timesteps": 2048}, seeds=(0,))
    run = train(spec)                      # run.weights, run.config, run.checkpoints, run.tb, ...
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.callbacks import build_callbacks
from agents.config import (
    ALGOS,
    DEFAULT_BASE,
    DEFAULT_LYAPUNOV_MAX_SECONDS,
    DEFAULT_LYAPUNOV_SCENARIO,
    DEFAULT_LYAPUNOV_SECONDS,
    RunConfig,
    TrainSpec,
    TrainSpecError,
    build_policy_kwargs,
    parse_override,
)
from agents.envs import TRAIN_SEED_STRIDE, VecLogReward, env_seconds, make_raw_env, make_train_env
from agents.policy import ALGO_CLASSES, read_run_config
from agents.residual import zero_init_policy
from pneutele_gym.policies import save_policy
from pneutele_gym.runs import ExistingRunError, RunFolder

#: The CLI flag of each :class:`TrainSpec` field the flags set (a bad value is a usage error naming the flag).
FLAGS = {"seeds": "--seed", "run_dir": "--run-dir", "init_from": "--init-from", "save_every": "--save-freq",
         "eval_every": "--eval-freq", "eval_episodes": "--eval-episodes", "eval_seconds": "--eval-seconds",
         "lyapunov_every": "--lyapunov-freq", "lyapunov_scenario": "--lyapunov-scenario",
         "lyapunov_seconds": "--lyapunov-seconds", "lyapunov_max_seconds": "--lyapunov-max-seconds",
         "algo": "--algo", "action_mode": "--action-mode"}


# ---------------------------------------------------------------------------------------------- the run folder
def run_name(cfg: RunConfig, init_from: Path | None = None) -> str:
    """``<scenario>-<mode>[-<base>][-finetuned]``: the base is named unless it is the paper's SMC, and a run
    started with ``--init-from`` is marked ``-finetuned``: runs of different problems never share a folder."""
    name = f"{cfg.scenario}-{cfg.action_mode}"
    if cfg.action_mode == "residual" and cfg.base != DEFAULT_BASE:
        name += f"-{cfg.base}"
    if init_from is not None:
        name += "-finetuned"
    return name


def default_folder(spec: TrainSpec, seed: int) -> RunFolder:
    """The default layout's folder of ``seed``: ``<log_folder>/<algo>/<run_name>/seed<seed>`` (not created)."""
    return RunFolder.under(spec.log_folder, spec.algo, run_name(spec.config, spec.init_from), f"seed{seed}")


def _fresh_folder(spec: TrainSpec, seed: int) -> RunFolder:
    """The default layout's folder of ``seed`` if it holds no run, else the next free ``seed<k>-2``, ... (created)."""
    return RunFolder.fresh(spec.log_folder, spec.algo, run_name(spec.config, spec.init_from), f"seed{seed}")


def prepare_folder(spec: TrainSpec) -> tuple[RunFolder, int]:
    """The folder the spec's one run writes to, created, and the run's resume count (0 for a fresh run).

    A resumed run continues its checkpoint's folder. A fresh run goes to ``run_dir``, or to the default layout's
    folder if it holds no run (else the next free ``seed<k>-2``, ...; with ``overwrite``, the layout's own); a
    folder holding a run is refused (:class:`pneutele_gym.runs.ExistingRunError`) unless ``overwrite``, which
    deletes that run's files first."""
    seed = spec.seeds[0]
    if spec.resume is not None:
        folder, _, _ = RunFolder.of_checkpoint(spec.resume)
        return folder.create(), int(read_run_config(folder.path).get("resume_count", 0)) + 1
    if spec.run_dir is not None:
        folder = RunFolder(spec.run_dir)
    elif spec.overwrite:
        folder = default_folder(spec, seed)
    else:
        return _fresh_folder(spec, seed), 0
    found = folder.existing_files()
    if found and not spec.overwrite:
        raise ExistingRunError(f"{folder} already holds a run ({', '.join(found)}); pass --overwrite to replace "
                               "it, --resume CHECKPOINT to continue it, or another --run-dir / --log-folder")
    if found:
        folder.clear()
    return folder.create(), 0


# ---------------------------------------------------------------------------------------------- the model
def build_model(cfg: RunConfig, venv: VecEnv, seed: int, tensorboard_log: str | None, verbose: int) -> BaseAlgorithm:
    """A fresh model of ``cfg`` on ``venv`` (zero-initialized action head if ``cfg.zero_init``)."""
    cls = ALGO_CLASSES[cfg.algo]
    kwargs: dict[str, Any] = dict(cfg.algo_kwargs)
    if cfg.noise_type is not None:
        shape = venv.action_space.shape
        n = int(shape[0]) if shape else 1
        noise_cls = NormalActionNoise if cfg.noise_type == "normal" else OrnsteinUhlenbeckActionNoise
        kwargs["action_noise"] = noise_cls(np.zeros(n), cfg.noise_std * np.ones(n))
    model = cls(cfg.policy, venv, seed=seed, device="cpu", tensorboard_log=tensorboard_log, verbose=verbose,
                policy_kwargs=build_policy_kwargs(cfg.policy_kwargs), **kwargs)
    if cfg.zero_init:
        zero_init_policy(model, cfg.policy_kwargs.get("log_std_init"))
    return model


def init_from_run(model: BaseAlgorithm, venv: VecEnv, run_dir: Path) -> None:
    """Start ``model`` from the safe files of ``run_dir`` (fine-tuning): the policy's weights from ``policy.pt``
    (read with ``weights_only=True``; the network shapes must match) and, if ``venv`` is a ``VecNormalize``, its
    observation statistics from ``normalization.json`` (the reward statistics start afresh: the safe format does
    not hold them, and the fine-tuning reward may differ). The optimizer starts afresh too."""
    import torch

    from pneutele_gym.policies import read_normalization, read_weights

    run = RunFolder(Path(run_dir))
    if not run.weights.is_file():
        raise FileNotFoundError(f"init_from: {run} holds no {run.weights.name}")
    state = read_weights(run.weights)
    own = model.policy.state_dict()
    if set(state) != set(own) or any(tuple(state[k].shape) != tuple(own[k].shape) for k in own):
        raise ValueError(f"init_from: the weights in {run.weights} do not fit this configuration's policy "
                         "(another algorithm or network size)")
    with torch.no_grad():
        model.policy.load_state_dict(state)
    norm = run.normalization
    if isinstance(venv, VecNormalize) and venv.norm_obs:
        if not norm.is_file():
            raise FileNotFoundError(f"init_from: {run} holds no {norm.name}, and this run normalizes observations")
        stats = read_normalization(norm)
        obs_rms: Any = venv.obs_rms  # a RunningMeanStd (a dict of them only for dict observations)
        if stats.mean.shape != obs_rms.mean.shape:
            raise ValueError(f"init_from: {norm} has {stats.mean.size} observation entries, the env "
                             f"{obs_rms.mean.size}")
        obs_rms.mean = np.array(stats.mean, dtype=np.float64)
        obs_rms.var = np.array(stats.var, dtype=np.float64)
        count = json.loads(norm.read_text()).get("count")
        obs_rms.count = float(count) if count is not None else 1e6


def resume_model(cfg: RunConfig, checkpoint: Path, seed: int, resume_count: int, tb_dir: str | None,
                 verbose: int) -> tuple[BaseAlgorithm, VecEnv]:
    """The model and training env of ``checkpoint`` (SB3's pickles: the caller has checked trust), the
    sub-environments reseeded ``TRAIN_SEED_STRIDE * seed + 100 * resume_count + i``."""
    _, vec_path, buffer_path = RunFolder.of_checkpoint(checkpoint)
    raw: VecEnv = make_raw_env(cfg)
    raw.seed(TRAIN_SEED_STRIDE * seed + 100 * resume_count)
    if cfg.reward_log_scale is not None:
        raw = VecLogReward(raw, cfg.reward_log_scale)
    venv: VecEnv = raw
    if cfg.normalize is not None:
        if not vec_path.exists():
            raise FileNotFoundError(f"checkpoint {checkpoint} has no VecNormalize statistics {vec_path}")
        normalized = VecNormalize.load(str(vec_path), raw)
        normalized.training = True
        venv = normalized
    model = ALGO_CLASSES[cfg.algo].load(checkpoint, env=venv, device="cpu", tensorboard_log=tb_dir, verbose=verbose)
    load_buffer = getattr(model, "load_replay_buffer", None)  # the off-policy algorithms'
    if buffer_path.exists() and load_buffer is not None:
        load_buffer(buffer_path)
    return model, venv


def start_model(spec: TrainSpec, cfg: RunConfig, resume_count: int, tb_dir: str | None) -> tuple[BaseAlgorithm,
                                                                                                     VecEnv]:
    """The model and training env a run starts from: fresh (or from ``init_from``'s safe files), or resumed."""
    seed = spec.seeds[0]
    if spec.resume is not None:
        return resume_model(cfg, spec.resume, seed, resume_count, tb_dir, spec.verbose)
    venv = make_train_env(cfg, seed, cfg.algo_kwargs.get("gamma", 0.99))
    model = build_model(cfg, venv, seed, tb_dir, spec.verbose)
    if spec.init_from is not None:
        init_from_run(model, venv, spec.init_from)
    return model, venv


# ---------------------------------------------------------------------------------------------- training
def train(spec: TrainSpec) -> RunFolder:
    """Train (or resume) the one run of ``spec`` (a single seed; :func:`train_all` for several) and return its
    folder, which then holds the files :class:`pneutele_gym.runs.RunFolder` names.

    A fresh run refuses a folder holding a previous run (:class:`pneutele_gym.runs.ExistingRunError`) unless
    ``spec.overwrite`` (:func:`prepare_folder`). ``spec.resume`` unpickles the checkpoint's files (SB3's zip, the
    VecNormalize pickle, the replay buffer), which runs any code a crafted file holds: it needs
    ``spec.trusted``, the caller's statement that the files are its own (``PermissionError`` otherwise).
    """
    if len(spec.seeds) != 1:
        raise TrainSpecError(f"TrainSpec.seeds: train() runs one seed, got {list(spec.seeds)} (train_all trains "
                             "each in turn)", "seeds")
    if spec.resume is not None and not spec.trusted:
        raise PermissionError(f"resuming unpickles {spec.resume} and its VecNormalize statistics, which runs any "
                              "code a crafted file holds: pass trusted=True (--trusted) for checkpoints of your "
                              "own runs")
    cfg = spec.config
    folder, resume_count = prepare_folder(spec)
    tb_dir, progress_bar = _reporting(spec, folder)
    model, venv = start_model(spec, cfg, resume_count, tb_dir)
    start_steps = int(model.num_timesteps)
    _write_config(folder, spec, cfg, resume_count)
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    completed = False
    try:
        _learn(spec, cfg, model, build_callbacks(spec, cfg, folder), start_steps, progress_bar)
        completed = True
    finally:  # an interrupted segment is timed too (resume it from its last checkpoint)
        wall = time.perf_counter() - t0
        _append_timing(folder, _segment(venv, model, resume_count, completed, start_steps, wall, load_start))
    save_policy(folder.path, model, venv if isinstance(venv, VecNormalize) else None)  # what load_policy reads
    _save_checkpoint(folder, cfg.algo, model, venv)  # SB3's pickles, for --resume only
    venv.close()
    return folder


def train_all(spec: TrainSpec) -> list[RunFolder]:
    """:func:`train` for each seed of ``spec`` in turn (a default-layout run never replaces an earlier one)."""
    return [train(spec.for_seed(seed)) for seed in spec.seeds]


def _reporting(spec: TrainSpec, folder: RunFolder) -> tuple[str | None, bool]:
    """(TensorBoard folder or None, progress bar on): what was asked, where the libraries are installed."""
    tb_dir = str(folder.tb) if spec.tensorboard and _has_tensorboard() else None
    if spec.tensorboard and tb_dir is None:
        print("tensorboard is not installed: training without TensorBoard logs", file=sys.stderr)
    progress_bar = spec.progress_bar
    if progress_bar and not _has_progress_bar():
        print("tqdm and rich are needed for the progress bar: training without it", file=sys.stderr)
        progress_bar = False
    return tb_dir, progress_bar


def _learn(spec: TrainSpec, cfg: RunConfig, model: BaseAlgorithm, callback: Any, start_steps: int,
           progress_bar: bool) -> None:
    """``model.learn`` up to the budget, in whole collections (a note says when the budget rounds up)."""
    remaining = cfg.n_timesteps - start_steps
    if remaining <= 0:
        return
    steps = whole_collections(cfg, remaining)
    if steps != remaining:
        print(f"note: {remaining} steps round up to whole collections of {collection_size(cfg)} samples "
              f"({cfg.n_envs} copies x {collection_size(cfg) // cfg.n_envs} steps): this run trains "
              f"{steps} steps, and the progress bar counts to that", file=sys.stderr)
    model.learn(total_timesteps=steps, callback=callback, tb_log_name=cfg.algo,
                reset_num_timesteps=spec.resume is None and start_steps == 0, progress_bar=progress_bar)


def _segment(venv: VecEnv, model: BaseAlgorithm, resume_count: int, completed: bool, start_steps: int, wall: float,
             load_start: tuple[float, float, float]) -> dict[str, Any]:
    """The ``timing.json`` record of one training segment."""
    env_s, env_steps = env_seconds(venv)
    return {
        "segment": resume_count, "completed": completed, "start_timesteps": start_steps,
        "end_timesteps": int(model.num_timesteps), "wall_seconds": wall, "env_seconds": env_s,
        "env_steps": env_steps, "env_share": env_s / wall if wall > 0 else float("nan"),
        "env_us_per_step": 1e6 * env_s / env_steps if env_steps else float("nan"),
        "loadavg_start": list(load_start), "loadavg_end": list(os.getloadavg()), "cpu_count": os.cpu_count(),
        "torch_threads": _torch_threads(),
    }


def collection_size(cfg: RunConfig) -> int:
    """Environment steps one collection adds: a PPO rollout (``n_envs x n_steps``), one step of every copy for
    SAC/TD3 (``n_envs x train_freq`` when ``train_freq`` counts steps)."""
    if cfg.algo == "ppo":
        return cfg.n_envs * int(cfg.algo_kwargs.get("n_steps", 2048))
    freq = cfg.algo_kwargs.get("train_freq", 1)
    return cfg.n_envs * (int(freq) if isinstance(freq, int) else 1)


def whole_collections(cfg: RunConfig, steps: int) -> int:
    """``steps`` rounded up to whole collections: what SB3 trains for a budget of ``steps`` (it stops only
    after a whole rollout), given to ``learn`` as such so that its progress bar ends where training ends and a
    linear schedule reaches 0 at the last update instead of going past it (negative learning rates)."""
    per = collection_size(cfg)
    return -(-int(steps) // per) * per


def _save_checkpoint(folder: RunFolder, algo: str, model: BaseAlgorithm, venv: VecEnv) -> None:
    """The final model as a checkpoint ``<algo>_<n>_steps.zip`` (+ VecNormalize, replay buffer), CheckpointCallback's
    names, so that ``--resume`` can continue (and extend) the run from where it ended."""
    n = int(model.num_timesteps)
    model.save(folder.checkpoint(algo, n))
    if isinstance(venv, VecNormalize):
        venv.save(str(folder.checkpoint_vecnormalize(algo, n)))
    save_buffer = getattr(model, "save_replay_buffer", None)  # the off-policy algorithms'
    if algo in ("sac", "td3") and save_buffer is not None:
        save_buffer(folder.checkpoint_replay_buffer(algo, n))


# ---------------------------------------------------------------------------------------------- the records
def _has_tensorboard() -> bool:
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        return False
    return True


def _has_progress_bar() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "stable_baselines3": stable_baselines3.__version__,
            "torch": str(torch.__version__), "gymnasium": gymnasium.__version__, "numpy": np.__version__}


def _torch_threads() -> int:
    import torch

    return int(torch.get_num_threads())


def _write_config(folder: RunFolder, spec: TrainSpec, cfg: RunConfig, resume_count: int) -> None:
    previous = read_run_config(folder.path)
    seed, resume, command = spec.seeds[0], spec.resume, spec.command
    record = {
        "name": f"{cfg.algo}-{cfg.action_mode}-{cfg.scenario}-seed{seed}",
        "algo": cfg.algo,
        "key": cfg.key,
        "seed": seed,
        "n_timesteps": cfg.n_timesteps,
        "env_kwargs": cfg.env_kwargs,
        "hyperparams": cfg.raw,
        "command": previous.get("command", command),
        "resume_count": resume_count,
        "resumed_from": ([*previous.get("resumed_from", []), str(resume)] if resume is not None else []),
        "git_commit": previous.get("git_commit", _git_commit()),
        "versions": _versions(),
    }
    if resume is not None and command is not None:
        record["resume_commands"] = [*previous.get("resume_commands", []), command]
    with folder.config.open("w") as fh:
        yaml.safe_dump(record, fh, sort_keys=False)


def _append_timing(folder: RunFolder, segment: dict[str, Any]) -> None:
    path = folder.timing
    data: dict[str, Any] = {"segments": []}
    if path.exists():
        data = json.loads(path.read_text())
    data["segments"].append(segment)
    segs = data["segments"]
    wall = sum(s["wall_seconds"] for s in segs)
    env_s = sum(s["env_seconds"] for s in segs)
    # Sums over segments: the compute spent, including any steps redone after resuming from an older checkpoint.
    data["total"] = {"wall_seconds": wall, "env_seconds": env_s, "env_share": env_s / wall if wall > 0 else None,
                     "timesteps": segs[-1]["end_timesteps"], "segments": len(segs)}
    path.write_text(json.dumps(data, indent=2) + "\n")


# ---------------------------------------------------------------------------------------------- the command
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=(__doc__ or "").split("\n\n")[0])
    # None defaults mark "not given" (a resume warns about what it ignores); the real defaults are TrainSpec's.
    parser.add_argument("--algo", choices=ALGOS, default=None, help="default: ppo")
    parser.add_argument("--scenario", default=None, help="preset name, part of the YAML key (default: mixed)")
    parser.add_argument("--action-mode", choices=("residual", "direct"), default=None, help="default: residual")
    parser.add_argument("--base", default=None,
                        help="the SMC under the residual: paper-smc (default), tuned-smc or bl-smc")
    parser.add_argument("--seed", type=int, nargs="+", default=None, help="one or more seeds >= 0, trained in turn")
    parser.add_argument("--hyperparams", nargs="*", default=[], metavar="NAME=VALUE",
                        help="override entries of the YAML file (values read as YAML; mappings merge)")
    parser.add_argument("--hyperparams-dir", type=Path, default=None, help="folder of <algo>.yml files")
    parser.add_argument("--log-folder", type=Path, default=Path("runs"))
    parser.add_argument("--run-dir", type=Path, default=None, help="write here instead of the default layout")
    parser.add_argument("--overwrite", action="store_true", help="replace a previous run in the run folder")
    parser.add_argument("--resume", type=Path, default=None, metavar="CHECKPOINT",
                        help="continue the run of this checkpoint (.zip; SB3 pickles: needs --trusted); "
                        "settings come from its config.yml (--hyperparams n_timesteps=N extends the budget)")
    parser.add_argument("--trusted", action="store_true",
                        help="--resume unpickles the checkpoint (zip, VecNormalize .pkl, replay buffer), which runs "
                        "any code a crafted file holds: say so for checkpoints of your own runs")
    parser.add_argument("--init-from", type=Path, default=None, metavar="RUN_DIR",
                        help="fine-tune: start a fresh run from this run folder's policy.pt and normalization.json "
                        "(same algorithm and network; optimizer and reward statistics start afresh)")
    parser.add_argument("--save-freq", type=int, default=50_000, help="checkpoint period [env steps] (> 0)")
    parser.add_argument("--eval-freq", type=int, default=100_000,
                        help="validation period [env steps] (0: no validation)")
    parser.add_argument("--eval-episodes", type=int, default=4, help="validation episodes (fixed seeds)")
    parser.add_argument("--eval-seconds", type=float, default=4.0, help="validation episode length [s]")
    parser.add_argument("--lyapunov-freq", type=int, default=0,
                        help="period [env steps] of the largest Lyapunov exponent of the policy's loop (0: off)")
    parser.add_argument("--lyapunov-scenario", default=DEFAULT_LYAPUNOV_SCENARIO,
                        help=f"preset of that loop (default {DEFAULT_LYAPUNOV_SCENARIO})")
    parser.add_argument("--lyapunov-seconds", type=float, default=DEFAULT_LYAPUNOV_SECONDS,
                        help=f"its longest simulated horizon [s] (default {DEFAULT_LYAPUNOV_SECONDS:g})")
    parser.add_argument("--lyapunov-max-seconds", type=float, default=DEFAULT_LYAPUNOV_MAX_SECONDS,
                        help=f"its wall-clock budget per evaluation [s] (default {DEFAULT_LYAPUNOV_MAX_SECONDS:g})")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: small MLPs, shared CPU)")
    parser.add_argument("--no-progress-bar", action="store_true")
    parser.add_argument("--no-tensorboard", action="store_true")
    parser.add_argument("-v", "--verbose", type=int, default=0)
    parser.add_argument("--ray", action="store_true", help="train the seeds as parallel Ray tasks (local instance)")
    parser.add_argument("--ray-address", default=None, help="train the seeds on this Ray cluster (ray://host:port)")
    return parser


def _options(args: argparse.Namespace, command: str | None) -> dict[str, Any]:
    """The :class:`TrainSpec` fields the flags set besides the problem (output, watching, reporting)."""
    return {"save_every": args.save_freq, "progress_bar": not args.no_progress_bar,
            "tensorboard": not args.no_tensorboard, "verbose": args.verbose, "command": command,
            "eval_every": args.eval_freq, "eval_episodes": args.eval_episodes, "eval_seconds": args.eval_seconds,
            "lyapunov_every": args.lyapunov_freq, "lyapunov_scenario": args.lyapunov_scenario,
            "lyapunov_seconds": args.lyapunov_seconds, "lyapunov_max_seconds": args.lyapunov_max_seconds}


def _resume_spec(parser: argparse.ArgumentParser, args: argparse.Namespace, overrides: dict[str, Any],
                 options: dict[str, Any]) -> TrainSpec:
    """The spec of ``--resume``: the checkpoint's run with its config.yml's settings (a warning names the flags
    that this ignores); ``--hyperparams n_timesteps=N`` the one override it takes."""
    if not args.resume.exists():
        parser.error(f"--resume: no checkpoint at {args.resume}")
    if not args.trusted:
        parser.error(f"--resume unpickles {args.resume} and its VecNormalize statistics (SB3's own files), which "
                     "runs any code a crafted file holds: add --trusted if these are checkpoints of your own "
                     "runs (evaluating a run needs no pickle: python -m agents.evaluate --model RUN_DIR)")
    run, _, _ = RunFolder.of_checkpoint(args.resume)
    ignored = [f"--{name.replace('_', '-')}" for name in ("algo", "scenario", "action_mode", "base", "seed")
               if getattr(args, name) is not None]
    ignored += (["--run-dir"] if args.run_dir is not None else []) + (["--overwrite"] if args.overwrite else [])
    ignored += [f"--hyperparams {k}" for k in overrides if k != "n_timesteps"]
    if ignored:
        print(f"warning: --resume continues {run} with the settings of its config.yml; ignoring "
              f"{', '.join(ignored)}", file=sys.stderr)
    budget = None
    if "n_timesteps" in overrides:
        budget = int(float(overrides["n_timesteps"]))
        if budget < 1:
            parser.error(f"n_timesteps must be >= 1, got {overrides['n_timesteps']!r}")
    return TrainSpec.resuming(args.resume, budget, trusted=True, **options)


def parse_spec(argv: list[str] | None = None) -> tuple[TrainSpec, argparse.Namespace]:
    """The :class:`TrainSpec` the command line ``argv`` asks for (and the parsed flags, for ``--threads`` and
    ``--ray``): a bad value is a usage error naming its flag, before any folder is made."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        overrides = dict(parse_override(o) for o in args.hyperparams)
    except ValueError as exc:
        parser.error(str(exc))
    command = "python -m agents.train " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    options = _options(args, command)
    if args.init_from is not None:
        if args.resume is not None:
            parser.error("--init-from starts a fresh run; it cannot be combined with --resume")
        if not RunFolder(args.init_from).weights.is_file():
            parser.error(f"--init-from: {args.init_from} holds no {RunFolder(args.init_from).weights.name}")
    try:
        if args.resume is not None:
            return _resume_spec(parser, args, overrides, options), args
        if args.base is not None:
            overrides["base"] = args.base
        spec = TrainSpec.from_hyperparams(
            args.algo or "ppo", args.scenario or "mixed", args.action_mode or "residual", overrides,
            args.hyperparams_dir, seeds=tuple(args.seed) if args.seed is not None else (0,),
            log_folder=args.log_folder, run_dir=args.run_dir, overwrite=args.overwrite, init_from=args.init_from,
            **options)
    except TrainSpecError as exc:
        flag = FLAGS.get(exc.field or "")
        parser.error(f"{flag}: {exc}" if flag else str(exc))
    except (KeyError, ValueError, FileNotFoundError) as exc:
        parser.error(str(exc))
    if spec.run_dir is not None:  # a folder the user named: refused before training anything if it holds a run
        found = RunFolder(spec.run_dir).existing_files()
        if found and not spec.overwrite:
            parser.error(f"{spec.run_dir} already holds a run ({', '.join(found)}); pass --overwrite to replace "
                         "it, --resume CHECKPOINT --trusted to continue it, or another --run-dir")
    return spec, args


def main(argv: list[str] | None = None) -> int:
    spec, args = parse_spec(argv)
    import torch

    torch.set_num_threads(max(1, args.threads))
    if args.ray or args.ray_address:  # the same runs as Ray tasks (agents/ray_runner.py)
        from agents.ray_runner import train_seeds

        for run in train_seeds(spec, address=args.ray_address, threads=args.threads):
            _report(run)
        return 0
    for seed in spec.seeds:
        one = spec.for_seed(seed)
        if one.resume is None and one.run_dir is None and not one.overwrite:
            default, folder = default_folder(one, seed), _fresh_folder(one, seed)
            if folder != default:
                print(f"note: {default} holds a run; this one goes to {folder} (--overwrite replaces that run "
                      "instead)", file=sys.stderr)
            one = one.replace(run_dir=folder.path)
        _report(train(one))
    return 0


def _report(run: RunFolder) -> None:
    timing = json.loads(run.timing.read_text())["total"]
    share = timing["env_share"]
    print(f"{run}: {timing['timesteps']} timesteps in {timing['wall_seconds']:.1f} s wall, "
          f"environment {100 * share:.1f}% of it" if share is not None else f"{run}: done")


if __name__ == "__main__":
    raise SystemExit(main())
