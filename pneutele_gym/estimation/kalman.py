"""Kalman filters for the signals the SMC needs: velocities, accelerations and the master's jerk.

Each measured position (slave x_s, master x_m) gets a 4-state filter (position, velocity, acceleration, jerk)
with a continuous white-noise "snap" (4th derivative) of spectral density ``q_position``; the measured force
F_ext gets a 2-state filter (force, rate) with white noise on the force's second derivative (``q_force``).
Pressures are used as measured. F, Q (filterpy's ``Q_continuous_white_noise``), H and R are built once in
numpy; the predict/update step then runs either in filterpy (``backend="filterpy"``, the reference) or in a
compiled numba kernel (``backend="numba"``) that performs exactly filterpy's operations (predict
``x = F x``, ``P = F P F' + Q``; update with the Joseph form ``P = (I - K H) P (I - K H)' + K R K'``);
``tests/estimation/test_estimation.py`` checks the two agree on the same data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from pneutele_gym.layout import ESTIMATE, index
from pneutele_gym.params import check_positive
from pneutele_gym.physics.jit import compiled_entry

EST_NAMES = ESTIMATE  #: the estimate's layout (:data:`pneutele_gym.layout.ESTIMATE`)
EST = index(EST_NAMES)


def chain_model(n: int, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of an n-fold integrator chain driven by white noise of spectral density q on its n-th derivative."""
    from filterpy.common import Q_continuous_white_noise

    F = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            F[i, j] = dt ** (j - i) / math.factorial(j - i)
    return F, np.asarray(Q_continuous_white_noise(dim=n, dt=dt, spectral_density=q), dtype=np.float64)


class KalmanModel(NamedTuple):
    """The linear model of one filter (:func:`kf_step`): transition ``F`` (n, n), process noise ``Q`` (n, n),
    measurement row ``H`` (1, n) and the measurement's variance ``R``."""

    F: np.ndarray
    Q: np.ndarray
    H: np.ndarray
    R: float


@njit(cache=True, inline="always")
def congruence(A, P, AP, out):
    """out = A P A' (``AP`` is scratch): the covariance propagation of both predict and the Joseph update."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += A[i, k] * P[k, j]
            AP[i, j] = s
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += AP[i, k] * A[j, k]
            out[i, j] = s


@njit(cache=True)
def kf_step(x, P, z, model, scratch):
    """One filterpy-identical predict + update with a scalar measurement ``z``; ``x``, ``P`` in place.

    ``model`` is a :class:`KalmanModel` (``H`` is (1, n), ``R`` a scalar variance); ``scratch`` = ``(work, vwork)``
    of shapes (3, n, n) and (3, n).
    """
    F, Q, H, R = model
    work, vwork = scratch
    n = x.shape[0]
    FP = work[0]
    Pn = work[1]
    # predict: x = F x ; P = F P F' + Q
    xt = vwork[0]
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += F[i, k] * x[k]
        xt[i] = s
    for i in range(n):
        x[i] = xt[i]
    congruence(F, P, FP, Pn)
    for i in range(n):
        for j in range(n):
            P[i, j] = Pn[i, j] + Q[i, j]
    # update: y = z - H x ; S = H P H' + R ; K = P H' / S ; x += K y
    y = z
    for k in range(n):
        y -= H[0, k] * x[k]
    pht = vwork[1]
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += P[i, k] * H[0, k]
        pht[i] = s
    S = R
    for k in range(n):
        S += H[0, k] * pht[k]
    K = vwork[2]
    for i in range(n):
        K[i] = pht[i] * (1.0 / S)
        x[i] += K[i] * y
    # Joseph form: P = (I - K H) P (I - K H)' + K R K'
    ikh = work[2]
    for i in range(n):
        for j in range(n):
            ikh[i, j] = (1.0 if i == j else 0.0) - K[i] * H[0, j]
    congruence(ikh, P, FP, Pn)
    for i in range(n):
        for j in range(n):
            P[i, j] = Pn[i, j] + K[i] * R * K[j]


@dataclass(frozen=True)
class EstimatorSettings:
    """Tuning of the state estimator (docs/estimation.md).

    ``q_position`` [m^2/s^7]: spectral density of the white snap driving the position models; ``q_force``
    [N^2/s^3]: of the white second derivative of the force; ``position_sigma`` [m], ``force_sigma`` [N]: the
    measurement standard deviations the filters assume (match the sensor model's).
    """

    q_position: float = 1.0e9
    q_force: float = 1.0e6
    position_sigma: float = 2.0e-6
    force_sigma: float = 0.1

    def __post_init__(self) -> None:
        for name in ("q_position", "q_force", "position_sigma", "force_sigma"):
            check_positive(name, getattr(self, name))


class StateEstimator:
    """Velocities, accelerations and the master's jerk from measured positions, pressures and force.

    ``update(z)`` with ``z = [x_s, x_m, P1, P2, F_ext]`` (one sample, every 2 ms) returns the estimate vector
    ``[x_s, v_s, a_s, x_m, v_m, a_m, j_m, P1, P2, F_ext, dF_ext]`` (layout ``EST_NAMES``).
    """

    def __init__(self, dt: float, settings: EstimatorSettings | None = None, backend: str = "numba") -> None:
        self.dt = check_positive("dt", dt)
        self.settings = settings or EstimatorSettings()
        if backend not in ("numba", "filterpy"):
            raise ValueError(f"backend must be 'numba' or 'filterpy', got {backend!r}")
        self.backend = backend
        s = self.settings
        self.F4, self.Q4 = chain_model(4, dt, s.q_position)
        self.F2, self.Q2 = chain_model(2, dt, s.q_force)
        self.H4 = np.array([[1.0, 0.0, 0.0, 0.0]])
        self.H2 = np.array([[1.0, 0.0]])
        self.R4 = s.position_sigma**2
        self.R2 = s.force_sigma**2
        self._m4 = KalmanModel(self.F4, self.Q4, self.H4, self.R4)
        self._m2 = KalmanModel(self.F2, self.Q2, self.H2, self.R2)
        self._s4 = (np.zeros((3, 4, 4)), np.zeros((3, 4)))  # kf_step's scratch (work, vwork)
        self._s2 = (np.zeros((3, 2, 2)), np.zeros((3, 2)))
        # kf_step's compiled function, looked up at the first update: numba would type the named tuples in Python
        # at every call (a few microseconds, as much as the step); both filters' arguments have the same types
        self._kf: Any = None
        self.out = np.zeros(len(EST_NAMES))
        self.reset(np.zeros(5))

    def reset(self, z0: np.ndarray) -> np.ndarray:
        """Start at the first measurement (at rest), with a prior variance of a few sensor sigmas."""
        z0 = np.asarray(z0, dtype=np.float64)
        s = self.settings
        p4 = np.diag([s.position_sigma**2, 1e-4, 1e-2, 1.0])
        p2 = np.diag([s.force_sigma**2, 1e2])
        self.xs, self.xm = np.array([z0[0], 0, 0, 0.0]), np.array([z0[1], 0, 0, 0.0])
        self.f = np.array([z0[4], 0.0])
        self.Ps, self.Pm, self.Pf = p4.copy(), p4.copy(), p2.copy()
        if self.backend == "filterpy":
            self._kfs = [self._filterpy(self.xs, p4, 4), self._filterpy(self.xm, p4, 4), self._filterpy(self.f, p2, 2)]
        self._fill(z0)
        return self.out.copy()

    def _filterpy(self, x0: np.ndarray, P0: np.ndarray, n: int):
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=n, dim_z=1)
        kf.x = x0.reshape(n, 1).copy()
        kf.P = P0.copy()
        kf.F = self.F4 if n == 4 else self.F2
        kf.Q = self.Q4 if n == 4 else self.Q2
        kf.H = self.H4 if n == 4 else self.H2
        kf.R = np.array([[self.R4 if n == 4 else self.R2]])
        return kf

    def update(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=np.float64)
        if self.backend == "numba":
            if self._kf is None:
                self._kf = compiled_entry(kf_step, self.xs, self.Ps, 0.0, self._m4, self._s4)
            step = self._kf
            step(self.xs, self.Ps, float(z[0]), self._m4, self._s4)
            step(self.xm, self.Pm, float(z[1]), self._m4, self._s4)
            step(self.f, self.Pf, float(z[4]), self._m2, self._s2)
        else:
            for kf, v, dst in zip(self._kfs, (z[0], z[1], z[4]), (self.xs, self.xm, self.f), strict=True):
                kf.predict()
                kf.update(v)
                dst[:] = kf.x.ravel()
            self.Ps, self.Pm, self.Pf = self._kfs[0].P, self._kfs[1].P, self._kfs[2].P
        self._fill(z)
        return self.out.copy()

    def _fill(self, z: np.ndarray) -> None:
        o = self.out
        o[0:3] = self.xs[:3]
        o[3:7] = self.xm
        o[7] = z[2]
        o[8] = z[3]
        o[9:11] = self.f
