"""Control laws: the paper's sliding mode controller, sampled (for the environment) and continuous, its named
bases (paper, tuned, boundary layer), the PID baseline, and what a policy is (:class:`Policy`)."""

from pneutele_gym.control.bases import SMC_BASES, base_gains, load_smc_gains
from pneutele_gym.control.pid import PIDGains, PIDPolicy, load_pid_gains
from pneutele_gym.control.policy import ObservationPolicy, Policy
from pneutele_gym.control.smc import SMCLaw, SMCPolicy, smc_law

__all__ = ["SMC_BASES", "ObservationPolicy", "PIDGains", "PIDPolicy", "Policy", "SMCLaw", "SMCPolicy",
           "base_gains", "load_pid_gains", "load_smc_gains", "smc_law"]
