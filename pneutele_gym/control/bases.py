"""The named SMC bases: the paper's SMC, the same law with tuned gains, and the boundary-layer SMC.

The environment evaluates the control law itself at every 2 ms sample (from the plant state, with its
``gains=``: ``SMCGains()`` = delta 60 rad/s, K_rb 3000, a 1e4 unless told otherwise) and reports it in the
observation; :class:`pneutele_gym.control.SMCPolicy` applies it. In ``direct`` mode it returns the normalized SMC
command, in ``residual`` mode a zero residual; both give the same closed loop bit for bit (tests/agents/test_agents.py).
A base is therefore a set of gains for the environment (:func:`base_gains`), and the same policy on top:

* ``paper-smc``: the paper's gains, the reference of every comparison.
* ``tuned-smc``: the paper's law, tanh(a S), with delta, K_rb and a tuned by the repository's tuner
  (``python -m baselines.tune --controller smc``; :data:`SMC_GAINS_FILE`).
* ``bl-smc``: the boundary-layer law, sat(S / phi) in place of tanh(a S) (``SMCGains(phi=...)`` > 0,
  :func:`pneutele_gym.control.smc.switching`), with delta, K_rb and phi tuned alike (:data:`BL_SMC_GAINS_FILE`).

The tuned gains ship as package data, ``pneutele_gym/control/tuned/*.yml``.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from pneutele_gym.params import SMCGains, check_finite

PAPER_GAINS = SMCGains()
TUNED_DIR = Path(__file__).resolve().parent / "tuned"
SMC_GAINS_FILE = TUNED_DIR / "smc_gains.yml"
BL_SMC_GAINS_FILE = TUNED_DIR / "bl_smc_gains.yml"
#: The named SMC bases: name -> gains file (None: the paper's gains).
SMC_BASES: dict[str, Path | None] = {"paper-smc": None, "tuned-smc": SMC_GAINS_FILE, "bl-smc": BL_SMC_GAINS_FILE}


def load_smc_gains(path: str | Path) -> SMCGains:
    """Tuned SMC gains from a YAML file written by the tuner (key ``gains``)."""
    with Path(path).open() as fh:
        data = yaml.safe_load(fh) or {}
    gains = data.get("gains")
    if not isinstance(gains, dict):
        raise ValueError(f"{path} has no 'gains' mapping")
    return SMCGains(**{k: check_finite(f"{path}: {k}", v) for k, v in gains.items()})


def base_gains(name: str) -> SMCGains:
    """The gains of a named SMC base (``paper-smc``, ``tuned-smc``, ``bl-smc``)."""
    if name not in SMC_BASES:
        raise ValueError(f"unknown SMC base {name!r}; known: {sorted(SMC_BASES)}")
    path = SMC_BASES[name]
    if path is None:
        return PAPER_GAINS
    if not path.exists():
        raise FileNotFoundError(f"base {name!r} needs its tuned gains {path} (python -m baselines.tune)")
    return load_smc_gains(path)
