"""The ``pneutele`` command.

    pneutele demo [--scenario soft-spring] [--seconds 10] [--seed 0] [--out runs/demo-episode.png]
    pneutele stability ...      (Lyapunov spectrum of a closed loop; see docs/stability.md)
    pneutele map --system env --x K_rb 300,1000,3000 --y stiffness 1200,5000,10000 [--backend processes|ray]
                 [--out runs/stability-map.png]

Output paths (``--out``): a file name with an image extension (.png, .pdf, .svg, .jpg) is written as given; a
name without an extension gets ``.png``; an existing directory, or a name ending in ``/``, receives the
default file name inside it. Missing parent directories are created, and the path is checked (the file is
tried for writing) before anything is computed. ``pneutele map`` writes its CSV and JSON next to the image, with
the same name and ``.csv`` / ``.json``; a grid point that fails is recorded as failed with its reason in all
three (and in the printed table), and the other points keep their results (exit status 1 only if every point
failed). Every bad value is a usage error that names its flag (exit status 2).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pneutele_gym.outputs import IMAGE_SUFFIXES

if TYPE_CHECKING:
    from pneutele_gym.control.policy import Policy


def run_episode(env_kwargs: dict[str, Any], policy: Policy, seed: int) -> dict[str, np.ndarray]:
    """One deterministic episode of ``policy`` on ``PneumaticTeleop-v0``
    (:func:`pneutele_gym.envs.rollout.rollout`).

    Returns the time series of every ``info`` signal (sample 0 is the reset state, whose ``u_applied`` is the
    SMC command at t = 0) and ``reward`` (the return, one entry).
    """
    import gymnasium as gym

    from pneutele_gym import ENV_ID
    from pneutele_gym.envs.rollout import rollout

    env = gym.make(ENV_ID, **env_kwargs)
    episode = rollout(env, policy, seed=seed)
    env.close()
    series = dict(episode.info)
    series["u_applied"] = series["u_applied"].copy()
    series["u_applied"][0] = series["u_smc"][0]
    series["reward"] = np.array([episode.total_reward()])
    return series


def run_smc_episode(scenario: str, seconds: float, seed: int) -> dict[str, np.ndarray]:
    """One episode under the paper's SMC (direct mode); see :func:`run_episode`."""
    from pneutele_gym.control import SMCPolicy

    kwargs = {"scenario": scenario, "episode_seconds": seconds, "action_mode": "direct"}
    return run_episode(kwargs, SMCPolicy("direct"), seed)


def summarize(s: dict[str, np.ndarray]) -> str:
    e = s["e"]
    u = s["u_applied"][1:]
    lines = [
        f"duration                {s['t'][-1]:.3f} s ({len(e) - 1} steps of 2 ms)",
        f"tracking error e        RMS {1e3 * np.sqrt(np.mean(e**2)):.3f} mm, peak {1e3 * np.abs(e).max():.3f} mm",
        f"master travel           {1e3 * s['x_m'].min():.1f} .. {1e3 * s['x_m'].max():.1f} mm",
        f"external force F_ext    {s['F_ext'].min():.1f} .. {s['F_ext'].max():.1f} N "
        f"(rendered F_m {s['F_m'].min():.3f} .. {s['F_m'].max():.3f} N)",
        f"chamber pressures       {s['P1'].min() / 1e5:.3f} .. {s['P1'].max() / 1e5:.3f} bar (P1), "
        f"{s['P2'].min() / 1e5:.3f} .. {s['P2'].max() / 1e5:.3f} bar (P2)",
        f"valve command           {u.min():.2f} .. {u.max():.2f} V, mean |du| per sample "
        f"{np.mean(np.abs(np.diff(u))):.3f} V, total variation {np.sum(np.abs(np.diff(u))):.0f} V",
        f"end-stop hits           {int(np.sum(s['stop_hits']))} substeps",
        f"episode return          {s['reward'][0]:.1f}",
    ]
    return "\n".join(lines)


def plot_episode(s: dict[str, np.ndarray], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = s["t"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, 1e3 * s["x_m"], label="master x_m")
    ax[0].plot(t, 1e3 * s["x_s"], "--", label="slave x_s")
    ax[0].set_ylabel("position [mm]")
    ax[0].legend(loc="best")
    ax[1].plot(t, 1e3 * s["e"], color="C3")
    ax[1].set_ylabel("error e = x_s - x_m [mm]")
    ax[2].plot(t, s["F_ext"], label="F_ext (slave)")
    ax[2].plot(t, s["F_m"] / max(float(np.max(np.abs(s["F_m"]))), 1e-12) * float(np.max(np.abs(s["F_ext"]))),
               ":", label="F_m (rendered, rescaled)")
    ax[2].set_ylabel("force [N]")
    ax[2].legend(loc="best")
    ax[3].plot(t, s["u_applied"], lw=0.5, color="C2")
    ax[3].set_ylabel("valve command [V]")
    ax[3].set_xlabel("time [s]")
    ax[3].set_ylim(-0.2, 10.2)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def resolve_out(out: str, default_name: str) -> Path:
    """The file that ``--out out`` names (see the module docstring); raises ``ValueError`` saying why not."""
    from pneutele_gym.outputs import resolve_file

    return resolve_file(out, default_name, IMAGE_SUFFIXES)


def prepare_out(ap: argparse.ArgumentParser, out: str, default_name: str, flag: str = "--out",
                suffixes: tuple[str, ...] = IMAGE_SUFFIXES) -> Path:
    """The file ``out`` names, its directory created and the file checked writable (before anything is computed),
    or a usage error naming ``flag``."""
    from pneutele_gym.outputs import prepare_file

    try:
        return prepare_file(out, default_name, suffixes)
    except ValueError as exc:
        ap.error(f"argument {flag}: {exc}")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from exc
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    v = _seed(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return v


def _demo(args: argparse.Namespace, out: Path) -> int:
    t0 = time.perf_counter()
    s = run_smc_episode(args.scenario, args.seconds, args.seed)
    wall = time.perf_counter() - t0
    print(f"PneumaticTeleop-v0, scenario {args.scenario!r}, seed {args.seed}, SMC (paper gains) at 500 Hz")
    print(summarize(s))
    print(f"wall time               {wall:.2f} s (including numba start-up)")
    plot_episode(s, str(out), f"{args.scenario}: SMC, seed {args.seed}")
    print(f"plot written to {out}")
    return 0


def _floats(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise ValueError(f"expected comma-separated numbers, got {text!r}") from exc
    if not vals or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"expected comma-separated finite numbers, got {text!r}")
    return vals


def env_map_names() -> set[str]:
    """The parameter names an ``env`` stability map can vary (see :mod:`pneutele_gym.stability.studies.sweep`)."""
    import dataclasses
    import inspect

    from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv
    from pneutele_gym.params import PneumaticParams, SMCGains

    options = set(inspect.signature(PneumaticTeleopEnv.__init__).parameters) - {"self", "scenario", "params",
                                                                                 "gains", "episode_seconds"}
    return ({f.name for f in dataclasses.fields(PneumaticParams)} | {f.name for f in dataclasses.fields(SMCGains)}
            | {"stiffness", "contact", "delay", "delay_to_slave", "delay_to_master"} | options)


def _map_axes(ap: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, tuple[str, list[float]]]:
    """The --x and --y axes, checked (names and numbers), or a usage error naming the flag."""
    axes = {}
    for flag, (name, text) in (("--x", args.x), ("--y", args.y)):
        if args.system == "env" and name not in env_map_names():
            ap.error(f"argument {flag}: unknown parameter {name!r}; known: {sorted(env_map_names())}")
        try:
            axes[flag] = (name, _floats(text))
        except ValueError as exc:
            ap.error(f"argument {flag}: {exc}")
    if args.system == "env":
        from pneutele_gym.scenarios import PRESETS

        if args.scenario not in PRESETS:
            ap.error(f"argument --scenario: unknown scenario {args.scenario!r}; known: {sorted(PRESETS)}")
        if args.policy:
            from pneutele_gym.policies import PolicyFileError, load_policy

            try:  # checked before the output folder is made and the sweep starts, not in its workers
                load_policy(args.policy)
            except PolicyFileError as exc:
                raise SystemExit(f"--policy: {exc}") from None
    return axes


def _map(ap: argparse.ArgumentParser, args: argparse.Namespace, axes: dict[str, Any], out: Path) -> int:
    from pneutele_gym.stability.studies.sweep import stability_map

    fixed: dict[str, Any] = {"t_final": args.t_final}
    if args.system == "env":
        fixed["scenario"] = args.scenario
        if args.policy:
            fixed["policy_path"] = args.policy
    try:
        m = stability_map(args.system, x=axes["--x"], y=axes["--y"], backend=args.backend, n_workers=args.workers,
                          **fixed)
    except (ValueError, TypeError) as exc:  # a value out of its range, refused before the sweep (names it)
        ap.error(f"argument --x/--y: {exc}")
    print(m.summary())
    csv_path, json_path = out.with_suffix(".csv"), out.with_suffix(".json")
    m.plot(str(out))
    m.to_csv(str(csv_path))
    m.to_json(str(json_path))
    print(f"heat map written to {out} and {csv_path} ({json_path})")
    if m.failed.all():
        print("every grid point failed (reasons above)", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    from pneutele_gym.envs.config import EPISODE_SECONDS_MAX
    from pneutele_gym.scenarios import PRESETS

    fmt = argparse.ArgumentDefaultsHelpFormatter
    ap = argparse.ArgumentParser(prog="pneutele", description="pneutele-gym command line", formatter_class=fmt)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="simulate one teleoperation episode under SMC, print a summary, write a plot",
                       formatter_class=fmt)
    d.add_argument("--scenario", default="soft-spring", choices=sorted(PRESETS), help="preset scenario")
    d.add_argument("--seconds", type=_positive_float, default=10.0,
                   help=f"episode length [s], at most {EPISODE_SECONDS_MAX:g}")
    d.add_argument("--seed", type=_seed, default=0, help="seed of the episode's random draws (>= 0)")
    d.add_argument("--out", default="runs/demo-episode.png",
                   help="image file, or a directory to write demo-episode.png into")
    sub.add_parser("stability", help="Lyapunov spectrum of a closed loop (see docs/stability.md)", add_help=False)
    mp = sub.add_parser("map", help="largest Lyapunov exponent over a grid of two parameters (heat map)",
                        formatter_class=fmt)
    mp.add_argument("--system", choices=["env", "paper"], default="env", help="sampled env or the paper's eq. 31")
    mp.add_argument("--x", nargs=2, metavar=("NAME", "VALUES"), default=["K_rb", "300,1000,3000"],
                    help="parameter of the columns and its comma-separated values")
    mp.add_argument("--y", nargs=2, metavar=("NAME", "VALUES"), default=["stiffness", "1200,5000,10000"],
                    help="parameter of the rows and its comma-separated values")
    mp.add_argument("--scenario", default="soft-spring", help="preset scenario (system env)")
    mp.add_argument("--policy", default=None, help="a trained run folder (config.yml, policy.pt) instead of SMC")
    mp.add_argument("--t-final", type=_positive_float, default=4.0, help="length of each run [s]")
    mp.add_argument("--backend", choices=["serial", "processes", "ray"], default="processes",
                    help="where the grid points run")
    mp.add_argument("--workers", type=_positive_int, default=None, help="processes (default: one per core)")
    mp.add_argument("--out", default="runs/stability-map.png",
                    help="image file (the CSV goes next to it), or a directory to write stability-map.png into")
    args, rest = ap.parse_known_args(argv)
    if args.cmd in ("demo", "map"):
        if rest:
            ap.error(f"unrecognized arguments: {' '.join(rest)}")
        sub_ap = d if args.cmd == "demo" else mp
        if args.cmd == "demo" and args.seconds > EPISODE_SECONDS_MAX:
            d.error(f"argument --seconds: must be at most {EPISODE_SECONDS_MAX:g}, got {args.seconds!r}")
        if args.cmd == "demo":
            return _demo(args, prepare_out(sub_ap, args.out, "demo-episode.png"))
        axes = _map_axes(mp, args)
        return _map(mp, args, axes, prepare_out(sub_ap, args.out, "stability-map.png"))
    from pneutele_gym.stability.cli import main as stability_main

    return int(stability_main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
