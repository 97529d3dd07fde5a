"""Sensor models and the Kalman-filter state estimator."""

from pneutele_gym.estimation.kalman import (
    EST,
    EST_NAMES,
    EstimatorSettings,
    KalmanModel,
    StateEstimator,
    kf_step,
)
from pneutele_gym.estimation.sensors import SensorModel

__all__ = ["SensorModel", "StateEstimator", "EstimatorSettings", "KalmanModel", "kf_step", "EST", "EST_NAMES"]
