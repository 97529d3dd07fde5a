"""Trained policies from files, without running any code stored in them.

:func:`load_policy` reads a training run folder (or one of its weight files) and returns a policy with the
``predict(obs, deterministic=True)`` interface of :class:`pneutele_gym.control.SMCPolicy`: raw observations of
``PneumaticTeleop-v0`` in, the frozen training normalization applied, the deterministic action out, with the
shapes and values stable-baselines3's own ``model.predict`` gives after ``VecNormalize.normalize_obs``.

A run folder in the safe format holds::

    config.yml           algorithm, env_kwargs (action mode, residual scale), hyperparameters (network
                         architecture, activation, normalize), and a ``policy_files`` entry naming the two below
    policy.pt            the policy network's weights: a torch state dict, read with ``torch.load(weights_only=True)``
    normalization.json   the observation statistics (mean, variance, epsilon, clip) as plain numbers, if the run
                         normalized its observations (an ``.npz`` of the same arrays is read too, without pickle)

Nothing in these files is executed: YAML is read with ``yaml.safe_load``, the weights with torch's weights-only
unpickler (tensors and plain containers only), the statistics with ``json`` or ``numpy.load(allow_pickle=False)``.
The network is rebuilt from ``config.yml`` (PPO's Gaussian MLP policy, SAC's and TD3's MLP actors) and its weights
are loaded into it.

stable-baselines3's own files are different: ``vecnormalize.pkl`` is a pickle and the ``data`` entry of a
``model.zip`` holds cloudpickled objects, and unpickling either runs whatever code a crafted file asks for. They are
read only with ``trusted=True`` (see :func:`load_policy`), and :func:`convert_sb3_run` turns a trusted SB3 run into
the safe format. Without ``trusted=True``, a ``model.zip`` is only ever opened as a zip archive to read its
``policy.pth`` weights entry with the weights-only unpickler; its ``data`` entry is never read.

Pure numpy and torch: stable-baselines3 is imported only on the ``trusted=True`` path.

Modules: :mod:`~pneutele_gym.policies.files` (the safe files: reading, writing, :class:`PolicyFileError`),
:mod:`~pneutele_gym.policies.actors` (SB3's MLP actors in torch), :mod:`~pneutele_gym.policies.loaded`
(:class:`LoadedPolicy`, :class:`TrustedSB3Policy`, :func:`load_policy`, :func:`convert_sb3_run`).
"""

from pneutele_gym.policies.actors import build_actor, load_weights_into
from pneutele_gym.policies.files import (
    ALGOS,
    FORMAT,
    ObsNormalization,
    PolicyFileError,
    read_config,
    read_normalization,
    read_weights,
    save_policy,
)
from pneutele_gym.policies.loaded import (
    DEFAULT_RESIDUAL_SCALE,
    ActorIO,
    LoadedPolicy,
    TrustedSB3Policy,
    convert_sb3_run,
    load_policy,
)
from pneutele_gym.runs import CONFIG_FILE, NORMALIZATION_FILE, SB3_MODEL_FILE, SB3_VECNORM_FILE, WEIGHTS_FILE

__all__ = [
    "ALGOS", "ActorIO", "CONFIG_FILE", "DEFAULT_RESIDUAL_SCALE", "FORMAT", "NORMALIZATION_FILE", "SB3_MODEL_FILE",
    "SB3_VECNORM_FILE", "WEIGHTS_FILE", "LoadedPolicy", "ObsNormalization", "PolicyFileError", "TrustedSB3Policy",
    "build_actor", "convert_sb3_run", "load_policy", "load_weights_into", "read_config",
    "read_normalization", "read_weights", "save_policy",
]
