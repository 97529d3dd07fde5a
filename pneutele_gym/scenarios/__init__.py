"""What surrounds the system: what the slave touches (:mod:`.contacts`), scripted operators and named presets."""

from pneutele_gym.scenarios.contacts import (
    Combined,
    EnvironmentForce,
    FreeSpace,
    FunctionForce,
    HumanForce,
    SlaveEnvironment,
    Spring,
)
from pneutele_gym.scenarios.operators import (
    OPERATORS,
    ConstantForce,
    FunctionOperator,
    Operator,
    OperatorForce,
    PeriodicMotion,
    RandomMotion,
    StepSequence,
    make_operator,
)
from pneutele_gym.scenarios.presets import PRESETS, MixedScenario, make_scenario
from pneutele_gym.scenarios.profile import Profile, smooth_random
from pneutele_gym.scenarios.scenario import Realization, Scenario, pack

__all__ = [
    "Combined", "EnvironmentForce", "FreeSpace", "FunctionForce", "HumanForce", "SlaveEnvironment", "Spring",
    "OPERATORS", "ConstantForce", "FunctionOperator", "Operator", "OperatorForce", "PeriodicMotion",
    "RandomMotion", "StepSequence", "make_operator", "PRESETS", "MixedScenario", "make_scenario", "Profile",
    "smooth_random", "Realization", "Scenario", "pack",
]
