"""The callbacks of a training run, in one module, and :func:`build_callbacks`, which assembles a run's.

* :class:`LyapunovCallback`: stability while learning (below);
* :class:`ValidationCallback`: the deterministic policy on fixed validation episodes every ``--eval-freq`` steps;
* :class:`RolloutRewardCallback`: ``rollout/step_reward_mean``, the mean per-step training reward of each rollout;
* :class:`ZeroInitCallback`: :func:`agents.residual.zero_init_policy` at the start of training, for trainers that
  build the model themselves (rl-zoo3's ``callback:`` key);
* SB3's ``CheckpointCallback``, writing into the run folder's ``checkpoints/``
  (:class:`pneutele_gym.runs.RunFolder`).

Stability while learning: the largest Lyapunov exponent of the current policy's closed loop, every N steps.

:class:`LyapunovCallback` (``python -m agents.train --lyapunov-freq N``) evaluates, at the start of training, every
``N`` environment steps (at the first rollout start at or after each multiple of N, i.e. right after a gradient
update) and at the end of training, the largest Lyapunov exponent lambda_1 of the sampled closed loop of the policy
being trained on one fixed scenario (``--lyapunov-scenario``, default ``paper-step``, reset with a fixed seed), with
the library evaluator :func:`pneutele_gym.stability.closed_loop_spectrum` on its compiled backend. The loop is the
run's own: its action mode, residual scale, base controller (``gains``), plant and controller model (``params``,
``controller_params``) and substeps; the training-only options (plant randomization, the training scenario's draws,
sensors, estimator and channel) are left out, so the loop is the ideal, deterministic one the verdicts are defined
for.

The policy evaluated is :func:`live_policy`: a :class:`pneutele_gym.policies.LoadedPolicy` (the class
:func:`pneutele_gym.policies.load_policy` returns) built from the live SB3 model's actor weights and a frozen copy
of the live ``VecNormalize`` observation statistics, in memory (nothing is written to disk), acting
deterministically on the batch of observations the compiled backend hands it. It gives the actions the saved run
would give, so the exponent reported at the end of training is the one ``closed_loop_spectrum`` gives for
``load_policy(RUN_DIR)`` with the same settings (one exponent, ``k=1``; the scenario's seed) and horizon (a run the
wall budget ends stops at a horizon that depends on the machine's load).

Each evaluation is a sequential run (it stops once the verdict is decided at the evaluator's resolution, 0.05 1/s)
bounded by ``t_final`` simulated seconds and ``max_seconds`` of wall time, so that it does not dominate training.
The evaluator takes no decision look before 100 s of accumulated horizon; a run that a budget ends is judged once
on all its data, and its interval decides the verdict or leaves it ``"inconclusive"``. It prints one line, e.g.
(the PPO entry's residual on the paper's SMC, after 0.5M steps, with a 15 s wall budget)::

    lyapunov 507904: lambda_1 = +0.490 [+0.225, +0.755] 1/s, chaotic, horizon 88.8 s (stopped: max_seconds, 15.0 s wall)

and records the TensorBoard scalars ``stability/lambda_1``, ``stability/ci_low``, ``stability/ci_high`` [1/s],
``stability/horizon_s``, ``stability/verdict_code`` (:data:`VERDICT_CODES`) and the text ``stability/verdict``,
at the step evaluated (the callback writes the logger out itself).
A loop that leaves the physical range during the evaluation (the evaluator's ``NonFiniteError``) is reported as
such (a line and the verdict code of ``"unstable"`` with no exponent); training goes on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecNormalize

from agents.config import (
    DEFAULT_LYAPUNOV_MAX_SECONDS,
    DEFAULT_LYAPUNOV_SCENARIO,
    DEFAULT_LYAPUNOV_SECONDS,
    ENV_ID,
    RunConfig,
    TrainSpec,
)
from agents.envs import VALIDATION_SEED_BASE
from agents.residual import zero_init_policy
from pneutele_gym.envs.metrics import batch_metrics
from pneutele_gym.policies import ActorIO, LoadedPolicy, ObsNormalization, build_actor
from pneutele_gym.runs import RunFolder
from pneutele_gym.scenarios.presets import PRESETS
from pneutele_gym.stability import NonFiniteError, closed_loop_spectrum
from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.core.verdict import (
    VERDICT_CHAOTIC,
    VERDICT_EXP_STABLE,
    VERDICT_INCONCLUSIVE,
    VERDICT_MARGINAL,
    VERDICT_UNSTABLE,
)

#: ``stability/verdict_code`` of each verdict (ordered from calm to wild; inconclusive apart).
VERDICT_CODES: dict[str, int] = {VERDICT_INCONCLUSIVE: -1, VERDICT_EXP_STABLE: 0, VERDICT_MARGINAL: 1,
                                 VERDICT_CHAOTIC: 2, VERDICT_UNSTABLE: 3}
#: The options of the training environment that define the evaluated loop (the rest are training-only draws or
#: non-ideal measurement, left out; see the module docstring).
LOOP_KWARGS = ("action_mode", "residual_scale", "params", "gains", "controller_params", "substeps")
DEFAULT_SEED = 0  #: seed of the scenario's reset (the same loop at every evaluation)


def loop_env_kwargs(env_kwargs: Mapping[str, Any], scenario: str) -> dict[str, Any]:
    """The ``gym.make`` options of the evaluated loop: ``scenario`` with the run's :data:`LOOP_KWARGS`."""
    out = {k: v for k, v in env_kwargs.items() if k in LOOP_KWARGS}
    out.setdefault("action_mode", "residual")
    out["scenario"] = scenario
    return out


def live_policy(model: BaseAlgorithm, vecnormalize: Any = None, env_kwargs: Mapping[str, Any] | None = None,
                policy_kwargs: Mapping[str, Any] | None = None, algo: str | None = None,
                name: str = "live") -> LoadedPolicy:
    """The deterministic policy of an SB3 ``model`` in memory, as :func:`pneutele_gym.policies.load_policy` would
    load it from the run's files: its actor network rebuilt by :func:`pneutele_gym.policies.build_actor` and given
    a *copy* of the model's weights, and a frozen copy of ``vecnormalize``'s observation statistics (if it
    normalizes observations). Later training does not change the returned policy.

    Args:
        model: a PPO, SAC or TD3 model with an ``MlpPolicy``.
        vecnormalize: the training ``VecNormalize`` (or None: raw observations).
        env_kwargs: the run's ``gym.make`` options (action mode, residual scale, ...), kept on the policy.
        policy_kwargs: the run's policy keyword arguments in their YAML form (``net_arch``, ``activation_fn`` as
            a name, ...), as ``config.yml`` records them.
        algo: ``"ppo"``, ``"sac"`` or ``"td3"`` (default: from the model's class).
    """
    algo = (algo or type(model).__name__).lower()
    space = model.action_space
    low = np.asarray(space.low, dtype=np.float32).ravel()  # type: ignore[attr-defined]
    high = np.asarray(space.high, dtype=np.float32).ravel()  # type: ignore[attr-defined]
    obs_dim = int(np.prod(model.observation_space.shape))  # type: ignore[arg-type]
    actor = build_actor(algo, dict(policy_kwargs or {}), obs_dim, int(low.size), label=f"{algo} policy_kwargs")
    state = model.policy.state_dict()
    wanted = actor.state_dict()
    missing = [k for k in wanted if k not in state]
    if missing:
        raise ValueError(f"the {algo} model has no {missing[:3]} weights: its policy is not the MLP that "
                         "policy_kwargs describes")
    actor.load_state_dict({k: state[k].detach().cpu().clone().to(v.dtype) for k, v in wanted.items()}, strict=True)
    actor.eval()
    normalization = None
    if vecnormalize is not None and getattr(vecnormalize, "norm_obs", False):
        rms = vecnormalize.obs_rms
        normalization = ObsNormalization(np.array(rms.mean, dtype=np.float64, copy=True),
                                         np.array(rms.var, dtype=np.float64, copy=True),
                                         vecnormalize.epsilon, vecnormalize.clip_obs, source="VecNormalize")
    return LoadedPolicy(actor, ActorIO(algo, algo != "ppo", low, high, obs_dim), normalization,
                        dict(env_kwargs or {}), name, Path("."))


def format_line(steps: int, res: LyapunovResult) -> str:
    """``lyapunov <steps>: lambda_1 = ... [lo, hi] 1/s, <verdict>, horizon ... s (stopped: <reason>)``."""
    lo, hi = (float(v) for v in res.ci95[0])
    return (f"lyapunov {steps}: lambda_1 = {float(res.exponents[0]):+.3f} [{lo:+.3f}, {hi:+.3f}] 1/s, "
            f"{res.verdict}, horizon {res.horizon:.1f} s (stopped: {res.stop_reason}, {res.wall_time:.1f} s wall)")


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


class LyapunovCallback(BaseCallback):
    """lambda_1 of the live policy's loop on ``scenario``: at the start of training, at the first rollout start at
    or after each multiple of ``every`` environment steps (after a gradient update, so the policy evaluated is the
    one that acts next), and at the end of training (the final policy, the one the run saves).

    Args:
        env_kwargs: the run's ``gym.make`` options (only :data:`LOOP_KWARGS` are used).
        policy_kwargs: the run's policy keyword arguments (YAML form, see :func:`live_policy`).
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        every: evaluation period [environment steps over all sub-environments], > 0.
        scenario: a preset name (:data:`pneutele_gym.scenarios.presets.PRESETS`).
        t_final: longest simulated horizon of one evaluation [s].
        max_seconds: wall-clock budget of one evaluation [s].
        log: where the line goes (default ``print``).
        evaluator_kwargs: further keyword arguments of ``closed_loop_spectrum``: ``seed`` (of the scenario's
            reset, default :data:`DEFAULT_SEED`), ``t_transient`` (simulated time skipped before accumulating [s],
            default 0, below ``t_final``), ``sequential``, ...

    ``history`` holds one record per evaluation (steps, lambda_1, ci_low, ci_high, verdict, horizon, stop reason,
    wall time). Raises ``ValueError`` naming the argument for bad settings, before any training.
    """

    def __init__(self, env_kwargs: Mapping[str, Any], policy_kwargs: Mapping[str, Any], algo: str, every: int,
                 scenario: str = DEFAULT_LYAPUNOV_SCENARIO, t_final: float = DEFAULT_LYAPUNOV_SECONDS,
                 max_seconds: float = DEFAULT_LYAPUNOV_MAX_SECONDS, log: Callable[[str], Any] = print,
                 **evaluator_kwargs: Any) -> None:
        super().__init__()
        if isinstance(every, bool) or not isinstance(every, int | np.integer) or every <= 0:
            raise ValueError(f"lyapunov_freq must be a positive number of environment steps, got {every!r}")
        if scenario not in PRESETS:
            raise ValueError(f"lyapunov_scenario must be one of {sorted(PRESETS)}, got {scenario!r}")
        self.every = int(every)
        self.scenario = scenario
        self.t_final = _positive("lyapunov_t_final", t_final)
        self.max_seconds = _positive("lyapunov_max_seconds", max_seconds)
        t_transient = evaluator_kwargs.pop("t_transient", 0.0)
        if not (math.isfinite(float(t_transient)) and 0 <= float(t_transient) < self.t_final):
            raise ValueError(f"lyapunov t_transient must be >= 0 and below t_final ({self.t_final}), "
                             f"got {t_transient!r}")
        self.t_transient = float(t_transient)
        self.seed = int(evaluator_kwargs.pop("seed", DEFAULT_SEED))
        self.algo = algo
        self.policy_kwargs = dict(policy_kwargs)
        self.env_kwargs = loop_env_kwargs(env_kwargs, scenario)
        self.evaluator_kwargs = dict(evaluator_kwargs)
        self.log = log
        self._env = gym.make(ENV_ID, **self.env_kwargs)  # built now: bad options fail before training
        self._next = 0
        self._last = -1
        self.history: list[dict[str, Any]] = []

    def evaluate(self, policy: Any) -> LyapunovResult:
        """lambda_1 of ``policy``'s loop with this callback's settings (the number a line reports)."""
        return closed_loop_spectrum(self._env, policy, t_final=self.t_final, t_transient=self.t_transient, k=1,
                                    seed=self.seed, max_seconds=self.max_seconds, backend="compiled",
                                    deterministic=True, **self.evaluator_kwargs)

    def _evaluate(self) -> None:
        steps = int(self.num_timesteps)
        policy = live_policy(self.model, self.model.get_vec_normalize_env(), self.env_kwargs, self.policy_kwargs,
                             self.algo, name=f"{self.algo}@{steps}")
        t0 = time.perf_counter()
        try:
            res = self.evaluate(policy)
        except NonFiniteError as exc:
            self.log(f"lyapunov {steps}: the loop left the physical range during the evaluation "
                     f"({time.perf_counter() - t0:.1f} s wall): {exc}")
            self.history.append({"timesteps": steps, "verdict": "left the physical range", "error": str(exc)})
            self.logger.record("stability/verdict_code", VERDICT_CODES[VERDICT_UNSTABLE])
            self.logger.record("stability/verdict", "left the physical range",
                               exclude=("stdout", "log", "csv", "json"))
            self.logger.dump(steps)
            return
        lo, hi = (float(v) for v in res.ci95[0])
        lam = float(res.exponents[0])
        self.history.append({"timesteps": steps, "lambda_1": lam, "ci_low": lo, "ci_high": hi,
                             "verdict": res.verdict, "horizon": float(res.horizon), "stop_reason": res.stop_reason,
                             "wall_seconds": float(res.wall_time)})
        self.log(format_line(steps, res))
        self.logger.record("stability/lambda_1", lam)
        self.logger.record("stability/ci_low", lo)
        self.logger.record("stability/ci_high", hi)
        self.logger.record("stability/horizon_s", float(res.horizon))
        self.logger.record("stability/verdict_code", VERDICT_CODES[res.verdict])
        self.logger.record("stability/verdict", res.verdict, exclude=("stdout", "log", "csv", "json"))
        # written now, at the step evaluated (the algorithm's own dump comes a rollout later, and never after the
        # final evaluation); entries other callbacks or the last update recorded go out with it, at this step
        self.logger.dump(steps)

    def _on_training_start(self) -> None:
        self._evaluate()  # the starting point (for a zero-initialized residual: its base controller)
        self._last = int(self.num_timesteps)
        self._next = self._last + self.every

    def _on_rollout_start(self) -> None:
        # A rollout starts after the latest gradient update: the policy evaluated is the one that acts next.
        if self.num_timesteps >= self._next:
            self._evaluate()
            self._last = int(self.num_timesteps)
            while self._next <= self.num_timesteps:
                self._next += self.every

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps > self._last:  # the final policy, after the last update: the one the run saves
            self._evaluate()
            self._last = int(self.num_timesteps)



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

    def __init__(self, env_kwargs: Mapping[str, Any], every: int, episodes: int, seconds: float,
                 log: Callable[[str], Any] = print) -> None:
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


class ZeroInitCallback(BaseCallback):
    """:func:`agents.residual.zero_init_policy` at the start of training, as a stable-baselines3 callback: what
    ``zero_init: true`` does in ``agents.train``, for trainers that build the model themselves (rl-zoo3's
    ``callback:`` key in ``agents/hyperparams/*.yml``). ``log_std_init`` defaults to the model's
    ``policy_kwargs`` entry. It acts only on a fresh model (``num_timesteps == 0``), never on one that continues
    training."""

    def __init__(self, log_std_init: float | None = None) -> None:
        super().__init__()
        self.log_std_init = log_std_init

    def _on_training_start(self) -> None:
        if int(self.model.num_timesteps) == 0:
            std = self.log_std_init
            if std is None:
                std = (getattr(self.model, "policy_kwargs", None) or {}).get("log_std_init")
            zero_init_policy(self.model, std)

    def _on_step(self) -> bool:
        return True


def build_callbacks(spec: TrainSpec, cfg: RunConfig, folder: RunFolder) -> CallbackList:
    """The callbacks of ``spec``'s run (``cfg`` its resolved settings) writing into ``folder``: checkpoints every
    ``spec.save_every`` steps, the rollout reward, and, if asked for, validation and stability while learning."""
    callbacks: list[BaseCallback] = [CheckpointCallback(
        save_freq=max(spec.save_every // cfg.n_envs, 1),
        save_path=str(folder.checkpoints),
        name_prefix=cfg.algo,
        save_replay_buffer=cfg.algo in ("sac", "td3"),
        save_vecnormalize=cfg.normalize is not None,
    ), RolloutRewardCallback()]
    if spec.eval_every > 0:
        callbacks.append(ValidationCallback(cfg.env_kwargs, spec.eval_every, spec.eval_episodes, spec.eval_seconds))
    if spec.lyapunov_every > 0:
        callbacks.append(LyapunovCallback(cfg.env_kwargs, cfg.policy_kwargs, cfg.algo, spec.lyapunov_every,
                                          scenario=spec.lyapunov_scenario, t_final=spec.lyapunov_seconds,
                                          max_seconds=spec.lyapunov_max_seconds))
    return CallbackList(callbacks)
