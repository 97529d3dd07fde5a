"""exp and tanh compiled inline into the kernels, without a call into the C library.

``math.exp`` and ``math.tanh`` in compiled code call glibc through numba's helper library: a call, glibc's
errno-setting compatibility wrapper of ``exp`` and, for tanh, a separate ``expm1``. The right-hand side needs exp
once (the Stribeck curve of LuGre friction) and the loads and the SMC law tanh a few times per step, so that
overhead was a few percent of the vector environment's step. :func:`exp` and :func:`tanh` below are inlined
instead; they are faithful to the last bits, with the error bounds derived in their docstrings and checked by
``tests/physics/test_elementary.py`` against a high-precision reference (``decimal``).

Both use the same reduction. With N = 128 and L = ln 2 / N, an argument x is written x = k L + r with k the
integer nearest fl(x N / ln 2), so |r| <= L / 2 + 2^-34 L < 0.0027077 =: rho (for |x| <= 709), and with
k = N m + j (0 <= j < N)

    exp(x) = 2^m 2^(j/N) exp(r).

The N values 2^(j/N) are tabulated as a pair T_hi + T_lo (T_hi the nearest double, T_lo the nearest double to
the rest; built at import from ``decimal`` at 60 digits), exp(r) - 1 comes from its Taylor polynomial, and 2^m
is a power of two built from its exponent bits, so the scaling is exact. u = 2^-53 is the unit roundoff (a
rounding's relative error is at most u; one ulp of a double in [1, 2) is 2u).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_N = 128  #: table size: k = N m + j

with localcontext() as _ctx:
    _ctx.prec = 60
    _LN2 = Decimal(2).ln()
    _L = _LN2 / _N
    # L to 35 significant bits (L is in [2^-8, 2^-7)), so that k * C1 is exact for |k| < 2^18
    _C1_D = (_L * 2**42).to_integral_value() / Decimal(2**42)
    INV_L = float(_N / _LN2)  #: N / ln 2, rounded
    C1 = float(_C1_D)  #: L = ln 2 / N, high part (35 significant bits)
    C2 = float(_L - _C1_D)  #: L - C1, rounded (|L - C1 - C2| < 2.4e-30)
    _tab = []
    for _j in range(_N):
        _t = (_LN2 * _j / _N).exp()  # 2^(j/N)
        _hi = float(_t)
        _tab += [_hi, float(_t - Decimal(_hi))]
#: [T_hi(0), T_lo(0), T_hi(1), ...]: T_hi(j) the double nearest 2^(j/N), T_lo(j) the double nearest the rest
EXP_TABLE = np.array(_tab)
EXP_TABLE.setflags(write=False)

_SHIFT = 6755399441055744.0  # 1.5 * 2^52: x + _SHIFT - _SHIFT rounds x (|x| < 2^51) to the nearest integer
_INV_2 = 0.5
_INV_6 = 1.0 / 6.0
_INV_24 = 1.0 / 24.0
_INV_120 = 1.0 / 120.0
_INV_720 = 1.0 / 720.0

#: exp's fast path covers [EXP_LO, EXP_HI]: there exp(x) is a normal double and 2^m (m >= -1022) too
EXP_LO = -708.0
EXP_HI = 709.0
#: below this exp(x) < 2^-1075, which rounds to 0 (-1075 ln 2 = -745.1332...)
EXP_ZERO = -745.14
#: for |x| at or above this, tanh(x) rounds to +-1 (1 - tanh x < 2 exp(-2|x|) < 2^-54 beyond 55 ln 2 / 2 = 19.0615...)
TANH_ONE = 19.1
#: below this tanh uses its Taylor polynomial
TANH_POLY = 0.08
_T3 = -1.0 / 3.0
_T5 = 2.0 / 15.0
_T7 = -17.0 / 315.0
_T9 = 62.0 / 2835.0
_T11 = -1382.0 / 155925.0
_T13 = 21844.0 / 6081075.0


def _f64_from_bits_typer(typingctx, bits):
    """The double whose IEEE 754 bit pattern is the int64 ``bits`` (a bit cast, no conversion)."""
    if not isinstance(bits, types.Integer):
        return None
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


_f64_from_bits: Any = intrinsic(_f64_from_bits_typer)  # called from compiled code as _f64_from_bits(bits)


def _quotient_typer(typingctx, num, den):
    """num / den as the bare IEEE 754 division, without the check for a zero ``den`` (and the ZeroDivisionError
    path) that numba adds to ``/``; only for a ``den`` that cannot be zero."""
    if not (isinstance(num, types.Float) and isinstance(den, types.Float)):
        return None
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fdiv(args[0], args[1])

    return sig, codegen


_quotient: Any = intrinsic(_quotient_typer)  # _quotient(num, den)


@njit(cache=True, inline="always")
def _reduce(x: float):
    """(2^m, T_hi(j), T_lo(j), r) with x = (N m + j) L + r, |r| <= rho, for |x| <= 709.

    k = N m + j is fl(x INV_L) rounded to the nearest integer (|x / L - k| <= 1/2 + 2^-34, as 2 u |x| / L < 2^-34).
    k C1 is exact (|k| < 2^18, C1 has 35 bits); x - k C1 is exact: Sterbenz's lemma for |k| >= 2 (x / (k C1) is
    within [1/2, 2]), and for |k| = 1 with |x| < C1 / 2 both are multiples of ulp(x) = 2^-61 with a difference
    below 2^-8 = 2^53 ulp(x). The computed r is then within u |r| + 2^-78 of the exact x - k L (u = 2^-53, the
    unit roundoff).
    """
    kf = (x * INV_L + _SHIFT) - _SHIFT
    k = int(kf)
    j = k & (_N - 1)
    m = k >> 7
    r = (x - kf * C1) - kf * C2
    scale = _f64_from_bits((m + 1023) << 52)
    return scale, EXP_TABLE[2 * j], EXP_TABLE[2 * j + 1], r


@njit(cache=True, inline="always")
def _exp_fast(x: float) -> float:
    """:func:`exp`'s value on [-708, 709] (see there)."""
    scale, t_hi, t_lo, r = _reduce(x)
    q = r + r * r * (_INV_2 + r * (_INV_6 + r * (_INV_24 + r * _INV_120)))
    return (t_hi + (t_lo + t_hi * q)) * scale


@njit(cache=True, inline="always")
def exp(x: float) -> float:
    """e^x, within 0.54 units in the last place (ulp) of the exact value on [-708, 709]; below -745.14 it returns
    0.0 (e^x rounds to zero there); elsewhere (the subnormal range, overflow, infinities, NaN) math.exp.

    On [-708, 709] (``_exp_fast``): exp(x) = 2^m (T_hi + b) with b = T_lo + T_hi q,
    q = r + r^2 (1/2 + r (1/6 + r (1/24 + r / 120))) (Horner's rule). Every rounding has a relative error of at
    most u. The errors of the sum y~ = T_hi + b before its rounding, against the exact y* = 2^(j/N) e^r*
    (r* = x - k L exactly), in units of u, with T_hi < 2 and |q| <= e^rho - 1 < 0.002712:

    * the reduction (see ``_reduce``): 2 e^rho (rho + 2^-25) < 0.0055;
    * the Taylor remainder: 2 rho^6 / 6! e^rho / u < 0.0099;
    * the rounding of r + r^2 P: 2 |q| < 0.0055 (those inside r^2 P, below 4 u |r^2 P| < 4 u rho |q| / 2, are
      below 3e-5);
    * the roundings of T_hi q and of T_lo + T_hi q: 0.0055 each;
    * T_lo q, left out: |T_lo| <= u (half an ulp of T_hi in [1, 2)), so below 0.0028;
    * the table, |2^(j/N) - T_hi - T_lo| < 2^-105: negligible.

    Together |y~ - y*| < 0.035 u, with y* in [e^-rho, 2 e^rho) = [0.9972, 1.995), where one ulp is at least u.
    Rounding y~ adds at most half an ulp (if y~ and y* lie on either side of 1, y~ rounds to 1 and the error stays
    below 0.035 u). So y is within 0.535 ulp of y*, and the scaling by 2^m (m >= -1022 on [-708, 709], where the
    result is a normal double) is exact.
    """
    if EXP_LO <= x <= EXP_HI:
        return _exp_fast(x)
    if x < EXP_ZERO:
        return 0.0
    return math.exp(x)


@njit(cache=True, inline="always")
def exp_nonpositive(x: float) -> float:
    """:func:`exp` for an argument known not to exceed 709 (made for x <= 0, such as the Stribeck curve's
    -(v / v_sv)^2), bit for bit, with one comparison less: the fast path's upper limit is not checked, so above 709
    the result is wrong."""
    if x >= EXP_LO:
        return _exp_fast(x)
    if x < EXP_ZERO:
        return 0.0
    return math.exp(x)


@njit(cache=True, inline="always")
def tanh(x: float) -> float:
    """tanh(x) with a relative error below 3.01 u (so within 3.01 ulp); +-1 for |x| >= 19.1; odd, tanh(-0.0) = -0.0;
    NaN for NaN. tanh(|x|) is computed and given the sign of x.

    For a = |x| < 0.08: the Taylor polynomial a + a s, s = z (c3 + z (c5 + ... + z c13)), z = a^2, with
    c3 = -1/3, c5 = 2/15, c7 = -17/315, c9 = 62/2835, c11 = -1382/155925, c13 = 21844/6081075 (rounded). The
    series alternates with decreasing terms, so the remainder is below c15 a^15 (c15 = 929569/638512875), less
    than 0.006 u tanh a at 0.08. s has a relative error below 4.01 u (the roundings of z, of c3, of the sum with
    c3 and of the last product; the inner terms are below 0.0026 of c3), a s adds u, and |a s| <= a^2 / 3
    < 0.0022 tanh a: before the last rounding the error is below 0.017 u tanh a, and the rounding adds u (relative).

    For 0.08 <= a < 19.1: tanh a = e / (e + 2) with e = expm1(2 a) >= e^0.16 - 1 = 0.1735 (no cancellation), and
    e = (2^m T_hi - 1) + 2^m (T_lo + T_hi q) with the reduction of :func:`exp` of 2a (exact: 2a is) and q the
    Taylor polynomial of degree 6 of e^r - 1 (remainder below 8e-20 |q|). 2^m T_hi - 1 is exact for m <= 52 (a
    multiple of 2^(m-52), below 2^(m+1)). The errors of the second term, relative to 2^m T_hi |q|, in units of u:
    1.003 for the reduction, 1 for r + r^2 P, 1 for T_hi q, 1 for the sum with T_lo, 1 for the T_lo q left out
    (|T_lo| <= u), 0.007 for the rest: at most 5.01. Since 2^m T_hi |q| = (e + 1) e^-r |q| <= (1 + 1/e) (e^rho - 1) e
    < 0.0184 e, and the final sum rounds once (and 2^m T_hi - 1 once more when m >= 53, where
    2^m T_hi |q| < 0.0028 e), e has a relative error below 1.093 u (m <= 52) or 2.02 u (m >= 53, e > 2^53). The
    quotient's sensitivity to e is 2 / (e + 2) (below 0.921, or 2^-52 when m >= 53); the sum e + 2 and the division
    round once each: the relative error of tanh a is below 1.093 * 0.921 u + 2 u < 3.01 u.

    One ulp of t is more than u |t|, so a relative error eps is less than eps / u ulp.
    """
    a = abs(x)
    if a < TANH_POLY:
        z = a * a
        t = a + a * (z * (_T3 + z * (_T5 + z * (_T7 + z * (_T9 + z * (_T11 + z * _T13))))))
    elif a < TANH_ONE:
        scale, t_hi, t_lo, r = _reduce(a + a)
        q = r + r * r * (_INV_2 + r * (_INV_6 + r * (_INV_24 + r * (_INV_120 + r * _INV_720))))
        e = (scale * t_hi - 1.0) + scale * (t_lo + t_hi * q)
        t = _quotient(e, e + 2.0)  # e + 2 >= 2
    elif a >= TANH_ONE:
        t = 1.0
    else:
        return x + x
    return math.copysign(t, x)
