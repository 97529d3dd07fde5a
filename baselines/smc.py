"""The SMC reference: the paper's sliding mode control (eqs. 12-21) with the paper's gains.

The environment evaluates the control law itself at every 2 ms sample (from the plant state, with
``SMCGains()`` = delta 60 rad/s, K_rb 3000, a 1e4 unless ``gains=`` says otherwise) and reports it in the
observation; :class:`pneutele_gym.control.SMCPolicy` applies it. In ``direct`` mode it returns the normalized SMC
command, in ``residual`` mode a zero residual; both give the same closed loop bit for bit (tests/test_agents.py).
"""

from __future__ import annotations

from pneutele_gym.control import SMCPolicy
from pneutele_gym.params import SMCGains

PAPER_GAINS = SMCGains()


def smc_policy(action_mode: str = "direct") -> SMCPolicy:
    """The SMC reference policy for an environment in ``action_mode``."""
    return SMCPolicy(action_mode)
