"""Learned controllers for ``PneumaticTeleop-v0``: hyperparameters, training, evaluation and shipped models.

``agents`` (and its sibling ``baselines``) are *not* installed by ``pip install -e .``: they are run as modules
from the repository root, where the root directory is first on ``sys.path``::

    python -m agents.train --algo ppo --scenario mixed --seed 0
    python -m agents.evaluate --model agents/trained/ppo-residual-mixed/seed0

so they can never shadow, or be shadowed by, unrelated installed packages of the same generic names (an old PyPI
package is called ``baselines``). docs/learning.md explains the choice.

Modules:

* :mod:`agents.config`: the rl-zoo3-style YAML hyperparameters (``agents/hyperparams/<algo>.yml``) and
  :class:`~agents.config.TrainSpec`, a training run as a frozen, validated record.
* :mod:`agents.residual`: zero initialization of a policy's last layer, so that residual training starts at SMC.
* :mod:`agents.envs`: the training vector environment (Monitor, step timing, VecNormalize).
* :mod:`agents.policy`: loading a saved run (:func:`pneutele_gym.policies.load_policy`) and SB3 models in memory.
* :mod:`agents.callbacks`: a run's callbacks: checkpoints, validation, the rollout reward, stability while learning
  (lambda_1 of the policy's closed loop every N steps), zero initialization for rl-zoo3.
* :mod:`agents.train`, :mod:`agents.evaluate`: the two commands (``agents.train.train(spec)`` returns the run's
  :class:`pneutele_gym.runs.RunFolder`).
* :mod:`agents.ray_runner`: seed trainings as Ray tasks.

Episodes, metrics, evaluation seeds, the SMC bases and run folders are the library's (``pneutele_gym.envs.rollout``,
``pneutele_gym.envs.metrics``, ``pneutele_gym.control``, ``pneutele_gym.runs``): ``agents`` imports the
library, never ``baselines`` (tests/docs/test_house.py).
"""

#: Marks this package as the repository's own (a different installed ``agents`` has no such attribute).
PNEUTELE_AGENTS = True
