"""Hyperparameters in rl-zoo3's YAML format: one file per algorithm, rl-zoo3's entry plus the project's section.

``agents/hyperparams/<algo>.yml`` holds rl-zoo3's entry ``PneumaticTeleop-v0`` (rl-zoo3's keys only, so that
``python -m rl_zoo3.train --algo <algo> --env PneumaticTeleop-v0 --gym-packages pneutele_gym --conf-file
agents/hyperparams/<algo>.yml`` reads it) and a section ``pneutele`` that maps a key
``PneumaticTeleop-v0/<scenario>/<action_mode>`` to the project's own settings of that run, on top of rl-zoo3's
entry (the project entry's keys replace the entry's; ``env_kwargs`` adds to it; rl-zoo3's ``scenario`` and
``action_mode`` in ``env_kwargs`` give way to the key's). A file without that section (``--hyperparams-dir``) may
map the keys directly, as before. The keys rl-zoo3 uses keep their meaning:

=================  ============================================================================================
``n_timesteps``    training budget (environment steps over all sub-environments)
``policy``         SB3 policy name (``MlpPolicy``)
``n_envs``         number of sub-environments (copies of the training vector environment)
``vec_env``        ``native`` (default: the compiled vector env, ``SB3VecEnv``) or ``dummy`` (SB3's
                   ``DummyVecEnv`` of single environments; same trajectories, slower), see :mod:`agents.envs`
``reward_log_scale`` (ours, default none) train on -log(1 - r / scale) instead of the reward r
                   (:class:`agents.envs.VecLogReward`; evaluation keeps the environment's reward)
``normalize``      ``true``/``false`` or a mapping of ``VecNormalize`` options (``norm_obs``, ``norm_reward``,
                   ``clip_obs``, ...); its ``gamma`` defaults to the algorithm's
``env_kwargs``     keyword arguments of ``gym.make("PneumaticTeleop-v0", ...)`` (scenario and action mode come
                   from the key)
``policy_kwargs``  SB3 policy keyword arguments: rl-zoo3's ``"dict(...)"`` string or a mapping; ``activation_fn`` is
                   ``nn.Tanh`` in the string, a name (``tanh``, ``relu``, ``elu``) in a mapping
``noise_type``     ``normal`` or ``ornstein-uhlenbeck`` action noise (off-policy algorithms), with ``noise_std``
everything else    keyword arguments of the algorithm's constructor; ``lin_<x>`` is a linear schedule from x to 0
=================  ============================================================================================

Two keys are ours: ``zero_init`` (default false) zeroes the last layer of the policy's action head after
construction (:func:`agents.residual.zero_init_policy`), so that a residual policy starts exactly at its base
controller; ``base`` (default ``paper-smc``) names that base, the SMC the residual adds to: ``paper-smc`` (the
paper's gains), ``tuned-smc`` or ``bl-smc`` (the tuned gains of ``pneutele_gym/control/tuned/smc_gains.yml``
and ``bl_smc_gains.yml``, see :mod:`pneutele_gym.control.bases`); it becomes ``env_kwargs["gains"]`` (so it must not be
given together with ``env_kwargs: {gains: ...}``).

``--hyperparams`` overrides merge into the entry: a mapping given for a key whose entry is a mapping (``env_kwargs``,
``policy_kwargs``, ``normalize``) updates that mapping key by key (``policy_kwargs={net_arch: [32, 32]}`` keeps the
entry's ``log_std_init``); any other value replaces the entry's.

rl-zoo3 writes ``policy_kwargs`` as a Python string (``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``) that it
``eval``-s; this module reads it with :func:`parse_kwargs_string`, which accepts literals and ``nn.<Module>`` names
only: nothing read from a file is ever evaluated. rl-zoo3's ``callback``, ``env_wrapper`` and similar keys
(:data:`ZOO_ONLY_KEYS`) are rl-zoo3's alone; ``agents.train`` builds its environment and zero-initializes itself.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pneutele_gym.outputs import RUNS

ENV_ID = "PneumaticTeleop-v0"
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3")
_OURS = {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "policy_kwargs", "zero_init", "noise_type",
         "noise_std", "base", "vec_env", "reward_log_scale"}
DEFAULT_BASE = "paper-smc"


def linear_schedule(initial: float) -> Any:
    """rl-zoo3's ``lin_<x>``: a value that falls linearly from ``initial`` to 0 over training, as stable-baselines3's
    own schedule object (``stable_baselines3.common.utils.LinearSchedule(initial, 0, 1)``, or ``get_linear_fn``
    on SB3 releases before that class), so that a saved model (which pickles its schedules) loads wherever SB3 is
    installed, without this repository on ``sys.path``.

    SB3 calls schedules with ``progress_remaining``, 1 at the start of training and 0 at the end; with
    ``reset_num_timesteps=False`` (resuming) the progress continues from where the checkpoint stopped.
    """
    try:
        from stable_baselines3.common.utils import LinearSchedule as SB3LinearSchedule
    except ImportError:  # SB3 < 2.6: the function form (its closure pickles by value, as SB3's own code)
        from stable_baselines3.common.utils import get_linear_fn

        return get_linear_fn(float(initial), 0.0, 1.0)
    return SB3LinearSchedule(float(initial), 0.0, 1.0)


class LinearSchedule:
    """The schedule of checkpoints written before :func:`linear_schedule` (kept so that ``--resume`` still
    unpickles them; new runs never pickle it: a model holding it loads only where ``agents`` is importable)."""

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial

    def __repr__(self) -> str:
        return f"lin_{self.initial:g}"


def config_key(scenario: str, action_mode: str) -> str:
    """The YAML key of a scenario and action mode: ``PneumaticTeleop-v0/<scenario>/<action_mode>``."""
    return f"{ENV_ID}/{scenario}/{action_mode}"


@dataclass
class RunConfig:
    """The resolved settings of one training run (see the module docstring for each field's meaning)."""

    algo: str
    key: str
    n_timesteps: int
    policy: str = "MlpPolicy"
    n_envs: int = 1
    normalize: dict[str, Any] | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    zero_init: bool = False
    noise_type: str | None = None
    noise_std: float = 0.1
    base: str = DEFAULT_BASE  #: the SMC the residual adds to (see the module docstring)
    vec_env: str = "native"  #: the training vector environment (``native`` or ``dummy``)
    reward_log_scale: float | None = None  #: train on -log(1 - r / scale) (:class:`agents.envs.VecLogReward`)
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)  #: the entry as written (plus overrides), for the record

    @property
    def action_mode(self) -> str:
        return str(self.env_kwargs["action_mode"])

    @property
    def scenario(self) -> str:
        return str(self.env_kwargs["scenario"])


def hyperparams_path(algo: str, directory: Path | None = None) -> Path:
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {ALGOS}")
    return (directory or HYPERPARAMS_DIR) / f"{algo}.yml"


#: a number in exponent notation that YAML 1.1 leaves a string (its floats need a dot and a signed exponent:
#: ``1e-4``, ``2e6``, ``1.5e7``)
_EXPONENT_FLOAT = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")


def parse_override(text: str) -> tuple[str, Any]:
    """``name=value`` with the value read as YAML (``n_timesteps=2000``, ``policy_kwargs={net_arch: [8]}``), a number
    in exponent notation (``1e-4``, ``1.5e7``) as a float."""
    if "=" not in text:
        raise ValueError(f"hyperparameter override must look like name=value, got {text!r}")
    name, value = text.split("=", 1)
    name = name.strip()
    if not name:
        raise ValueError(f"hyperparameter override has no name: {text!r}")
    parsed = yaml.safe_load(value)
    if isinstance(parsed, str) and _EXPONENT_FLOAT.fullmatch(parsed.strip()):
        # PyYAML reads 1e-4 and 1.5e7 as strings; a user means the number
        parsed = float(parsed)
    return name, parsed


def load_config(
    algo: str,
    scenario: str = "mixed",
    action_mode: str = "residual",
    overrides: dict[str, Any] | None = None,
    directory: Path | None = None,
) -> RunConfig:
    """The settings of ``algo`` for ``scenario`` and ``action_mode``, with ``overrides`` applied on top.

    Raises ``KeyError`` naming the keys present if the file has no entry for this configuration.
    """
    path = hyperparams_path(algo, directory)
    with path.open() as fh:
        table = yaml.safe_load(fh) or {}
    if not isinstance(table, dict):
        raise ValueError(f"{path} must hold a mapping of entries, got {type(table).__name__}")
    key = config_key(scenario, action_mode)
    if PROJECT_SECTION in table:  # rl-zoo3's entry (keyed by the env id) under the project's own entries
        project = table[PROJECT_SECTION] or {}
        if key not in project:
            raise KeyError(f"{path} has no entry {key!r} in its {PROJECT_SECTION!r} section; entries: "
                           f"{sorted(project)}")
        zoo = normalize_entry(dict(table.get(ENV_ID) or {}), f"{path}: {ENV_ID}")
        zoo_env = {k: v for k, v in (zoo.get("env_kwargs") or {}).items() if k not in ("scenario", "action_mode")}
        zoo = {k: v for k, v in zoo.items() if k not in ZOO_ONLY_KEYS} | ({"env_kwargs": zoo_env} if zoo_env else {})
        own = normalize_entry(dict(project[key] or {}), f"{path}: {key}")
        # the project's entry replaces the keys it gives (a policy_kwargs of its own is the whole mapping), except
        # env_kwargs, which adds to rl-zoo3's
        env = {**(zoo.get("env_kwargs") or {}), **(own.get("env_kwargs") or {})}
        entry = {**zoo, **own} | ({"env_kwargs": env} if env else {})
    else:  # a file in the layout of one entry per configuration (--hyperparams-dir)
        if key not in table:
            known = sorted(k for k in table if not str(k).startswith("."))
            raise KeyError(f"{path} has no entry {key!r}; entries: {known}")
        entry = normalize_entry(dict(table[key]), f"{path}: {key}")
    entry = merge_overrides(entry, overrides or {})
    return resolve(algo, key, entry, scenario, action_mode)


#: The top-level section of a hyperparameter file that holds the project's own entries (rl-zoo3 reads only the
#: entry named by the environment id).
PROJECT_SECTION = "pneutele"
#: Keys of the rl-zoo3 entry that only rl-zoo3 uses (how it builds the environment); agents.train builds its own.
ZOO_ONLY_KEYS = ("env_wrapper", "vec_env_wrapper", "callback", "frame_stack", "monitor_kwargs")


def normalize_entry(entry: dict[str, Any], where: str) -> dict[str, Any]:
    """``entry`` with rl-zoo3's string form of ``policy_kwargs`` (``"dict(net_arch=[64, 64],
    activation_fn=nn.Tanh)"``) read into a mapping, safely (:func:`parse_kwargs_string`: literals and
    ``nn.<Name>`` only, nothing evaluated)."""
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = parse_kwargs_string(entry["policy_kwargs"], f"{where}: policy_kwargs")
    return entry


def parse_kwargs_string(text: str, where: str = "policy_kwargs") -> dict[str, Any]:
    """rl-zoo3's ``"dict(key=value, ...)"`` (or ``"{'key': value}"``) as a mapping, read without evaluating it.

    Values may be literals (numbers, strings, booleans, None, lists, tuples, dicts of literals) or a torch module
    name ``nn.Tanh`` / ``th.nn.ReLU`` / ``torch.nn.ELU``, which becomes the lower-case name (``"tanh"``) that
    :func:`build_policy_kwargs` maps back to the class; anything else (calls, names, arithmetic) raises
    ``ValueError``.
    """
    import ast

    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ValueError(f"{where}: not a dict(...) expression: {text!r} ({exc.msg})") from None

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Attribute):
            base = node.value
            names = []
            while isinstance(base, ast.Attribute):
                names.append(base.attr)
                base = base.value
            if isinstance(base, ast.Name):
                names.append(base.id)
            if ".".join(reversed(names)) in ("nn", "th.nn", "torch.nn"):
                return node.attr.lower()
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            return {kw.arg: value(kw.value) for kw in node.keywords if kw.arg is not None}
        if isinstance(node, (ast.List, ast.Tuple)):
            return [value(v) for v in node.elts]
        if isinstance(node, ast.Dict):
            return {value(k): value(v) for k, v in zip(node.keys, node.values, strict=True) if k is not None}
        try:
            return ast.literal_eval(node)
        except ValueError:
            raise ValueError(f"{where}: only literals and nn.<Module> names are read, not "
                             f"{ast.unparse(node)!r} (in {text!r})") from None

    out = value(tree)
    if not isinstance(out, dict):
        raise ValueError(f"{where}: expected dict(...) or a mapping, got {text!r}")
    return out


def merge_overrides(entry: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``entry`` with ``overrides`` applied: mappings merge into mappings key by key (recursively), anything else
    replaces. Neither argument is modified."""
    out = copy.deepcopy(entry)
    for k, v in overrides.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def resolve(algo: str, key: str, entry: dict[str, Any], scenario: str, action_mode: str) -> RunConfig:
    """Split a YAML entry into a :class:`RunConfig` (validating the keys that are ours)."""
    if "n_timesteps" not in entry:
        raise ValueError(f"entry {key!r} needs n_timesteps")
    n_timesteps = int(float(entry["n_timesteps"]))
    if n_timesteps < 1:
        raise ValueError(f"n_timesteps must be >= 1, got {entry['n_timesteps']!r}")
    n_envs = int(entry.get("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
    env_kwargs = dict(entry.get("env_kwargs") or {})
    for name in ("scenario", "action_mode"):
        if name in env_kwargs:
            raise ValueError(f"entry {key!r}: env_kwargs must not set {name!r}, the key does")
    env_kwargs["scenario"] = scenario
    env_kwargs["action_mode"] = action_mode
    base = str(entry.get("base", DEFAULT_BASE))
    if base != DEFAULT_BASE:
        if "gains" in env_kwargs:
            raise ValueError(f"entry {key!r}: give either base ({base!r}) or env_kwargs gains, not both")
        from pneutele_gym.control.bases import base_gains  # the tuned gains ship with the control laws

        env_kwargs["gains"] = base_gains(base).to_dict()
    normalize = entry.get("normalize", False)
    if normalize is True:
        normalize = {}
    elif normalize is False or normalize is None:
        normalize = None
    elif not isinstance(normalize, dict):
        raise ValueError(f"normalize must be true, false or a mapping, got {normalize!r}")
    vec_env = str(entry.get("vec_env", "native"))
    if vec_env not in ("native", "dummy"):
        raise ValueError(f"vec_env must be 'native' or 'dummy', got {vec_env!r}")
    noise_type = entry.get("noise_type")
    if noise_type not in (None, "normal", "ornstein-uhlenbeck"):
        raise ValueError(f"noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")
    policy_kwargs = dict(entry.get("policy_kwargs") or {})
    if "net_arch" in policy_kwargs:
        check_net_arch(policy_kwargs["net_arch"])
    algo_kwargs = {k: _schedule(v) for k, v in entry.items() if k not in _OURS}
    return RunConfig(
        algo=algo,
        key=key,
        n_timesteps=n_timesteps,
        policy=str(entry.get("policy", "MlpPolicy")),
        n_envs=n_envs,
        normalize=normalize,
        env_kwargs=env_kwargs,
        policy_kwargs=policy_kwargs,
        zero_init=bool(entry.get("zero_init", False)),
        noise_type=noise_type,
        noise_std=float(entry.get("noise_std", 0.1)),
        base=base,
        vec_env=vec_env,
        reward_log_scale=None if entry.get("reward_log_scale") is None else float(entry["reward_log_scale"]),
        algo_kwargs=algo_kwargs,
        raw=entry,
    )


def check_net_arch(net_arch: Any) -> None:
    """``policy_kwargs.net_arch``: a list of layer widths (integers >= 1), or a mapping of such lists (``pi``,
    ``vf``, ``qf``); anything else raises ``ValueError`` naming it (torch would fail later, or build nothing)."""

    def widths(value: Any, where: str) -> None:
        if not isinstance(value, list) or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1
                                                  for w in value):
            raise ValueError(f"policy_kwargs.{where} must be a list of layer widths (integers >= 1), got {value!r}")

    if isinstance(net_arch, dict):
        unknown = set(net_arch) - {"pi", "vf", "qf"}
        if unknown:
            raise ValueError(f"policy_kwargs.net_arch: unknown key(s) {sorted(unknown)}; known: pi, vf, qf")
        for k, v in net_arch.items():
            widths(v, f"net_arch.{k}")
    else:
        widths(net_arch, "net_arch")


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            initial = float(value[4:])
        except ValueError:
            raise ValueError(f"a linear schedule is lin_<number>, got {value!r}") from None
        if not math.isfinite(initial):
            raise ValueError(f"a linear schedule starts at a finite number, got {value!r}")
        return linear_schedule(initial)
    return value


def build_policy_kwargs(policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """SB3 policy keyword arguments from their YAML form (activation function names become torch classes)."""
    import torch.nn as nn

    out = dict(policy_kwargs)
    act = out.get("activation_fn")
    if isinstance(act, str):
        table = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "gelu": nn.GELU}
        if act.lower() not in table:
            raise ValueError(f"unknown activation_fn {act!r}; known: {sorted(table)}")
        out["activation_fn"] = table[act.lower()]
    return out


# ----------------------------------------------------------------------------------------------------------------
# A training run as data
# ----------------------------------------------------------------------------------------------------------------

#: The stability-while-learning defaults (:class:`agents.callbacks.LyapunovCallback`).
DEFAULT_LYAPUNOV_SCENARIO = "paper-step"
DEFAULT_LYAPUNOV_SECONDS = 300.0  #: longest simulated horizon of one evaluation [s]
DEFAULT_LYAPUNOV_MAX_SECONDS = 20.0  #: wall-clock budget of one evaluation [s]


class TrainSpecError(ValueError):
    """A :class:`TrainSpec` field with a bad value (the message names the field, ``field`` holds its name)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class Budget:
    """How much a run trains, and on what: ``n_timesteps`` environment steps over ``n_envs`` copies of the
    native (``vec_env="native"``) or SB3's ``DummyVecEnv`` (``"dummy"``) training vector environment."""

    n_timesteps: int
    n_envs: int
    vec_env: str


def resolve_entry(algo: str, key: str, entry: dict[str, Any], scenario: str, action_mode: str) -> RunConfig:
    """:func:`resolve`, also for the form a run records: a ``base`` together with ``env_kwargs.gains`` means
    the gains that base had when the run started (a run resumed later keeps them, whatever the tuned files
    say today); a hyperparameter file must give one of the two (:func:`load_config` refuses both)."""
    base = entry.get("base")
    if base is None or base == DEFAULT_BASE or "gains" not in (entry.get("env_kwargs") or {}):
        return resolve(algo, key, entry, scenario, action_mode)
    cfg = resolve(algo, key, {k: v for k, v in entry.items() if k != "base"}, scenario, action_mode)
    cfg.base = str(base)
    cfg.raw = entry
    return cfg


@dataclass(frozen=True)
class TrainSpec:
    """Everything one ``python -m agents.train`` invocation decides, validated once: a frozen record.

    The problem and its settings (what ``config.yml`` records):

    * ``algo``: ``ppo``, ``sac`` or ``td3``; ``scenario``, ``action_mode``: the YAML key
      ``PneumaticTeleop-v0/<scenario>/<action_mode>``;
    * ``hyperparams``: the resolved entry of ``agents/hyperparams/<algo>.yml`` with the overrides applied (the
      module docstring lists its keys; ``base`` is the SMC under the residual, ``env_kwargs`` the options of
      ``gym.make``); read as :attr:`base`, :attr:`env_kwargs` (the ``gym.make`` keyword arguments, a plain
      mapping), :attr:`budget` and :attr:`config` (the :class:`RunConfig` the trainer uses);
    * ``seeds``: the training seeds (>= 0), trained in turn (one run folder each).

    Where it goes: ``log_folder`` (default ``runs``; the run folder is
    ``<log_folder>/<algo>/<scenario>-<mode>[-<base>][-finetuned]/seed<k>``, or the next free ``seed<k>-2``, ...),
    or ``run_dir`` (one seed only); ``overwrite`` replaces a run there instead. How it starts: ``init_from``
    (a run folder's safe files, fine-tuning) or ``resume`` (a checkpoint of this run, unpickled: ``trusted``
    must say the files are yours). What it watches: checkpoints every ``save_every`` steps, validation every
    ``eval_every`` steps (0: off) on ``eval_episodes`` episodes of ``eval_seconds``, lambda_1 every
    ``lyapunov_every`` steps (0: off) on ``lyapunov_scenario`` within ``lyapunov_seconds`` simulated and
    ``lyapunov_max_seconds`` wall seconds. How it reports: ``progress_bar``, ``tensorboard``, ``verbose``;
    ``command`` is the command line recorded in ``config.yml``.

    Build it with :meth:`from_hyperparams` (the YAML file and overrides), :meth:`resuming` (a checkpoint),
    :meth:`from_dict` / :meth:`from_yaml` (a spec written by :meth:`to_dict` / :meth:`to_yaml`), and change it
    with :meth:`replace` or :meth:`with_hyperparams`. A bad value raises :class:`TrainSpecError` naming the
    field; a bad hyperparameter the ``ValueError`` of :func:`resolve` naming the key.
    """

    algo: str
    hyperparams: dict[str, Any]
    scenario: str = "mixed"
    action_mode: str = "residual"
    seeds: tuple[int, ...] = (0,)
    log_folder: Path = RUNS
    run_dir: Path | None = None
    overwrite: bool = False
    init_from: Path | None = None
    resume: Path | None = None
    trusted: bool = False
    save_every: int = 50_000
    eval_every: int = 0
    eval_episodes: int = 4
    eval_seconds: float = 4.0
    lyapunov_every: int = 0
    lyapunov_scenario: str = DEFAULT_LYAPUNOV_SCENARIO
    lyapunov_seconds: float = DEFAULT_LYAPUNOV_SECONDS
    lyapunov_max_seconds: float = DEFAULT_LYAPUNOV_MAX_SECONDS
    progress_bar: bool = True
    tensorboard: bool = True
    verbose: int = 0
    command: str | None = None
    _config: RunConfig = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("log_folder", "run_dir", "init_from", "resume"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, Path(value))
        if isinstance(self.seeds, int | str) or not self.seeds:
            raise TrainSpecError(f"TrainSpec.seeds must be a non-empty sequence of seeds, got {self.seeds!r}",
                                 "seeds")
        object.__setattr__(self, "seeds", tuple(self.seeds))
        object.__setattr__(self, "hyperparams", copy.deepcopy(dict(self.hyperparams)))
        self._check()
        object.__setattr__(self, "_config", resolve_entry(self.algo, self.key, copy.deepcopy(self.hyperparams),
                                                          self.scenario, self.action_mode))

    def _check(self) -> None:
        from pneutele_gym.scenarios.presets import PRESETS

        def bad(name: str, why: str) -> TrainSpecError:
            return TrainSpecError(f"TrainSpec.{name} {why}, got {getattr(self, name)!r}", name)

        if self.algo not in ALGOS:
            raise bad("algo", f"must be one of {ALGOS}")
        if self.action_mode not in ("residual", "direct"):
            raise bad("action_mode", "must be 'residual' or 'direct'")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise bad("seeds", "must be integers >= 0")
        if self.run_dir is not None and len(self.seeds) > 1:
            raise bad("run_dir", f"takes a single seed (seeds {list(self.seeds)})")
        if self.resume is not None and self.init_from is not None:
            raise bad("init_from", "starts a fresh run; it cannot be combined with resume")
        for name, low in (("save_every", 1), ("eval_every", 0), ("eval_episodes", 1), ("lyapunov_every", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise bad(name, f"must be an integer >= {low}")
        for name in ("eval_seconds", "lyapunov_seconds", "lyapunov_max_seconds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value)
                                                                                     and value > 0):
                raise bad(name, "must be a finite number > 0")
        if self.lyapunov_scenario not in PRESETS:
            raise bad("lyapunov_scenario", f"must be one of {sorted(PRESETS)}")

    # ------------------------------------------------------------------------------------------ read as
    @property
    def key(self) -> str:
        """The YAML key ``PneumaticTeleop-v0/<scenario>/<action_mode>``."""
        return config_key(self.scenario, self.action_mode)

    @property
    def config(self) -> RunConfig:
        """The resolved settings the trainer uses (a fresh copy: changing it changes no spec)."""
        return copy.deepcopy(self._config)

    @property
    def base(self) -> str:
        """The SMC under the residual: ``paper-smc``, ``tuned-smc`` or ``bl-smc``."""
        return self._config.base

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``gym.make("PneumaticTeleop-v0", ...)`` (the base's gains among them)."""
        return copy.deepcopy(self._config.env_kwargs)

    @property
    def budget(self) -> Budget:
        return Budget(self._config.n_timesteps, self._config.n_envs, self._config.vec_env)

    # ------------------------------------------------------------------------------------------ built from
    @classmethod
    def from_hyperparams(cls, algo: str = "ppo", scenario: str = "mixed", action_mode: str = "residual",
                         overrides: dict[str, Any] | None = None, directory: Path | None = None,
                         **options: Any) -> TrainSpec:
        """The spec of ``agents/hyperparams/<algo>.yml`` (or ``directory``'s) for ``scenario`` and
        ``action_mode`` with ``overrides`` merged in (:func:`load_config`), and the other fields from
        ``options``."""
        cfg = load_config(algo, scenario, action_mode, overrides, directory)
        return cls(algo=algo, hyperparams=cfg.raw, scenario=scenario, action_mode=action_mode, **options)

    @classmethod
    def resuming(cls, checkpoint: Path, n_timesteps: int | None = None, **options: Any) -> TrainSpec:
        """The spec that continues the run of ``checkpoint`` (``<run>/checkpoints/<algo>_<n>_steps.zip``) with
        the settings of its ``config.yml``, its seed, and ``n_timesteps`` in total if given (a larger budget)."""
        from agents.policy import read_run_config
        from pneutele_gym.runs import RunFolder

        run, _, _ = RunFolder.of_checkpoint(checkpoint)
        record = read_run_config(run.path)
        if not record:
            raise FileNotFoundError(f"{run.path} has no {run.config.name}")
        hyperparams = recorded_hyperparams(record)
        if n_timesteps is not None:
            hyperparams["n_timesteps"] = n_timesteps
        env = record["env_kwargs"]
        return cls(algo=record["algo"], hyperparams=hyperparams, scenario=env["scenario"],
                   action_mode=env["action_mode"], seeds=(int(record["seed"]),), resume=Path(checkpoint),
                   **options)

    def replace(self, **changes: Any) -> TrainSpec:
        """A copy with ``changes`` (validated as a new spec)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise TrainSpecError(f"TrainSpec has no field {unknown[0]!r}; fields: {sorted(fields)}", unknown[0])
        return TrainSpec(**{**fields, **changes})

    def with_hyperparams(self, overrides: dict[str, Any]) -> TrainSpec:
        """A copy with ``overrides`` merged into the hyperparameters (:func:`merge_overrides`)."""
        return self.replace(hyperparams=merge_overrides(self.hyperparams, overrides))

    def for_seed(self, seed: int) -> TrainSpec:
        """The spec of one of its runs."""
        return self.replace(seeds=(seed,))

    # ------------------------------------------------------------------------------------------ as data
    def to_dict(self) -> dict[str, Any]:
        """The spec as plain YAML data (paths as strings, seeds as a list); :meth:`from_dict` reads it back."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if not f.init:
                continue
            value = getattr(self, f.name)
            if isinstance(value, Path):
                value = str(value)
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = copy.deepcopy(value)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainSpec:
        """A spec from :meth:`to_dict`'s form; an unknown field raises :class:`TrainSpecError` naming it."""
        known = {f.name for f in dataclasses.fields(cls) if f.init}
        unknown = sorted(set(data) - known)
        if unknown:
            raise TrainSpecError(f"TrainSpec has no field {unknown[0]!r}; fields: {sorted(known)}", unknown[0])
        for name in ("algo", "hyperparams"):
            if name not in data:
                raise TrainSpecError(f"TrainSpec.{name} is required", name)
        return cls(**dict(data))

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str) -> TrainSpec:
        data = yaml.safe_load(text)
        if not isinstance(data, Mapping):
            raise TrainSpecError(f"a TrainSpec in YAML is a mapping of its fields, got {type(data).__name__}")
        return cls.from_dict(data)


def recorded_hyperparams(record: Mapping[str, Any]) -> dict[str, Any]:
    """The hyperparameters of a run's ``config.yml`` record, its base's gains as the run started with them
    (the form :func:`resolve_entry` reads; today's tuned files do not change a resumed run)."""
    env_kwargs = record["env_kwargs"]
    hyperparams = dict(record["hyperparams"])
    base = hyperparams.pop("base", None)
    if base is not None and "gains" in env_kwargs:
        hyperparams["env_kwargs"] = {**(hyperparams.get("env_kwargs") or {}), "gains": env_kwargs["gains"]}
    if base is not None:
        hyperparams["base"] = base
    return hyperparams
