"""The benchmark: every policy on the fixed held-out suite, tables (Markdown, CSV) and plots (PNG).

    python -m baselines.benchmark                              # the full benchmark, into runs/benchmark/
    python -m baselines.benchmark --suite tiny --seeds 1       # seconds: the tests' version
    python -m baselines.benchmark --policy smc --policy pid    # a subset
    python -m baselines.benchmark --model mine=runs/ppo/mixed-residual/seed0   # add your own model(s)
    python -m baselines.benchmark --out docs/benchmark --figures docs/figures   # regenerate docs/results.md's
    python -m baselines.benchmark --ray                        # every (scenario, member) a task on local Ray
    python -m baselines.benchmark --ray-address ray://head:10001               # ... on a Ray cluster

Policies (``--policy``, default all that exist):

* ``smc``: the paper's SMC with the paper's gains (:class:`pneutele_gym.control.SMCPolicy`), direct mode: the
  reference.
* ``smc-tuned``: the same law with the gains tuned by :mod:`baselines.tune`
  (``pneutele_gym/control/tuned/smc_gains.yml``, :mod:`pneutele_gym.control.bases`).
* ``bl-smc``: the boundary-layer SMC, sat(S / phi), tuned alike (``pneutele_gym/control/tuned/bl_smc_gains.yml``).
* ``pid``: PID + velocity feedforward (:mod:`pneutele_gym.control.pid`) with the gains tuned alike
  (``pneutele_gym/control/tuned/pid_gains.yml``), direct mode.
* ``ppo-residual``: the shipped residual PPO policies, ``agents/trained/ppo-residual-mixed/seed*/``, in the
  residual mode and scale they were trained with.
* ``ppo-direct``: the shipped pure PPO policies (no SMC underneath), ``agents/trained/ppo-direct-mixed/seed*/``.
* ``flagship``: the best learned controller, ``agents/trained/flagship/seed*/`` (a residual PPO on the tuned SMC,
  see agents/trained/flagship/README.md).
* ``sac``, ``td3``: residual SAC and TD3 on the tuned SMC, trained on the flagship's problem (training mix,
  randomized plant, log-compressed reward) for a smaller budget, ``agents/trained/sac-residual-mixed/seed*/`` and
  ``agents/trained/td3-residual-mixed/seed*/`` (their README.md; docs/learning.md compares them with the flagship).

Every policy runs one deterministic episode per (member, scenario, evaluation seed); a learned policy's members
are its training seeds, so its spread covers training seeds and evaluation seeds. The metrics are those of
:mod:`pneutele_gym.envs.metrics`, plus the largest Lyapunov exponent of the closed loop,
``pneutele_gym.stability.closed_loop_spectrum(env, policy, ...).exponents[0]`` [1/s] with its 95 % interval and
verdict (a sequential run from the episode's reset: until the verdict is decided at 0.05 1/s, at most
:data:`LYAPUNOV_SETTINGS`' horizon and wall-time budget, which may outlast the episode), and beside it the
renormalised twin's estimate (:func:`pneutele_gym.stability.twin_divergence`) over the horizon the spectrum used,
computed on the first evaluation seed of each (member, scenario) (``--lyapunov-seeds`` for more,
``--no-lyapunov`` to skip).

Learned policies are read by :func:`pneutele_gym.policies.load_policy` (weights, observation statistics and
config.yml; nothing in the files is executed).

Outputs (``--out``, default ``runs/benchmark``): ``episodes.csv`` (one row per episode), ``summary.csv`` (mean,
standard deviation and count per policy and scenario), ``summary.md`` (the table of docs/results.md),
``spectra.json`` (every Lyapunov result in full: exponents, standard errors, intervals, verdicts, twins),
``score.md`` and ``score.csv`` (:mod:`baselines.score`: per scenario every policy's mean reward with its 95 %
interval, ratios to the paper's and the best tuned classical baseline, rank, and the suite score; skipped with
``--no-score``, recomputed from ``episodes.csv`` alone by ``python -m baselines.score``);
``--figures`` (default ``<out>/figures``): ``benchmark-<scenario>.png``, one typical episode (the first seed) of
every policy: master and slave positions, tracking error, contact force, valve command (full and a zoom), and
the score's ``pareto-<scenario>.png`` and ``pareto.png`` (RMS error against chattering, one point per member).

``--ray`` (a local Ray instance, ``--ray-cpus`` CPUs) or ``--ray-address`` (a cluster) runs every (scenario,
policy member) as a Ray task (:func:`pneutele_gym.ray_tasks.ray_map`); each task runs :func:`run` on its share,
and the results are put back in the serial order, so the tables are those of the serial run
(tests/baselines/test_parallel.py) except where a spectrum's wall-time budget (``max_seconds``) cut it, which
depends on the machine's speed in either case.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines import score
from baselines.suite import BenchScenario, suite
from pneutele_gym import ENV_ID
from pneutele_gym.control import PIDPolicy, Policy, SMCPolicy, base_gains
from pneutele_gym.envs.metrics import EVAL_SEED_BASE, METRICS, Trace, episode_metrics
from pneutele_gym.envs.rollout import rollout
from pneutele_gym.policies import LoadedPolicy, load_policy
from pneutele_gym.ray_tasks import RayTarget
from pneutele_gym.runs import RunFolder

REPO = Path(__file__).resolve().parents[1]
TRAINED = REPO / "agents" / "trained"
LEARNED = {"ppo-residual": "ppo-residual-mixed", "ppo-direct": "ppo-direct-mixed", "flagship": "flagship",
           "sac": "sac-residual-mixed", "td3": "td3-residual-mixed"}
POLICY_ORDER = ("smc", "smc-tuned", "bl-smc", "pid", "ppo-residual", "ppo-direct", "flagship", "sac", "td3")
#: Tuned SMC baselines: policy name -> the named base whose gains the environment's SMC uses.
TUNED_SMC = {"smc-tuned": "tuned-smc", "bl-smc": "bl-smc"}
LYAP = "lyapunov_max"
LYAP_LO = "lyapunov_ci_low"
LYAP_HI = "lyapunov_ci_high"
LYAP_TWIN = "lyapunov_twin"
LYAP_COLUMNS = (LYAP, LYAP_LO, LYAP_HI, LYAP_TWIN)
COLUMNS = (*(m[0] for m in METRICS), *LYAP_COLUMNS)
UNITS = {**{m[0]: m[1] for m in METRICS}, **{c: "1/s" for c in LYAP_COLUMNS}}
#: Keyword options of ``closed_loop_spectrum`` per suite (``seed`` is the episode's): the three largest
#: exponents, the evaluator's default steps and resolution; ``t_final`` the longest horizon [s] (the run stops
#: earlier once its verdict is decided), ``max_seconds`` its wall-time budget. ``twin``: whether the twin runs.
#: The tiny suite runs a fixed horizon of one episode with no wall-time budget (no wall-clock dependence: its
#: numbers are reproducible, even when the first spectrum of a fresh checkout compiles the evaluator's kernels).
LYAPUNOV_SETTINGS: dict[str, dict[str, Any]] = {
    "held-out": {"k": 3, "t_final": 300.0, "max_seconds": 60.0, "twin": True},
    "tiny": {"k": 1, "sequential": False, "twin": False, "max_seconds": math.inf},
}


#: The full Lyapunov results of the last :func:`run` (one dict per spectrum), written to ``spectra.json``.
SPECTRA: list[dict[str, Any]] = []


@dataclass
class BenchPolicy:
    """A policy of the benchmark: its members (training seeds; one for a fixed controller) and env options."""

    name: str
    members: list[tuple[str, Policy]]
    env_kwargs: dict[str, Any] = field(default_factory=dict)


def learned_members(folder: Path) -> list[tuple[str, Policy]]:
    """Every run under ``folder`` (``folder`` itself, or its sub-folders ``folder/*/``) as (label, policy)."""
    if RunFolder(folder).holds_run():
        return [(folder.name, load_policy(folder))]
    return ([(d.name, load_policy(d)) for d in sorted(folder.iterdir()) if RunFolder(d).holds_run()]
            if folder.is_dir() else [])


def make_policy(name: str, trained: Path = TRAINED) -> BenchPolicy | None:
    """A benchmark policy by name (None if a learned one has no shipped model)."""
    if name == "smc":
        return BenchPolicy("smc", [("paper-gains", SMCPolicy("direct"))], {"action_mode": "direct"})
    if name in TUNED_SMC:
        gains = base_gains(TUNED_SMC[name])
        return BenchPolicy(name, [("tuned", SMCPolicy("direct"))], {"action_mode": "direct", "gains": gains})
    if name == "pid":
        return BenchPolicy("pid", [("tuned", PIDPolicy())], {"action_mode": "direct"})
    if name in LEARNED:
        return from_models(name, learned_members(trained / LEARNED[name]))
    raise ValueError(f"unknown policy {name!r}; known: {POLICY_ORDER} (or --model NAME=PATH)")


def from_models(name: str, members: list[tuple[str, Policy]]) -> BenchPolicy | None:
    """A benchmark policy from loaded models (their env options must agree)."""
    if not members:
        return None
    opts = [m.eval_env_kwargs() for _, m in members if isinstance(m, LoadedPolicy)]
    if any(o != opts[0] for o in opts):
        raise ValueError(f"the models of {name!r} were trained with different env options: {opts}")
    return BenchPolicy(name, members, opts[0] if opts else {})


def largest_lyapunov(env: gym.Env, policy: Policy, seed: int, t_final: float,
                     settings: dict[str, Any]) -> tuple[dict[str, float], str, dict[str, Any]]:
    """The largest Lyapunov exponent [1/s] of ``policy``'s closed loop on ``env`` from the episode reset with
    ``seed``: ``{lyapunov_max, lyapunov_ci_low, lyapunov_ci_high, lyapunov_twin}``, the verdict and the whole
    result as a dict. ``settings`` are :data:`LYAPUNOV_SETTINGS`' (``t_final`` defaults to the episode's
    ``t_final``)."""
    from pneutele_gym.stability import closed_loop_spectrum, twin_divergence

    opts = dict(settings)
    twin = bool(opts.pop("twin", False))
    opts.setdefault("t_final", t_final)
    result = closed_loop_spectrum(env, policy, seed=seed, reset=True, **opts)
    record = result.to_dict()
    ci = np.asarray(result.ci95, dtype=float)[0]
    values = {LYAP: float(np.asarray(result.exponents)[0]), LYAP_LO: float(ci[0]), LYAP_HI: float(ci[1]),
              LYAP_TWIN: math.nan}
    if twin:
        total = float(result.settings["t_final"] - result.settings["t_start"])
        try:
            tw = twin_divergence(env, policy, t_final=total, t_transient=min(10.0, 0.1 * total), seed=seed)
        except ValueError as exc:  # a run too short for 16 renormalisations
            record["twin"] = f"not run: {exc}"
        else:
            values[LYAP_TWIN] = tw.exponent
            record["twin"] = tw.to_dict()
    return values, str(result.verdict), record


def run(
    scenarios: tuple[BenchScenario, ...],
    policies: list[BenchPolicy],
    seeds: list[int],
    lyapunov_seeds: int = 1,
    lyapunov_settings: dict[str, Any] | None = None,
    log: Callable[[str], None] = print,
    lyapunov_members: int | None = None,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Trace]]]:
    """Every (policy member, scenario, seed) episode: the rows, and the first seed's traces for the plots.

    ``lyapunov_seeds`` is how many of the seeds also get the Lyapunov exponent (0 for none), on the first
    ``lyapunov_members`` members of each policy (``None``: every member).
    """
    rows: list[dict[str, Any]] = []
    traces: dict[str, dict[str, Trace]] = {}
    spectra = SPECTRA
    spectra.clear()
    for bs in scenarios:
        traces[bs.name] = {}
        for bp in policies:
            env = gym.make(ENV_ID, scenario=bs.scenario, episode_seconds=bs.seconds,
                           **{**bp.env_kwargs, **bs.env_kwargs})
            for j, (label, policy) in enumerate(bp.members):
                with_lyapunov = lyapunov_members is None or j < lyapunov_members
                for k, seed in enumerate(seeds):
                    t0 = time.perf_counter()
                    trace = Trace.of(rollout(env, policy, seed=seed), env)
                    row: dict[str, Any] = {"policy": bp.name, "member": label, "scenario": bs.name, "seed": seed,
                                           **episode_metrics(trace)}
                    row.update({c: math.nan for c in LYAP_COLUMNS})
                    row["verdict"] = ""
                    if k < lyapunov_seeds and with_lyapunov:
                        values, row["verdict"], record = largest_lyapunov(env, policy, seed, bs.seconds,
                                                                          lyapunov_settings or {})
                        row.update(values)
                        spectra.append({"policy": bp.name, "member": label, "scenario": bs.name, "seed": seed,
                                        **record})
                    rows.append(row)
                    if k == 0 and bp.name not in traces[bs.name]:
                        traces[bs.name][bp.name] = trace
                    le = (f"LE {row[LYAP]:.3g} 1/s" if math.isfinite(row[LYAP])
                          else f"LE {row['verdict']}" if row["verdict"] else "LE not computed")
                    log(f"{bs.name:>18} {bp.name:>13} {label:>12} seed {seed}: rms {row['rms_error']:.3f} mm, "
                        f"chattering {row['chattering']:.0f} V/s, {le} ({time.perf_counter() - t0:.1f} s)")
            env.close()
    return rows, traces


def _run_unit(bs: BenchScenario, bp: BenchPolicy, seeds: list[int], lyapunov_seeds: int,
              lyapunov_settings: dict[str, Any] | None, verbose: bool
              ) -> tuple[list[dict[str, Any]], dict[str, dict[str, Trace]], list[dict[str, Any]]]:
    """One (scenario, policy member) of :func:`run`, as a Ray task runs it: its rows, traces and spectra."""
    import torch

    torch.set_num_threads(1)
    rows, traces = run((bs,), [bp], seeds, lyapunov_seeds, lyapunov_settings,
                       log=print if verbose else (lambda s: None))
    return rows, traces, list(SPECTRA)


def run_ray(
    scenarios: tuple[BenchScenario, ...],
    policies: list[BenchPolicy],
    seeds: list[int],
    lyapunov_seeds: int = 1,
    lyapunov_settings: dict[str, Any] | None = None,
    verbose: bool = True,
    lyapunov_members: int | None = None,
    target: RayTarget | None = None,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Trace]]]:
    """:func:`run` with every (scenario, policy member) a Ray task (:func:`pneutele_gym.ray_tasks.ray_map`) on
    ``target`` (None: a local instance with every CPU): the same rows, traces and :data:`SPECTRA`, in the same
    order (each task runs :func:`run` on its share)."""
    from pneutele_gym.ray_tasks import ray_map

    target = target or RayTarget()
    units = [(bs, BenchPolicy(bp.name, [member], bp.env_kwargs), seeds,
              lyapunov_seeds if lyapunov_members is None or j < lyapunov_members else 0, lyapunov_settings, verbose)
             for bs in scenarios for bp in policies for j, member in enumerate(bp.members)]
    rows: list[dict[str, Any]] = []
    traces: dict[str, dict[str, Trace]] = {bs.name: {} for bs in scenarios}
    SPECTRA.clear()
    results = ray_map(_run_unit, units, address=target.address, num_cpus=target.num_cpus, working_dir=REPO)
    for (bs, bp, *_), (r, tr, spectra) in zip(units, results, strict=True):
        rows += r
        SPECTRA.extend(spectra)
        if bp.name not in traces[bs.name] and bp.name in tr[bs.name]:
            traces[bs.name][bp.name] = tr[bs.name][bp.name]
    return rows, traces


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean, standard deviation (over all members and seeds) and count per (policy, scenario), in row order."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["policy"]), []).append(r)
    out = []
    for (scen, pol), rs in groups.items():
        s: dict[str, Any] = {"scenario": scen, "policy": pol, "n": len(rs)}
        for c in COLUMNS:
            vals = np.array([r[c] for r in rs], dtype=float)
            vals = vals[np.isfinite(vals)]
            s[f"{c}_mean"] = float(np.mean(vals)) if vals.size else math.nan
            s[f"{c}_std"] = float(np.std(vals)) if vals.size else math.nan
            s[f"{c}_n"] = int(vals.size)
        verdicts = [str(r.get("verdict", "")) for r in rs if r.get("verdict") not in (None, "")]
        s["verdicts"] = "; ".join(f"{v} ({verdicts.count(v)})" if len(set(verdicts)) > 1 or len(verdicts) > 1
                                  else v for v in dict.fromkeys(verdicts))
        out.append(s)
    return out


def _fmt(mean: float, std: float, n: int) -> str:
    if not math.isfinite(mean):
        return "n/a"
    digits = 3 if abs(mean) < 100 else 0
    if n <= 1:
        return f"{mean:.{digits}f}" if digits else f"{mean:.0f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if digits else f"{mean:.0f} ± {std:.0f}"


def markdown(summary: list[dict[str, Any]], scenarios: tuple[BenchScenario, ...], seeds: list[int],
             lyapunov_members: int | None = None) -> str:
    """The results table: one row per (scenario, policy), mean ± standard deviation over members and seeds."""
    names = {"rms_error": "RMS e", "peak_error": "peak e", "transparency": "transp.", "chattering": "chatter",
             "effort": "effort", "stop_hits": "stop hits", "mean_reward": "reward", LYAP: "λ_max",
             LYAP_LO: "λ_max 95 % low", LYAP_HI: "λ_max 95 % high", LYAP_TWIN: "twin λ_max"}
    head = ("| scenario | policy | n | " + " | ".join(f"{names[c]} [{UNITS[c]}]" for c in COLUMNS)
            + " | stability verdict |")
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for s in summary:
        cells = [_fmt(s[f"{c}_mean"], s[f"{c}_std"], s[f"{c}_n"]) for c in COLUMNS]
        lines.append(f"| {s['scenario']} | {s['policy']} | {s['n']} | " + " | ".join(cells)
                     + f" | {s['verdicts'] or 'n/a'} |")
    legend = [
        "",
        f"Evaluation seeds {seeds[0]}..{seeds[-1]}; n = members (training seeds) x evaluation seeds; "
        "mean ± standard deviation over them; λ_max (the largest Lyapunov exponent of the sampled closed loop) on the "
        "first evaluation seed of " + ("each member" if lyapunov_members is None else
                                       f"the first {lyapunov_members} member(s) of each policy") +
        ", with its 95 % interval, the renormalised twin's estimate and the verdict at resolution 0.05 1/s "
        "(count of members in parentheses).",
        "Held-out scenarios: " + "; ".join(f"`{b.name}`: {b.held_out}" for b in scenarios) + ".",
    ]
    return "\n".join(lines + legend) + "\n"


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        raise ValueError(f"nothing to write to {path}: no rows")
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot(traces: dict[str, Trace], title: str, path: Path, zoom: tuple[float, float] = (2.0, 2.1)) -> None:
    """One typical episode per policy: positions, error, contact force, valve command (full and zoomed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(9, 12), sharex=False)
    t_end = min(float(tr["t"][-1]) for tr in traces.values()) if traces else zoom[1]
    if zoom[1] > t_end:  # a short episode (the tiny suite): zoom on its last tenth instead of an empty window
        width = min(zoom[1] - zoom[0], 0.1 * t_end)
        zoom = (t_end - width, t_end)
    colors = {n: f"C{i}" for i, n in enumerate(POLICY_ORDER)}
    for i, (name, tr) in enumerate(traces.items()):
        c = colors.get(name, f"C{len(POLICY_ORDER) + i}")
        t = tr["t"]
        if i == 0:
            axes[0].plot(t, 1e3 * tr["x_m"], color="k", lw=1.0, ls="--", label=f"master ({name})")
        axes[0].plot(t, 1e3 * tr["x_s"], color=c, lw=0.9, label=f"slave, {name}")
        axes[1].plot(t, 1e3 * tr["e"], color=c, lw=0.7, label=name)
        axes[2].plot(t, tr["F_ext"], color=c, lw=0.8, label=name)
        axes[3].plot(t, tr["u_applied"], color=c, lw=0.4, label=name)
        sel = (t >= zoom[0]) & (t <= zoom[1])
        axes[4].step(t[sel], tr["u_applied"][sel], where="pre", color=c, lw=0.9, label=name)
    axes[0].set_ylabel("position [mm]")
    axes[1].set_ylabel("e = x_s - x_m [mm]")
    axes[2].set_ylabel("F_ext [N]")
    axes[3].set_ylabel("valve command [V]")
    axes[4].set_ylabel(f"command, zoom {zoom[0]:.3g}-{zoom[1]:.3g} s [V]")
    axes[4].set_xlabel("t [s]")
    axes[3].set_ylim(-0.2, 10.2)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.benchmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="held-out", choices=("held-out", "tiny"))
    parser.add_argument("--policy", action="append", default=None, choices=POLICY_ORDER,
                        help="policies to run (repeatable; default: all that exist)")
    parser.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                        help="add a learned policy: a model.zip, a run directory, or a folder of seed*/ runs")
    parser.add_argument("--trained", type=Path, default=TRAINED, help="folder of the shipped models")
    parser.add_argument("--seeds", type=int, default=3, help="evaluation seeds per scenario")
    parser.add_argument("--seed-base", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--lyapunov-seeds", type=int, default=1, help="seeds per member that get λ_max")
    parser.add_argument("--lyapunov-members", type=int, default=None,
                        help="members (training seeds) per learned policy that get λ_max (default: all)")
    parser.add_argument("--lyapunov-max-seconds", type=float, default=None,
                        help="wall-time budget of each spectrum and of each twin [s] (default: the suite's)")
    parser.add_argument("--no-lyapunov", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("runs") / "benchmark",
                        help="folder of the tables (default: runs/benchmark)")
    parser.add_argument("--figures", type=Path, default=None, help="folder of the plots (default: <out>/figures)")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--no-score", action="store_true", help="skip score.md / score.csv and the Pareto plots")
    parser.add_argument("--ray", action="store_true",
                        help="run every (scenario, policy member) as a Ray task on a local instance")
    parser.add_argument("--ray-address", default=None, help="run the tasks on this Ray cluster (ray://host:port)")
    parser.add_argument("--ray-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.ray_cpus is not None and args.ray_cpus < 1:
        parser.error("--ray-cpus must be >= 1")
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    if args.lyapunov_members is not None and args.lyapunov_members < 1:
        parser.error("--lyapunov-members must be >= 1")
    if args.lyapunov_max_seconds is not None and not (math.isfinite(args.lyapunov_max_seconds)
                                                      and args.lyapunov_max_seconds > 0):
        parser.error("--lyapunov-max-seconds must be a positive number of seconds")

    import torch

    torch.set_num_threads(1)
    figures = args.figures if args.figures is not None else args.out / "figures"
    names = args.policy or list(POLICY_ORDER)
    try:
        policies = [p for p in (make_policy(n, args.trained) for n in names) if p is not None]
    except ValueError as exc:  # a shipped run that does not load (PolicyFileError names the file)
        parser.error(f"--trained: {exc}")
    for spec in args.model:
        if "=" not in spec:
            parser.error(f"--model takes NAME=PATH, got {spec!r}")
        name, path = spec.split("=", 1)
        try:
            bp = from_models(name, learned_members(Path(path)) if Path(path).is_dir()
                             else [(Path(path).parent.name, load_policy(path))])
        except ValueError as exc:
            parser.error(f"--model {name}: {exc}")
        if bp is None:
            parser.error(f"--model {name}: no run (config.yml + policy.pt) at {path} or in its sub-folders")
        policies.append(bp)
    missing = [n for n in names if n not in {p.name for p in policies}]
    if not policies:
        parser.error(f"none of the requested policies exists: {missing} have no trained run under {args.trained}")
    if missing:
        print(f"skipping {missing}: no trained run under {args.trained}")
    for flag, folder in (("--out", args.out), ("--figures", None if args.no_plots else figures)):
        try:  # checked before the computation, not after it
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"{flag}: cannot create {folder} ({exc})")
    scenarios = suite(args.suite)
    seeds = [args.seed_base + k for k in range(args.seeds)]
    t0 = time.perf_counter()
    settings = dict(LYAPUNOV_SETTINGS[args.suite])
    if args.lyapunov_max_seconds is not None:
        settings["max_seconds"] = args.lyapunov_max_seconds
    if args.ray or args.ray_address:
        rows, traces = run_ray(scenarios, policies, seeds, 0 if args.no_lyapunov else args.lyapunov_seeds, settings,
                               verbose=not args.quiet, lyapunov_members=args.lyapunov_members,
                               target=RayTarget(args.ray_address, args.ray_cpus))
    else:
        rows, traces = run(scenarios, policies, seeds, 0 if args.no_lyapunov else args.lyapunov_seeds, settings,
                           log=(lambda s: None) if args.quiet else print, lyapunov_members=args.lyapunov_members)
    summary = summarize(rows)
    write_csv(args.out / "episodes.csv", rows)
    write_csv(args.out / "summary.csv", summary)
    table = markdown(summary, scenarios, seeds, args.lyapunov_members)
    (args.out / "summary.md").write_text(table)
    (args.out / "spectra.json").write_text(json.dumps(SPECTRA, indent=1) + "\n")
    if not args.no_plots:
        for bs in scenarios:
            plot(traces[bs.name], f"{bs.name}: {bs.held_out}", figures / f"benchmark-{bs.name}.png")
    print(table)
    if not args.no_score:
        try:
            print(score.write_score(rows, args.out, None if args.no_plots else figures, str(args.out / "episodes.csv")))
        except ValueError as exc:  # a subset without the paper's SMC or a tuned baseline has no score
            print(f"no score: {exc}")
    print(f"{len(rows)} episodes in {time.perf_counter() - t0:.1f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
