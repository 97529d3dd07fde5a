"""Seed trainings as Ray tasks (``python -m agents.train --seed 0 1 2 --ray``), by
:func:`pneutele_gym.ray_tasks.ray_map`.

Ray is optional (``pip install -e '.[ray]'``) and imported only when a command is asked to use it; the local
instance, a cluster (``--ray-address``) or a caller's own instance are :func:`~pneutele_gym.ray_tasks.ray_map`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pneutele_gym.ray_tasks import ray_map

REPO = Path(__file__).resolve().parents[1]


def _train_one(cfg: Any, seed: int, kwargs: dict[str, Any], threads: int) -> str:
    import torch

    from agents.train import train

    torch.set_num_threads(max(1, threads))
    return str(train(cfg, seed, **kwargs))


def train_seeds(cfg: Any, seeds: Sequence[int], kwargs: dict[str, Any], address: str | None = None,
                threads: int = 1) -> list[Path]:
    """``agents.train.train(cfg, seed, **kwargs)`` for every seed as Ray tasks; the run directories, in order.

    Each run is the same as a local one with that seed (the seed decides everything a run draws). The run
    folders are written by the tasks where they run: on a cluster, ``kwargs["log_folder"]`` must be a folder every
    node shares (a network file system), or the runs stay on the nodes that trained them.
    """
    kwargs = {**kwargs, "progress_bar": False}  # tasks' bars would interleave
    if address is None:  # a local instance: the folders are the driver's, whatever the workers' directory
        kwargs.update({k: Path(v).resolve() for k, v in kwargs.items()
                       if k in ("log_folder", "run_dir", "init_from") and v is not None})
    return [Path(p) for p in ray_map(_train_one, [(cfg, s, kwargs, threads) for s in seeds], address=address,
                                     cpus_per_task=max(1, threads), working_dir=REPO)]
