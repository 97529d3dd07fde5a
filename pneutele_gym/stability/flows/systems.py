"""Reference systems with known spectra, for validation and for the reproduction of Appendix 1.

* Lorenz (1963), sigma = 10, rho = 28, beta = 8/3: spectrum ~ (0.9056, 0, -14.5723) (Sprott, *Chaos and
  Time-Series Analysis*, 2003, table A.1; sum = -(sigma + 1 + beta) = -13.6667 exactly).
* Henon map (1976), a = 1.4, b = 0.3: spectrum ~ (0.41922, -1.62319) (Sprott 2003; sum = ln b exactly).
* Lozi map (1978), a = 1.7, b = 0.5: (0.4703, -1.1634) (Sprott 2003; sum = ln b exactly).
* Logistic map at r = 4: ln 2 exactly. Roessler (a = b = 0.2, c = 5.7): (0.0714, 0, -5.3943) (Sprott 2003).
* Hopf normal form: a limit cycle with exponents 0 and -2 mu exactly.
* Linear flows dx/dt = A x: the exponents are the real parts of the eigenvalues of A.
* The nonlinear mass-spring-damper of the paper's Appendix 1 (eqs. A.1-A.3), with the Jacobian printed as
  eq. A.4 and the correct one (d(K x^2)/dx = 2 K x, not 2 K x1 x2).

Each system is offered as numba functions ``f(x) -> dx`` and ``jacobian(x) -> J`` (fast back end).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

#: Published Lorenz spectrum (sigma=10, rho=28, beta=8/3), Sprott (2003).
LORENZ_SPECTRUM = (0.9056, 0.0, -14.5723)
#: Published Henon spectrum (a=1.4, b=0.3), Sprott (2003).
HENON_SPECTRUM = (0.41922, -1.62319)


@njit(cache=True)
def lorenz(x: FloatArray) -> FloatArray:
    """Lorenz flow with sigma = 10, rho = 28, beta = 8/3."""
    return np.array([10.0 * (x[1] - x[0]), x[0] * (28.0 - x[2]) - x[1], x[0] * x[1] - 8.0 / 3.0 * x[2]])


@njit(cache=True)
def lorenz_jacobian(x: FloatArray) -> FloatArray:
    """Analytic Jacobian of :func:`lorenz`."""
    return np.array([[-10.0, 10.0, 0.0], [28.0 - x[2], -1.0, -x[0]], [x[1], x[0], -8.0 / 3.0]])


@njit(cache=True)
def henon(x: FloatArray) -> FloatArray:
    """Henon map with a = 1.4, b = 0.3."""
    return np.array([1.0 - 1.4 * x[0] * x[0] + x[1], 0.3 * x[0]])


@njit(cache=True)
def henon_jacobian(x: FloatArray) -> FloatArray:
    """Analytic Jacobian of :func:`henon`."""
    return np.array([[-2.8 * x[0], 1.0], [0.3, 0.0]])


def linear_flow(a: Any) -> tuple[Any, Any]:
    """``(f, J)`` for dx/dt = A x (Python callables); exponents = sorted real parts of eig(A)."""
    mat = np.array(a, dtype=np.float64)
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1]:
        raise ValueError(f"A must be square, got shape {mat.shape}")

    def f(x: FloatArray) -> FloatArray:
        return mat @ x

    def jac(x: FloatArray) -> FloatArray:
        return mat

    return f, jac


# Appendix 1: M x'' + B x' + K x^2 = K_p (X_d - x), M = 0.1, B = 5, K = 15, K_p = 50, X_d = 1.
MSD_M = 0.1
MSD_B = 5.0
MSD_K = 15.0
MSD_KP = 50.0
MSD_XD = 1.0


@njit(cache=True)
def msd(x: FloatArray) -> FloatArray:
    """Eq. A.3: the nonlinear mass-spring-damper of Appendix 1."""
    return np.array([x[1], (MSD_KP * (MSD_XD - x[0]) - MSD_B * x[1] - MSD_K * x[0] * x[0]) / MSD_M])


@njit(cache=True)
def msd_jacobian(x: FloatArray) -> FloatArray:
    """The correct Jacobian of eq. A.3: d/dx1 of -K x1^2 / M is -2 K x1 / M."""
    return np.array([[0.0, 1.0], [-(2.0 * MSD_K * x[0] + MSD_KP) / MSD_M, -MSD_B / MSD_M]])


@njit(cache=True)
def msd_jacobian_paper(x: FloatArray) -> FloatArray:
    """The Jacobian as printed in eq. A.4 (with 2 K x1 x2 in place of 2 K x1)."""
    return np.array([[0.0, 1.0], [-(2.0 * MSD_K * x[0] * x[1] + MSD_KP) / MSD_M, -MSD_B / MSD_M]])


def msd_equilibrium() -> float:
    """The equilibrium position of eq. A.3: K x^2 + K_p x - K_p X_d = 0, positive root."""
    return float((-MSD_KP + np.sqrt(MSD_KP**2 + 4.0 * MSD_K * MSD_KP * MSD_XD)) / (2.0 * MSD_K))


#: Lozi map (a = 1.7, b = 0.5, Lozi 1978): (0.4703, -1.1634) as tabulated by Sprott (2003), table A.1;
#: det DF = -b everywhere, so the sum is ln b exactly. (A 2e7-iteration run of this evaluator gives
#: lambda_1 = 0.47013 +- 0.00004, see docs/stability.md.)
LOZI_SPECTRUM = (0.4703, -1.1634)
LOZI_A = 1.7
LOZI_B = 0.5


@njit(cache=True)
def lozi(x: FloatArray) -> FloatArray:
    """Lozi map x' = 1 - a |x| + y, y' = b x with a = 1.7, b = 0.5."""
    return np.array([1.0 - LOZI_A * abs(x[0]) + x[1], LOZI_B * x[0]])


@njit(cache=True)
def lozi_jacobian(x: FloatArray) -> FloatArray:
    """Jacobian of :func:`lozi` (piecewise constant; x = 0 has measure zero on the attractor)."""
    s = 1.0 if x[0] >= 0.0 else -1.0
    return np.array([[-LOZI_A * s, 1.0], [LOZI_B, 0.0]])


@njit(cache=True)
def logistic4(x: FloatArray) -> FloatArray:
    """Logistic map at r = 4, x' = 4 x (1 - x); its exponent is ln 2 exactly (conjugate to the tent map)."""
    return np.array([4.0 * x[0] * (1.0 - x[0])])


@njit(cache=True)
def logistic4_jacobian(x: FloatArray) -> FloatArray:
    """Derivative of :func:`logistic4`."""
    return np.array([[4.0 - 8.0 * x[0]]])


#: Roessler flow (a = b = 0.2, c = 5.7): (0.0714, 0, -5.3943) (Sprott 2003, table A.1); the sum equals the
#: time average of the divergence a + x - c.
ROESSLER_SPECTRUM = (0.0714, 0.0, -5.3943)


@njit(cache=True)
def roessler(x: FloatArray) -> FloatArray:
    """Roessler flow with a = b = 0.2, c = 5.7."""
    return np.array([-x[1] - x[2], x[0] + 0.2 * x[1], 0.2 + x[2] * (x[0] - 5.7)])


@njit(cache=True)
def roessler_jacobian(x: FloatArray) -> FloatArray:
    """Analytic Jacobian of :func:`roessler`."""
    return np.array([[0.0, -1.0, -1.0], [1.0, 0.2, 0.0], [x[2], 0.0, x[0] - 5.7]])


def hopf_flow(mu: float = 1.0, omega: float = 2.0, beta: float = 1.0) -> tuple[Any, Any]:
    """Hopf normal form dr/dt = r (mu - r^2), dtheta/dt = omega + beta r^2 in Cartesian coordinates.

    For mu > 0 its attractor is the circle r = sqrt(mu); the exponents are exactly 0 (along the cycle) and
    -2 mu (the radial contraction d/dr [r (mu - r^2)] at r^2 = mu), for any omega and beta (the twist beta
    shears the frame but leaves the exponents). Returns Python callables ``(f, J)``.
    """

    def f(x: FloatArray) -> FloatArray:
        r2 = x[0] * x[0] + x[1] * x[1]
        w = omega + beta * r2
        return np.array([(mu - r2) * x[0] - w * x[1], (mu - r2) * x[1] + w * x[0]])

    def jac(x: FloatArray) -> FloatArray:
        a, b = x[0], x[1]
        r2 = a * a + b * b
        w = omega + beta * r2
        return np.array([
            [mu - r2 - 2 * a * a - 2 * beta * a * b, -2 * a * b - w - 2 * beta * b * b],
            [-2 * a * b + w + 2 * beta * a * a, mu - r2 - 2 * b * b + 2 * beta * a * b],
        ])

    return f, jac
