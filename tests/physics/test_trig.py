"""sin_cos against sine and cosine computed independently in high precision (the standard library's decimal).

The reference reduces the exact value of each float64 argument by pi/2 (pi from Machin's formula to 110 digits) and
sums the Taylor series to 1e-100; the error bounds asserted are the ones derived in sin_cos's docstring (1.05 ulp
for every component, 0.92 ulp for a component that comes from the cosine kernel, an error norm of 1.28 u for the
pair), as are the facts the derivation rests on: the constants' bits, the minimax polynomials' truncation errors
and the smallest reduced argument of a double up to the limit.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
from numba import njit

from pneutele_gym.physics import trig
from pneutele_gym.physics.trig import SIN_COS_LIMIT, sin_cos

U = 2.0**-53
PREC = 110


def _pi() -> Decimal:
    """pi to about PREC digits by Machin's formula, pi = 16 atan(1/5) - 4 atan(1/239)."""
    with localcontext() as ctx:
        ctx.prec = PREC + 10

        def atan_inv(n: int) -> Decimal:
            x = Decimal(1) / n
            term, total, k = x, Decimal(0), 0
            while abs(term) > Decimal(10) ** -(PREC + 5):
                total += term / (2 * k + 1) if k % 2 == 0 else -term / (2 * k + 1)
                term *= x * x
                k += 1
            return total

        return +(16 * atan_inv(5) - 4 * atan_inv(239))


with localcontext() as _ctx:
    _ctx.prec = PREC
    PIO2 = _pi() / 2
PIO2_EXACT = Fraction(PIO2)  # within 1e-105 of pi/2
K_MAX = 1_018_593  # the docstring's bound on |k| below the limit


def _reference(x: float) -> tuple[Decimal, Decimal]:
    """sin x and cos x of the float x, relative error below 1e-70 (|x - k pi/2| >= 2^-61 for the arguments used)."""
    with localcontext() as ctx:
        ctx.prec = PREC
        d = Decimal(x)
        k = int((d / PIO2).to_integral_value())
        r = d - k * PIO2
        z = r * r
        s = c = Decimal(0)
        ts, tc, n = r, Decimal(1), 0
        while abs(ts) > Decimal(10) ** -100 or abs(tc) > Decimal(10) ** -100:
            s += ts
            c += tc
            ts = -ts * z / ((2 * n + 2) * (2 * n + 3))
            tc = -tc * z / ((2 * n + 1) * (2 * n + 2))
            n += 1
        return [(s, c), (c, -s), (-s, -c), (-c, s)][k % 4]


def _ulp(y: Decimal) -> Decimal:
    """2^(floor(log2 |y|) - 52) of the exact nonzero value y."""
    _, e = math.frexp(float(abs(y)))
    if Decimal(2) ** (e - 1) > abs(y):  # the float rounded up to a power of two
        e -= 1
    return Decimal(2) ** (e - 53)


@njit(cache=True)
def _sin_cos_all(xs):
    out = np.empty((xs.size, 2))
    for i in range(xs.size):
        out[i, 0], out[i, 1] = sin_cos(xs[i])
    return out


def _worst(xs) -> tuple[float, float, float]:
    """Over the arguments: the largest error in ulps of the exact value, the largest for components of magnitude
    above sin(pi/4 + 1e-9) (which come from the cosine kernel), and the largest error norm of a pair in units of u
    (for |x| >= 1)."""
    got = _sin_cos_all(np.asarray(xs, dtype=np.float64))
    worst = worst_cos_kernel = worst_norm = 0.0
    cos_kernel_min = Decimal("0.70710678189")
    for x, (s, c) in zip(xs, got.tolist(), strict=True):
        es, ec = _reference(x)
        err = [abs(Decimal(v) - e) for v, e in ((s, es), (c, ec))]
        for v_err, e in zip(err, (es, ec), strict=True):
            if e != 0:
                in_ulps = float(v_err / _ulp(e))
                worst = max(worst, in_ulps)
                if abs(e) > cos_kernel_min:
                    worst_cos_kernel = max(worst_cos_kernel, in_ulps)
        if abs(x) >= 1.0:
            worst_norm = max(worst_norm, math.hypot(float(err[0]), float(err[1])) / U)
    return worst, worst_cos_kernel, worst_norm


def _assert_within_bounds(xs) -> None:
    worst, worst_cos_kernel, worst_norm = _worst(xs)
    assert worst <= 1.05 and worst_cos_kernel <= 0.92 and worst_norm <= 1.28


def test_the_constants_are_the_documented_pieces_of_pi_over_2():
    def significant_bits(v: float) -> int:
        num = Fraction(v).numerator
        return (num // (num & -num)).bit_length()

    p1, p2, p3, p4, p1t = (Fraction(v) for v in (trig.PIO2_1, trig.PIO2_2, trig.PIO2_3, trig.PIO2_4, trig.PIO2_1T))
    assert max(significant_bits(v) for v in (trig.PIO2_1, trig.PIO2_2, trig.PIO2_3)) <= 33
    assert abs(PIO2_EXACT - (p1 + p2 + p3 + p4)) < Fraction(2) ** -159
    assert math.log2(float(abs(PIO2_EXACT - (p1 + p1t)))) < -87.8
    assert trig.INV_PIO2 == float(1 / PIO2_EXACT)
    # every k of an argument below the limit: |fl(x fl(2/pi))| <= LIMIT * 2/pi * (1 + 2u) rounds to <= K_MAX < 2^20
    assert round(SIN_COS_LIMIT * trig.INV_PIO2 * (1 + 2 * U)) <= K_MAX < 2**20
    assert K_MAX * float(p1t) * (1 + U) < 2.0**-13.9
    assert math.log2(U * K_MAX * float(p1t) + K_MAX * float(abs(PIO2_EXACT - (p1 + p1t)))) < -66.3


def _min_distance_to_integer(alpha: Fraction, k_max: int) -> Fraction:
    """min over 1 <= k <= k_max of |k alpha - m| (m integer): attained at the largest convergent denominator of
    alpha's continued fraction that is <= k_max (best approximations of the second kind are convergents)."""
    p0, q0, p1, q1 = 0, 1, 1, 0
    a = alpha
    best = None
    while True:
        digit = a.numerator // a.denominator
        p0, q0, p1, q1 = p1, q1, digit * p1 + p0, digit * q1 + q0
        if q1 > k_max:
            return best
        if q1 >= 1:
            d = abs(q1 * alpha - p1)
            best = d if best is None else min(best, d)
        a = 1 / (a - digit)


def _hardest_arguments() -> tuple[Fraction, list[float]]:
    """The lower bound of |x - k pi/2| over doubles 1/2 <= |x| <= LIMIT with k != 0 (per binade 2^j <= x < 2^(j+1),
    x = m 2^(j-52), |x - k pi/2| = 2^(j-52) |m - k alpha|, alpha = 2^(52-j) pi/2), and the doubles closest to
    multiples of pi/2 found on the way (m = the convergent's numerator when it lies in the binade)."""
    worst = None
    args = []
    for j in range(-1, 21):
        top = min(2.0 ** (j + 1), SIN_COS_LIMIT)
        alpha = PIO2_EXACT * Fraction(2) ** (52 - j)
        k_max = min(K_MAX, math.ceil(top * 2 / math.pi + 1))
        d = _min_distance_to_integer(alpha, k_max) * Fraction(2) ** (j - 52)
        worst = d if worst is None else min(worst, d)
        p0, q0, p1, q1 = 0, 1, 1, 0
        a = alpha
        while q1 <= k_max:
            digit = a.numerator // a.denominator
            p0, q0, p1, q1 = p1, q1, digit * p1 + p0, digit * q1 + q0
            x = p1 * 2.0 ** (j - 52)
            if q1 <= k_max and 2.0**j <= x < top:
                args.append(x)
            a = 1 / (a - digit)
    return worst, args


def test_no_double_up_to_the_limit_reduces_below_2_to_the_minus_60_5():
    worst, args = _hardest_arguments()
    assert math.log2(float(worst)) >= -60.5
    # the bound is attained: 45.553093477052 (k = 29) is the double closest to a multiple of pi/2 below the limit
    nearest = min(abs(Fraction(x) - round(Fraction(x) / PIO2_EXACT) * PIO2_EXACT) for x in args)
    assert nearest == worst and 45.553093477052 in args
    # the reduction is as accurate on them as the bound says
    _assert_within_bounds(args + [-a for a in args])


def _sup_on_grid(q: list[Decimal], z_max: Decimal, grid: int) -> Decimal:
    """An upper bound of |q(z)| on [0, z_max] for the polynomial q (coefficients from degree 0): the largest value on
    the grid of step 1/grid plus the linear interpolation's error h^2/8 max |q''| (max |q''| bounded by the sum of
    |coefficient| n (n - 1) z_max^(n - 2))."""
    def value(z: Decimal) -> Decimal:
        acc = Decimal(0)
        for a in reversed(q):
            acc = acc * z + a
        return acc

    n_pts = int(z_max * grid) + 2
    top = max(abs(value(Decimal(i) / grid)) for i in range(n_pts))
    second = sum(n * (n - 1) * abs(q[n]) * z_max ** (n - 2) for n in range(2, len(q)))
    return top + second / (8 * grid * grid)


def test_the_kernels_truncation_errors_are_the_documented_ones():
    # |sin t / t - (1 + S1 t^2 + ... + S6 t^12)| <= 2^-57.9 and |cos t - (1 - t^2/2 + C1 t^4 + ... + C6 t^14)| <=
    # 2^-59.7 for |t| <= 0.7854 (>= pi/4 + 4e-10, the largest reduced argument): the series of sin t / t and
    # cos t in z = t^2 to degree 15 (the alternating remainder is below z^16 / 32! < 1e-40) minus the polynomials
    with localcontext() as ctx:
        ctx.prec = 60
        z_max = Decimal(0.7854) ** 2
        qs = [Decimal((-1) ** n) / math.factorial(2 * n + 1) for n in range(16)]
        qc = [Decimal((-1) ** n) / math.factorial(2 * n) for n in range(16)]
        qs[0] -= 1
        qc[0] -= 1
        qc[1] += Decimal("0.5")
        for i in range(6):
            qs[i + 1] -= Decimal(trig.SIN_COEFFS[i])
            qc[i + 2] -= Decimal(trig.COS_COEFFS[i])
        margin = Decimal(10) ** -40  # the remainder and the 60-digit evaluation
        assert _sup_on_grid(qs, z_max, 2**14) + margin <= Decimal(2.0**-57.9)
        assert _sup_on_grid(qc, z_max, 2**14) + margin <= Decimal(2.0**-59.7)


def test_the_vector_horner_rounds_as_the_scalar_one():
    # the kernels' two Horner chains share one vector register: lane by lane the same roundings as Python's floats
    s1, s2, s3, s4, s5, s6 = trig.SIN_COEFFS
    c1, c2, c3, c4, c5, c6 = trig.COS_COEFFS
    rng = np.random.default_rng(5)
    for z in np.concatenate([rng.uniform(0.0, 0.6169, 3000), [0.0, 0.6169, 2.0**-60, 1e-300]]).tolist():
        ps = s2 + z * (s3 + z * (s4 + z * (s5 + z * s6)))
        pc = c1 + z * (c2 + z * (c3 + z * (c4 + z * (c5 + z * c6))))
        assert trig.horner_pair(z) == (ps, pc)


def test_random_arguments_up_to_the_limit():
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.uniform(-SIN_COS_LIMIT, SIN_COS_LIMIT, 3000), rng.uniform(-20.0, 20.0, 2000),
                         np.exp(rng.uniform(math.log(1e-12), math.log(SIN_COS_LIMIT), 2000)),
                         [SIN_COS_LIMIT, -SIN_COS_LIMIT, math.pi / 4, np.nextafter(math.pi / 4, 1.0), 1.0]])
    _assert_within_bounds(xs.tolist())


def test_arguments_near_multiples_of_pi_over_2():
    # the doubles nearest k pi/2 and a few ulps around them (reduced arguments down to 1e-16 of pi/2 x k), and
    # reduced arguments around the short path's threshold 2^-5
    rng = np.random.default_rng(1)
    ks = np.concatenate([np.arange(1, 400), rng.integers(400, K_MAX - 1, 600), [K_MAX - 1]])
    xs = []
    for k in ks.tolist():
        x0 = float(k * PIO2_EXACT)
        xs += [x0, np.nextafter(x0, 0.0), np.nextafter(x0, math.inf), x0 + 2.0**-5 * 1.0001, x0 - 2.0**-5 * 0.9999]
    xs = [x for x in xs if abs(x) <= SIN_COS_LIMIT]
    _assert_within_bounds(xs + [-x for x in xs])


def test_the_angles_the_env_evaluates():
    # w t for harmonics of 0.1 .. 126 rad/s (the scenarios' bands up to 20 Hz) at sample instants k * 2 ms of an
    # hour, and at the stage times of a period (t0 + j h/2)
    rng = np.random.default_rng(2)
    w = rng.uniform(0.1, 2 * math.pi * 20.0, 3000)
    t = rng.integers(0, 1_800_000, 3000) * 0.002 + rng.integers(0, 9, 3000) * (0.002 / 8)
    xs = np.concatenate([w * t, [126.0 * 3600.0, 0.1 * 0.002]])
    _assert_within_bounds(xs.tolist())


def test_tiny_arguments_and_zero():
    assert sin_cos(0.0) == (0.0, 1.0) and math.copysign(1.0, sin_cos(0.0)[0]) == 1.0
    s, c = sin_cos(-0.0)
    assert s == 0.0 and math.copysign(1.0, s) == -1.0 and c == 1.0
    # below 2^-27 the sine is the argument and the cosine 1, both correctly rounded
    for x in (5e-324, -5e-324, 2.2e-308, 1e-200, 1e-17, 2.0**-27 * 0.999, -(2.0**-27) * 0.999):
        assert sin_cos(x) == (x, 1.0)
    rng = np.random.default_rng(3)
    _assert_within_bounds(np.exp(rng.uniform(math.log(1e-300), math.log(2.0**-5), 500)).tolist())


def test_odd_and_even_exactly():
    rng = np.random.default_rng(4)
    xs = np.concatenate([rng.uniform(0.0, SIN_COS_LIMIT, 2000), rng.uniform(0.0, 10.0, 2000)])
    pos = _sin_cos_all(xs)
    neg = _sin_cos_all(-xs)
    assert np.array_equal(neg[:, 0], -pos[:, 0]) and np.array_equal(neg[:, 1], pos[:, 1])


def test_math_sin_cos_beyond_the_limit_and_for_non_finite_arguments():
    lim = SIN_COS_LIMIT
    for x in (np.nextafter(lim, math.inf), -np.nextafter(lim, math.inf), 2.0e6, -3.3e7, 1e22, 1.7e308):
        assert sin_cos(x) == (math.sin(x), math.cos(x))
    for x in (math.inf, -math.inf, math.nan):
        s, c = sin_cos(x)
        assert math.isnan(s) and math.isnan(c)
