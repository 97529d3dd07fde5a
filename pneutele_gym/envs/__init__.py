"""Gymnasium environments."""

from pneutele_gym.envs.config import ACTION_MODES, CONTROL_PERIOD, TeleopConfig
from pneutele_gym.envs.observation import OBS_FIELDS, OBS_INDEX, OBS_NAMES
from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv

__all__ = ["PneumaticTeleopEnv", "TeleopConfig", "OBS_FIELDS", "OBS_INDEX", "OBS_NAMES", "ACTION_MODES",
           "CONTROL_PERIOD"]
