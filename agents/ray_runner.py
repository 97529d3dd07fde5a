"""Seed trainings as Ray tasks (``python -m agents.train --seed 0 1 2 --ray``), by
:func:`pneutele_gym.ray_tasks.ray_map`.

Ray is optional (``pip install -e '.[ray]'``) and imported only when a command is asked to use it; the local
instance, a cluster (``--ray-address``) or a caller's own instance are :func:`~pneutele_gym.ray_tasks.ray_map`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agents.config import TrainSpec
    from pneutele_gym.runs import RunFolder

from pneutele_gym.ray_tasks import ray_map

REPO = Path(__file__).resolve().parents[1]


def _train_one(spec: TrainSpec, threads: int) -> RunFolder:
    import torch

    from agents.train import train

    torch.set_num_threads(max(1, threads))
    return train(spec)


def train_seeds(spec: TrainSpec, address: str | None = None, threads: int = 1) -> list[RunFolder]:
    """``agents.train.train`` for every seed of the ``agents.config.TrainSpec`` as Ray tasks; the run folders
    (``pneutele_gym.runs.RunFolder``), in order.

    Each run is the same as a local one with that seed (the seed decides everything a run draws). The run
    folders are written by the tasks where they run: on a cluster, ``spec.log_folder`` must be a folder every
    node shares (a network file system), or the runs stay on the nodes that trained them.
    """
    spec = spec.replace(progress_bar=False)  # tasks' bars would interleave
    if address is None:  # a local instance: the folders are the driver's, whatever the workers' directory
        spec = spec.replace(**{k: Path(v).resolve() for k in ("log_folder", "run_dir", "init_from")
                               if (v := getattr(spec, k)) is not None})
    return list(ray_map(_train_one, [(spec.for_seed(s), threads) for s in spec.seeds], address=address,
                        cpus_per_task=max(1, threads), working_dir=REPO))
