"""The model as pure compiled functions (numba): valve flow, LuGre friction, chambers, piston with end stops,
master arm, the assembled right-hand side and the fixed-step RK4 integrator.

Every consumer (single env, vector env, continuous-time closed loop, stability evaluator) calls these same
functions; the state layout is :data:`pneutele_gym.layout.STATE`, read through its generated ``X_*`` indices
(:mod:`pneutele_gym._indices`).
"""
