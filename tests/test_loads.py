"""The scenario's time profiles at the RK4 stage times: angle addition within a period against math.sin/cos.

Rounding analysis of :func:`pneutele_gym.physics.loads.stage_profile` (u = 2^-53, unit roundoff). A harmonic's
(sin, cos) pair starts every period from math.sin/cos at t0 (each within 1 ulp: error norm <= sqrt(2) u) and is
advanced by the rotation with the rounded cos d and sin d (d = w h/2, each within u). One advance rounds two
products and a sum per component (<= 2u (|s cos d| + |c sin d|) <= 2u by Cauchy-Schwarz, a norm <= 2 sqrt(2) u)
and rotates by coefficients off by <= u each (a norm <= 2u); it carries the previous error along
with a gain <= 1 + 2u. So after j advances the pair is within (sqrt(2) + 5 j) u (to first order in u) of the
exact rotation of the angle w t0 + j d. That angle differs from the one math.sin/cos is given at the stage time,
fl(w fl(t0 + j h/2)), by the rounding of the products and sums: <= 4 u w tau_j. A profile sums K harmonics of
amplitude |a| + |b| and rounds K + 1 additions. Hence at stage j, per profile,

    |error| <= u sum_k (|a_k| + |b_k|) (sqrt(2) + 5 j + 2 + 4 w_k tau_j + K + 1),

the 2 for the reference's own math.sin/cos. The bound grows with j <= 2 n_sub inside one period only, never with
the number of periods (every period re-anchors); its w tau term is the rounding of the time itself, which the
direct evaluation has too.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS
from pneutele_gym.physics.loads import profile_rate, profile_value, profile_value_rate, stage_profile

U = 2.0**-53
DT = 0.002


@njit
def _worst_ratio(prof, periods, n_sub, dt):
    """max over the given periods and all their stage times of |angle addition - math.sin/cos| / bound."""
    half = 0.5 * dt / n_sub
    n_half = 2 * n_sub
    tab = np.zeros((n_half + 1, 1))
    nh = int(prof[1])
    worst = 0.0
    for k in periods:
        t0 = k * dt
        stage_profile(prof, 0, t0, half, n_half, tab, 0)
        for j in range(n_half + 1):
            tj = t0 + j * half
            ref = prof[0]
            bound = 0.0
            for m in range(nh):
                a = prof[3 + 3 * m]
                b = prof[4 + 3 * m]
                w = prof[5 + 3 * m]
                ref += a * math.sin(w * tj) + b * math.cos(w * tj)
                bound += (abs(a) + abs(b)) * (math.sqrt(2.0) + 5.0 * j + 2.0 + 4.0 * w * tj + nh + 1.0)
            worst = max(worst, abs(tab[j, 0] - ref) / (U * bound))
    return worst


def _profile(harmonics):
    h = np.asarray(harmonics, dtype=np.float64)
    return np.concatenate([[0.3, len(h), 0.0], h.ravel()])


def test_angle_addition_within_rounding_bound_at_every_stage_over_one_hour():
    # three harmonics up to 20 Hz (the scenarios' upper band), amplitudes of either sign
    prof = _profile([[1.0, -0.7, 2 * math.pi * 0.37], [-0.45, 0.2, 2 * math.pi * 3.1], [0.8, 0.9, 2 * math.pi * 20.0]])
    n_periods = int(3600.0 / DT)
    # the first and the last 10 s of the hour and every 61st period in between (1.8e6 periods in all)
    periods = np.unique(np.concatenate([np.arange(5000), np.arange(0, n_periods, 61),
                                        np.arange(n_periods - 5000, n_periods)])).astype(np.int64)
    for n_sub in (2, DEFAULT_SUBSTEPS, 40):
        assert _worst_ratio(prof, periods, n_sub, DT) <= 1.0


def test_steps_switch_at_the_stage_times_as_in_the_direct_evaluation():
    # a step at t = 0.0123 s falls inside a period: stages before it lack it, stages from it on have it
    prof = np.array([0.0, 1.0, 1.0, 0.5, 0.25, 7.0, 0.0123, 2.0])
    n_sub = 5
    half = 0.5 * DT / n_sub
    tab = np.zeros((2 * n_sub + 1, 1))
    t0 = 6 * DT
    stage_profile(prof, 0, t0, half, 2 * n_sub, tab, 0)
    for j in range(2 * n_sub + 1):
        tj = t0 + j * half
        assert abs(tab[j, 0] - profile_value(prof, 0, tj)) <= 1e-14
        assert (tab[j, 0] > 1.5) == (tj >= 0.0123)


def test_value_and_rate_from_one_sin_and_cos_equal_the_separate_evaluations():
    prof = _profile([[1.0, -0.7, 3.0], [-0.45, 0.2, 19.0]])
    for t in (0.0, 0.37, 1234.5678):
        v, r = profile_value_rate(prof, 0, t)
        assert v == profile_value(prof, 0, t) and r == profile_rate(prof, 0, t)
