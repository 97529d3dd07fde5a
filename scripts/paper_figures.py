"""Regenerate the paper's figures in simulation (the committed ones are docs/figures/*.png).

* Figs. 2, 3 -- the simulated bilateral step task (``paper-step``): master side (F_h, F_m, x_m, F_ext) and
  slave side (x_s, e, P1/P2, u), under the sampled SMC at 500 Hz, with the continuous-time closed loop of eq. 31
  (``paper_closed_loop``) drawn over it.
* Figs. 5, 6, 7 -- the experiments in simulation: soft spring, stiff spring, human resistive/assistive force;
  panels (a) tracking, (b) external force, (c) error, (d) controller output, as in the paper. Each under SMC and,
  when a trained residual policy is given (``--residual``, default: the shipped one if present), under it too.

    python -m scripts.paper_figures [--out DIR] [--residual agents/trained/ppo-residual-mixed/seed0]
    python -m scripts.paper_figures --out docs/figures        # refresh the committed figures and their numbers
    python -m scripts.paper_figures --check docs/figures      # recompute the numbers, compare, write nothing

By default the figures go into a new folder ``runs/paper-figures-<UTC time>/`` (nothing is overwritten; the
committed figures change only when ``--out docs/figures`` says so). Beside the figures, ``paper_figures.json``
holds the numbers their legends print (RMS error [mm] and total variation of the command [V] of every curve of
Figs. 5-7), so that ``--check`` (and ``tests/stability/studies/test_paper_figures.py``) can tell whether a
committed figure still shows what the code computes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pneutele_gym.cli import run_episode
from pneutele_gym.control import SMCPolicy
from pneutele_gym.stability.studies.paper_loop import paper_closed_loop

SHIPPED = Path("agents/trained/ppo-residual-mixed/seed0")


def fig23(out: Path, seconds: float = 1.5) -> list[Path]:
    s = run_episode({"scenario": "paper-step", "episode_seconds": seconds, "action_mode": "direct"},
                    SMCPolicy("direct"), seed=0)
    sys = paper_closed_loop()
    tc, xc = sys.simulate(seconds, h=1e-5, every=20)
    t = s["t"]
    x_m_c = xc[:, 0] - xc[:, 7]
    f_ext_c = -sys.K_ext * xc[:, 0]
    u_c = np.array([sys.control(x)[0] for x in xc]) + 5.0

    fig, ax = plt.subplots(2, 2, figsize=(10, 6.5))
    ax[0, 0].plot(t, s["F_h"])
    ax[0, 0].set(title="(a) force of operator's hand F_h", ylabel="N")
    ax[0, 1].plot(t, s["F_m"], label="sampled SMC")
    ax[0, 1].plot(tc, sys.params.K_fs * f_ext_c, "--", label="continuous (eq. 31)")
    ax[0, 1].set(title="(b) force of master manipulator F_m", ylabel="N")
    ax[0, 1].legend()
    ax[1, 0].plot(t, 1e3 * s["x_m"])
    ax[1, 0].plot(tc, 1e3 * x_m_c, "--")
    ax[1, 0].set(title="(c) displacement of master x_m", ylabel="mm", xlabel="time [s]")
    ax[1, 1].plot(t, s["F_ext"])
    ax[1, 1].plot(tc, f_ext_c, "--")
    ax[1, 1].set(title="(d) external force F_ext", ylabel="N", xlabel="time [s]")
    fig.suptitle("Fig. 2 in simulation: bilateral step task, master side (F_h = 1 N, K_ext = 100 N/m)")
    fig.tight_layout()
    p2 = out / "fig2_step_master.png"
    fig.savefig(p2, dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(2, 2, figsize=(10, 6.5))
    ax[0, 0].plot(t, 1e3 * s["x_s"], label="sampled SMC, 500 Hz")
    ax[0, 0].plot(tc, 1e3 * xc[:, 0], "--", label="continuous (eq. 31)")
    ax[0, 0].axhline(1e3 * sys.steady_position(), color="k", lw=0.6, ls=":", label="eq. 40")
    ax[0, 0].set(title="(a) displacement of slave x_s", ylabel="mm")
    ax[0, 0].legend()
    ax[0, 1].plot(t, 1e3 * s["e"])
    ax[0, 1].plot(tc, 1e3 * xc[:, 7], "--")
    ax[0, 1].set(title="(b) tracking error e = x_s - x_m", ylabel="mm")
    ax[1, 0].plot(t, s["P1"] / 1e5, label="P1")
    ax[1, 0].plot(t, s["P2"] / 1e5, label="P2")
    ax[1, 0].plot(tc, xc[:, 2] / 1e5, "--", label="P1 (eq. 31)")
    ax[1, 0].plot(tc, xc[:, 3] / 1e5, "--", label="P2 (eq. 31)")
    ax[1, 0].set(title="(c) chamber pressures", ylabel="bar", xlabel="time [s]")
    ax[1, 0].legend(fontsize=8)
    ax[1, 1].plot(t, s["u_applied"], lw=0.6)
    ax[1, 1].plot(tc, np.clip(u_c, 0.0, 10.0), "--", lw=0.6)
    ax[1, 1].set(title="(d) control signal u", ylabel="V", xlabel="time [s]", ylim=(-0.2, 10.2))
    fig.suptitle("Fig. 3 in simulation: bilateral step task, slave side")
    fig.tight_layout()
    p3 = out / "fig3_step_slave.png"
    fig.savefig(p3, dpi=100)
    plt.close(fig)
    return [p2, p3]


#: The experiments of Figs. 5-7: (figure number, scenario, title).
EXPERIMENTS = (
    (5, "soft-spring", "periodic tracking against a soft spring (1.2 kN/m)"),
    (6, "stiff-spring", "periodic tracking against a stiff spring (10 kN/m)"),
    (7, "human-force", "tracking under an arbitrary resistive/assistive human force (70 N peak)"),
)
NUMBERS_FILE = "paper_figures.json"
EXPERIMENT_SECONDS = 12.0


def experiment_series(scenario: str, policies: dict[str, tuple[Any, dict]], seconds: float = EXPERIMENT_SECONDS
                      ) -> dict[str, tuple[dict[str, np.ndarray], dict[str, float]]]:
    """Each policy's episode (seed 0) of ``scenario`` and the numbers its legend prints: RMS error [mm] and total
    variation of the applied command [V]."""
    out = {}
    for label, (policy, env_kwargs) in policies.items():
        s = run_episode({"scenario": scenario, "episode_seconds": seconds, **env_kwargs}, policy, seed=0)
        rms = float(1e3 * np.sqrt(np.mean(s["e"] ** 2)))
        tv = float(np.sum(np.abs(np.diff(s["u_applied"][1:]))))
        out[label] = (s, {"rms_error_mm": rms, "total_variation_V": tv})
    return out


def fig_experiment(out: Path, number: int, scenario: str, title: str, policies: dict[str, tuple[Any, dict]],
                   seconds: float = EXPERIMENT_SECONDS) -> tuple[Path, dict[str, dict[str, float]]]:
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    numbers = {}
    for k, (label, (s, nums)) in enumerate(experiment_series(scenario, policies, seconds).items()):
        numbers[label] = nums
        t = s["t"]
        style = "-" if k == 0 else "--"
        if k == 0:
            ax[0].plot(t, 1e3 * s["x_m"], color="k", lw=1.0, label="master x_m")
        ax[0].plot(t, 1e3 * s["x_s"], style, lw=0.9, label=f"slave x_s ({label})")
        ax[1].plot(t, s["F_ext"], style, lw=0.9, label=label)
        rms, tv = nums["rms_error_mm"], nums["total_variation_V"]
        ax[2].plot(t, 1e3 * s["e"], style, lw=0.6, label=f"{label}: RMS {rms:.3f} mm")
        ax[3].plot(t, s["u_applied"], style, lw=0.5, label=f"{label}: total variation {tv:.0f} V")
    ax[0].set(title="(a) tracking response", ylabel="mm")
    ax[1].set(title="(b) external force", ylabel="N")
    ax[2].set(title="(c) position error between master and slave", ylabel="mm")
    ax[3].set(title="(d) actuator controller output", ylabel="V", xlabel="time [s]", ylim=(-0.2, 10.2))
    for a in ax:
        a.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Fig. {number} in simulation: {title}")
    fig.tight_layout()
    path = out / f"fig{number}_{scenario}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path, numbers


def load_residual(path: Path | None) -> Any:
    if path is None or not path.exists():
        return None
    from agents.policy import LearnedPolicy

    return LearnedPolicy.load(path)


def figure_policies(residual_path: Path | None) -> dict[str, tuple[Any, dict]]:
    """The curves of Figs. 5-7: SMC, and the residual policy at ``residual_path`` if there is one."""
    policies: dict[str, tuple[Any, dict]] = {"SMC": (SMCPolicy("direct"), {"action_mode": "direct"})}
    residual = load_residual(residual_path)
    if residual is not None:  # evaluated with the action mode and residual scale it was trained with
        policies["SMC + PPO residual"] = (residual, residual.eval_env_kwargs())
    return policies


def figure_numbers(residual_path: Path | None) -> dict[str, dict[str, dict[str, float]]]:
    """What :data:`NUMBERS_FILE` holds, recomputed (no plotting): ``{"fig<n>_<scenario>": {label: numbers}}``."""
    policies = figure_policies(residual_path)
    return {f"fig{n}_{scen}": {label: nums for label, (_, nums) in experiment_series(scen, policies).items()}
            for n, scen, _ in EXPERIMENTS}


def compare_numbers(committed: dict[str, Any], fresh: dict[str, Any], rel: float = 1e-6) -> list[str]:
    """The differences between two sets of figure numbers (empty if they agree to ``rel``)."""
    problems = []
    for fig_name in sorted(set(committed) | set(fresh)):
        a, b = committed.get(fig_name, {}), fresh.get(fig_name, {})
        for label in sorted(set(a) | set(b)):
            if label not in a or label not in b:
                problems.append(f"{fig_name}: curve {label!r} only in {'the committed' if label in a else 'the new'}")
                continue
            for key, va in a[label].items():
                vb = b[label].get(key)
                if vb is None or abs(va - vb) > rel * max(abs(va), abs(vb), 1e-12):
                    problems.append(f"{fig_name} {label} {key}: committed {va:.6g}, computed now {vb}")
    return problems


def main(argv: list[str] | None = None) -> int:
    from pneutele_gym.outputs import fresh_folder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None,
                    help="folder of the figures (default: a new folder runs/paper-figures-<UTC time>/)")
    ap.add_argument("--residual", type=Path, default=SHIPPED if SHIPPED.exists() else None)
    ap.add_argument("--check", type=Path, default=None, metavar="DIR",
                    help=f"recompute the numbers of Figs. 5-7 and compare with DIR/{NUMBERS_FILE}; writes nothing")
    args = ap.parse_args(argv)
    if args.check is not None:
        numbers_path = args.check / NUMBERS_FILE
        if not numbers_path.is_file():
            ap.error(f"--check: {numbers_path} does not exist")
        committed = json.loads(numbers_path.read_text())
        print(f"recomputing the numbers of Figs. 5-7 (3 scenarios x {len(figure_policies(args.residual))} "
              f"policies, {EXPERIMENT_SECONDS:g} s each) ...", flush=True)
        problems = compare_numbers(committed["figures"], figure_numbers(args.residual))
        for p in problems:
            print(p)
        print(f"{numbers_path}: " + ("up to date" if not problems else f"{len(problems)} number(s) differ: "
                                     f"regenerate with --out {args.check}"))
        return 1 if problems else 0
    if args.out is None:
        out = fresh_folder("", "paper-figures")
    else:
        out = args.out
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            ap.error(f"--out: cannot create {str(out)!r}: {exc.strerror or exc}")
        if not os.access(out, os.W_OK):
            ap.error(f"--out: cannot write into {str(out)!r}")
    print("figs. 2, 3: paper-step under SMC and eq. 31 ...", flush=True)
    written = fig23(out)
    policies = figure_policies(args.residual)
    numbers: dict[str, Any] = {}
    for number, scenario, title in EXPERIMENTS:
        print(f"fig. {number}: {scenario}, {len(policies)} policies ...", flush=True)
        path, nums = fig_experiment(out, number, scenario, title, policies)
        written.append(path)
        numbers[path.stem] = nums
    record = {"residual": None if args.residual is None else str(args.residual), "seed": 0,
              "episode_seconds": EXPERIMENT_SECONDS, "figures": numbers,
              "command": "python -m scripts.paper_figures " + " ".join(sys.argv[1:] if argv is None else argv)}
    (out / NUMBERS_FILE).write_text(json.dumps(record, indent=2) + "\n")
    written.append(out / NUMBERS_FILE)
    for p in written:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
