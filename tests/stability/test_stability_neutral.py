"""What a marginal verdict means: the neutral directions and the exponent transverse to them.

Linear flows with a known neutral subspace: ``A = S D S^-1`` (``S`` a fixed skewed basis) with one or two zero
eigenvalues. The neutral subspace is the span of the corresponding columns of ``S`` (analytic); the transverse
exponent is the next eigenvalue (the RK4 map's, ``ln |R(h mu)| / h``, which RK4 leaves at 0 for mu = 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import lyapunov_spectrum
from pneutele_gym.stability.core.neutral import name_components, neutral_count, neutral_report, subspace_angles
from pneutele_gym.stability.flows import systems as S

SKEW = np.array([[1.0, 0.9, 0.5], [0.0, 0.5, 0.8], [0.0, 0.0, 0.3]])
NAMES = ("position", "velocity", "pressure")


def rk4_rate(mu: float, h: float) -> float:
    z = h * mu
    return math.log(abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)) / h


def run(diag: tuple[float, float, float], upper: float = 0.0):
    t = np.diag(diag)
    t[1, 2] = upper
    a = SKEW @ t @ np.linalg.inv(SKEW)
    f, jac = S.linear_flow(a)
    q0 = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))[0]
    return lyapunov_spectrum(f, [1.0, 0.5, -0.3], None, dt=0.01, jacobian=jac, q0=q0, state_names=NAMES)


def test_one_neutral_direction_is_the_zero_eigenvector():
    res = run((0.0, -1.0, -3.0), upper=5.0)
    assert res.verdict == "marginal"
    assert res.neutral_direction is not None and res.neutral_direction.shape == (3, 1)
    # the eigenvector of the zero eigenvalue is the first column of S
    assert subspace_angles(res.neutral_direction, SKEW[:, 0])[0] < 1e-6
    h = res.settings["dt"]
    assert res.transverse_ci95 is not None
    assert res.transverse_ci95[0] <= rk4_rate(-1.0, h) <= res.transverse_ci95[1]
    assert res.transverse_exponent == pytest.approx(-1.0, abs=1e-6)
    text = res.summary()
    assert "marginal: one neutral direction (position" in text
    assert "attracting transversally at lambda_2 = -1" in text
    d = res.to_dict()
    assert d["transverse_exponent"] == res.transverse_exponent and len(d["neutral_direction"]) == 3


def test_two_neutral_directions_span_the_zero_eigenspace():
    res = run((0.0, 0.0, -2.0))
    assert res.verdict == "marginal"
    assert res.neutral_direction is not None and res.neutral_direction.shape == (3, 2)
    assert np.max(subspace_angles(res.neutral_direction, SKEW[:, :2])) < 1e-6
    assert res.transverse_ci95 is not None
    assert res.transverse_ci95[0] <= rk4_rate(-2.0, res.settings["dt"]) <= res.transverse_ci95[1]
    assert "two neutral directions" in res.summary() and "lambda_3" in res.summary()


def test_no_neutral_report_when_the_leading_exponent_is_not_zero():
    res = run((-0.5, -1.0, -3.0))
    assert res.verdict == "exponentially stable"
    assert res.neutral_direction is None and math.isnan(res.transverse_exponent)
    assert "neutral" not in res.summary()


def test_pure_functions():
    ci = np.array([[-1e-3, 1e-3], [-2e-3, 2e-3], [-1.1, -0.9]])
    assert neutral_count(ci, 0.01) == 2
    assert neutral_count(ci, 1e-4) == 0
    rep = neutral_report([0.0, 0.0, -1.0], ci, np.eye(3), resolution=0.01, names=NAMES)
    assert rep is not None and rep.n_neutral == 2 and rep.attracting
    assert rep.transverse_exponent == -1.0
    # every computed exponent neutral: nothing transverse to report
    rep2 = neutral_report([0.0], ci[:1], np.eye(3)[:, :1], resolution=0.01)
    assert rep2 is not None and math.isnan(rep2.transverse_exponent) and "raise k" in rep2.describe()
    # components are read in scaled coordinates: a 1e5 Pa entry and a 1e-3 m entry compare as relative changes
    comp = name_components([1e5, 0.0, 1e-3], scale=[1e5, 1.0, 1e-3], names=("P", "v", "x"))
    assert [c[0] for c in comp] == ["P", "x"] and comp[0][1] == pytest.approx(1 / math.sqrt(2))
    with pytest.raises(ValueError, match="frame must have shape"):
        neutral_report([0.0, -1.0], ci[:2], np.eye(3), resolution=0.01)
    with pytest.raises(ValueError, match="scale"):
        name_components([1.0, 2.0], scale=[1.0, 0.0])
    assert subspace_angles(np.eye(3)[:, :1], np.array([1.0, 1.0, 0.0]))[0] == pytest.approx(math.pi / 4)


def test_map_with_a_unit_eigenvalue_names_its_eigenvector():
    """``x -> M x`` with eigenvalues 1, 0.5, 0.2 (M = S D S^-1): neutral direction S e1, transverse ln 0.5."""
    m_mat = SKEW @ np.diag([1.0, 0.5, 0.2]) @ np.linalg.inv(SKEW)
    from pneutele_gym.stability import lyapunov_spectrum_map

    q0 = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))[0]
    res = lyapunov_spectrum_map(lambda x: m_mat @ x, np.zeros(3), None, jacobian=lambda x: m_mat, q0=q0,
                                chunk_steps=8)
    assert res.verdict == "marginal"
    assert res.neutral_direction is not None
    assert subspace_angles(res.neutral_direction, SKEW[:, 0])[0] < 1e-6
    assert res.transverse_ci95 is not None
    assert res.transverse_ci95[0] <= math.log(0.5) <= res.transverse_ci95[1]
