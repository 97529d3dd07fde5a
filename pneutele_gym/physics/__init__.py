"""The model as pure compiled functions (numba): valve flow, LuGre friction, chambers, piston with end stops,
master arm, the assembled right-hand side and the fixed-step RK4 integrator.

Every consumer (single env, vector env, continuous-time closed loop, stability evaluator) calls these same
functions; the state layout is fixed by the ``X_*`` indices in :mod:`pneutele_gym.physics.state`.
"""

from pneutele_gym.physics.state import NX, STATE_NAMES, X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, X_XV, X_Z

__all__ = ["NX", "X_XS", "X_VS", "X_P1", "X_P2", "X_XV", "X_Z", "X_XM", "X_VM", "STATE_NAMES"]
