"""Control laws: the paper's sliding mode controller, sampled (for the environment) and continuous."""

from pneutele_gym.control.smc import SMCPolicy, smc_law

__all__ = ["SMCPolicy", "smc_law"]
