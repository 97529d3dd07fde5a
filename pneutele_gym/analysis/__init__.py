"""Analysis-ready systems: the paper's continuous-time closed loop (eq. 31)."""

from pneutele_gym.analysis.closed_loop import STATE_NAMES, PaperClosedLoop, paper_closed_loop

__all__ = ["paper_closed_loop", "PaperClosedLoop", "STATE_NAMES"]
