"""Gymnasium environments."""

from pneutele_gym.envs.observation import OBS_FIELDS, OBS_INDEX, OBS_NAMES
from pneutele_gym.envs.teleop_env import ACTION_MODES, CONTROL_PERIOD, PneumaticTeleopEnv

__all__ = ["PneumaticTeleopEnv", "OBS_FIELDS", "OBS_INDEX", "OBS_NAMES", "ACTION_MODES", "CONTROL_PERIOD"]
