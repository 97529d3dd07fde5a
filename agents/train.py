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
that run's files first); an explicit ``--run-dir`` that holds a run is refused unless ``--overwrite``::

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
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.callbacks import DEFAULT_MAX_SECONDS, DEFAULT_SCENARIO, DEFAULT_T_FINAL, LyapunovCallback
from agents.config import (
    ALGOS,
    DEFAULT_BASE,
    RunConfig,
    build_policy_kwargs,
    load_config,
    parse_override,
    resolve,
)
from agents.envs import (
    TRAIN_SEED_STRIDE,
    VALIDATION_SEED_BASE,
    VecLogReward,
    env_seconds,
    make_raw_env,
    make_train_env,
)
from agents.policy import (
    ALGO_CLASSES,
    CONFIG_FILE,
    MODEL_FILE,
    NORMALIZATION_FILE,
    VECNORM_FILE,
    WEIGHTS_FILE,
    read_run_config,
)
from agents.residual import zero_init_policy
from pneutele_gym.envs.metrics import batch_metrics
from pneutele_gym.policies import save_policy
from pneutele_gym.scenarios.presets import PRESETS

TIMING_FILE = "timing.json"
CHECKPOINT_DIR = "checkpoints"
TB_DIR = "tb"
#: What a run writes into its folder (what ``--overwrite`` deletes; nothing else in the folder is touched).
RUN_FILES = (WEIGHTS_FILE, NORMALIZATION_FILE, MODEL_FILE, VECNORM_FILE, CONFIG_FILE, TIMING_FILE, CHECKPOINT_DIR,
             TB_DIR)


class ExistingRunError(FileExistsError):
    """A fresh run was asked to write into a folder that already holds a run."""


def existing_run_files(run_dir: Path) -> list[str]:
    """The files of a previous run in ``run_dir`` (empty if there is none)."""
    return [name for name in RUN_FILES if (run_dir / name).exists()]


def clear_run(run_dir: Path) -> None:
    """Delete a previous run's files from ``run_dir`` (only the names of :data:`RUN_FILES`)."""
    for name in RUN_FILES:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


class RolloutRewardCallback(BaseCallback):
    """Logs ``rollout/step_reward_mean``: the mean per-step training reward of each rollout before VecNormalize
    (the environment's, or its log transform with ``reward_log_scale``), visible from the first rollout on, long
    before the first 10 s episode ends."""

    def __init__(self) -> None:
        super().__init__()
        self._sum = 0.0
        self._n = 0

    def _on_rollout_start(self) -> None:
        self._sum, self._n = 0.0, 0

    def _on_step(self) -> bool:
        env = self.training_env
        rewards = env.get_original_reward() if isinstance(env, VecNormalize) else self.locals.get("rewards")
        if rewards is not None:
            r = np.asarray(rewards, dtype=np.float64)
            self._sum += float(r.sum())
            self._n += r.size
        return True

    def _on_rollout_end(self) -> None:
        if self._n:
            self.logger.record("rollout/step_reward_mean", self._sum / self._n)


class ValidationCallback(BaseCallback):
    """Every ``every`` steps (and at the start): the deterministic policy on fixed validation episodes; prints a
    line and records ``eval/mean_reward``, ``eval/rms_error_mm``, ``eval/chattering_V_per_s``."""

    def __init__(self, env_kwargs: dict[str, Any], every: int, episodes: int, seconds: float,
                 log: Any = print) -> None:
        super().__init__()
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k != "episode_seconds"}
        self.every = int(every)
        self.seeds = [VALIDATION_SEED_BASE + k for k in range(episodes)]
        self.seconds = float(seconds)
        self.log = log
        self._next = 0
        self.history: list[dict[str, float]] = []

    def _evaluate(self) -> None:
        from agents.policy import LearnedPolicy

        env = self.training_env
        policy = LearnedPolicy(self.model, env if isinstance(env, VecNormalize) else None, self.env_kwargs)
        m = batch_metrics(policy, self.env_kwargs, self.seeds, self.seconds)
        steps = int(self.num_timesteps)
        self.history.append({"timesteps": steps, **m})
        self.log(f"eval {steps}: reward {m['mean_reward']:.5f}, RMS error {m['rms_error']:.4f} mm, "
                 f"chattering {m['chattering']:.1f} V/s ({len(self.seeds)} validation episodes of "
                 f"{self.seconds:g} s)")
        self.logger.record("eval/mean_reward", m["mean_reward"])
        self.logger.record("eval/rms_error_mm", m["rms_error"])
        self.logger.record("eval/chattering_V_per_s", m["chattering"])
        # written now: SAC and TD3 dump their logs only every few episodes (log_interval), and a later evaluation
        # would overwrite these values before that
        self.logger.dump(steps)

    def _on_training_start(self) -> None:
        self._evaluate()  # the starting point (for a zero-initialized residual: its base controller)
        self._next = int(self.num_timesteps) + self.every

    def _on_rollout_start(self) -> None:
        # A rollout starts right after an update: the policy scored is the one the last update produced (scoring
        # inside _on_step would score the policy of the rollout being collected, the one before the next update).
        if self.num_timesteps >= self._next:
            self._evaluate()
            while self._next <= self.num_timesteps:
                self._next += self.every

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        # the final policy, the one the run saves (unless the last look already scored it)
        if not self.history or self.history[-1]["timesteps"] != int(self.num_timesteps):
            self._evaluate()


def run_directory(log_folder: Path, cfg: RunConfig, seed: int, init_from: Path | None = None) -> Path:
    """The default run folder: ``<log_folder>/<algo>/<scenario>-<mode>[-<base>][-finetuned]/seed<seed>``.

    The base is named unless it is the paper's SMC (``mixed-residual-tuned-smc``), and a run started with
    ``--init-from`` is marked ``-finetuned``: runs of different problems never share a folder.
    """
    name = f"{cfg.scenario}-{cfg.action_mode}"
    if cfg.action_mode == "residual" and cfg.base != DEFAULT_BASE:
        name += f"-{cfg.base}"
    if init_from is not None:
        name += "-finetuned"
    return log_folder / cfg.algo / name / f"seed{seed}"


def free_run_directory(folder: Path) -> Path:
    """``folder`` if it holds no run, else the first of ``folder-2``, ``folder-3``, ... that holds none (as
    rl-zoo3 numbers its experiments): a new run in the default layout never stops at, or replaces, an old one."""
    if not existing_run_files(folder):
        return folder
    k = 2
    while existing_run_files(folder.with_name(f"{folder.name}-{k}")):
        k += 1
    return folder.with_name(f"{folder.name}-{k}")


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


def build_model(cfg: RunConfig, venv: VecEnv, seed: int, tensorboard_log: str | None, verbose: int) -> BaseAlgorithm:
    """A fresh model of ``cfg`` on ``venv`` (zero-initialized action head if ``cfg.zero_init``)."""
    cls = ALGO_CLASSES[cfg.algo]
    kwargs: dict[str, Any] = dict(cfg.algo_kwargs)
    if cfg.noise_type is not None:
        n = venv.action_space.shape[0]  # type: ignore[index]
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

    run_dir = Path(run_dir)
    weights = run_dir / WEIGHTS_FILE
    if not weights.is_file():
        raise FileNotFoundError(f"init_from: {run_dir} holds no {WEIGHTS_FILE}")
    state = read_weights(weights)
    own = model.policy.state_dict()
    if set(state) != set(own) or any(tuple(state[k].shape) != tuple(own[k].shape) for k in own):
        raise ValueError(f"init_from: the weights in {weights} do not fit this configuration's policy "
                         "(another algorithm or network size)")
    with torch.no_grad():
        model.policy.load_state_dict(state)
    norm = run_dir / NORMALIZATION_FILE
    if isinstance(venv, VecNormalize) and venv.norm_obs:
        if not norm.is_file():
            raise FileNotFoundError(f"init_from: {run_dir} holds no {NORMALIZATION_FILE}, and this run normalizes "
                                    "observations")
        stats = read_normalization(norm)
        if stats.mean.shape != venv.obs_rms.mean.shape:
            raise ValueError(f"init_from: {norm} has {stats.mean.size} observation entries, the env "
                             f"{venv.obs_rms.mean.size}")
        venv.obs_rms.mean = np.array(stats.mean, dtype=np.float64)
        venv.obs_rms.var = np.array(stats.var, dtype=np.float64)
        count = json.loads(norm.read_text()).get("count")
        venv.obs_rms.count = float(count) if count is not None else 1e6


def _checkpoint_files(checkpoint: Path) -> tuple[Path, Path, Path]:
    """(run directory, VecNormalize file, replay buffer file) of a checkpoint ``<algo>_<n>_steps.zip``."""
    stem = checkpoint.stem
    if not stem.endswith("_steps"):
        raise ValueError(f"{checkpoint} is not a checkpoint written by this script (<algo>_<n>_steps.zip)")
    prefix, _, steps = stem[: -len("_steps")].rpartition("_")
    folder = checkpoint.parent
    run_dir = folder.parent if folder.name == CHECKPOINT_DIR else folder
    return (run_dir, folder / f"{prefix}_vecnormalize_{steps}_steps.pkl",
            folder / f"{prefix}_replay_buffer_{steps}_steps.pkl")


def train(
    cfg: RunConfig,
    seed: int,
    log_folder: Path = Path("runs"),
    run_dir: Path | None = None,
    resume: Path | None = None,
    save_every: int = 50_000,
    progress_bar: bool = True,
    tensorboard: bool = True,
    verbose: int = 0,
    command: str | None = None,
    overwrite: bool = False,
    eval_every: int = 0,
    eval_episodes: int = 4,
    eval_seconds: float = 4.0,
    lyapunov_every: int = 0,
    lyapunov_kwargs: dict[str, Any] | None = None,
    init_from: Path | None = None,
    trusted: bool = False,
) -> Path:
    """Train (or resume) one run of ``cfg`` with ``seed``; returns its run directory.

    ``save_every`` is the checkpoint period in environment steps (over all sub-environments). A fresh run refuses
    a folder holding a previous run (:class:`ExistingRunError`) unless ``overwrite``, which deletes that run's
    files first. ``eval_every`` > 0 runs the validation of :class:`ValidationCallback` that often;
    ``lyapunov_every`` > 0 the stability evaluation of :class:`agents.callbacks.LyapunovCallback` (its options in
    ``lyapunov_kwargs``: ``scenario``, ``t_final``, ``max_seconds``, ...). ``init_from`` (a fresh run only) starts
    the model from a run folder's safe files instead of a fresh initialization (:func:`init_from_run`).
    Without ``run_dir`` the run goes to :func:`run_directory`'s folder, or, if that holds a run already (and not
    ``overwrite``), to the next free ``seed<k>-2``, ``seed<k>-3``, ... (:func:`free_run_directory`).

    ``resume`` unpickles the checkpoint's files (SB3's zip, the VecNormalize pickle, the replay buffer), which runs
    any code a crafted file holds: it needs ``trusted=True``, the caller's statement that the files are its own.
    """
    if save_every <= 0:
        raise ValueError(f"save_every must be > 0 environment steps, got {save_every!r}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed!r}")
    resume_count = 0
    if resume is not None and not trusted:
        raise PermissionError(f"resuming unpickles {resume} and its VecNormalize statistics, which runs any code a "
                              "crafted file holds: pass trusted=True (--trusted) for checkpoints of your own runs")
    if resume is not None:
        resume = Path(resume)
        run_dir, vec_path, buffer_path = _checkpoint_files(resume)
        previous = read_run_config(run_dir)
        resume_count = int(previous.get("resume_count", 0)) + 1
    else:
        if run_dir is None:  # the default layout: a fresh folder unless overwrite (then the layout's own)
            run_dir = run_directory(log_folder, cfg, seed, init_from)
            if not overwrite:
                run_dir = free_run_directory(run_dir)
        found = existing_run_files(run_dir)
        if found and not overwrite:
            raise ExistingRunError(f"{run_dir} already holds a run ({', '.join(found)}); pass --overwrite to replace "
                                   "it, --resume CHECKPOINT to continue it, or another --run-dir / --log-folder")
        if found:
            clear_run(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    tb_dir = str(run_dir / TB_DIR) if tensorboard and _has_tensorboard() else None
    if tensorboard and tb_dir is None:
        print("tensorboard is not installed: training without TensorBoard logs", file=sys.stderr)
    if progress_bar and not _has_progress_bar():
        print("tqdm and rich are needed for the progress bar: training without it", file=sys.stderr)
        progress_bar = False
    gamma = cfg.algo_kwargs.get("gamma", 0.99)

    if resume is None:
        venv = make_train_env(cfg, seed, gamma)
        model = build_model(cfg, venv, seed, tb_dir, verbose)
        if init_from is not None:
            init_from_run(model, venv, Path(init_from))
    else:
        raw: VecEnv = make_raw_env(cfg)
        raw.seed(TRAIN_SEED_STRIDE * seed + 100 * resume_count)
        if cfg.reward_log_scale is not None:
            raw = VecLogReward(raw, cfg.reward_log_scale)
        if cfg.normalize is not None:
            if not vec_path.exists():
                raise FileNotFoundError(f"checkpoint {resume} has no VecNormalize statistics {vec_path}")
            venv = VecNormalize.load(str(vec_path), raw)
            venv.training = True
        else:
            venv = raw
        model = ALGO_CLASSES[cfg.algo].load(resume, env=venv, device="cpu", tensorboard_log=tb_dir, verbose=verbose)
        if buffer_path.exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buffer_path)  # type: ignore[attr-defined]
    start_steps = int(model.num_timesteps)
    remaining = cfg.n_timesteps - start_steps
    _write_config(run_dir, cfg, seed, command, resume, resume_count)

    callbacks: list[BaseCallback] = [CheckpointCallback(
        save_freq=max(save_every // cfg.n_envs, 1),
        save_path=str(run_dir / CHECKPOINT_DIR),
        name_prefix=cfg.algo,
        save_replay_buffer=cfg.algo in ("sac", "td3"),
        save_vecnormalize=cfg.normalize is not None,
    ), RolloutRewardCallback()]
    if eval_every > 0:
        callbacks.append(ValidationCallback(cfg.env_kwargs, eval_every, eval_episodes, eval_seconds))
    if lyapunov_every > 0:
        callbacks.append(LyapunovCallback(cfg.env_kwargs, cfg.policy_kwargs, cfg.algo, lyapunov_every,
                                          **(lyapunov_kwargs or {})))
    callback = CallbackList(callbacks)
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    completed = False
    try:
        if remaining > 0:
            steps = whole_collections(cfg, remaining)
            if steps != remaining:
                print(f"note: {remaining} steps round up to whole collections of {collection_size(cfg)} samples "
                      f"({cfg.n_envs} copies x {collection_size(cfg) // cfg.n_envs} steps): this run trains "
                      f"{steps} steps, and the progress bar counts to that", file=sys.stderr)
            model.learn(total_timesteps=steps, callback=callback, tb_log_name=cfg.algo,
                        reset_num_timesteps=resume is None and start_steps == 0, progress_bar=progress_bar)
        completed = True
    finally:  # an interrupted segment is timed too (resume it from its last checkpoint)
        wall = time.perf_counter() - t0
        env_s, env_steps = env_seconds(venv)
        _append_timing(run_dir, {
            "segment": resume_count, "completed": completed, "start_timesteps": start_steps,
            "end_timesteps": int(model.num_timesteps), "wall_seconds": wall, "env_seconds": env_s,
            "env_steps": env_steps, "env_share": env_s / wall if wall > 0 else float("nan"),
            "env_us_per_step": 1e6 * env_s / env_steps if env_steps else float("nan"),
            "loadavg_start": list(load_start), "loadavg_end": list(os.getloadavg()), "cpu_count": os.cpu_count(),
            "torch_threads": _torch_threads(),
        })
    save_policy(run_dir, model, venv if isinstance(venv, VecNormalize) else None)  # what load_policy reads
    _save_checkpoint(run_dir / CHECKPOINT_DIR, cfg.algo, model, venv)  # SB3's pickles, for --resume only
    venv.close()
    return run_dir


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


def _save_checkpoint(folder: Path, algo: str, model: BaseAlgorithm, venv: VecEnv) -> None:
    """The final model as a checkpoint ``<algo>_<n>_steps.zip`` (+ VecNormalize, replay buffer), CheckpointCallback's
    names, so that ``--resume`` can continue (and extend) the run from where it ended."""
    n = int(model.num_timesteps)
    model.save(folder / f"{algo}_{n}_steps.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(folder / f"{algo}_vecnormalize_{n}_steps.pkl"))
    if algo in ("sac", "td3") and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(folder / f"{algo}_replay_buffer_{n}_steps.pkl")


def _torch_threads() -> int:
    import torch

    return int(torch.get_num_threads())


def _write_config(run_dir: Path, cfg: RunConfig, seed: int, command: str | None, resume: Path | None,
                  resume_count: int) -> None:
    previous = read_run_config(run_dir)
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
    with (run_dir / CONFIG_FILE).open("w") as fh:
        yaml.safe_dump(record, fh, sort_keys=False)


def _append_timing(run_dir: Path, segment: dict[str, Any]) -> None:
    path = run_dir / TIMING_FILE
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


def config_from_run(run_dir: Path) -> RunConfig:
    """The :class:`RunConfig` stored in a run directory's ``config.yml`` (used to resume with the same settings)."""
    record = read_run_config(run_dir)
    if not record:
        raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE}")
    env_kwargs = record["env_kwargs"]
    hyperparams = dict(record["hyperparams"])
    base = hyperparams.pop("base", None)
    if base is not None and "gains" in env_kwargs:  # the gains the run started with, not today's tuned file
        hyperparams["env_kwargs"] = {**(hyperparams.get("env_kwargs") or {}), "gains": env_kwargs["gains"]}
    cfg = resolve(record["algo"], record["key"], hyperparams, env_kwargs["scenario"], env_kwargs["action_mode"])
    if base is not None:
        cfg.base = str(base)
        cfg.raw["base"] = base
    return cfg


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    # None defaults mark "not given" (a resume warns about what it ignores); the real defaults are in DEFAULTS.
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
    parser.add_argument("--lyapunov-scenario", default=DEFAULT_SCENARIO,
                        help=f"preset of that loop (default {DEFAULT_SCENARIO})")
    parser.add_argument("--lyapunov-seconds", type=float, default=DEFAULT_T_FINAL,
                        help=f"its longest simulated horizon [s] (default {DEFAULT_T_FINAL:g})")
    parser.add_argument("--lyapunov-max-seconds", type=float, default=DEFAULT_MAX_SECONDS,
                        help=f"its wall-clock budget per evaluation [s] (default {DEFAULT_MAX_SECONDS:g})")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: small MLPs, shared CPU)")
    parser.add_argument("--no-progress-bar", action="store_true")
    parser.add_argument("--no-tensorboard", action="store_true")
    parser.add_argument("-v", "--verbose", type=int, default=0)
    parser.add_argument("--ray", action="store_true", help="train the seeds as parallel Ray tasks (local instance)")
    parser.add_argument("--ray-address", default=None, help="train the seeds on this Ray cluster (ray://host:port)")
    args = parser.parse_args(argv)
    if args.save_freq <= 0:
        parser.error(f"--save-freq must be > 0 environment steps, got {args.save_freq}")
    if args.eval_freq < 0:
        parser.error(f"--eval-freq must be >= 0 (0: no validation), got {args.eval_freq}")
    if args.eval_episodes < 1:
        parser.error(f"--eval-episodes must be >= 1, got {args.eval_episodes}")
    if not (args.eval_seconds > 0 and np.isfinite(args.eval_seconds)):
        parser.error(f"--eval-seconds must be > 0, got {args.eval_seconds}")
    if args.lyapunov_freq < 0:
        parser.error(f"--lyapunov-freq must be >= 0 (0: off), got {args.lyapunov_freq}")
    if args.lyapunov_scenario not in PRESETS:
        parser.error(f"--lyapunov-scenario must be one of {sorted(PRESETS)}, got {args.lyapunov_scenario!r}")
    for flag in ("lyapunov_seconds", "lyapunov_max_seconds"):
        if not (getattr(args, flag) > 0 and np.isfinite(getattr(args, flag))):
            parser.error(f"--{flag.replace('_', '-')} must be > 0, got {getattr(args, flag)}")
    if args.seed is not None and any(s < 0 for s in args.seed):
        parser.error(f"--seed takes seeds >= 0, got {args.seed}")
    try:
        overrides = dict(parse_override(o) for o in args.hyperparams)
    except ValueError as exc:
        parser.error(str(exc))

    import torch

    torch.set_num_threads(max(1, args.threads))
    command = "python -m agents.train " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    common = {"save_every": args.save_freq, "progress_bar": not args.no_progress_bar,
              "tensorboard": not args.no_tensorboard, "verbose": args.verbose, "command": command,
              "eval_every": args.eval_freq, "eval_episodes": args.eval_episodes, "eval_seconds": args.eval_seconds,
              "lyapunov_every": args.lyapunov_freq,
              "lyapunov_kwargs": {"scenario": args.lyapunov_scenario, "t_final": args.lyapunov_seconds,
                                  "max_seconds": args.lyapunov_max_seconds}}
    if args.init_from is not None:
        if args.resume is not None:
            parser.error("--init-from starts a fresh run; it cannot be combined with --resume")
        if not (args.init_from / WEIGHTS_FILE).is_file():
            parser.error(f"--init-from: {args.init_from} holds no {WEIGHTS_FILE}")
    if args.resume is not None:
        if not args.resume.exists():
            parser.error(f"--resume: no checkpoint at {args.resume}")
        if not args.trusted:
            parser.error(f"--resume unpickles {args.resume} and its VecNormalize statistics (SB3's own files), which "
                         "runs any code a crafted file holds: add --trusted if these are checkpoints of your own "
                         "runs (evaluating a run needs no pickle: python -m agents.evaluate --model RUN_DIR)")
        run_dir, _, _ = _checkpoint_files(args.resume)
        cfg = config_from_run(run_dir)
        ignored = [f"--{name.replace('_', '-')}" for name in ("algo", "scenario", "action_mode", "base", "seed")
                   if getattr(args, name) is not None]
        ignored += (["--run-dir"] if args.run_dir is not None else []) + (["--overwrite"] if args.overwrite else [])
        ignored += [f"--hyperparams {k}" for k in overrides if k != "n_timesteps"]
        if ignored:
            print(f"warning: --resume continues {run_dir} with the settings of its config.yml; ignoring "
                  f"{', '.join(ignored)}", file=sys.stderr)
        if "n_timesteps" in overrides:
            budget = int(float(overrides["n_timesteps"]))
            if budget < 1:
                parser.error(f"n_timesteps must be >= 1, got {overrides['n_timesteps']!r}")
            cfg.n_timesteps = budget
            cfg.raw["n_timesteps"] = budget
        seed = int(read_run_config(run_dir)["seed"])
        out = train(cfg, seed, resume=args.resume, trusted=True, **common)  # type: ignore[arg-type]
        _report(out)
        return 0
    if args.base is not None:
        overrides["base"] = args.base
    try:
        cfg = load_config(args.algo or "ppo", args.scenario or "mixed", args.action_mode or "residual", overrides,
                          args.hyperparams_dir)
    except (KeyError, ValueError, FileNotFoundError) as exc:
        parser.error(str(exc))
    seeds = args.seed if args.seed is not None else [0]
    if args.run_dir is not None and len(seeds) > 1:
        parser.error("--run-dir takes a single --seed")
    if args.run_dir is not None:  # a folder the user named: refused before training anything if it holds a run
        found = existing_run_files(args.run_dir)
        if found and not args.overwrite:
            parser.error(f"{args.run_dir} already holds a run ({', '.join(found)}); pass --overwrite to replace it, "
                         "--resume CHECKPOINT --trusted to continue it, or another --run-dir")
    if args.ray or args.ray_address:  # the same runs as Ray tasks (agents/ray_runner.py)
        from agents.ray_runner import train_seeds

        for out in train_seeds(cfg, seeds, {"log_folder": args.log_folder, "run_dir": args.run_dir,
                                            "overwrite": args.overwrite, "init_from": args.init_from, **common},
                               address=args.ray_address, threads=args.threads):
            _report(out)
        return 0
    for seed in seeds:
        default = run_directory(args.log_folder, cfg, seed, args.init_from)
        run_dir = args.run_dir
        if run_dir is None and not args.overwrite:
            run_dir = free_run_directory(default)
            if run_dir != default:
                print(f"note: {default} holds a run; this one goes to {run_dir} (--overwrite replaces that run "
                      "instead)", file=sys.stderr)
        out = train(cfg, seed, log_folder=args.log_folder, run_dir=run_dir, overwrite=args.overwrite,
                    init_from=args.init_from, **common)  # type: ignore[arg-type]
        _report(out)
    return 0


def _report(run_dir: Path) -> None:
    timing = json.loads((run_dir / TIMING_FILE).read_text())["total"]
    share = timing["env_share"]
    print(f"{run_dir}: {timing['timesteps']} timesteps in {timing['wall_seconds']:.1f} s wall, "
          f"environment {100 * share:.1f}% of it" if share is not None else f"{run_dir}: done")


if __name__ == "__main__":
    raise SystemExit(main())
