"""Sine and cosine of one argument together, compiled, for the scenario profiles' harmonic angles.

The kernels need sin(w t) and cos(w t) of the same angle, once per harmonic and control period, at angles from
zero to about 10^5 rad (w up to 2 pi 20 Hz, an episode up to an hour). :func:`sin_cos` computes both from one
argument reduction and is inlined into the kernels; its error bound is derived in its docstring and checked by
tests/physics/test_trig.py against values computed in exact rational arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

from llvmlite import ir
from numba import njit
from numba.core import types
from numba.extending import intrinsic

#: Largest |x| that :func:`sin_cos` reduces itself (``math.sin``/``math.cos`` beyond it, and for NaN and inf):
#: below it the quadrant count k = round(x 2/pi) has |k| <= 1,018,593 < 2^20, so that k times any of the
#: 33-bit parts of pi/2 below is exact in float64 (20 + 33 bits). 1.6e6 rad is 3.5 hours of the scenarios'
#: highest band (20 Hz).
SIN_COS_LIMIT = 1.6e6
#: Reduced arguments |r_hi| below this go through the longer reduction (``k != 0`` only).
_SHORT_MIN = 2.0**-5

# pi/2 = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_4 + (< 2^-159) (P1 .. P4 in sin_cos's docstring): its successive 33-bit
# pieces (at most 33 significant bits each) and the rest rounded to float64; PIO2_1T (P1T) = pi/2 - PIO2_1 rounded
# to float64 (off by < 2^-87.8); INV_PIO2 = 2/pi rounded. These are fdlibm's constants (e_rem_pio2.c's pio2_1,
# pio2_2, pio2_3, pio2_3t, pio2_1t and invpio2); tests/physics/test_trig.py recomputes them from pi.
PIO2_1 = float.fromhex("0x1.921fb54400000p+0")
PIO2_2 = float.fromhex("0x1.0b4611a600000p-34")
PIO2_3 = float.fromhex("0x1.3198a2e000000p-69")
PIO2_4 = float.fromhex("0x1.b839a252049c1p-104")
PIO2_1T = float.fromhex("0x1.0b4611a626331p-34")
INV_PIO2 = float.fromhex("0x1.45f306dc9c883p-1")
#: 1.5 * 2^52: x + _ROUND - _ROUND rounds x to the nearest integer (ties to even) for |x| < 2^51.
_ROUND = 6755399441055744.0

# fdlibm's minimax coefficients (k_sin.c, k_cos.c, published as within about 2^-58 on |t| <= pi/4): on
# |t| <= 0.7854, |sin t / t - (1 + S1 t^2 + ... + S6 t^12)| <= 2^-57.9 and
# |cos t - (1 - t^2/2 + C1 t^4 + ... + C6 t^14)| <= 2^-59.7 (tests/physics/test_trig.py bounds both).
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
#: (S1, ..., S6) and (C1, ..., C6) of the kernels, for tests.
SIN_COEFFS = (_S1, _S2, _S3, _S4, _S5, _S6)
COS_COEFFS = (_C1, _C2, _C3, _C4, _C5, _C6)


def _horner_pair_typing(typingctx, z):
    """(S2 + z (S3 + z (S4 + z (S5 + z S6))), C1 + z (C2 + z (C3 + z (C4 + z (C5 + z C6))))) by Horner's rule,
    the two chains in the two lanes of one vector register (numba does not pair them itself): five vector
    multiply-adds instead of nine scalar ones. Each lane rounds exactly as the scalar expression does (the sine's
    lane starts from 0 z + S6 = S6 exactly); tests/physics/test_trig.py checks the results bit for bit against it."""
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        vec = ir.VectorType(ir.DoubleType(), 2)
        i32 = ir.IntType(32)
        zv = builder.insert_element(ir.Constant(vec, ir.Undefined), args[0], ir.Constant(i32, 0))
        zv = builder.shuffle_vector(zv, ir.Constant(vec, ir.Undefined), ir.Constant(ir.VectorType(i32, 2), [0, 0]))
        acc = ir.Constant(vec, [0.0, _C6])
        for cs, cc in ((_S6, _C5), (_S5, _C4), (_S4, _C3), (_S3, _C2), (_S2, _C1)):
            acc = builder.fadd(builder.fmul(acc, zv), ir.Constant(vec, [cs, cc]))
        ps = builder.extract_element(acc, ir.Constant(i32, 0))
        pc = builder.extract_element(acc, ir.Constant(i32, 1))
        return context.make_tuple(builder, signature.return_type, [ps, pc])

    return sig, codegen


# (the cast tells type checkers how compiled code calls it)
_horner_pair = cast(Callable[[float], tuple[float, float]], intrinsic(_horner_pair_typing))


@njit(cache=True)
def horner_pair(z: float):
    """The kernels' two polynomials at z as :func:`sin_cos` evaluates them (for tests)."""
    return _horner_pair(z)


@njit(cache=True, inline="always")
def _two_diff(a: float, b: float):
    """(s, e) with s = fl(a - b) and s + e = a - b exactly (Knuth's two-sum, any magnitudes)."""
    s = a - b
    bb = a - s
    return s, (a - (s + bb)) - (b - bb)


@njit(cache=True, inline="always")
def sin_cos(x: float):
    """(sin x, cos x), each within 1.05 ulp of the exact value, for |x| <= :data:`SIN_COS_LIMIT`; beyond it and for
    NaN and inf ``(math.sin(x), math.cos(x))``.

    u = 2^-53; ulp(y) = 2^(floor(log2 |y|) - 52); every operation rounds to nearest, by at most u times its result's
    magnitude (numba compiles without fastmath: no operation is fused or reordered, which the error-free steps
    below need). Bounds are to first order in u.

    **Reduction.** k = round(fl(x fl(2/pi))) (|k| <= 1,018,593 < 2^20, so k times a 33-bit part is exact) and the
    exact reduced argument r = x - k pi/2, |r| <= pi/4 + 4e-10, is represented as t + l (|l| <= ulp(t)/2) with
    t + l = r - delta:

    * short path: A = x - k P1 is exact (k P1 is a double, and x and k P1 are within a factor 2 of each other for
      k != 0: Sterbenz); W = fl(k P1T), t = fl(A - W), l = (A - t) - W. It is taken when |t| >= 2^-5 (or k = 0,
      where A = x, W = 0, delta = 0): then |A| > |W| (|W| < 2^-13.9), so t + l = A - W exactly (Fast2Sum), and
      delta = (W - k P1T) + k (P1 + P1T - pi/2), |delta| <= u |k P1T| + |k| 2^-87.8 < 2^-66.3, which relative to
      |r| >= 2^-5 is below 2^-61.3;
    * long path (|t| < 2^-5 and k != 0, 4 % of the arguments): B = k P2 and C = k P3 are exact, A - B and then its
      rounded value minus C go through exact two-sums (h + e and h2 + e2), l' = fl(fl(e + e2) - fl(k P4)),
      t = fl(h2 + l'), l = (h2 - t) + l'. For a double 0 < |x| <= SIN_COS_LIMIT and k != 0, |r| >= 2^-60.5 (in each
      binade 2^j <= |x| < 2^(j+1), |r| = 2^(j-52) |m - k 2^(52-j) pi/2| for integers m, k, bounded from below by
      the convergents of 2^(52-j) pi/2, its best approximations; tests/physics/test_trig.py recomputes it),
      so |h2| >> |l'| (|e| <= u |h|, |e2| <= u |h2|, |k P4| < 2^-83.2, |h| <= |r| + 2^-48.6) and the last step is an
      exact Fast2Sum: |delta| <= 2u (|e| + |e2|) + 2u |k P4| + |k| 2^-159 <= 4.1 u^2 |r| + 2^-135, relative to |r| below
      2^-70.

    In either path |delta| <= 2^-61.3 |r| = 0.0032 u |r| and |delta| <= 2^-66.3 = 0.0001 u.

    **Kernels** (the structure of fdlibm's k_sin.c and k_cos.c; the two Horner chains side by side in one vector
    register, rounding as the scalar expressions), with z = fl(t^2), |t| <= 0.7854, z <= 0.6169. The
    polynomials' truncation errors on that range, |sin t / t - (1 + S1 t^2 + t^4 P_s(t^2))| <= 2^-57.9 and
    |cos t - (1 - t^2/2 + t^4 P_c(t^2))| <= 2^-59.7, are checked by tests/physics/test_trig.py.

    * Sine: S = t - ((z (l/2 - v P_s) - l) - v S1), v = fl(z t), P_s = S2 + z (S3 + ... + z S6) by Horner's rule;
      evaluated exactly this is t (1 + S1 t^2 + t^4 P_s) + l (1 - t^2/2). Against sin(t + l): the polynomial's
      2^-57.9 |t| = 0.0335 u |t|; the first-order correction for l misses |l| (t^4/24 + |l|/2) <= 0.0159 u |t|.
      Rounding, as multiples of u |t|: P_s is within 8.83e-3 u of its exact value (|P_s| <= 8.46e-3); fl(v P_s)
      (<= 5.22e-3 |t|, v off by 2u relative) within 0.0211; the difference l/2 - v P_s 0.0263; its product with z
      (<= 3.22e-3 |t|) 0.0227; the subtraction of l 0.0259; fl(v S1) (<= 0.1028 |t|) within 3 * 0.1028 = 0.3084;
      their difference (<= 0.106 |t|) 0.4403 in all. With delta and |t| <= (1 + 2u) |r|, the value before the
      final subtraction's rounding is within 0.4929 u |r| <= 0.548 u |sin r| of sin r (|sin r| >= 0.9003 |r| for
      |r| <= 0.7854), less than 0.548 ulp of it. Rounding to nearest then adds at most half an ulp of sin r (an
      error below one ulp cannot carry the value across a power of two so far that the larger ulp above counts):
      S is within 1.048 ulp of sin r.
    * Cosine: C = w + (((1 - w) - z/2) + (z (z P_c) - t l)), w = fl(1 - z/2), P_c = C1 + z (C2 + ... + z C6) by
      Horner's rule: z/2 is exact and (1 - w) - z/2 is w's rounding error exactly (Sterbenz twice), so w plus it
      is 1 - z/2 exactly; evaluated exactly C is 1 - t^2/2 + t^4 P_c - t l. Against cos(t + l): the polynomial's
      2^-59.7 = 0.0096 u; the correction misses |l| |t - sin t| + l^2/2 <= (u/2) t^3/6 + u^2 <= 0.0404 u (|l| <=
      ulp(t)/2 <= u/2 for |t| < 1). Rounding, as multiples of u: z is within ulp(z)/2 <= u/2 of t^2, so z/2 within
      1/4; P_c (<= 0.0426) within 0.0452; fl(z P_c) (<= 0.0263) within 0.0803; fl(z (z P_c)) (<= 0.0162) within
      0.0819; the two additions of the tail (<= 0.0162 + u) 0.0162 each: 0.3643 before the final addition, with
      the rest 0.4144 u. cos r lies in [0.7071, 1], where an ulp is u (cos r = 1 only for r = 0), and the final
      addition rounds by at most u/2: C is within 0.915 ulp of cos r.

    By quadrant (k mod 4) the result is (S, C), (C, -S), (-S, -C) or (-C, S): each component within 1.05 ulp of
    the exact sin x, cos x, within 0.92 ulp where it comes from C (magnitude > 0.7071). In absolute terms (for
    angle addition), since |S| <= 0.7072 and ulp(y) <= u for |y| < 1, the S component is within 0.5 u + 0.548 u *
    0.7072 <= 0.888 u and the C component within 0.915 u: the pair's error norm is at most 1.28 u. The reduction
    and the kernels commute with negation (rounding to nearest, ties to even, is symmetric), so sin_cos(-x) is
    (-s, c) of sin_cos(x) = (s, c) exactly; sin_cos(0.0) = (0.0, 1.0), sin_cos(-0.0) = (-0.0, 1.0), and below
    |x| = 2^-27 the result is (x, 1.0) (the correctly rounded values).
    """
    if not abs(x) <= SIN_COS_LIMIT:
        return math.sin(x), math.cos(x)
    fk = (x * INV_PIO2 + _ROUND) - _ROUND
    a = x - fk * PIO2_1
    w = fk * PIO2_1T
    t = a - w
    lo = (a - t) - w
    if abs(t) < _SHORT_MIN and fk != 0.0:
        h, e = _two_diff(a, fk * PIO2_2)
        h2, e2 = _two_diff(h, fk * PIO2_3)
        l2 = (e + e2) - fk * PIO2_4
        t = h2 + l2
        lo = (h2 - t) + l2
    z = t * t
    v = z * t
    ps, pcore = _horner_pair(z)
    s = t - ((z * (0.5 * lo - v * ps) - lo) - v * _S1)
    pc = z * pcore
    hz = 0.5 * z
    wc = 1.0 - hz
    c = wc + (((1.0 - wc) - hz) + (z * pc - t * lo))
    n = int(fk) & 3
    if n & 1:
        s, c = c, -s
    if n & 2:
        s, c = -s, -c
    return s, c
