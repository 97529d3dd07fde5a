"""The fixed held-out benchmark suite: scenarios and seeds that the training mix does not contain.

The ``mixed`` training preset (pneutele_gym/scenarios/presets.py) draws periodic motions of 0.02-0.08 m at
0.1-0.6 Hz, random motions of 0.02-0.06 m in the 0.05-0.6 Hz band, sequences of 3 steps, springs of
300 N/m - 5 kN/m and human forces of 20-60 N. Every scenario below leaves those ranges in at least one named
setting, and episodes are reset with seeds from :data:`pneutele_gym.envs.metrics.EVAL_SEED_BASE` (training uses
seeds below 1000 per training seed, ``agents.envs.TRAIN_SEED_STRIDE``; the gain tuning, :mod:`baselines.tune`, uses
500 and up of the mix).

The training mix also randomizes the plant per episode (:data:`TRAINING_SPREADS`: +-10-15 % on mass, friction and
the valve, smaller on supply pressure and temperature) while every controller keeps the nominal model. The
``mismatch-*`` scenarios put the plant outside those spreads (+-20-30 % on mass, friction and valve gain) with
operators and environments inside the mix, so they measure robustness to model error alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pneutele_gym.params import PlantRandomization, PneumaticParams
from pneutele_gym.scenarios import (
    Combined,
    FreeSpace,
    HumanForce,
    PeriodicMotion,
    RandomMotion,
    Scenario,
    Spring,
    StepSequence,
)

__all__ = ["BenchScenario", "HELD_OUT", "TINY", "TRAINING_SPREADS", "suite", "training_env_kwargs"]

#: Plant randomization of the training mix (learners and tuned baselines alike); relative half-widths.
TRAINING_SPREADS = PlantRandomization(mass=0.1, lugre=0.15, viscous=0.15, discharge=0.1, valve_gain=0.1,
                                      valve_tau=0.15, dead_volume=0.1, supply_pressure=0.05, temperature=0.03)


def training_env_kwargs() -> dict[str, Any]:
    """The ``gym.make`` options of the training mix: the ``mixed`` preset with :data:`TRAINING_SPREADS`."""
    return {"scenario": "mixed", "plant_randomization": TRAINING_SPREADS.to_dict()}


def mismatched_plant(**factors: float) -> PneumaticParams:
    """The nominal plant with parameters multiplied by ``factors`` (``lugre`` scales F_c, F_s, sigma_0, sigma_1)."""
    nominal = PneumaticParams()
    changes: dict[str, float] = {}
    for name, f in factors.items():
        for field_name in (("F_c", "F_s", "sigma_0", "sigma_1") if name == "lugre" else (name,)):
            changes[field_name] = getattr(nominal, field_name) * f
    return nominal.replace(**changes)


@dataclass(frozen=True)
class BenchScenario:
    """A named held-out scenario and why it is outside the training mix."""

    name: str
    scenario: Scenario
    held_out: str  #: the setting(s) outside the training ranges
    seconds: float = 10.0
    #: extra ``gym.make`` options (a mismatched plant: ``params`` apart from the nominal ``controller_params``)
    env_kwargs: dict[str, Any] = field(default_factory=dict)


def _held_out() -> tuple[BenchScenario, ...]:
    periodic = PeriodicMotion(start=0.10, amplitude=0.05, frequency=0.25)
    return (
        BenchScenario("stiff-10k", Scenario(periodic, Spring(10_000.0, contact=0.18), name="stiff-10k"),
                      "10 kN/m spring (mix: 0.3-5 kN/m), the paper's stiff environment"),
        BenchScenario("soft-100", Scenario(PeriodicMotion(0.10, 0.06, 0.25), Spring(100.0, contact=0.12),
                                           name="soft-100"),
                      "100 N/m spring (mix: >= 300 N/m), the paper's simulated spring"),
        BenchScenario("human-70", Scenario(PeriodicMotion(0.10, 0.05, 0.25), HumanForce(peak=70.0), name="human-70"),
                      "70 N human force (mix: 20-60 N), the paper's Fig. 7"),
        BenchScenario("fast-periodic", Scenario(PeriodicMotion(0.12, 0.04, 0.9), Spring(2000.0, contact=0.14),
                                                name="fast-periodic"),
                      "0.9 Hz periodic motion (mix: <= 0.6 Hz) into a 2 kN/m spring"),
        BenchScenario("wide-random", Scenario(RandomMotion(start=0.16, amplitude=0.09, band=(0.3, 1.0)), FreeSpace(),
                                              name="wide-random"),
                      "random motion of 0.09 m in the 0.3-1.0 Hz band (mix: <= 0.06 m, <= 0.6 Hz)"),
        BenchScenario("steps-stiff-human",
                      Scenario(StepSequence(0.10, (0.16, 0.22, 0.12, 0.20, 0.14), (0.5, 2.5, 4.5, 6.5, 8.5)),
                               Combined((Spring(8000.0, contact=0.18), HumanForce(peak=70.0, mode="resistive"))),
                               name="steps-stiff-human"),
                      "5 steps (mix: 3) into an 8 kN/m spring with a 70 N resistive human"),
        BenchScenario("mismatch-heavy", Scenario(periodic, Spring(1000.0, contact=0.14), name="mismatch-heavy"),
                      "plant mass, LuGre and viscous friction +30 % (mix: +-10/15/15 %), 1 kN/m spring",
                      env_kwargs={"params": mismatched_plant(M=1.3, lugre=1.3, B=1.3),
                                  "controller_params": PneumaticParams()}),
        BenchScenario("mismatch-valve", Scenario(RandomMotion(start=0.16, amplitude=0.05), FreeSpace(),
                                                 name="mismatch-valve"),
                      "valve gain -25 %, time constant +30 %, discharge coefficient -20 % (mix: +-10/15/10 %)",
                      env_kwargs={"params": mismatched_plant(K_v=0.75, tau=1.3, C=0.8),
                                  "controller_params": PneumaticParams()}),
        BenchScenario("mismatch-light", Scenario(periodic, Spring(4000.0, contact=0.16), name="mismatch-light"),
                      "plant mass -25 %, LuGre friction -30 %, valve gain +25 % (mix: +-10/15/10 %), 4 kN/m spring",
                      env_kwargs={"params": mismatched_plant(M=0.75, lugre=0.7, K_v=1.25),
                                  "controller_params": PneumaticParams()}),
    )


HELD_OUT: tuple[BenchScenario, ...] = _held_out()
#: A one-scenario, fraction-of-a-second suite for tests.
TINY: tuple[BenchScenario, ...] = (BenchScenario(HELD_OUT[0].name, HELD_OUT[0].scenario, HELD_OUT[0].held_out, 0.2),)


def suite(name: str) -> tuple[BenchScenario, ...]:
    """``"held-out"`` (the benchmark) or ``"tiny"`` (tests)."""
    table = {"held-out": HELD_OUT, "tiny": TINY}
    if name not in table:
        raise ValueError(f"unknown suite {name!r}; known: {sorted(table)}")
    return table[name]
