"""pneutele-gym: bilateral teleoperation of a pneumatic actuator as a Gymnasium testbed.

``import pneutele_gym`` registers ``PneumaticTeleop-v0``::

    import gymnasium as gym
    import pneutele_gym  # noqa: F401
    env = gym.make("PneumaticTeleop-v0", scenario="soft-spring")
"""

from gymnasium.envs.registration import register, registry

from pneutele_gym.params import PAPER_GAINS, PAPER_PARAMS, PneumaticParams, SMCGains

__version__ = "0.1.0"

if "PneumaticTeleop-v0" not in registry:
    register(id="PneumaticTeleop-v0", entry_point="pneutele_gym.envs.teleop_env:PneumaticTeleopEnv",
             vector_entry_point="pneutele_gym.envs.vector_env:PneumaticTeleopVectorEnv")

__all__ = ["PneumaticParams", "SMCGains", "PAPER_PARAMS", "PAPER_GAINS", "__version__"]
