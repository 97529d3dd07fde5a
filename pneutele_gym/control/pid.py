"""PID control with velocity feedforward: the simple baseline practitioners try first.

The valve command about its 5 V neutral [V] is

    u = -(k_p e + k_d e_dot + k_i int_e) + k_v v_m

with e = x_s - x_m the tracking error, e_dot its rate, int_e its integral (the environment's trapezoidal integral
at the 2 ms samples, the same one the SMC uses) and v_m the master's velocity. The feedforward term is the
physical one for a flow-controlled cylinder: in free space the piston's steady velocity is roughly proportional to
the valve opening (about 0.7 m/s per volt on this rig, docs/learning.md), so k_v ~ 1.4 V s/m asks the valve for
the flow the master's motion needs and leaves the feedback only the error. Every term uses the observation alone
(no hidden state), at the same 500 Hz as SMC; the action is u / 5 V clipped to [-1, 1] (``direct`` mode).

The shipped gains (``pneutele_gym/control/tuned/pid_gains.yml``, package data) come from the repository's tuner,
``python -m baselines.tune --controller pid``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from pneutele_gym.control.policy import ObservationPolicy
from pneutele_gym.layout import OBSERVATION_NAMES, OBSERVATION_SCALING, index
from pneutele_gym.params import PneumaticParams, check_finite, check_nonnegative

PID_GAINS_FILE = Path(__file__).resolve().parent / "tuned" / "pid_gains.yml"
#: The observation entries the law reads, in the order of its weights.
_TERMS = ("e", "e_dot", "int_e", "v_m")


@dataclass(frozen=True)
class PIDGains:
    """Gains of :class:`PIDPolicy` (SI units, volts of valve command)."""

    k_p: float = 100.0  #: [V/m] proportional
    k_d: float = 1.0  #: [V s/m] derivative
    k_i: float = 0.0  #: [V/(m s)] integral
    k_v: float = 1.4  #: [V s/m] master-velocity feedforward

    def __post_init__(self) -> None:
        for name in ("k_p", "k_d", "k_i", "k_v"):
            check_nonnegative(name, getattr(self, name))

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def load_pid_gains(path: str | Path = PID_GAINS_FILE) -> PIDGains:
    """The tuned gains from ``pid_gains.yml`` (key ``gains``)."""
    with Path(path).open() as fh:
        data = yaml.safe_load(fh) or {}
    gains = data.get("gains")
    if not isinstance(gains, dict):
        raise ValueError(f"{path} has no 'gains' mapping")
    return PIDGains(**{k: float(check_finite(k, v)) for k, v in gains.items()})


class PIDPolicy(ObservationPolicy):
    """PID + velocity feedforward with SB3's ``predict`` interface, for ``action_mode="direct"``.

    Args:
        gains: the controller gains (default: the tuned ones of :data:`PID_GAINS_FILE` if present).
        params: the plant parameters of the environment (to undo its observation scaling).
    """

    action_mode = "direct"

    def __init__(self, gains: PIDGains | None = None, params: PneumaticParams | None = None) -> None:
        if gains is None:
            gains = load_pid_gains() if PID_GAINS_FILE.exists() else PIDGains()
        self.gains = gains
        self.params = params if params is not None else PneumaticParams()
        # (offset, scale) of the entries read: the observation's scaling for these parameters (layout.py)
        offset, scale = zip(*(OBSERVATION_SCALING[name](self.params) for name in _TERMS), strict=True)
        self._offset = np.array(offset, dtype=np.float64)
        self._scale = np.array(scale, dtype=np.float64)
        g = gains
        # u [V] = w . physical(obs); a linear map of the observation, so no float reordering between calls.
        obs_index = index(OBSERVATION_NAMES)
        self._idx = np.array([obs_index[name] for name in _TERMS])
        self._w = np.array([-g.k_p, -g.k_d, -g.k_i, g.k_v])
        self._u_max = float(self.params.u_max)

    def command(self, observation: np.ndarray) -> np.ndarray:
        """The unsaturated valve command about neutral [V] for observations of shape (15,) or (n, 15)."""
        obs = np.asarray(observation, dtype=np.float64)
        phys = obs[..., self._idx] * self._scale + self._offset
        return phys @ self._w

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized valve command in [-1, 1] (``predict`` checks the observation and shapes the action)."""
        return np.clip(self.command(obs) / self._u_max, -1.0, 1.0)
