"""pneutele-gym: bilateral teleoperation of a pneumatic actuator as a Gymnasium testbed.

``import pneutele_gym`` registers ``PneumaticTeleop-v0``::

    import gymnasium as gym
    import pneutele_gym  # noqa: F401
    env = gym.make("PneumaticTeleop-v0", scenario="soft-spring")
"""

from gymnasium.envs.registration import register, registry

from pneutele_gym import _kernel_cache
from pneutele_gym.params import PAPER_GAINS, PAPER_PARAMS, PneumaticParams, SMCGains

# before any module of the package defines a compiled kernel (params defines none): numba's cache then notices an
# edit of any compiled source (see _kernel_cache), not only of the kernel's own file
_kernel_cache.install()

__version__ = "0.1.0"
#: The environment's registered name (``gym.make(ENV_ID, ...)``).
ENV_ID = "PneumaticTeleop-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="pneutele_gym.envs.teleop_env:PneumaticTeleopEnv",
             vector_entry_point="pneutele_gym.envs.vector_env:PneumaticTeleopVectorEnv")

__all__ = ["ENV_ID", "PneumaticParams", "SMCGains", "PAPER_PARAMS", "PAPER_GAINS", "__version__"]
