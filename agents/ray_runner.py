"""Ray tasks for the repository's scripts: the benchmark's episodes and spectra, seed trainings, tuning workers.

Ray is optional (``pip install -e '.[ray]'``) and imported only here, only when a command is asked to use it
(``--ray`` or ``--ray-address``): importing :mod:`pneutele_gym`, :mod:`agents` or :mod:`baselines` never imports
it. :func:`ray_map` runs a function on argument tuples as Ray tasks and returns the results in the order of the
arguments, so a command's output does not depend on which task finished first.

* no address, Ray not yet initialized: a local Ray instance (``num_cpus`` CPUs, default all), shut down after;
* ``address="ray://host:port"`` (Ray Client) or ``"auto"`` / ``"host:port"`` (a cluster this machine is a node
  of): that cluster; the repository is shipped to its workers as the job's working directory (without ``.git``,
  ``.venv`` and ``runs/``), so its nodes need the same Python packages installed, not a copy of the repository;
* Ray already initialized by the caller (a test's ``ray.init(num_cpus=2)``): that instance, left running.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agents.config import TrainSpec
    from pneutele_gym.runs import RunFolder

REPO = Path(__file__).resolve().parents[1]
#: What a cluster's workers do not need of the repository.
EXCLUDES = [".git", ".venv", "runs", "**/__pycache__", "*.db"]


def _ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise SystemExit("--ray needs Ray: pip install -e '.[ray]'") from exc
    return ray


def ray_map(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], address: str | None = None,
            num_cpus: int | None = None, cpus_per_task: float = 1.0) -> list[Any]:
    """``[fn(*a) for a in args]``, each call a Ray task (results in the order of ``args``)."""
    ray = _ray()
    started = False
    if not ray.is_initialized():
        if address is None:  # a local instance: the workers import the repository from its folder
            runtime_env = {"env_vars": {"PYTHONPATH": str(REPO)}}
            ray.init(num_cpus=num_cpus, include_dashboard=False, runtime_env=runtime_env)
        else:  # a cluster: ship the repository as the job's working directory
            ray.init(address=address, runtime_env={"working_dir": str(REPO), "excludes": EXCLUDES})
        started = True
    try:
        remote = ray.remote(num_cpus=cpus_per_task)(fn)
        return list(ray.get([remote.remote(*a) for a in args]))
    finally:
        if started:
            ray.shutdown()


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
                        cpus_per_task=max(1, threads)))
