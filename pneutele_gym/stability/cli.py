"""Command line of the LE evaluator (wired as ``pneutele stability ...``).

    pneutele stability closed-loop --scenario paper-step --policy smc --out le.png   # until decided (<= 60 s)
    pneutele stability closed-loop --policy agents/trained/ppo-residual-mixed/seed0     # a trained run folder
    pneutele stability table2 --out table2.png        # the paper's Table 2 (eq. 31, continuous time)
    pneutele stability appendix1                      # the paper's Appendix 1
    pneutele stability lorenz | henon                 # validation against published spectra

Each prints a table (exponents, standard errors, 95 % intervals, trace check, verdict with its resolution) and
writes a convergence plot: to ``--out`` (a file, or a folder that gets ``<target>.png``; ``--out ''`` for none),
by default to a new file ``runs/stability/<target>-<UTC time>.png`` that never overwrites an earlier one;
``--json`` writes the numbers; ``--tol`` sets the resolution. Both paths are checked (the file is tried for
writing) before anything is computed, and every bad value is a usage error naming its flag (exit status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pneutele_gym.stability.core.record import LyapunovResult

SB3_ALGOS = ("ppo", "sac", "td3", "a2c", "ddpg")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from exc


def _positive(text: str) -> float:
    v = _number(text)
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _non_negative(text: str) -> float:
    v = _number(text)
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _integer(minimum: int) -> Any:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return v

    return parse


def _scenario(text: str) -> str:
    from pneutele_gym.scenarios import PRESETS

    if text not in PRESETS:
        raise argparse.ArgumentTypeError(f"unknown scenario {text!r}; known: {', '.join(sorted(PRESETS))}")
    return text


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pneutele stability``."""
    p = argparse.ArgumentParser(prog="pneutele stability", description="Lyapunov-exponent stability evaluator")
    sub = p.add_subparsers(dest="target")

    def common(sp: argparse.ArgumentParser, target: str) -> None:
        sp.add_argument("--out", default=None,
                        help=f"convergence plot (.png, .pdf, .svg, .jpg; a folder gets {target}.png); '' for none "
                             f"(default: a new file runs/stability/{target}-<UTC time>.png, never overwritten)")
        sp.add_argument("--json", default=None, help="write the result as JSON to this path (.json)")
        sp.add_argument("--tol", type=_positive, default=None, help="resolution of the verdict [1/s] (old name)")

    cl = sub.add_parser("closed-loop", help="the environment under a policy, as a map at the 2 ms period")
    cl.add_argument("--scenario", type=_scenario, default="paper-step",
                    help="scenario preset name (default paper-step)")
    cl.add_argument("--policy", default="smc", help="'smc' or a trained run folder (config.yml, policy.pt; "
                    "read by pneutele_gym.policies.load_policy, which runs no code from the files)")
    cl.add_argument("--algo", default=None, choices=SB3_ALGOS, help="expected algorithm of the run (checked)")
    cl.add_argument("--action-mode", default=None, choices=("direct", "residual"),
                    help="environment action mode (default: direct for smc, the run's own for a run)")
    cl.add_argument("--seconds", type=_positive, default=None,
                    help="longest simulated horizon [s] (default: run until the verdict is decided or "
                         "--max-seconds of wall time end; the run may outlast the env's episode)")
    cl.add_argument("--resolution", type=_positive, default=None,
                    help="resolution of the verdict [1/s] (default 0.05; --tol is an old name)")
    cl.add_argument("--max-seconds", type=_positive, default=60.0, help="wall-clock budget [s] (default 60)")
    cl.add_argument("--fixed-horizon", action="store_true",
                    help="run exactly --seconds and judge once (default: sequential, stop when decided)")
    cl.add_argument("--no-resolve", action="store_true",
                    help="a study tool: one run at the env's own substep count, without the resolution check "
                         "(default: the verdict is checked at two substep counts, docs/stability.md)")
    cl.add_argument("--transient", type=_non_negative, default=0.0, help="simulated time skipped first [s]")
    cl.add_argument("--seed", type=_integer(0), default=0)
    cl.add_argument("--fd-step", type=_positive, default=None, help="FD step relative to state_scales()")
    cl.add_argument("--fd-scheme", default="forward", choices=("forward", "central"),
                    help="'central' runs the (slow) environment backend")
    cl.add_argument("--backend", default="auto", choices=("auto", "compiled", "environment"))
    cl.add_argument("-k", type=_integer(0), default=3, help="number of exponents (default 3; 0 for all)")
    cl.add_argument("--no-twin", action="store_true",
                    help="skip the renormalised-twin estimate of lambda_1 reported beside the spectrum")
    cl.add_argument("--twin-perturbation", type=_positive, default=1e-5,
                    help="twin separation relative to state_scales() (default 1e-5)")
    cl.add_argument("--twin-renorm", type=_integer(1), default=5, help="samples between twin renormalisations")
    common(cl, "closed-loop")

    t2 = sub.add_parser("table2", help="the paper's Table 2 (eq. 31 in continuous time)")
    t2.add_argument("--t-final", type=_positive, default=5000.0, help="simulated time [s] (default 5000)")
    t2.add_argument("--dt", type=_positive, default=1e-5, help="RK4 step [s] (default 1e-5)")
    common(t2, "table2")

    a1 = sub.add_parser("appendix1", help="the paper's Appendix 1 (nonlinear mass-spring-damper)")
    common(a1, "appendix1")
    for name in ("lorenz", "henon"):
        sp = sub.add_parser(name, help=f"validation: the {name} system against its published spectrum")
        common(sp, name)
    return p


def prepare_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Resolve and check ``--out`` and ``--json`` before anything is computed (a usage error naming the flag)."""
    from pneutele_gym.outputs import IMAGE_SUFFIXES, fresh_path, prepare_file

    target = str(args.target)
    try:
        if args.out is None:
            args.out = str(prepare_file(str(fresh_path("stability", target, ".png")), f"{target}.png",
                                        IMAGE_SUFFIXES))
        elif args.out != "":
            args.out = str(prepare_file(args.out, f"{target}.png", IMAGE_SUFFIXES))
    except ValueError as exc:
        parser.error(f"argument --out: {exc}")
    try:
        if args.json is not None:
            args.json = str(prepare_file(args.json, f"{target}.json", (".json",)))
    except ValueError as exc:
        parser.error(f"argument --json: {exc}")


@contextlib.contextmanager
def progress(label: str, every: float = 20.0, stream: Any = None) -> Iterator[None]:
    """Print ``label ...`` now and ``label: still running, <t> s`` every ``every`` seconds of wall time until the
    block ends, then ``label: done in <t> s`` (so that a run of minutes is never silent)."""
    out = sys.stderr if stream is None else stream
    print(f"{label} ...", file=out, flush=True)
    t0 = time.perf_counter()
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(every):
            print(f"{label}: still running, {time.perf_counter() - t0:.0f} s", file=out, flush=True)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        print(f"{label}: done in {time.perf_counter() - t0:.1f} s", file=out, flush=True)


def _load_policy(args: argparse.Namespace) -> Any:
    """The run of ``--policy`` (None for 'smc'); its action mode and residual scale set the env's."""
    if args.policy == "smc":
        return None
    from pneutele_gym.policies import PolicyFileError, load_policy

    try:
        policy = load_policy(args.policy, algo=args.algo)
    except PolicyFileError as exc:
        raise SystemExit(f"--policy: {exc}") from None
    if args.action_mode not in (None, policy.action_mode):
        raise SystemExit(f"--action-mode {args.action_mode} contradicts the run's {policy.action_mode!r}")
    return policy


def _report(res: LyapunovResult, args: argparse.Namespace, title: str, reference: Any = None) -> None:
    print(res.summary())
    if args.out:
        from pneutele_gym.stability.plot import convergence_plot

        path = convergence_plot(res, args.out, title=title, reference=reference)
        print(f"convergence plot: {path}")
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_dict(), indent=2, default=str))
        print(f"json: {args.json}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pneutele stability``; returns the exit status (0 on success)."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.target is None:
        parser.print_help()
        return 2
    prepare_outputs(parser, args)
    run = {"closed-loop": _closed_loop, "table2": _table2, "appendix1": _appendix1}.get(args.target, _reference)
    return run(args)


def _closed_loop(args: Any) -> int:
    """The spectrum of a scenario's sampled loop under a policy, then (unless ``--no-twin``) its twin."""
    import gymnasium as gym

    import pneutele_gym.envs  # noqa: F401  (registers PneumaticTeleop-v0)
    from pneutele_gym.stability.loop.closed_loop import closed_loop_spectrum
    from pneutele_gym.stability.loop.options import CLOSED_LOOP_FD_STEP

    learned = _load_policy(args)
    env_kwargs = {"action_mode": args.action_mode or "direct"} if learned is None else learned.eval_env_kwargs()
    mode = env_kwargs["action_mode"]
    env = gym.make("PneumaticTeleop-v0", scenario=args.scenario, **env_kwargs)
    from pneutele_gym.control import SMCPolicy

    policy = learned if learned is not None else SMCPolicy.for_env(env)
    budget = (f"{args.seconds:g} s simulated" if args.fixed_horizon and args.seconds is not None
              else f"until decided, at most {args.max_seconds:g} s of wall time")
    try:
        with progress(f"closed-loop spectrum of {args.scenario} under {args.policy} ({budget})"):
            res = closed_loop_spectrum(
                env, policy, t_final=args.seconds, t_transient=args.transient, k=args.k or None, seed=args.seed,
                fd_step=CLOSED_LOOP_FD_STEP if args.fd_step is None else args.fd_step, fd_scheme=args.fd_scheme,
                resolution=args.resolution, tol=args.tol, max_seconds=args.max_seconds,
                sequential=not args.fixed_horizon, backend=args.backend, resolve=not args.no_resolve)
    except ValueError as exc:
        raise SystemExit(f"pneutele stability closed-loop: {exc}") from None
    _report(res, args, f"{args.scenario}, policy {args.policy} ({mode}): {res.verdict}")
    if not args.no_twin:
        _twin(env, policy, res, args)
    return 0


def _twin(env: Any, policy: Any, res: LyapunovResult, args: Any) -> None:
    """The twin over the horizon the spectrum needed (transient included), its own transient 10 % of it."""
    from pneutele_gym.stability.loop.twin import twin_divergence

    total = res.settings["t_final"] - res.settings["t_start"]
    ttr = args.transient if args.transient > 0 else min(10.0, 0.1 * total)
    try:
        with progress(f"twin divergence over {total:g} s"):
            tw = twin_divergence(env, policy, t_final=total, t_transient=ttr, seed=args.seed,
                                 perturbation=args.twin_perturbation, renorm_interval=args.twin_renorm,
                                 backend=args.backend, max_seconds=args.max_seconds,
                                 resolve=not args.no_resolve)
    except ValueError as exc:
        print(f"twin divergence: not run ({exc})")
        return
    from pneutele_gym.stability.loop.resolution import reconcile_twin

    print(tw.summary())
    lo, hi = res.ci95[0]
    res = reconcile_twin(res, tw)
    agree = res.settings["twin_agrees"]
    print(f"lambda_1 (tangent) {res.exponents[0]:.4g} [{lo:.4g}, {hi:.4g}] vs twin {tw.exponent:.4g} "
          f"[{tw.ci95[0]:.4g}, {tw.ci95[1]:.4g}]: intervals "
          + {True: "overlap", False: "do NOT overlap", None: "cannot be compared (no interval)"}[agree])
    print(f"verdict with the twin: {res.verdict}" + (f" ({res.decision_reason})" if agree is False else ""))
    if args.json:
        data = json.loads(Path(args.json).read_text())
        data["twin"] = tw.to_dict()
        Path(args.json).write_text(json.dumps(data, indent=2, default=str))


def _table2(args: Any) -> int:
    from pneutele_gym.stability.studies.paper import PAPER_TABLE2, format_table2, table2

    with progress(f"table2: eq. 31 over {args.t_final:g} s at dt {args.dt:g} s "
                  f"({args.t_final / args.dt:.3g} RK4 steps)"):
        t2 = table2(t_final=args.t_final, dt=args.dt, resolution=args.tol)
    print(format_table2(t2))
    _report(t2.result, args, f"Table 2 (eq. 31): {t2.result.verdict}", reference=PAPER_TABLE2)
    return 0


def _appendix1(args: Any) -> int:
    from pneutele_gym.stability.studies.paper import PAPER_A1_EXPONENTS, PAPER_A5_X1, appendix1

    with progress("appendix1"):
        a1 = appendix1(resolution=args.tol)
    print(f"x1 after one RK4 step of 0.01 s: {np.round(a1.x1_single_step, 5)} (paper {PAPER_A5_X1}); "
          f"exact solution {np.round(a1.x1_accurate, 5)}")
    print(f"psi1 (correct Jacobian):\n{np.round(a1.psi1_correct, 4)}\npsi1 (eq. A.4):\n"
          f"{np.round(a1.psi1_paper_jacobian, 4)}")
    print(f"exponents after 100 s, correct Jacobian: {np.round(a1.result_correct.exponents, 3)}; "
          f"with eq. A.4: {np.round(a1.result_paper_jacobian.exponents, 3)}; paper {PAPER_A1_EXPONENTS}")
    _report(a1.result_correct, args, "Appendix 1 (correct Jacobian)")
    return 0


def _reference(args: Any) -> int:
    """The reference systems with published spectra: the Lorenz flow and the Henon map."""
    from pneutele_gym.stability.flows import systems as S
    from pneutele_gym.stability.flows.flow import lyapunov_spectrum
    from pneutele_gym.stability.maps.iterated_map import lyapunov_spectrum_map

    if args.target == "lorenz":
        with progress("lorenz: spectrum until decided (at most 1000 s)"):
            res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 1010.0, dt=0.01, jacobian=S.lorenz_jacobian,
                                    t_transient=10.0, tol=args.tol)
        _report(res, args, "Lorenz", reference=S.LORENZ_SPECTRUM)
        print(f"published (Sprott 2003): {S.LORENZ_SPECTRUM}")
        return 0
    with progress("henon: spectrum until decided (at most 1e6 iterations)"):
        res = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 1_000_000, jacobian=S.henon_jacobian, n_transient=1000,
                                    tol=args.tol)
    _report(res, args, "Henon", reference=S.HENON_SPECTRUM)
    print(f"published (Sprott 2003): {S.HENON_SPECTRUM}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
