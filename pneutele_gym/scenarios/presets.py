"""Named scenarios, selected with ``gym.make("PneumaticTeleop-v0", scenario=NAME)``.

================  ===========================================================================================
``paper-step``    Section 3 of the paper (Figs. 2, 3): constant hand force F_h = 1 N from rest at x = 0,
                  a 100 N/m spring in contact from x = 0 (eq. 22), both chambers at 3 bar.
``soft-spring``   Fig. 5 in simulation: periodic hand motion 0.10 -> 0.20 m (0.25 Hz) through free space
                  into a 1.2 kN/m spring whose free end is at 0.15 m.
``stiff-spring``  Fig. 6 in simulation: the same motion against a 10 kN/m spring at 0.18 m.
``human-force``   Fig. 7 in simulation: periodic motion about 0.15 m while a human pushes the slave's handle
                  with a random smooth force of 70 N peak, both resistive and assistive.
``free-space``    Periodic motion with nothing touching the slave.
``mixed``         The training distribution (default): a new draw at every reset of operator (periodic,
                  random or step motion), spring (none or 300 N/m - 5 kN/m, contact 0.12-0.30 m) and human
                  force (none, or 20-60 N in any of the three modes). Held-out evaluation should use
                  settings outside these ranges (e.g. the 10 kN/m spring, a 70 N human, 100 N/m).
================  ===========================================================================================
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from typing import Any, TypeVar

import numpy as np

from pneutele_gym.scenarios.contacts import Combined, FreeSpace, HumanForce, SlaveEnvironment, Spring
from pneutele_gym.scenarios.operators import (
    ConstantForce,
    Operator,
    PeriodicMotion,
    RandomMotion,
    StepSequence,
)
from pneutele_gym.scenarios.scenario import Scenario

_T = TypeVar("_T")
_DEFAULTS: dict[type, dict[str, Any]] = {}
_LOG_K_MIN, _LOG_K_MAX = float(np.log(300.0)), float(np.log(5000.0))  #: the spring stiffness's log-uniform range
_HUMAN_MODES = ("push", "resistive", "assistive")


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """``rng.uniform(low, high)`` for floats ``low < high``: numpy draws it as ``low + (high - low) * rng.random()``
    (the same number, from the same bits; test_scenarios checks it), which costs less than ``uniform``'s call."""
    return low + (high - low) * rng.random()


def _drawn(cls: type[_T], **values: Any) -> _T:
    """``cls(**values)`` for a frozen dataclass of this module's draws, without its constructor's checks: every
    value is drawn inside the ranges those checks accept (test_scenarios checks that the two construct equal
    objects)."""
    defaults = _DEFAULTS.get(cls)
    if defaults is None:
        defaults = _DEFAULTS[cls] = {f.name: f.default for f in fields(cls)  # type: ignore[arg-type]
                                     if f.default is not MISSING}
    obj = object.__new__(cls)
    attrs = obj.__dict__
    attrs.update(defaults)
    attrs.update(values)
    return obj


@dataclass(frozen=True)
class MixedScenario(Scenario):
    """The randomized training mix: :meth:`sample` draws a concrete :class:`Scenario` from ``rng``."""

    operator: Operator = PeriodicMotion()
    environment: SlaveEnvironment = FreeSpace()
    name: str = "mixed"

    def load_bounds(self) -> dict[str, float]:
        # the stiffest draw of sample(): a 5 kN/m spring, no contact damping, a 60 N resistive human at its switch's
        # velocity scale (peak / max_damping unless given)
        return {"spring_stiffness": 5000.0, "spring_damping": 0.0,
                "velocity_damper": 60.0 / HumanForce(peak=60.0).velocity_scale,
                "grip_stiffness": 0.0, "grip_damping": 0.0}

    def spring_preload(self, start: float | None = None) -> tuple[float, float, str]:
        # the stiffest drawn spring (5 kN/m) with its contact at the lowest draw (0.12 m), the start at the highest
        # (0.26 m: a random motion starts 0.06 m above the drawn 0.06-0.20 m)
        x0 = 0.26 if start is None else float(start)
        return 5000.0, max(x0 - 0.12, 0.0), "the mixed scenario's stiffest spring (5 kN/m, contact 0.12 m)"

    def sample(self, rng: np.random.Generator) -> Scenario:
        start = _uniform(rng, 0.06, 0.20)
        kind = int(rng.integers(3))
        if kind == 0:
            op: Operator = _drawn(
                PeriodicMotion, start=start, amplitude=_uniform(rng, 0.02, 0.08), frequency=_uniform(rng, 0.1, 0.6),
            )
        elif kind == 1:
            op = _drawn(RandomMotion, start=start + 0.06, amplitude=_uniform(rng, 0.02, 0.06))
        else:
            n = 3
            times = np.sort(rng.uniform(0.2, 8.0, n))
            pos = rng.uniform(0.05, 0.30, n)
            op = _drawn(StepSequence, start=start, positions=tuple(pos.tolist()), times=tuple(times.tolist()))
        parts: list[SlaveEnvironment] = []
        if rng.random() < 0.6:
            parts.append(_drawn(Spring, stiffness=float(np.exp(_uniform(rng, _LOG_K_MIN, _LOG_K_MAX))),
                                contact=_uniform(rng, 0.12, 0.30)))
        if rng.random() < 0.5:
            mode = _HUMAN_MODES[int(rng.integers(3))]
            parts.append(_drawn(HumanForce, peak=_uniform(rng, 20.0, 60.0), mode=mode))
        env: SlaveEnvironment = FreeSpace()
        if parts:
            env = _drawn(Combined, parts=tuple(parts), _flat_parts=tuple(parts))  # at most one spring, none nested
        return _drawn(Scenario, operator=op, environment=env, start=op.start_position(), name="mixed")


def _presets() -> dict[str, Scenario]:
    periodic = PeriodicMotion(start=0.10, amplitude=0.05, frequency=0.25)
    return {
        "paper-step": Scenario(ConstantForce(1.0), Spring(100.0, contact=0.0), start=0.0, name="paper-step"),
        "soft-spring": Scenario(periodic, Spring(1200.0, contact=0.15), name="soft-spring"),
        "stiff-spring": Scenario(periodic, Spring(10000.0, contact=0.18), name="stiff-spring"),
        "human-force": Scenario(
            PeriodicMotion(start=0.10, amplitude=0.05, frequency=0.25), HumanForce(peak=70.0), name="human-force"
        ),
        "free-space": Scenario(periodic, FreeSpace(), name="free-space"),
        "mixed": MixedScenario(),
    }


PRESETS: dict[str, Scenario] = _presets()


def make_scenario(spec: str | Scenario) -> Scenario:
    """A scenario from a preset name or a :class:`Scenario` instance."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ValueError(f"unknown scenario {spec!r}; known: {sorted(PRESETS)}")
        return PRESETS[spec]
    raise TypeError(f"scenario must be a preset name or a Scenario, got {type(spec).__name__}")
