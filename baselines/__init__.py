"""The benchmark suite, the tuning of the classical baselines, and the benchmark that compares them with learned
controllers.

Run as modules from the repository root (not installed by ``pip install -e .``; a top-level package named
``baselines`` collides with an old PyPI package, see docs/learning.md)::

    python -m baselines.tune --controller smc      # tune a baseline's gains (smc, bl-smc, pid), runs/tune/
    python -m baselines.benchmark         # every policy on the held-out suite: tables and plots

Modules:

* :mod:`baselines.tune`: one tuner for the SMC, the boundary-layer SMC and the PID: the env's reward on
  training-mix episodes, one budget.
* :mod:`baselines.suite`: the fixed held-out benchmark scenarios.
* :mod:`baselines.benchmark`: the benchmark command (Markdown and CSV tables, PNG plots, Lyapunov exponents).
* :mod:`baselines.score`: the per-scenario score of a benchmark's episodes.

The controllers themselves are the library's: the paper's SMC, its tuned and boundary-layer bases with their
shipped gains, and the PID (:mod:`pneutele_gym.control`); so are the rollout and the metrics
(:mod:`pneutele_gym.envs.rollout`, :mod:`pneutele_gym.envs.metrics`). ``baselines`` imports the library, never
``agents`` (tests/docs/test_house.py).

Pure PPO (no SMC underneath) is trained by ``python -m agents.train --action-mode direct`` and shipped beside the
residual policy under ``agents/trained/``; the benchmark loads those runs' files from there
(:func:`pneutele_gym.policies.load_policy`).
"""

#: Marks this package as the repository's own (the old PyPI ``baselines`` has no such attribute).
PNEUTELE_BASELINES = True
