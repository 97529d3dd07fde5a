"""Analysis-ready systems and studies built on the model: the paper's continuous-time closed loop (eq. 31,
:mod:`.paper_loop`) and the integrator's substep convergence study (:mod:`.convergence`)."""

from pneutele_gym.analysis.paper_loop import STATE_NAMES, PaperClosedLoop, paper_closed_loop

__all__ = ["paper_closed_loop", "PaperClosedLoop", "STATE_NAMES"]
