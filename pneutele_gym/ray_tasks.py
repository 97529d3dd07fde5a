"""Ray tasks for the repository's commands: :func:`ray_map` runs a function on argument tuples as Ray tasks.

Ray is optional (``pip install -e '.[ray]'``) and imported only inside :func:`ray_map`, only when a command is
asked to use it (``--ray`` or ``--ray-address``): importing :mod:`pneutele_gym`, ``agents`` or ``baselines`` never
imports it. The results come back in the order of the arguments, so a command's output does not depend on which
task finished first.

* no address, Ray not yet initialized: a local Ray instance (``num_cpus`` CPUs, default all), shut down after;
  its workers import the caller's code from ``working_dir`` (put first on their ``PYTHONPATH``);
* ``address="ray://host:port"`` (Ray Client) or ``"auto"`` / ``"host:port"`` (a cluster this machine is a node
  of): that cluster; ``working_dir`` is shipped to its workers as the job's working directory (without ``.git``,
  ``.venv`` and ``runs/``), so its nodes need the same Python packages installed, not a copy of the repository;
* Ray already initialized by the caller (a test's ``ray.init(num_cpus=2)``): that instance, left running.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: What a cluster's workers do not need of the working directory.
EXCLUDES = [".git", ".venv", "runs", "**/__pycache__", "*.db"]


def _ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise SystemExit("--ray needs Ray: pip install -e '.[ray]'") from exc
    return ray


@dataclass(frozen=True)
class RayTarget:
    """Where a command's Ray tasks run: ``address`` (None: a local instance; see :func:`ray_map`) and, for a
    local instance, ``num_cpus`` (None: all)."""

    address: str | None = None
    num_cpus: int | None = None


def ray_map(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], address: str | None = None,
            num_cpus: int | None = None, cpus_per_task: float = 1.0,
            working_dir: str | Path | None = None) -> list[Any]:
    """``[fn(*a) for a in args]``, each call a Ray task (results in the order of ``args``); ``working_dir``: the
    folder the tasks import ``fn``'s module from (the repository root for ``agents`` and ``baselines``)."""
    ray = _ray()
    started = False
    env: dict[str, Any] | None
    if not ray.is_initialized():
        if address is None:  # a local instance: the workers import the code from its folder
            env = {"env_vars": {"PYTHONPATH": str(working_dir)}} if working_dir is not None else None
            ray.init(num_cpus=num_cpus, include_dashboard=False, runtime_env=env)
        else:  # a cluster: ship the folder as the job's working directory
            env = {"working_dir": str(working_dir), "excludes": EXCLUDES} if working_dir is not None else None
            ray.init(address=address, runtime_env=env)
        started = True
    try:
        remote = ray.remote(num_cpus=cpus_per_task)(fn)
        return list(ray.get([remote.remote(*a) for a in args]))
    finally:
        if started:
            ray.shutdown()


__all__ = ["EXCLUDES", "RayTarget", "ray_map"]
