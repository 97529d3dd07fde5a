"""The fixed held-out benchmark suite: scenarios and seeds that the training mix does not contain.

The ``mixed`` training preset (pneutele_gym/scenarios/presets.py) draws periodic motions of 0.02-0.08 m at
0.1-0.6 Hz, random motions of 0.02-0.06 m in the 0.05-0.6 Hz band, sequences of 3 steps, springs of
300 N/m - 5 kN/m and human forces of 20-60 N. Every scenario below leaves those ranges in at least one named
setting, and episodes are reset with seeds from :data:`EVAL_SEED_BASE` (training uses seeds below 1000 per
training seed, ``agents.envs.TRAIN_SEED_STRIDE``; the PID tuning uses 500-507 of the mix).
"""

from __future__ import annotations

from dataclasses import dataclass

from agents.evaluate import EVAL_SEED_BASE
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

__all__ = ["EVAL_SEED_BASE", "BenchScenario", "HELD_OUT", "TINY", "suite"]


@dataclass(frozen=True)
class BenchScenario:
    """A named held-out scenario and why it is outside the training mix."""

    name: str
    scenario: Scenario
    held_out: str  #: the setting(s) outside the training ranges
    seconds: float = 10.0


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
