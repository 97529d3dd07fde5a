"""Stability maps: the largest Lyapunov exponent over a grid of two parameters, computed in parallel.

    from pneutele_gym.stability.studies.sweep import stability_map
    m = stability_map("env", x=("K_rb", [300, 1000, 3000]), y=("stiffness", [1200, 5000, 10000]),
                      scenario="soft-spring", t_final=2.0, backend="processes")
    m.plot("map.png"); m.to_csv("map.csv")

Every grid point is one call of a module-level *point function* with the two parameter values as keywords,
returning ``(largest exponent [1/s], its standard error)``. The same point function runs serially, in local
processes (``backend="processes"``, :class:`concurrent.futures.ProcessPoolExecutor`) or on Ray
(``backend="ray"``, an optional extra: ``pip install pneutele-gym[ray]``), so results do not depend on the
backend. Two point functions ship:

* ``"env"`` (:func:`env_point`): the sampled closed loop of ``PneumaticTeleop-v0`` under SMC (or a residual
  policy loaded from a path), via :func:`~pneutele_gym.stability.loop.closed_loop.closed_loop_spectrum`. A parameter
  name may be an SMC gain (``delta``, ``K_rb``, ``a``), any ``PneumaticParams`` field, ``stiffness`` or
  ``contact`` of the scenario's spring, a constant channel delay [s] (``delay`` for both directions,
  ``delay_to_slave``, ``delay_to_master``), or an environment option such as ``residual_scale``.
* ``"paper"`` (:func:`paper_point`): the continuous closed loop of eq. 31 with keyword overrides
  (``paper_closed_loop(**overrides)``), via :func:`~pneutele_gym.stability.flows.flow.lyapunov_spectrum`.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneutele_gym.params import PneumaticParams, SMCGains, check_positive

BACKENDS = ("serial", "processes", "ray")
_GAIN_NAMES = {f.name for f in dataclasses.fields(SMCGains)}
_PARAM_NAMES = {f.name for f in dataclasses.fields(PneumaticParams)}
_SPRING_NAMES = {"stiffness", "contact"}
_DELAY_NAMES = {"delay", "delay_to_slave", "delay_to_master"}  # [s], constant delays of the channel


def env_point_setup(scenario: str, values: dict[str, Any]) -> tuple[Any, SMCGains, PneumaticParams, dict[str, Any]]:
    """What :func:`env_point` builds from ``values`` before it simulates: (scenario, gains, plant parameters, the
    other env options). Cheap (no simulation): :func:`stability_map` calls it for every grid point first, so that
    a value out of its documented range is refused up front with the parameter's name."""
    from pneutele_gym.scenarios import Scenario, Spring, make_scenario

    gains = {k: v for k, v in values.items() if k in _GAIN_NAMES}
    params = {k: v for k, v in values.items() if k in _PARAM_NAMES}
    spring = {k: v for k, v in values.items() if k in _SPRING_NAMES}
    delays = {k: v for k, v in values.items() if k in _DELAY_NAMES}
    options = {k: v for k, v in values.items() if k not in _GAIN_NAMES | _PARAM_NAMES | _SPRING_NAMES | _DELAY_NAMES}
    if delays:
        from pneutele_gym.envs.channel import Channel

        d = delays.get("delay", 0.0)
        options["channel"] = Channel(delay_to_slave=delays.get("delay_to_slave", d),
                                     delay_to_master=delays.get("delay_to_master", d))
    scen = make_scenario(scenario)
    if spring:
        env0 = scen.environment
        if not isinstance(env0, Spring):
            raise ValueError(f"scenario {scenario!r} has no single spring to set {sorted(spring)} on")
        scen = Scenario(scen.operator, dataclasses.replace(env0, **spring), scen.start, scen.pressure, scen.name)
    return scen, SMCGains().replace(**gains), PneumaticParams().replace(**params), options


def env_point(
    *,
    scenario: str = "soft-spring",
    t_final: float = 2.0,
    t_transient: float = 0.0,
    seed: int = 0,
    policy_path: str | None = None,
    **values: Any,
) -> tuple[float, float]:
    """Largest exponent [1/s] and its standard error of the sampled closed loop with ``values`` applied."""
    import gymnasium as gym

    import pneutele_gym  # noqa: F401
    from pneutele_gym.control import SMCPolicy
    from pneutele_gym.stability.loop.closed_loop import closed_loop_spectrum

    scen, gains, params, options = env_point_setup(scenario, values)
    learned = None
    if policy_path is not None:  # a trained run folder, read without executing anything from its files
        from pneutele_gym.policies import load_policy

        learned = load_policy(policy_path)
        options.setdefault("residual_scale", learned.residual_scale)
    mode = "direct" if learned is None else learned.action_mode
    env = gym.make(
        "PneumaticTeleop-v0",
        scenario=scen,
        episode_seconds=t_final + 0.01,
        action_mode=mode,
        gains=gains,
        params=params,
        **options,
    )
    policy: Any = SMCPolicy("direct") if learned is None else learned
    res = closed_loop_spectrum(env, policy, t_final=t_final, t_transient=t_transient, k=1, seed=seed)
    return float(res.exponents[0]), float(np.asarray(res.stderr)[0])


def paper_point(*, t_final: float = 5000.0, dt: float = 1e-5, **overrides: Any) -> tuple[float, float]:
    """Largest exponent [1/s] and its standard error of eq. 31 with ``overrides`` (paper_closed_loop).

    The same integration as the Table 2 reproduction (:func:`pneutele_gym.stability.studies.paper.table2`): compiled
    right-hand side, finite-difference steps chosen at an equilibrium, exact tangent once at rest.
    """
    from pneutele_gym.stability.studies.paper import table2
    from pneutele_gym.stability.studies.paper_loop import paper_closed_loop

    res = table2(system=paper_closed_loop(**overrides), t_final=t_final, dt=dt, one_sided=False).result
    return float(res.exponents[0]), float(np.asarray(res.stderr)[0])


POINT_FUNCTIONS: dict[str, Callable[..., tuple[float, float]]] = {"env": env_point, "paper": paper_point}


@dataclass
class StabilityMap:
    """The largest exponent over a grid: ``lambda_max[i, j]`` at ``y_values[i]``, ``x_values[j]``.

    A grid point that failed (its point function raised, or returned a non-finite exponent) keeps NaN in
    ``lambda_max`` and ``stderr`` and its reason in ``errors[i, j]`` ("" for the points that ran); the summary,
    the CSV, the JSON and the plot all show it as failed, and every other point keeps its result.
    """

    x_name: str
    x_values: np.ndarray
    y_name: str
    y_values: np.ndarray
    lambda_max: np.ndarray
    stderr: np.ndarray
    backend: str
    wall_time: float
    settings: dict[str, Any] = field(default_factory=dict)
    errors: np.ndarray | None = None  #: the reason each point failed ("" where it ran), shape of ``lambda_max``

    def __post_init__(self) -> None:
        if self.errors is None:
            self.errors = np.full(np.shape(self.lambda_max), "", dtype=object)

    @property
    def failed(self) -> np.ndarray:
        """Boolean mask of the grid points that failed."""
        assert self.errors is not None
        return np.vectorize(bool, otypes=[bool])(self.errors)

    def failures(self) -> list[tuple[float, float, str]]:
        """``(y value, x value, reason)`` of every failed grid point."""
        assert self.errors is not None
        return [(float(self.y_values[i]), float(self.x_values[j]), str(self.errors[i, j]))
                for i, j in zip(*np.nonzero(self.failed), strict=True)]

    def summary(self) -> str:
        head = f"{self.y_name} \\ {self.x_name}".ljust(18) + "".join(f"{x:>14.4g}" for x in self.x_values)
        rows = [head]
        bad = self.failed
        for i, y in enumerate(self.y_values):
            cells = "".join(f"{'failed':>14}" if bad[i, j]
                            else f"{self.lambda_max[i, j]:>8.3g}+-{self.stderr[i, j]:<4.2g}"
                            for j in range(len(self.x_values)))
            rows.append(f"{y:<18.4g}{cells}")
        rows.append(f"largest exponent [1/s] +- standard error; backend {self.backend}, "
                    f"wall time {self.wall_time:.1f} s")
        fails = self.failures()
        if fails:
            rows.append(f"{len(fails)} of {bad.size} grid points failed (the others kept their results):")
            rows += [f"  {self.y_name} = {y:g}, {self.x_name} = {x:g}: {reason}" for y, x, reason in fails]
        return "\n".join(rows)

    def to_csv(self, path: str) -> None:
        """One row per grid point: the two values, the exponent and its standard error (empty for a failed
        point), ``status`` (``ok`` or ``failed``) and the failure's ``reason``."""
        assert self.errors is not None
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([self.y_name, self.x_name, "lambda_max_per_s", "stderr_per_s", "status", "reason"])
            for i, y in enumerate(self.y_values):
                for j, x in enumerate(self.x_values):
                    reason = str(self.errors[i, j])
                    if reason:
                        w.writerow([y, x, "", "", "failed", reason])
                    else:
                        w.writerow([y, x, self.lambda_max[i, j], self.stderr[i, j], "ok", ""])

    def to_dict(self) -> dict[str, Any]:
        """The map as plain JSON types: the axes, one record per grid point (``lambda_max`` and ``stderr`` are
        null and ``error`` holds the reason where a point failed), the backend, wall time and settings."""
        assert self.errors is not None
        points = []
        for i, y in enumerate(self.y_values):
            for j, x in enumerate(self.x_values):
                reason = str(self.errors[i, j])
                points.append({self.y_name: float(y), self.x_name: float(x),
                               "lambda_max": None if reason else float(self.lambda_max[i, j]),
                               "stderr": None if reason else float(self.stderr[i, j]),
                               "status": "failed" if reason else "ok", "error": reason or None})
        return {"x_name": self.x_name, "x_values": [float(v) for v in self.x_values], "y_name": self.y_name,
                "y_values": [float(v) for v in self.y_values], "points": points, "backend": self.backend,
                "wall_time": self.wall_time, "n_failed": int(self.failed.sum()),
                "settings": {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                             for k, v in self.settings.items()}}

    def to_json(self, path: str) -> None:
        import json

        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")

    def plot(self, path: str, title: str | None = None) -> None:
        """Heat map of the largest exponent (diverging colours centred on zero), values written in the cells;
        failed grid points are grey, hatched and labelled "failed"."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import TwoSlopeNorm

        lam = np.ma.masked_invalid(np.asarray(self.lambda_max, dtype=float))
        bad = self.failed
        lim = float(np.max(np.abs(lam))) if lam.count() else 1.0
        lim = lim or 1.0
        fig, ax = plt.subplots(figsize=(1.4 * len(self.x_values) + 3, 1.0 * len(self.y_values) + 2.2))
        cmap = plt.get_cmap("coolwarm").with_extremes(bad="0.8")
        im = ax.imshow(lam, origin="lower", cmap=cmap, norm=TwoSlopeNorm(0.0, -lim, lim), aspect="auto")
        ax.set_xticks(range(len(self.x_values)), [f"{v:g}" for v in self.x_values])
        ax.set_yticks(range(len(self.y_values)), [f"{v:g}" for v in self.y_values])
        ax.set_xlabel(axis_label(self.x_name))
        ax.set_ylabel(axis_label(self.y_name))
        for i in range(lam.shape[0]):
            for j in range(lam.shape[1]):
                if bad[i, j]:
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", color="0.4", lw=0))
                    ax.text(j, i, "failed", ha="center", va="center", fontsize=8, color="k")
                else:
                    ax.text(j, i, f"{lam[i, j]:.2g}\n+-{self.stderr[i, j]:.1g}", ha="center", va="center",
                            fontsize=8)
        fig.colorbar(im, ax=ax, label="largest Lyapunov exponent [1/s]")
        n_bad = int(bad.sum())
        note = f" ({n_bad} failed)" if n_bad else ""
        ax.set_title((title or f"largest exponent over {self.x_name} x {self.y_name}") + note)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)


def axis_label(name: str) -> str:
    """``name [unit]`` for a map parameter whose unit is known (gains, plant parameters, spring, delays)."""
    from pneutele_gym.params import GAIN_RANGES, PARAM_RANGES

    units = {k: v[2] for k, v in {**PARAM_RANGES, **GAIN_RANGES}.items()}
    units.update({"stiffness": "N/m", "contact": "m", "delay": "s", "delay_to_slave": "s", "delay_to_master": "s",
                  "K_ext": "N/m", "F_h": "N"})
    unit = units.get(name, "")
    return f"{name} [{unit}]" if unit else (f"{name} [-]" if name in units else name)


def _call(fn: Callable[..., tuple[float, float]], kwargs: dict[str, Any]) -> tuple[float, float, str]:
    """One grid point: ``(lambda, stderr, "")``, or ``(nan, nan, reason)`` if it raised or gave no finite
    exponent (so that one bad point does not lose the others)."""
    try:
        lam, err = fn(**kwargs)
    except Exception as exc:  # noqa: BLE001  (recorded per point; the map keeps the others)
        return math.nan, math.nan, f"{type(exc).__name__}: {exc}"
    lam, err = float(lam), float(err)
    if not math.isfinite(lam) and not (lam == -math.inf):  # -inf: exponentially stable to the float's limit
        return math.nan, math.nan, f"the point function returned lambda_max = {lam!r}"
    return lam, err, ""


def _run(fn: Callable[..., tuple[float, float]], jobs: list[dict[str, Any]], backend: str, n_workers: int
         ) -> list[tuple[float, float, str]]:
    if backend == "serial":
        return [_call(fn, kw) for kw in jobs]
    if backend == "processes":
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            return list(pool.map(_call, [fn] * len(jobs), jobs))
    try:
        import ray
    except ImportError as exc:
        raise ImportError("backend='ray' needs Ray: pip install 'pneutele-gym[ray]'") from exc
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=n_workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(_call)
        return list(ray.get([remote.remote(fn, kw) for kw in jobs]))
    finally:
        if started:
            ray.shutdown()


def stability_map(
    system: str | Callable[..., tuple[float, float]],
    *,
    x: tuple[str, Sequence[float]],
    y: tuple[str, Sequence[float]],
    backend: str = "processes",
    n_workers: int | None = None,
    **fixed: Any,
) -> StabilityMap:
    """The largest Lyapunov exponent at every point of the grid ``x`` x ``y``.

    Args:
        system: ``"env"``, ``"paper"`` or a module-level point function ``f(**kwargs) -> (lambda, stderr)``
            (it must pickle, to run in processes or on Ray).
        x, y: ``(parameter name, values)``.
        backend: ``"serial"``, ``"processes"`` (local, default) or ``"ray"``.
        n_workers: processes / Ray CPUs (default: the machine's cores).
        fixed: keyword arguments passed to every point (e.g. ``scenario=``, ``t_final=``).
    """
    fn = POINT_FUNCTIONS.get(system) if isinstance(system, str) else system
    if fn is None or not callable(fn):
        raise ValueError(f"system must be one of {sorted(POINT_FUNCTIONS)} or a callable, got {system!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    axes = []
    for label, axis in (("x", x), ("y", y)):
        if not (isinstance(axis, tuple) and len(axis) == 2 and isinstance(axis[0], str)):
            raise ValueError(f"{label} must be a (name, values) pair, got {axis!r}")
        vals = np.asarray(axis[1], dtype=np.float64)
        if vals.ndim != 1 or vals.size == 0 or not np.all(np.isfinite(vals)):
            raise ValueError(f"{label} values must be a non-empty 1-D sequence of finite numbers, got {axis[1]!r}")
        axes.append((axis[0], vals))
    (xn, xv), (yn, yv) = axes
    if xn == yn:
        raise ValueError(f"x and y must name different parameters, both are {xn!r}")
    import os

    workers = int(n_workers) if n_workers is not None else (os.cpu_count() or 1)
    check_positive("n_workers", workers)
    jobs = [fixed | {xn: float(a), yn: float(b)} for b in yv for a in xv]
    if fn is env_point:  # every value checked against its documented range before anything is simulated
        for kw in jobs:
            env_point_setup(str(kw.get("scenario", "soft-spring")),
                            {k: v for k, v in kw.items()
                             if k not in ("scenario", "t_final", "t_transient", "seed", "policy_path")})
    t0 = time.perf_counter()
    out = _run(fn, jobs, backend, workers)
    wall = time.perf_counter() - t0
    lam = np.array([o[0] for o in out]).reshape(len(yv), len(xv))
    err = np.array([o[1] for o in out]).reshape(len(yv), len(xv))
    errors = np.array([o[2] for o in out], dtype=object).reshape(len(yv), len(xv))
    return StabilityMap(xn, xv, yn, yv, lam, err, backend, wall, {"system": getattr(fn, "__name__", str(fn)),
                                                                  "n_workers": workers, **fixed}, errors)


__all__ = ["stability_map", "StabilityMap", "env_point", "paper_point", "POINT_FUNCTIONS", "BACKENDS"]
