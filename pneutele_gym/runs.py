"""Where a training run's files live: one :class:`RunFolder` names them all.

A run folder (written by ``python -m agents.train``, or shipped under ``agents/trained/``) holds::

    config.yml           the resolved settings, the exact command, the seed, library versions, the policy files
    policy.pt            the policy network's weights (a torch state dict, read with ``weights_only=True``)
    normalization.json   the observation statistics (absent if the run did not normalize observations)
    timing.json          wall time, time inside the environments, their share, machine load
    checkpoints/         stable-baselines3's own pickles, ``<algo>_<n>_steps.zip`` +
                         ``<algo>_vecnormalize_<n>_steps.pkl`` (+ ``<algo>_replay_buffer_<n>_steps.pkl``), the final
                         model's among them: read only by ``--resume``
    tb/                  TensorBoard logs: the learning curves (``eval/*``, ``rollout/*``, ``stability/*``)

and, for a run converted from stable-baselines3's own layout, ``model.zip`` and ``vecnormalize.pkl``.

:meth:`RunFolder.fresh` picks a folder for a new run that never stops at, or replaces, an old one (``seed0``,
else ``seed0-2``, ``seed0-3``, ...), below a root (default ``runs/``) that it refuses to leave.
:meth:`RunFolder.locate` finds the run a file belongs to (a ``policy.pt``, a checkpoint). Nothing here reads or
writes a file's contents: the loaders (:mod:`pneutele_gym.policies`) and the trainer (:mod:`agents.train`) do,
at the paths this module names.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from pneutele_gym.outputs import RUNS, OutputPathError

CONFIG_FILE = "config.yml"
WEIGHTS_FILE = "policy.pt"
NORMALIZATION_FILE = "normalization.json"
SB3_MODEL_FILE = "model.zip"
SB3_VECNORM_FILE = "vecnormalize.pkl"
TIMING_FILE = "timing.json"
CHECKPOINT_DIR = "checkpoints"
TB_DIR = "tb"
#: What a run writes into its folder (what replacing a run deletes; nothing else in the folder is touched).
RUN_FILES = (WEIGHTS_FILE, NORMALIZATION_FILE, SB3_MODEL_FILE, SB3_VECNORM_FILE, CONFIG_FILE, TIMING_FILE,
             CHECKPOINT_DIR, TB_DIR)
CHECKPOINT_SUFFIX = "_steps"


class ExistingRunError(FileExistsError):
    """A fresh run was asked to write into a folder that already holds a run."""


@dataclass(frozen=True)
class RunFolder:
    """The folder of one training run and the paths of its files (see the module docstring)."""

    path: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    # ------------------------------------------------------------------------------------------ the files
    @property
    def config(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def weights(self) -> Path:
        return self.path / WEIGHTS_FILE

    @property
    def normalization(self) -> Path:
        return self.path / NORMALIZATION_FILE

    @property
    def sb3_model(self) -> Path:
        return self.path / SB3_MODEL_FILE

    @property
    def sb3_vecnormalize(self) -> Path:
        return self.path / SB3_VECNORM_FILE

    @property
    def timing(self) -> Path:
        return self.path / TIMING_FILE

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINT_DIR

    @property
    def tb(self) -> Path:
        """The TensorBoard logs (the learning curves)."""
        return self.path / TB_DIR

    def checkpoint(self, algo: str, steps: int) -> Path:
        """The model checkpoint after ``steps`` environment steps: ``checkpoints/<algo>_<steps>_steps.zip``."""
        return self.checkpoints / f"{algo}_{int(steps)}{CHECKPOINT_SUFFIX}.zip"

    def checkpoint_vecnormalize(self, algo: str, steps: int) -> Path:
        return self.checkpoints / f"{algo}_vecnormalize_{int(steps)}{CHECKPOINT_SUFFIX}.pkl"

    def checkpoint_replay_buffer(self, algo: str, steps: int) -> Path:
        return self.checkpoints / f"{algo}_replay_buffer_{int(steps)}{CHECKPOINT_SUFFIX}.pkl"

    # ------------------------------------------------------------------------------------------ the state
    def existing_files(self) -> list[str]:
        """The names of :data:`RUN_FILES` present (empty if the folder holds no run)."""
        return [name for name in RUN_FILES if (self.path / name).exists()]

    def holds_run(self) -> bool:
        """Whether the folder is a loadable run: a ``config.yml`` and a policy's weights (``policy.pt`` or
        ``model.zip``)."""
        return self.config.is_file() and (self.weights.is_file() or self.sb3_model.is_file())

    def clear(self) -> None:
        """Delete a previous run's files (only the names of :data:`RUN_FILES`)."""
        for name in RUN_FILES:
            path = self.path / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()

    def create(self) -> RunFolder:
        """The folder, created with its parents (``self``)."""
        self.path.mkdir(parents=True, exist_ok=True)
        return self

    # ------------------------------------------------------------------------------------------ finding one
    @classmethod
    def under(cls, root: str | Path, *parts: str) -> RunFolder:
        """``root/part/part/...``, refused (:class:`pneutele_gym.outputs.OutputPathError`) if the parts lead
        outside ``root`` (an absolute part, ``..``)."""
        base = Path(root)
        path = base.joinpath(*parts)
        inside = base.resolve()
        target = path.resolve()
        if target != inside and inside not in target.parents:
            raise OutputPathError(f"the run folder {str(path)!r} lies outside {str(base)!r}: its name parts "
                                  f"{list(parts)} must not climb out of the root")
        return cls(path)

    @classmethod
    def fresh(cls, root: str | Path = RUNS, *parts: str) -> RunFolder:
        """A folder for a new run below ``root`` (default ``runs/``): ``root/parts...`` if it holds no run, else
        the first of ``...-2``, ``...-3``, ... that holds none (as rl-zoo3 numbers its experiments), created.
        Refused if the parts lead outside ``root`` (:meth:`under`)."""
        if not parts:
            raise ValueError("RunFolder.fresh needs the run's name parts below the root (e.g. 'ppo', 'seed0')")
        return cls._numbered(cls.under(root, *parts))

    @classmethod
    def _numbered(cls, first: RunFolder) -> RunFolder:
        candidate, k = first, 2
        while candidate.existing_files():
            candidate = cls(first.path.with_name(f"{first.path.name}-{k}"))
            k += 1
        return candidate.create()

    @classmethod
    def locate(cls, path: str | Path) -> tuple[RunFolder, Path | None]:
        """The run that ``path`` belongs to, and the file given (None for a folder: "the run's own weights").

        A file's run is its folder, or, for a checkpoint in ``checkpoints/`` (whose folder has no
        ``config.yml``), the folder above. ``FileNotFoundError`` if ``path`` does not exist.
        """
        path = Path(path)
        if path.is_dir():
            return cls(path), None
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such file or folder")
        folder = path.parent
        if folder.name == CHECKPOINT_DIR and not (folder / CONFIG_FILE).exists():
            folder = folder.parent  # a checkpoint of a run: the run's config.yml is one level up
        return cls(folder), path

    @classmethod
    def of_checkpoint(cls, checkpoint: str | Path) -> tuple[RunFolder, Path, Path]:
        """(the run, its VecNormalize file, its replay buffer file) of a checkpoint ``<algo>_<n>_steps.zip``
        (``ValueError`` for a file of another name)."""
        checkpoint = Path(checkpoint)
        stem = checkpoint.stem
        if not stem.endswith(CHECKPOINT_SUFFIX):
            raise ValueError(f"{checkpoint} is not a checkpoint written by agents.train (<algo>_<n>_steps.zip)")
        prefix, _, steps = stem[: -len(CHECKPOINT_SUFFIX)].rpartition("_")
        folder = checkpoint.parent
        run = cls(folder.parent if folder.name == CHECKPOINT_DIR else folder)
        return (run, folder / f"{prefix}_vecnormalize_{steps}{CHECKPOINT_SUFFIX}.pkl",
                folder / f"{prefix}_replay_buffer_{steps}{CHECKPOINT_SUFFIX}.pkl")


__all__ = ["CHECKPOINT_DIR", "CONFIG_FILE", "NORMALIZATION_FILE", "RUN_FILES", "SB3_MODEL_FILE", "SB3_VECNORM_FILE",
           "TB_DIR", "TIMING_FILE", "WEIGHTS_FILE", "ExistingRunError", "RunFolder"]
