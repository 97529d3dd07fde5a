"""Sensor models: additive Gaussian noise and quantization on positions, pressures and force."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutele_gym.params import check_nonnegative


@dataclass(frozen=True)
class SensorModel:
    """Measurement = quantize(true value + N(0, sigma^2)), per channel; a zero sigma or step disables it.

    Defaults resemble the rig's instruments: a 1 um encoder on both axes with 2 um of noise, 0.1 bar-class
    pressure transducers (200 Pa noise, 100 Pa steps) and a load cell with 0.1 N noise and 0.05 N steps.
    """

    position_noise: float = 2.0e-6  #: [m] standard deviation
    position_resolution: float = 1.0e-6  #: [m] quantization step
    pressure_noise: float = 200.0  #: [Pa]
    pressure_resolution: float = 100.0  #: [Pa]
    force_noise: float = 0.1  #: [N]
    force_resolution: float = 0.05  #: [N]

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            check_nonnegative(name, getattr(self, name))

    def measure(self, true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Measured ``[x_s, x_m, P1, P2, F_ext]`` from the true values (same order)."""
        true = np.asarray(true, dtype=np.float64)
        if true.shape != (5,):
            raise ValueError(f"true must be [x_s, x_m, P1, P2, F_ext] of shape (5,), got {true.shape}")
        sig = np.array([self.position_noise, self.position_noise, self.pressure_noise, self.pressure_noise,
                        self.force_noise])
        res = np.array([self.position_resolution, self.position_resolution, self.pressure_resolution,
                        self.pressure_resolution, self.force_resolution])
        z = true + sig * rng.standard_normal(5)
        return np.where(res > 0, np.round(z / np.where(res > 0, res, 1.0)) * res, z)
