"""Learning curves of training runs from their TensorBoard logs: validation reward, RMS error, chattering.

    .venv/bin/python -m scripts.learning_curves runs/flagship/ppo/mixed-residual/seed* --out runs/curves.png

Reads the ``eval/*`` scalars that ``agents.train`` logs every ``--eval-freq`` steps (the fixed validation episodes
of the training configuration) and ``rollout/step_reward_mean`` (the training reward per step of each rollout),
one line per run, and draws them against environment steps. ``--reference NAME=REWARD,RMS,CHATTER`` adds a
horizontal line per panel (e.g. the base controller's validation figures).

``--log FILE`` reads the validation lines (``eval <steps>: reward ..., RMS error ... mm, chattering ... V/s``)
that ``agents.train`` prints instead, for runs shipped without their TensorBoard logs: every ``eval 0`` line starts
the next run (``--log-names`` labels them; default run0, run1, ...). The training-reward panel stays empty then.

    .venv/bin/python -m scripts.learning_curves --log agents/trained/flagship/train.log \
        --log-names seed0 seed1 seed2 --out agents/trained/flagship/learning_curves.png
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

EVAL_LINE = re.compile(r"^eval (\d+): reward (\S+), RMS error (\S+) mm, chattering (\S+) V/s")

TAGS = (("eval/mean_reward", "validation reward per step"), ("eval/rms_error_mm", "validation RMS error [mm]"),
        ("eval/chattering_V_per_s", "validation chattering [V/s]"),
        ("rollout/step_reward_mean", "training reward per step (rollouts)"))


def scalars(run: Path) -> dict[str, tuple[list[int], list[float]]]:
    """The scalars of TAGS in a run's ``tb/`` folder (every events file below it)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from pneutele_gym.runs import RunFolder

    out: dict[str, tuple[list[int], list[float]]] = {}
    for events in sorted(RunFolder(run).tb.rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag, _ in TAGS:
            if tag in acc.Tags()["scalars"]:
                steps, values = out.setdefault(tag, ([], []))
                for ev in acc.Scalars(tag):
                    steps.append(int(ev.step))
                    values.append(float(ev.value))
    return out


def log_runs(text: str) -> list[dict[str, tuple[list[int], list[float]]]]:
    """The validation scalars of each run in a training log's text (a run starts at each ``eval 0`` line)."""
    runs: list[dict[str, tuple[list[int], list[float]]]] = []
    for line in text.splitlines():
        m = EVAL_LINE.match(line.strip())
        if m is None:
            continue
        step = int(m.group(1))
        if step == 0 or not runs:
            runs.append({})
        for (tag, _), value in zip(TAGS[:3], m.groups()[1:], strict=True):
            steps, values = runs[-1].setdefault(tag, ([], []))
            steps.append(step)
            values.append(float(value.rstrip(",")))
    return runs


def log_evaluations(path: Path) -> list[dict[str, tuple[list[int], list[float]]]]:
    """:func:`log_runs` of a log file."""
    return log_runs(path.read_text())


def from_log(text: str, names: list[str] | None = None) -> dict[str, dict[str, tuple[list[int], list[float]]]]:
    """The validation scalars of each run in a training log, labelled ``names`` (default run0, run1, ...)."""
    runs = log_runs(text)
    labels = names or [f"run{k}" for k in range(len(runs))]
    if len(labels) != len(runs):
        raise ValueError(f"--log-names gives {len(labels)} names for {len(runs)} runs in the log")
    return dict(zip(labels, runs, strict=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path, help="run folders (with a tb/ folder)")
    ap.add_argument("--log", type=Path, action="append", default=[], help="a training log's validation lines")
    ap.add_argument("--log-names", nargs="+", default=None, help="labels of the log's runs, in order")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    ap.add_argument("--title", default="")
    ap.add_argument("--reference", action="append", default=[], metavar="NAME=REWARD,RMS,CHATTER")
    args = ap.parse_args(argv)
    refs = []
    for spec in args.reference:
        name, _, vals = spec.partition("=")
        try:
            nums = [float(v) for v in vals.split(",")]
        except ValueError:
            ap.error(f"--reference takes NAME=REWARD,RMS,CHATTER, got {spec!r}")
        if len(nums) != 3:
            ap.error(f"--reference takes NAME=REWARD,RMS,CHATTER, got {spec!r}")
        refs.append((name, nums))
    if not args.runs and not args.log:
        ap.error("give run folders or --log FILE")
    data: dict[str, dict[str, tuple[list[int], list[float]]]] = {run.name: scalars(run) for run in args.runs}
    for log in args.log:
        if not log.is_file():
            ap.error(f"--log: no such file {log}")
        if args.runs:  # the log's runs replace the given folders' validation scalars, in order
            logged = log_evaluations(log)
            if len(logged) != len(args.runs):
                ap.error(f"--log: {log} holds {len(logged)} runs (eval 0 lines), {len(args.runs)} run folders given")
            for run, evals in zip(args.runs, logged, strict=True):
                data[run.name].update(evals)
            continue
        try:
            data.update(from_log(log.read_text(), args.log_names))
        except ValueError as exc:
            ap.error(str(exc))
    if not any(data.values()):
        ap.error("no eval/* or rollout/* scalars under the runs' tb/ folders")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(TAGS), 1, figsize=(8, 11), sharex=True)
    for i, (tag, label) in enumerate(TAGS):
        ax = axes[i]
        for run, sc in data.items():
            if tag in sc:
                steps, values = sc[tag]
                order = sorted(range(len(steps)), key=steps.__getitem__)
                ax.plot([steps[k] for k in order], [values[k] for k in order], marker="." if tag.startswith("eval")
                        else None, lw=1.0, label=run)
        if i < 3:
            for name, nums in refs:
                ax.axhline(nums[i], ls="--", color="k", lw=0.8, label=name)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not recorded (runs read from a training log)", ha="center", va="center",
                    transform=ax.transAxes, fontsize=8)
    axes[-1].set_xlabel("environment steps")
    axes[0].set_title(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
