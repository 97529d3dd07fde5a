"""One tuner for every classical baseline, an Optuna study: the same objective, budget and episodes for each.

    python -m baselines.tune --controller smc                  # the SMC's gains (delta, K_rb, a)
    python -m baselines.tune --controller bl-smc               # the boundary-layer SMC's (delta, K_rb, phi)
    python -m baselines.tune --controller pid                  # the PID + feedforward's (k_p, k_d, k_i, k_v)
    python -m baselines.tune --controller smc --workers 2      # two worker processes on the same study
    python -m baselines.tune --controller smc --sampler cmaes  # CMA-ES instead of TPE
    python -m baselines.tune --controller smc --out pneutele_gym/control/tuned/smc_gains.yml   # ship the result

Needs Optuna (``pip install -e '.[tune]'``; CMA-ES also needs ``cmaes``, in the same extra). The study lives in
an SQLite database, ``runs/tune/<name>.db`` (``--name``, default the controller's name; ``--storage URL`` for
any other Optuna storage, e.g. a PostgreSQL server the workers of a cluster share); running the same name again
continues the study until it holds ``--budget`` trials (so an interrupted tuning resumes where it stopped), and
``optuna-dashboard sqlite:///runs/tune/smc.db`` shows it. The best gains are written to ``runs/tune/<name>.yml``
unless ``--out`` says otherwise (the shipped gains, ``smc_gains.yml``, ``bl_smc_gains.yml`` and ``pid_gains.yml``
in ``pneutele_gym/control/tuned/``, were written with ``--out``; docs/learning.md has the commands, budget and
timing).

Objective: the mean per-step reward of ``PneumaticTeleop-v0`` with its default weights (the objective the learned
policies are trained on) over ``--episodes`` episodes (default 16) of ``--seconds`` (default 5 s) of the training
mix (:func:`baselines.suite.training_env_kwargs`: the ``mixed`` preset with the plant randomized by
``TRAINING_SPREADS`` while the controller keeps the nominal model), reset with seeds ``TUNE_SEED_BASE``,
``TUNE_SEED_BASE + 1``, ... (never the benchmark's held-out suite or its seeds). The episodes run in blocks of
``--block`` copies of the native vector environment (equal to single environments with those seeds,
tests/envs/test_vector_env.py); after each block the running mean is reported to Optuna, and with ``--prune`` the
pruner stops a trial whose latest running mean is below the median of the complete trials' at the same block
(every trial runs the same episodes in the same order, so the running means compare like with like; Optuna's own
MedianPruner compares a trial's best value over its blocks instead, which a non-monotone running mean defeats).
An episode that leaves the physical range scores -inf (the trial's ``failure`` attribute says why), so the
sampler learns to avoid its region.

Search: ``--budget`` trials in all (default 100, the starting point included, pruned and failed trials counted):
first the starting point (the paper's gains for both SMCs, with phi = 1 / a for the boundary layer; the PID's
physically reasoned defaults), then Optuna's multivariate TPE sampler (``--sampler cmaes``: CMA-ES) over each
gain's bounds on a log scale, seeded by ``--search-seed`` (worker ``i`` of ``--workers`` uses ``search seed +
i``; parallel workers make the order of trials, and so the search, depend on timing, and may end up to
``workers - 1`` trials past the budget, each stopping only after its running trial). ``--ray`` (or
``--ray-address``) runs the workers as Ray tasks instead of local processes; they must all reach the storage (an
SQLite file: one machine).

Every trial's gains, state and objective are written to the output, so the tuning can be checked and rerun.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from baselines.suite import training_env_kwargs
from pneutele_gym.control import PIDGains, PIDPolicy, Policy, SMCPolicy
from pneutele_gym.envs.rollout import rollout_batch
from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv
from pneutele_gym.params import SMCGains

REPO = Path(__file__).resolve().parents[1]
TUNE_SEED_BASE = 500  #: seeds of the tuning episodes (draws of the training mix)
DEFAULT_OUT = Path("runs") / "tune"
#: The documented tuning (docs/learning.md): 100 trials of 16 episodes of 5 s.
BUDGET, EPISODES, SECONDS, BLOCK = 100, 16, 5.0, 4
SAMPLERS = ("tpe", "cmaes")
#: Median pruner: no pruning during the first trials, nor in a trial's first blocks: the default 16 episodes
#: hold the two step sequences that weigh most in the objective at seeds 511 and 512 (docs/learning.md), so a
#: trial is judged from its third block (12 episodes, one of them included) on.
PRUNE_STARTUP_TRIALS, PRUNE_WARMUP_BLOCKS = 10, 2


@dataclass(frozen=True)
class Pruning:
    """How a study prunes partial evaluations: ``on`` (the running-median rule, or none), ``startup`` complete
    trials before any pruning, ``warmup`` blocks of episodes a trial always runs."""

    on: bool = True
    startup: int = PRUNE_STARTUP_TRIALS
    warmup: int = PRUNE_WARMUP_BLOCKS

    def __post_init__(self) -> None:
        for name in ("startup", "warmup"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"Pruning.{name} must be an int >= 0, got {value!r}")


@dataclass(frozen=True)
class Tunable:
    """A controller the tuner knows: its gains' names, bounds and starting point, and how to run it."""

    name: str
    bounds: dict[str, tuple[float, float]]
    start: dict[str, float]
    build: Callable[[dict[str, float]], tuple[dict[str, Any], Policy]]  #: gains -> (gym.make options, policy)
    description: str


def _smc(g: dict[str, float]) -> tuple[dict[str, Any], Policy]:
    return {"action_mode": "direct", "gains": SMCGains(delta=g["delta"], K_rb=g["K_rb"], a=g["a"])}, \
        SMCPolicy("direct")


def _bl_smc(g: dict[str, float]) -> tuple[dict[str, Any], Policy]:
    return {"action_mode": "direct", "gains": SMCGains(delta=g["delta"], K_rb=g["K_rb"], phi=g["phi"])}, \
        SMCPolicy("direct")


def _pid(g: dict[str, float]) -> tuple[dict[str, Any], Policy]:
    return {"action_mode": "direct"}, PIDPolicy(PIDGains(**g))


_PAPER = SMCGains()
TUNABLES: dict[str, Tunable] = {
    "smc": Tunable("smc", {"delta": (15.0, 240.0), "K_rb": (30.0, 3.0e4), "a": (1.0, 1.0e5)},
                   {"delta": _PAPER.delta, "K_rb": _PAPER.K_rb, "a": _PAPER.a}, _smc,
                   "the paper's SMC law (tanh(a S)) with tuned delta, K_rb, a"),
    "bl-smc": Tunable("bl-smc", {"delta": (15.0, 240.0), "K_rb": (30.0, 3.0e4), "phi": (1.0e-5, 10.0)},
                      {"delta": _PAPER.delta, "K_rb": _PAPER.K_rb, "phi": 1.0 / _PAPER.a}, _bl_smc,
                      "the boundary-layer SMC (sat(S / phi)) with tuned delta, K_rb, phi"),
    "pid": Tunable("pid", {"k_p": (5.0, 500.0), "k_d": (0.05, 50.0), "k_i": (0.1, 1.0e4), "k_v": (0.01, 10.0)},
                   {"k_p": 100.0, "k_d": 1.0, "k_i": 100.0, "k_v": 1.4}, _pid,
                   "PID + master-velocity feedforward with tuned k_p, k_d, k_i, k_v"),
}


class EpisodeFailed(RuntimeError):
    """An episode of the tuning left the physical range (the simulation raised FloatingPointError)."""


def running_means(tunable: Tunable, gains: dict[str, float], episodes: int, seconds: float,
                  seed_base: int = TUNE_SEED_BASE, block: int = BLOCK) -> Iterator[tuple[int, float]]:
    """After each block of episodes: (episodes done, mean per-step reward over them). Raises EpisodeFailed."""
    if episodes < 1 or block < 1:
        raise ValueError(f"episodes and block must be >= 1, got {episodes}, {block}")
    env_kwargs, policy = tunable.build(gains)
    total, done, steps = 0.0, 0, 0

    def add(rewards: np.ndarray, info: dict[str, Any]) -> None:
        nonlocal total
        total += float(rewards.sum())

    while done < episodes:
        n = min(block, episodes - done)
        venv = PneumaticTeleopVectorEnv(num_envs=n, episode_seconds=seconds,
                                        **{**training_env_kwargs(), **env_kwargs})
        try:
            steps += n * rollout_batch(venv, policy, [seed_base + done + k for k in range(n)], add)
        except FloatingPointError as exc:
            raise EpisodeFailed(f"an episode of seeds {seed_base + done}..{seed_base + done + n - 1} left the "
                                f"physical range with {gains}: {exc}") from exc
        finally:
            venv.close()
        done += n
        yield done, total / steps


def objective(tunable: Tunable, gains: dict[str, float], episodes: int = EPISODES, seconds: float = SECONDS,
              seed_base: int = TUNE_SEED_BASE, block: int = BLOCK) -> float:
    """Mean reward per step of ``tunable`` with ``gains`` over the tuning episodes (-inf if an episode fails)."""
    means = [-math.inf]
    try:
        means += [m for _, m in running_means(tunable, gains, episodes, seconds, seed_base, block)]
    except EpisodeFailed:
        return -math.inf
    return means[-1]


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as exc:  # an optional extra
        raise SystemExit("baselines.tune needs Optuna: pip install -e '.[tune]' (or pip install optuna)") from exc
    return optuna


def storage_url(name: str, storage: str | None = None, folder: Path = DEFAULT_OUT) -> str:
    """``storage``, or the SQLite file ``<folder>/<name>.db`` (its folder created)."""
    if storage:
        return storage
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{(folder / f'{name}.db').resolve()}"


@dataclass(frozen=True)
class StudySpec:
    """What a study is: checked against a stored study before it is continued."""

    controller: str
    episodes: int
    seconds: float
    seed_base: int
    block: int
    sampler: str

    def attrs(self) -> dict[str, Any]:
        return {"controller": self.controller, "episodes": self.episodes, "seconds": self.seconds,
                "seed_base": self.seed_base, "block": self.block, "sampler": self.sampler}


def _sampler(optuna: Any, kind: str, seed: int) -> Any:
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)  # the gains interact (K_rb with a, phi)
    if kind == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError as exc:
            raise SystemExit("--sampler cmaes needs the cmaes package: pip install -e '.[tune]'") from exc
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    raise ValueError(f"unknown sampler {kind!r}; known: {SAMPLERS}")


def running_median_pruner(optuna: Any, pruning: Pruning) -> Any:
    if not pruning.on:
        return optuna.pruners.NopPruner()
    startup, warmup = pruning.startup, pruning.warmup

    class RunningMedianPruner(optuna.pruners.BasePruner):
        """Prune when the trial's latest running mean is below the median of the complete trials' at that step.

        Optuna's MedianPruner compares a trial's *best* value over its steps, which suits learning curves; a
        running mean over episodes is not monotone (smooth episodes first, the costly step sequences later), so
        its best value would hide a trial that falls behind at the episodes that matter."""

        def prune(self, study: Any, trial: Any) -> bool:
            step = trial.last_step
            if step is None or step < warmup:
                return False
            done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            others = [t.intermediate_values[step] for t in done if step in t.intermediate_values]
            if len(others) < max(1, startup):
                return False
            return bool(trial.intermediate_values[step] < float(np.median(others)))

    return RunningMedianPruner()


def open_study(spec: StudySpec, name: str, url: str, seed: int = 0, pruning: Pruning = Pruning()) -> Any:
    """Create or continue the study ``name`` at ``url``; refuses a stored study of other settings."""
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=name, storage=url, direction="maximize", load_if_exists=True,
                                sampler=_sampler(optuna, spec.sampler, seed),
                                pruner=running_median_pruner(optuna, pruning))
    stored = study.user_attrs.get("spec")
    if stored is None:
        study.set_user_attr("spec", spec.attrs())
        if not study.trials:
            study.enqueue_trial(TUNABLES[spec.controller].start, user_attrs={"stage": "start"})
    elif stored != spec.attrs():
        raise ValueError(f"study {name!r} in {url} was made with {stored}, not {spec.attrs()}: continue it with "
                         "the same settings or give another --name")
    return study


def _trial_objective(spec: StudySpec) -> Callable[[Any], float]:
    optuna = _optuna()
    tunable = TUNABLES[spec.controller]

    def run(trial: Any) -> float:
        gains = {n: trial.suggest_float(n, lo, hi, log=True) for n, (lo, hi) in tunable.bounds.items()}
        value = -math.inf
        try:
            for k, (done, value) in enumerate(running_means(tunable, gains, spec.episodes, spec.seconds,
                                                            spec.seed_base, spec.block)):
                trial.report(value, k)
                if done < spec.episodes and trial.should_prune():
                    raise optuna.TrialPruned(f"running mean {value:.5f} after {done} episodes")
        except EpisodeFailed as exc:  # scored -inf (not a failed trial), so the sampler learns to avoid it
            trial.set_user_attr("failure", str(exc))
            return -math.inf
        return value

    return run


def _count(study: Any) -> int:
    return len([t for t in study.get_trials(deepcopy=False) if t.state.is_finished()])


def _progress(budget: int, log: Callable[[str], None], t0: float) -> Callable[[Any, Any], None]:
    def callback(study: Any, trial: Any) -> None:
        state = trial.state.name.lower()
        value = trial.value if trial.value is not None else (
            trial.intermediate_values[max(trial.intermediate_values)] if trial.intermediate_values else math.nan)
        try:
            best = f"{study.best_value:.5f}"
        except ValueError:
            best = "none yet"
        gains = ", ".join(f"{n}={v:.4g}" for n, v in trial.params.items())
        log(f"{study.study_name} trial {trial.number + 1:3d} ({_count(study)}/{budget}) {state}: {gains} -> "
            f"{value:.5f}; best {best} ({time.perf_counter() - t0:.0f} s)")

    return callback


def optimize(spec: StudySpec, name: str, url: str, budget: int, seed: int = 0, pruning: Pruning = Pruning(),
             log: Callable[[str], None] = print) -> int:
    """Run trials of the study until it holds ``budget`` finished trials; returns how many this call ran."""
    optuna = _optuna()
    study = open_study(spec, name, url, seed, pruning)
    before = _count(study)
    if before >= budget:
        return 0
    t0 = time.perf_counter()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.FAIL)
    study.optimize(_trial_objective(spec), n_trials=budget - before,
                   callbacks=[optuna.study.MaxTrialsCallback(budget, states=states), _progress(budget, log, t0)])
    return _count(study) - before


def _worker(spec: StudySpec, name: str, url: str, budget: int, seed: int, pruning: Pruning, quiet: bool) -> int:
    """One worker process (or Ray task) of a parallel study."""
    import torch

    torch.set_num_threads(1)
    log = (lambda s: None) if quiet else (lambda s: print(f"[worker {seed}] {s}", flush=True))
    return optimize(spec, name, url, budget, seed, pruning, log)


def record(spec: StudySpec, name: str, url: str, budget: int, wall: float) -> dict[str, Any]:
    """The output YAML's record of the study: best gains and every trial."""
    optuna = _optuna()
    study = optuna.load_study(study_name=name, storage=url)
    tunable = TUNABLES[spec.controller]
    trials = sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
    points = []
    for t in trials:
        if not t.state.is_finished():
            continue
        value = t.value if t.value is not None else (
            t.intermediate_values[max(t.intermediate_values)] if t.intermediate_values else None)
        points.append({"trial": t.number, "stage": t.user_attrs.get("stage", spec.sampler),
                       "state": t.state.name.lower(),
                       **{n: float(t.params[n]) for n in tunable.bounds if n in t.params},
                       "objective": None if value is None else float(value),
                       "episodes_run": min(spec.episodes, (t.last_step + 1) * spec.block)
                       if t.last_step is not None else 0})
    complete = [p for p in points if p["state"] == "complete"]
    if not complete:
        raise RuntimeError(f"study {name!r} has no complete trial (all {len(points)} pruned or failed)")
    best = max(complete, key=lambda p: p["objective"])
    start = next((p for p in points if p["stage"] == "start"), None)
    return {
        "controller": tunable.name,
        "description": tunable.description,
        "gains": {n: best[n] for n in tunable.bounds},
        "best_objective": best["objective"],
        "best_trial": best["trial"],
        "start": dict(tunable.start),
        "start_objective": None if start is None else start["objective"],
        "objective": "mean per-step reward, default weights, training mix (mixed preset, plant randomized by "
                     "baselines.suite.TRAINING_SPREADS, nominal controller model)",
        "training_env_kwargs": training_env_kwargs(),
        "episodes": spec.episodes,
        "episode_seconds": spec.seconds,
        "seeds_from": spec.seed_base,
        "block": spec.block,
        "budget": budget,
        "evaluations": len(points),
        "complete": len(complete),
        "pruned": sum(p["state"] == "pruned" for p in points),
        "failed": sum(p["state"] == "fail" for p in points),
        "sampler": spec.sampler,
        "study": name,
        "storage": url,
        "bounds": {n: list(b) for n, b in tunable.bounds.items()},
        "wall_seconds": wall,
        "loadavg_end": list(os.getloadavg()),
        "points": points,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.tune", description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", choices=sorted(TUNABLES), required=True)
    parser.add_argument("--budget", type=int, default=BUDGET, help=f"trials in the study (default {BUDGET})")
    parser.add_argument("--episodes", type=int, default=EPISODES,
                        help=f"training-mix episodes per trial (default {EPISODES})")
    parser.add_argument("--seconds", type=float, default=SECONDS, help=f"episode length [s] (default {SECONDS:g})")
    parser.add_argument("--block", type=int, default=BLOCK,
                        help=f"episodes per vector env, the pruner's step (default {BLOCK})")
    parser.add_argument("--sampler", choices=SAMPLERS, default="tpe")
    parser.add_argument("--search-seed", type=int, default=0, help="the sampler's seed")
    parser.add_argument("--prune", action="store_true",
                        help="stop trials whose running mean falls below the median (off by default: docs/learning.md)")
    parser.add_argument("--prune-startup", type=int, default=PRUNE_STARTUP_TRIALS,
                        help=f"trials before any pruning (default {PRUNE_STARTUP_TRIALS})")
    parser.add_argument("--name", default=None, help="the study's name (default: the controller's)")
    parser.add_argument("--storage", default=None, help="an Optuna storage URL (default sqlite:///runs/tune/NAME.db)")
    parser.add_argument("--workers", type=int, default=1, help="parallel workers on the study (default 1)")
    parser.add_argument("--ray", action="store_true", help="run the workers as Ray tasks (a local Ray instance)")
    parser.add_argument("--ray-address", default=None, help="run the workers on this Ray cluster (ray://host:port)")
    parser.add_argument("--out", type=Path, default=None, help="output YAML (default runs/tune/<name>.yml)")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.budget < 1:
        parser.error(f"--budget must be >= 1, got {args.budget}")
    for flag in ("episodes", "block", "workers"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag} must be >= 1, got {getattr(args, flag)}")
    if args.prune_startup < 0:
        parser.error(f"--prune-startup must be >= 0, got {args.prune_startup}")
    if not (args.seconds > 0 and math.isfinite(args.seconds)):
        parser.error(f"--seconds must be > 0, got {args.seconds}")
    name = args.name or args.controller
    if not name or "/" in name or name.startswith("."):
        parser.error(f"--name must be a plain file name, got {name!r}")
    spec = StudySpec(args.controller, args.episodes, float(args.seconds), TUNE_SEED_BASE, args.block, args.sampler)
    url = storage_url(name, args.storage)
    pruning = Pruning(args.prune, args.prune_startup)
    t0 = time.perf_counter()
    try:
        open_study(spec, name, url, args.search_seed, pruning)  # refuse a mismatch up front
    except ValueError as exc:
        parser.error(str(exc))
    common = (spec, name, url, args.budget)
    extra = (pruning, args.quiet)
    if args.ray or args.ray_address:
        from pneutele_gym.ray_tasks import ray_map

        ray_map(_worker, [(*common, args.search_seed + i, *extra) for i in range(args.workers)],
                address=args.ray_address, working_dir=REPO)
    elif args.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(args.workers) as pool:
            pool.starmap(_worker, [(*common, args.search_seed + i, *extra) for i in range(args.workers)])
    else:
        log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
        optimize(*common, args.search_seed, pruning, log)
    rec = record(spec, name, url, args.budget, time.perf_counter() - t0)
    command = "python -m baselines.tune " + " ".join(shlex.quote(a) for a in (argv if argv is not None
                                                                               else sys.argv[1:]))
    out = args.out or DEFAULT_OUT / f"{name}.yml"
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w") as fh:
        fh.write(f"# {rec['description']}, written by `{command}` (see baselines/tune.py).\n")
        yaml.safe_dump({"gains": rec.pop("gains"), "command": command, **rec}, fh, sort_keys=False)
    start = rec["start_objective"]
    print(f"{args.controller}: best {rec['best_objective']:.5f} (start "
          f"{'n/a' if start is None else f'{start:.5f}'}) in {rec['evaluations']} trials ({rec['complete']} complete, "
          f"{rec['pruned']} pruned, {rec['failed']} failed), {rec['wall_seconds']:.0f} s -> {out}; study {url}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
