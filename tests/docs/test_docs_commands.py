"""The training and evaluation commands of docs/learning.md run, in the order written, in a fresh folder.

Each ``python -m agents.train`` / ``agents.evaluate`` line of the page's first command block is run as a user
would type it one after the other (budgets made tiny, the placeholders ``<checkpoint>`` and the example
checkpoint replaced by the checkpoints the earlier commands wrote), from a folder that holds nothing but the
repository's ``agents`` and ``baselines`` (as in a fresh clone: no ``runs/``). A command that stops because an
earlier one's run folder is in its way fails the test.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LEARNING = REPO / "docs" / "learning.md"
#: The budget flags added to every training command: 2 copies, 64-step rollouts, 0.1 s episodes.
TINY_PPO = ["n_timesteps=256", "n_envs=2", "n_steps=64", "batch_size=64", "n_epochs=1",
            "env_kwargs={episode_seconds: 0.1}"]
TINY_OFF = ["n_timesteps=64", "n_envs=2", "learning_starts=32", "batch_size=32", "buffer_size=1000",
            "gradient_steps=1", "env_kwargs={episode_seconds: 0.1}"]
TINY_FLAGS = ["--no-progress-bar", "--no-tensorboard", "--eval-freq", "0", "--save-freq", "128",
              "--lyapunov-seconds", "1", "--lyapunov-max-seconds", "2"]


def documented_commands() -> list[list[str]]:
    """The ``agents.train`` and ``agents.evaluate`` commands of the page's first ``sh`` block, as argv lists."""
    text = LEARNING.read_text()
    block = text.split("```sh\n", 1)[1].split("```", 1)[0]
    block = re.sub(r"\\\n\s*", " ", block)  # continuation lines
    out = []
    for line in block.splitlines():
        line = line.split("#", 1)[0].strip()
        if "-m agents.train" in line or "-m agents.evaluate" in line:
            out.append(shlex.split(line.replace("<checkpoint>", "CHECKPOINT")))
    return out


def test_the_page_has_the_commands_this_test_runs():
    cmds = documented_commands()
    trains = [c for c in cmds if "agents.train" in c]
    assert len(trains) >= 8 and any("--resume" in c for c in trains) and any("--init-from" in c for c in trains)
    assert any("--seed" in c and c[c.index("--seed") + 1:c.index("--seed") + 4] == ["0", "1", "2"] for c in trains)


def _with_tiny_budget(args: list[str], tiny: list[str]) -> list[str]:
    """``args`` with the tiny budget added to its ``--hyperparams`` (after the page's own values, so it wins)."""
    if "--hyperparams" not in args:
        return [*args, "--hyperparams", *tiny]
    i = args.index("--hyperparams") + 1
    j = i
    while j < len(args) and not args[j].startswith("--"):
        j += 1
    return [*args[:j], *tiny, *args[j:]]


def _latest_checkpoint(root: Path) -> Path:
    ckpts = sorted(root.rglob("checkpoints/ppo_*_steps.zip"), key=lambda p: p.stat().st_mtime_ns)
    assert ckpts, "no checkpoint written by the earlier commands"
    return ckpts[-1]


@pytest.mark.heavy
def test_the_documented_commands_run_in_sequence_in_a_fresh_folder(tmp_path: Path, monkeypatch, capsys):
    from agents.evaluate import main as evaluate_main
    from agents.train import main as train_main

    for name in ("agents", "baselines"):
        (tmp_path / name).symlink_to(REPO / name)
    monkeypatch.chdir(tmp_path)
    first_run: Path | None = None
    for argv in documented_commands():
        module = argv[argv.index("-m") + 1]
        args = argv[argv.index("-m") + 2:]
        if module == "agents.evaluate":
            assert evaluate_main([*args, "--episodes", "1", "--episode-seconds", "0.1"]) == 0, argv
            continue
        if "--resume" in args:
            k = args.index("--resume") + 1
            ckpt = args[k]
            assert ckpt == "CHECKPOINT" or (first_run is not None and ckpt.startswith(str(first_run))), (
                f"the page resumes {ckpt}, which its first training command does not write")
            args[k] = str(_latest_checkpoint(tmp_path if ckpt == "CHECKPOINT" else tmp_path / first_run))
            assert "--trusted" in args, f"{argv}: --resume needs --trusted"
            if "--hyperparams" in args:  # "extend the budget": a little beyond the checkpoint
                h = args.index("--hyperparams") + 1
                args[h] = "n_timesteps=384"
            code = train_main([*args, *TINY_FLAGS])
        else:
            algo = args[args.index("--algo") + 1] if "--algo" in args else "ppo"
            code = train_main([*_with_tiny_budget(args, TINY_PPO if algo == "ppo" else TINY_OFF), *TINY_FLAGS])
        assert code == 0, argv
        if first_run is None:
            first_run = Path("runs/ppo/mixed-residual/seed0")
            assert (tmp_path / first_run / "policy.pt").is_file()
    err = capsys.readouterr().err
    assert "already holds a run" not in err
    runs = sorted(str(p.parent.relative_to(tmp_path)) for p in (tmp_path / "runs").rglob("config.yml"))
    assert len(runs) == len(set(runs)) >= 8, runs  # every fresh run got its own folder
