"""Learning curves of training runs from their TensorBoard logs: validation reward, RMS error, chattering.

    .venv/bin/python scripts/learning_curves.py runs/flagship/ppo/mixed-residual/seed* --out runs/curves.png

Reads the ``eval/*`` scalars that ``agents.train`` logs every ``--eval-freq`` steps (the fixed validation episodes
of the training configuration) and ``rollout/step_reward_mean`` (the training reward per step of each rollout),
one line per run, and draws them against environment steps. ``--reference NAME=REWARD,RMS,CHATTER`` adds a
horizontal line per panel (e.g. the base controller's validation figures). ``--log FILE`` takes the validation
panels from the ``eval <steps>: ...`` lines of a training log instead (the runs in the order given, one per
``eval 0:`` line), e.g. for SAC/TD3 runs trained before the validation callback wrote each evaluation to
TensorBoard at once (their logs held only the evaluations that preceded a log dump).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

TAGS = (("eval/mean_reward", "validation reward per step"), ("eval/rms_error_mm", "validation RMS error [mm]"),
        ("eval/chattering_V_per_s", "validation chattering [V/s]"),
        ("rollout/step_reward_mean", "training reward per step (rollouts)"))


def scalars(run: Path) -> dict[str, tuple[list[int], list[float]]]:
    """The scalars of TAGS in a run's ``tb/`` folder (every events file below it)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, tuple[list[int], list[float]]] = {}
    for events in sorted((run / "tb").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag, _ in TAGS:
            if tag in acc.Tags()["scalars"]:
                steps, values = out.setdefault(tag, ([], []))
                for ev in acc.Scalars(tag):
                    steps.append(int(ev.step))
                    values.append(float(ev.value))
    return out


def log_evaluations(path: Path) -> list[dict[str, tuple[list[int], list[float]]]]:
    """The ``eval`` lines of a training log of ``agents.train``, one dict of TAGS' eval scalars per run (a run
    starts at each ``eval 0:`` line)."""
    pattern = re.compile(r"^eval (\d+): reward (\S+), RMS error (\S+) mm, chattering (\S+) V/s")
    runs: list[dict[str, tuple[list[int], list[float]]]] = []
    for line in path.read_text().splitlines():
        m = pattern.match(line)
        if not m:
            continue
        step = int(m.group(1))
        if step == 0 or not runs:
            runs.append({tag: ([], []) for tag, _ in TAGS[:3]})
        for (tag, _), value in zip(TAGS[:3], m.groups()[1:], strict=True):
            runs[-1][tag][0].append(step)
            runs[-1][tag][1].append(float(value.rstrip(",")))
    return runs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders (with a tb/ folder)")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    ap.add_argument("--title", default="")
    ap.add_argument("--reference", action="append", default=[], metavar="NAME=REWARD,RMS,CHATTER")
    ap.add_argument("--log", type=Path, default=None,
                    help="training log whose eval lines replace the validation scalars (one run per 'eval 0:')")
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
    data = {run: scalars(run) for run in args.runs}
    if args.log is not None:
        if not args.log.is_file():
            ap.error(f"--log: no such file {args.log}")
        logged = log_evaluations(args.log)
        if len(logged) != len(args.runs):
            ap.error(f"--log: {args.log} holds {len(logged)} runs (eval 0 lines), {len(args.runs)} run folders given")
        for run, evals in zip(args.runs, logged, strict=True):
            data[run].update(evals)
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
                        else None, lw=1.0, label=run.name)
        if i < 3:
            for name, nums in refs:
                ax.axhline(nums[i], ls="--", color="k", lw=0.8, label=name)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("environment steps")
    axes[0].set_title(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
