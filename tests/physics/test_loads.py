"""The scenario's time profiles at the RK4 stage times: angle addition within a period against math.sin/cos.

Rounding analysis of :func:`pneutele_gym.physics.loads.stage_profile` (u = 2^-53, unit roundoff; to first order in u). A
harmonic's (sin, cos) pair starts every period from :func:`~pneutele_gym.physics.trig.sin_cos` at t0 (an error norm <=
1.28 u <= sqrt(2) u, derived there and checked by tests/physics/test_trig.py) and is advanced by the rotation with the
step angle's cos d and sin d (d = w h/2) from :func:`~pneutele_gym.physics.loads.step_sin_cos`, each within 1.07 u of
the exact value relative to it (proved there, checked below against the exact series). One advance rounds two products
and a sum per component (<= 2u (|s cos d| + |c sin d|) <= 2u by Cauchy-Schwarz, a norm <= 2 sqrt(2) u) and rotates by
coefficients off by a norm <= 1.07 u <= 2u; it carries the previous error along with a gain <= 1 + 2u. So after j
advances the pair is within (sqrt(2) + 5 j) u of the exact rotation of the angle w t0 + j d. That angle differs from the
one math.sin/cos is given at the stage time, fl(w fl(t0 + j h/2)), by the rounding of the products and sums: <= 4 u w
tau_j, which moves the pair by as much. The reference (math.sin/cos at that angle, each within 1 ulp <= u of the exact
value; or a direct evaluation by sin_cos, within 1.28 u) is within 2u more.

A profile's value sums c0 and K terms a s + b c: each term's products and sum round by <= 2u (|a| + |b|), on
either side, and each of the K additions by u times the partial sum, <= u (|c0| + sum_k (|a_k| + |b_k|)). Hence at
stage j, per profile,

    |value error| <= u [sum_k (|a_k| + |b_k|) (sqrt(2) + 5 j + 4 w_k tau_j + 6) + 2 K (|c0| + sum_k (|a_k| + |b_k|))].

The rate at the last stage n = 2 n_sub sums K terms w (a c - b s): the pair's error enters multiplied by
w (|a| + |b|), the two products, the difference and the factor w round by <= 3u w (|a| + |b|) on either side, the
K additions by u sum_k w_k (|a_k| + |b_k|) each, so

    |rate error| <= u sum_k w_k (|a_k| + |b_k|) (sqrt(2) + 5 n + 4 w_k tau_n + 2 + 6 + 2 K).

The bounds grow with j <= 2 n_sub inside one period only, never with the number of periods (every period
re-anchors); their w tau term is the rounding of the time itself, which the direct evaluation has too.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numba import njit

from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS
from pneutele_gym.physics.loads import (
    STEP_ANGLE_MAX,
    profile_rate,
    profile_value,
    profile_value_rate,
    sample_loads,
    stage_loads,
    stage_profile,
    step_sin_cos,
)
from pneutele_gym.scenarios.profile import BAND_MAX_HZ

U = 2.0**-53
DT = 0.002


@njit
def _worst_ratios(prof, periods, n_sub, dt):
    """max over the given periods and all their stage times of |angle addition - math.sin/cos| / bound, for the
    values at every stage and for the rate at the last stage."""
    half = 0.5 * dt / n_sub
    n_half = 2 * n_sub
    tab = np.zeros((n_half + 1, 2))
    nh = int(prof[1])
    amp = 0.0
    for m in range(nh):
        amp += abs(prof[3 + 3 * m]) + abs(prof[4 + 3 * m])
    worst = 0.0
    worst_rate = 0.0
    for k in periods:
        t0 = k * dt
        stage_profile(prof, 0, t0, half, n_half, tab, 0, 1)
        for j in range(n_half + 1):
            tj = t0 + j * half
            ref = prof[0]
            ref_rate = 0.0
            bound = 2.0 * nh * (abs(prof[0]) + amp)
            bound_rate = 0.0
            for m in range(nh):
                a = prof[3 + 3 * m]
                b = prof[4 + 3 * m]
                w = prof[5 + 3 * m]
                s = math.sin(w * tj)
                c = math.cos(w * tj)
                ref += a * s + b * c
                ref_rate += w * (a * c - b * s)
                bound += (abs(a) + abs(b)) * (math.sqrt(2.0) + 5.0 * j + 4.0 * w * tj + 6.0)
                bound_rate += w * (abs(a) + abs(b)) * (math.sqrt(2.0) + 5.0 * j + 4.0 * w * tj + 8.0 + 2.0 * nh)
            worst = max(worst, abs(tab[j, 0] - ref) / (U * bound))
            if j == n_half:
                worst_rate = max(worst_rate, abs(tab[j, 1] - ref_rate) / (U * bound_rate))
    return worst, worst_rate


def _profile(harmonics, c0=0.3):
    h = np.asarray(harmonics, dtype=np.float64)
    return np.concatenate([[c0, len(h), 0.0], h.ravel()])


def _exact_sin_cos(d: float) -> tuple[Fraction, Fraction]:
    """sin d and cos d of the float d from their Taylor series in exact rational arithmetic, to within 1e-60
    (|d| <= 0.25: the first omitted term, below 0.25^31 / 31!, bounds the alternating series' remainder)."""
    x = Fraction(d)
    z = x * x
    s = c = Fraction(0)
    term_s, term_c = x, Fraction(1)
    for k in range(15):
        s += term_s
        c += term_c
        term_s = -term_s * z / ((2 * k + 2) * (2 * k + 3))
        term_c = -term_c * z / ((2 * k + 1) * (2 * k + 2))
    return s, c


def test_step_sin_cos_is_within_its_bound_of_the_exact_values():
    # the documented bounds of step_sin_cos: 1.05 u |sin d| and 1.07 u cos d for |d| <= STEP_ANGLE_MAX, on a grid of
    # the range, its ends, tiny angles and the step angles of every band frequency at 1, 2, 4 and 40 substeps
    rng = np.random.default_rng(0)
    w = 2.0 * math.pi * np.concatenate([rng.uniform(0.0, BAND_MAX_HZ, 200), [BAND_MAX_HZ, 0.25, 1e-3]])
    angles = np.concatenate([
        np.linspace(-STEP_ANGLE_MAX, STEP_ANGLE_MAX, 801), rng.uniform(-STEP_ANGLE_MAX, STEP_ANGLE_MAX, 400),
        [STEP_ANGLE_MAX, -STEP_ANGLE_MAX, np.nextafter(STEP_ANGLE_MAX, 0.0), 1e-300, 1e-9, 2.0**-26],
        *[w * (0.5 * DT / n) for n in (1, 2, DEFAULT_SUBSTEPS, 40)],
    ])
    assert np.abs(angles).max() <= STEP_ANGLE_MAX
    worst_s = worst_c = 0.0
    for d in angles.tolist():
        s, c = step_sin_cos(d)
        es, ec = _exact_sin_cos(d)
        if d != 0.0:
            worst_s = max(worst_s, float(abs(Fraction(s) - es) / abs(es)) / U)
        worst_c = max(worst_c, float(abs(Fraction(c) - ec) / ec) / U)
    assert worst_s <= 1.05 and worst_c <= 1.07
    assert step_sin_cos(0.0) == (0.0, 1.0)


def test_step_sin_cos_uses_math_above_its_range():
    for d in (np.nextafter(STEP_ANGLE_MAX, 1.0), 0.3, -1.7, 40.0):
        assert step_sin_cos(d) == (math.sin(d), math.cos(d))
    s, c = step_sin_cos(math.nan)
    assert math.isnan(s) and math.isnan(c)


def test_angle_addition_within_rounding_bound_at_every_stage_over_one_hour():
    # three harmonics up to 20 Hz (the scenarios' upper band), amplitudes of either sign
    prof = _profile([[1.0, -0.7, 2 * math.pi * 0.37], [-0.45, 0.2, 2 * math.pi * 3.1], [0.8, 0.9, 2 * math.pi * 20.0]])
    n_periods = int(3600.0 / DT)
    # the first and the last 10 s of the hour and every 61st period in between (1.8e6 periods in all)
    periods = np.unique(np.concatenate([np.arange(5000), np.arange(0, n_periods, 61),
                                        np.arange(n_periods - 5000, n_periods)])).astype(np.int64)
    for n_sub in (1, 2, DEFAULT_SUBSTEPS, 40):
        worst, worst_rate = _worst_ratios(prof, periods, n_sub, DT)
        assert worst <= 1.0 and worst_rate <= 1.0


def test_a_large_offset_stays_within_the_bound():
    prof = _profile([[1.0, -0.7, 2 * math.pi * 0.37], [0.8, 0.9, 2 * math.pi * 20.0]], c0=250.0)
    worst, worst_rate = _worst_ratios(prof, np.arange(0, int(600.0 / DT), 7).astype(np.int64), DEFAULT_SUBSTEPS, DT)
    assert worst <= 1.0 and worst_rate <= 1.0


def test_steps_switch_at_the_stage_times_as_in_the_direct_evaluation():
    # a step at t = 0.0123 s falls inside a period: stages before it lack it, stages from it on have it
    prof = np.array([0.0, 1.0, 1.0, 0.5, 0.25, 7.0, 0.0123, 2.0])
    n_sub = 5
    half = 0.5 * DT / n_sub
    tab = np.zeros((2 * n_sub + 1, 2))
    t0 = 6 * DT
    stage_profile(prof, 0, t0, half, 2 * n_sub, tab, 0, 1)
    for j in range(2 * n_sub + 1):
        tj = t0 + j * half
        assert abs(tab[j, 0] - profile_value(prof, 0, tj)) <= 1e-14
        assert (tab[j, 0] > 1.5) == (tj >= 0.0123)
    # the rate at the last stage: the harmonic's derivative (the step adds none), w (a cos - b sin) = 7 (0.5 cos 7t
    # - 0.25 sin 7t) at t = t0 + dt, within the documented bound
    t1 = t0 + 2 * n_sub * half
    bound = U * 7.0 * 0.75 * (math.sqrt(2.0) + 5.0 * 2 * n_sub + 4.0 * 7.0 * t1 + 10.0)
    assert abs(tab[2 * n_sub, 1] - profile_rate(prof, 0, t1)) <= bound


def _scenario(profiles):
    """A packed scenario header (zeros) followed by the three given profiles (A, H, R)."""
    from pneutele_gym.physics.loads import S_HEADER, S_OFF_A, S_OFF_H, S_OFF_R

    scen = np.zeros(S_HEADER)
    parts = [scen]
    off = S_HEADER
    for idx, prof in zip((S_OFF_A, S_OFF_H, S_OFF_R), profiles, strict=True):
        scen[idx] = off
        parts.append(prof)
        off += prof.size
    return np.concatenate(parts)


def test_the_last_stage_row_is_the_direct_evaluation_at_the_sample_within_the_bound():
    # the sample after a period (the env's signals) reads the table's last row: values and rates agree with the
    # direct evaluation (sin_cos, sample_loads as after a reset) at t0 + dt within the bounds above
    profs = [_profile([[30.0, -12.0, 2 * math.pi * 0.25]], c0=5.0),
             _profile([[-4.0, 9.0, 2 * math.pi * 13.3], [2.5, 0.0, 2 * math.pi * 1.7]]),
             _profile([[0.0, 20.0, 2 * math.pi * 19.9], [6.0, 1.0, 2 * math.pi * 0.6], [1.0, 1.0, 2 * math.pi * 7.0]],
                      c0=40.0)]
    scen = _scenario(profs)
    for n_sub in (1, DEFAULT_SUBSTEPS, 9):
        half = 0.5 * (DT / n_sub)
        n_half = 2 * n_sub
        tab = np.zeros((n_half + 1, 8))
        direct = np.zeros(8)
        for k in (0, 1, 777, 1_800_000 - 1):
            t0 = k * DT
            stage_loads(t0, half, n_half, scen, tab, 2, 5)
            t1 = t0 + n_half * half
            sample_loads(t1, scen, direct, 2, 5)
            for i, prof in enumerate(profs):
                nh = int(prof[1])
                a, b, w = prof[3::3][:nh], prof[4::3][:nh], prof[5::3][:nh]
                amp = np.abs(a) + np.abs(b)
                bound = U * (np.sum(amp * (math.sqrt(2.0) + 5.0 * n_half + 4.0 * w * t1 + 6.0))
                             + 2 * nh * (abs(prof[0]) + amp.sum()))
                bound_rate = U * np.sum(w * amp * (math.sqrt(2.0) + 5.0 * n_half + 4.0 * w * t1 + 8.0 + 2 * nh))
                assert abs(tab[n_half, 2 + i] - direct[2 + i]) <= bound
                assert abs(tab[n_half, 5 + i] - direct[5 + i]) <= bound_rate
                assert direct[2 + i] == profile_value(prof, 0, t1) and direct[5 + i] == profile_rate(prof, 0, t1)


def test_value_and_rate_from_one_sin_and_cos_equal_the_separate_evaluations():
    prof = _profile([[1.0, -0.7, 3.0], [-0.45, 0.2, 19.0]])
    for t in (0.0, 0.37, 1234.5678):
        v, r = profile_value_rate(prof, 0, t)
        assert v == profile_value(prof, 0, t) and r == profile_rate(prof, 0, t)


def _bounds(prof, t, n):
    """The documented value and rate bounds of the profile ``prof`` at the last of n advances, at time t, with
    2 w t more for the two sample instants' own rounding (the stage time t0 + n h/2 against k dt)."""
    nh = int(prof[1])
    a, b, w = prof[3:3 + 3 * nh:3], prof[4:3 + 3 * nh:3], prof[5:3 + 3 * nh:3]
    amp = np.abs(a) + np.abs(b)
    value = U * (np.sum(amp * (math.sqrt(2.0) + 5.0 * n + 6.0 * w * t + 6.0)) + 2 * nh * (abs(prof[0]) + amp.sum()))
    rate = U * np.sum(w * amp * (math.sqrt(2.0) + 5.0 * n + 6.0 * w * t + 8.0 + 2 * nh))
    return value, rate


def test_the_env_reads_the_sample_from_the_periods_last_row(make_env):
    # the compiled step leaves the profiles and rates at the new sample in the table's last row (what the signals
    # read); a refresh at the same sample evaluates them directly: the two agree within the documented bounds
    from pneutele_gym.physics.integrator import EXT_A, EXT_DA
    from pneutele_gym.physics.loads import S_OFF_A, S_OFF_H, S_OFF_R

    env = make_env(scenario="mixed").unwrapped
    rng = np.random.default_rng(2)
    checked = 0
    for seed in range(6):
        env.reset(seed=seed)
        scen = env.drive.scen
        for _ in range(150):
            env.step(rng.uniform(-1.0, 1.0, 1))
        stepped = env.buffers.ext[-1].copy()
        env.refresh_signals()
        direct = env.buffers.ext[-1]
        n = 2 * env.substeps
        for i, idx in enumerate((S_OFF_A, S_OFF_H, S_OFF_R)):
            off = int(scen[idx])
            prof = scen[off:]
            bound, bound_rate = _bounds(prof, env.time, n)
            assert abs(stepped[EXT_A + i] - direct[EXT_A + i]) <= bound
            assert abs(stepped[EXT_DA + i] - direct[EXT_DA + i]) <= bound_rate
            checked += int(prof[1])
    assert checked > 0  # the draws had harmonics
