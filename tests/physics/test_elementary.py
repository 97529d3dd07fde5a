"""The inlined exp and tanh (physics/elementary.py) against decimal's exp at 40+ digits, with the error bounds their
docstrings derive: exp within 0.54 ulp on [-708, 709], tanh within a relative 3.01 u (u = 2^-53)."""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import pytest
from numba import njit

from pneutele_gym.physics import elementary as el

U = 2.0**-53
EXP_BOUND_ULP = 0.54  # exp's docstring: 0.5 + 0.035
TANH_BOUND_REL = 3.01  # tanh's docstring, in units of u


@njit(cache=True)
def _exp_all(xs):
    out = np.empty_like(xs)
    for i in range(xs.size):
        out[i] = el.exp(xs[i])
    return out


@njit(cache=True)
def _exp_nonpositive_all(xs):
    out = np.empty_like(xs)
    for i in range(xs.size):
        out[i] = el.exp_nonpositive(xs[i])
    return out


@njit(cache=True)
def _tanh_all(xs):
    out = np.empty_like(xs)
    for i in range(xs.size):
        out[i] = el.tanh(xs[i])
    return out


def _exact_exp(x: float) -> Decimal:
    with localcontext() as ctx:
        ctx.prec = 40
        return Decimal(x).exp()


def _exact_tanh(x: float) -> Decimal:
    """sign(x) (1 - e^-2|x|) / (1 + e^-2|x|) with enough digits that the cancellation of 1 - e^-2|x| for small x
    leaves 40."""
    d = Decimal(x)
    with localcontext() as ctx:
        ctx.prec = 40 + max(0, -d.adjusted())
        e2 = (-2 * abs(d)).exp()
        return ((1 - e2) / (1 + e2)).copy_sign(d)


def _ulp(y: Decimal) -> float:
    """One unit in the last place of a double at the (normal, nonzero) exact value y: 2^(floor(log2 |y|) - 52)."""
    e = math.frexp(abs(float(y)))[1]  # |float(y)| in [2^(e-1), 2^e); float(y) may have rounded up to 2^e
    if Decimal(2) ** (e - 1) > abs(y):
        e -= 1
    return 2.0 ** (e - 53)


def _exp_errors_ulp(xs: np.ndarray) -> np.ndarray:
    ys = _exp_all(xs)
    exact = [_exact_exp(x) for x in xs]
    return np.array([float(abs(Decimal(y) - e) / Decimal(_ulp(e))) for e, y in zip(exact, ys, strict=True)])


def _tanh_errors_rel(xs: np.ndarray) -> np.ndarray:
    """|tanh~ - tanh| / (u |tanh|) (0 where tanh x = 0)."""
    ts = _tanh_all(xs)
    out = []
    for x, t in zip(xs, ts, strict=True):
        ex = _exact_tanh(x)
        out.append(0.0 if ex == 0 else float(abs(Decimal(t) - ex) / (abs(ex) * Decimal(U))))
    return np.array(out)


def test_constants_and_table():
    """The facts the derivations use: C1 has 35 significant bits (k C1 exact for |k| < 2^18), C1 + C2 is ln 2 / N to
    2.4e-30, T_hi + T_lo is 2^(j/N) to 2^-105 with |T_lo| <= u, and the reduction's |r| bound rho."""
    with localcontext() as ctx:
        ctx.prec = 60
        ln2 = Decimal(2).ln()
        el_l = ln2 / 128
        m, e = math.frexp(el.C1)
        assert (m * 2**35) == int(m * 2**35)
        assert abs(el_l - Decimal(el.C1) - Decimal(el.C2)) < Decimal("2.4e-30")
        for j in range(128):
            hi, lo = el.EXP_TABLE[2 * j], el.EXP_TABLE[2 * j + 1]
            exact = Decimal(2) ** (Decimal(j) / 128)  # decimal's power, not the exp the table was built with
            assert abs(Decimal(hi) + Decimal(lo) - exact) < Decimal(2) ** -105
            assert 1.0 <= hi < 2.0 and abs(lo) <= U
        assert el_l / 2 + el_l * Decimal(2) ** -34 < Decimal("0.0027077")
        assert 2 * U * 709 * 128 / float(ln2) < 2.0**-34
    e_min = math.expm1(0.16)  # tanh's exp path: (1 + 1/e) (e^rho - 1) < 0.0184
    assert (1 + 1 / e_min) * math.expm1(0.0027077) < 0.0184


def test_exp_bound_on_the_fast_path():
    rng = np.random.default_rng(20261220)
    L = math.log(2) / 128
    xs = np.concatenate([
        rng.uniform(-708.0, 709.0, 3000),
        -(rng.uniform(0.0, 6.0, 3000) ** 2),  # the Stribeck curve's -(v / v_sv)^2 over |v| <= 6 v_sv
        -(rng.uniform(0.0, 30.0, 2000) ** 2),
        rng.uniform(-1.0, 1.0, 2000) * 10.0 ** rng.uniform(-20, 0, 2000),
        (rng.integers(-130000, 130000, 2000) + 0.5) * L,  # at the reduction's ties, |r| = rho
        np.array([el.EXP_LO, el.EXP_HI, 0.0, -0.0, 1e-300, -1e-300, 5e-324, 1.0, -1.0, L / 2, -L / 2]),
    ])
    xs = xs[(xs >= el.EXP_LO) & (xs <= el.EXP_HI)]
    err = _exp_errors_ulp(xs)
    assert err.max() <= EXP_BOUND_ULP
    assert _exp_all(np.array([0.0]))[0] == 1.0


def test_exp_outside_the_fast_path():
    """Below -745.14 exactly 0 (e^x < 2^-1075 rounds to zero); between it and -708 (subnormal results) and above
    709 (up to overflow) the library's exp; infinities and NaN as IEEE 754 wants them, never a NaN for a number."""
    assert -745.14 < -1075 * math.log(2)
    xs = np.array([-745.15, -746.0, -1e4, -1e300, -np.inf, -745.13, -730.0, -708.5, 709.5, 710.0, 1e300, np.inf])
    ys = _exp_all(xs)
    assert np.all(ys[:5] == 0.0)
    for x, y in zip(xs[5:], ys[5:], strict=True):
        assert y == math.exp(x) if x < 709.78 else y == math.inf
    assert math.isnan(_exp_all(np.array([np.nan]))[0])
    assert not np.any(np.isnan(_exp_all(-np.logspace(-10, 300, 500))))


def test_exp_nonpositive_is_exp():
    """Bit for bit exp up to 709, on the fast path, in the subnormal range, at -inf and NaN."""
    rng = np.random.default_rng(5)
    xs = np.concatenate([-(rng.uniform(0.0, 40.0, 5000) ** 2), rng.uniform(-760.0, 709.0, 5000),
                         np.array([0.0, -0.0, 709.0, -708.0, -745.14, -745.15, -np.inf, np.nan])])
    a, b = _exp_nonpositive_all(xs), _exp_all(xs)
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


def test_tanh_bound():
    rng = np.random.default_rng(7)
    xs = np.concatenate([
        rng.uniform(-20.0, 20.0, 3000),
        rng.uniform(-1.0, 1.0, 2000),
        rng.uniform(-0.08, 0.08, 2000),  # the polynomial's range
        rng.uniform(0.079, 0.081, 500),  # either side of the switch to the exp path
        rng.uniform(-1.0, 1.0, 1000) * 10.0 ** rng.uniform(-300, -1, 1000),
        rng.uniform(18.0, 19.2, 500),  # where tanh reaches 1, the exp path's m >= 53
        np.array([el.TANH_POLY, np.nextafter(el.TANH_POLY, 0.0), el.TANH_ONE, np.nextafter(el.TANH_ONE, 0.0),
                  5e-324, -5e-324, 2.2250738585072014e-308, 1.0, -1.0, 0.5, 19.0615, 30.0, 1e300]),
    ])
    assert _tanh_errors_rel(xs).max() <= TANH_BOUND_REL


def test_tanh_special_values():
    xs = np.array([0.0, -0.0, np.inf, -np.inf, 19.1, -19.1, 1e300])
    ts = _tanh_all(xs)
    assert ts[0] == 0.0 and math.copysign(1.0, ts[0]) == 1.0
    assert ts[1] == 0.0 and math.copysign(1.0, ts[1]) == -1.0
    assert list(ts[2:]) == [1.0, -1.0, 1.0, -1.0, 1.0]
    assert math.isnan(_tanh_all(np.array([np.nan]))[0])
    # tanh rounds to 1 from 55 ln 2 / 2 = 19.06 on, so the cut at 19.1 changes no value
    assert _exact_tanh(19.1) > 1 - Decimal(2) ** -54
    tiny = np.array([1e-300, 5e-324, -2e-310])
    assert np.array_equal(_tanh_all(tiny), tiny)  # tanh x rounds to x there


@pytest.mark.parametrize("seed", [0, 1])
def test_tanh_is_odd(seed):
    xs = np.random.default_rng(seed).uniform(0.0, 25.0, 2000)
    assert np.array_equal(_tanh_all(-xs), -_tanh_all(xs))
