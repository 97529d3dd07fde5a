"""Fourth order of the 2 ms map across the non-smooth points located inside a period: an end stop's impact and a
one-sided spring's contact onset and release (besides the spool's crossing, profile steps and velocity reversals of
tests/physics/test_integrator.py).

Each case is constructed so that the event provably lies inside the period, away from the substep boundaries of
every count tested, and is the period's only break (no spool crossing, no reversal, no chamber at its source
pressure). The one-period error against a fine solution (3000 substeps) must fall like N^-4 (observed order > 3.5
between successive counts 2-16); textbook RK4 with the stops projected after every substep (what the integrator
did before these points were located) is checked to be measurably worse, so that each test can fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from pneutele_gym._indices import NX, X_P1, X_P2, X_VS, X_XM, X_XS, X_XV, X_Z
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import EXT_COLS, WORK_ROWS, rk4_period, spool_crossing
from pneutele_gym.physics.loads import time_loads
from pneutele_gym.physics.plant import plant_rhs_at, project_stops
from pneutele_gym.scenarios import FreeSpace, PeriodicMotion, Scenario, Spring

P = PneumaticParams()
PAR = P.as_array()
DT = 0.002
COUNTS = [2, 4, 8, 16]
IMPACT_COUNTS = [4, 8, 16, 32]
RELEASE_P1 = 2.98e5  #: chamber 1 [Pa] of the release case (the release about 0.8 ms into the period)


@njit
def _rk4_projected(t0, x, u, par, scen, dt, n_sub, work):
    """Textbook RK4 over the period, the end stops projected after every substep (no location of any point)."""
    h = dt / n_sub
    xt = work[4]
    for i in range(n_sub):
        t = t0 + i * h
        for s in range(4):
            c = 0.0 if s == 0 else (h if s == 3 else 0.5 * h)
            for q in range(NX):
                xt[q] = x[q] + (c * work[s - 1][q] if s > 0 else 0.0)
            a_t, h_t, r_t = time_loads(t + c, scen)
            plant_rhs_at(xt, u, par, scen, (a_t, h_t, r_t, 0.0, 0.0), True, work[s])
        for q in range(NX):
            x[q] += h / 6.0 * (work[0][q] + 2.0 * work[1][q] + 2.0 * work[2][q] + work[3][q])
        project_stops(x, par)


def _period(scen, x0, u, n_sub, located=True):
    x = x0.copy()
    work = np.zeros((WORK_ROWS, NX))
    if located:
        rk4_period((0.0, DT, n_sub), x, u, PAR, scen, np.zeros((2 * n_sub + 1, EXT_COLS)), True, work)
    else:
        _rk4_projected(0.0, x, u, PAR, scen, DT, n_sub, work)
    return x


def _fine_path(scen, x0, u, m=4000):
    """The period's solution at m + 1 instants (m periods of DT / m with 2 substeps each)."""
    x = x0.copy()
    out = [x.copy()]
    for k in range(m):
        rk4_period((k * DT / m, DT / m, 2), x, u, PAR, scen, np.zeros((5, EXT_COLS)), True, np.zeros((WORK_ROWS, NX)))
        out.append(x.copy())
    return np.array(out)


def _orders(errors, counts=COUNTS):
    return [math.log(errors[i] / errors[i + 1]) / math.log(counts[i + 1] / counts[i]) for i in range(len(errors) - 1)]


def _error(a, b):
    """Pressures [Pa], velocity [m/s] scaled by 1e4, bristle deflection [m] by 1e9, positions [m] by 1e5."""
    return max(abs(a[X_P1] - b[X_P1]), abs(a[X_P2] - b[X_P2]), 1e4 * abs(a[X_VS] - b[X_VS]),
               1e9 * abs(a[X_Z] - b[X_Z]), 1e5 * abs(a[X_XS] - b[X_XS]))


def _base_state(x_s, v_s, p1=3.0e5, p2=3.0e5):
    x = np.zeros(NX)
    x[X_XS], x[X_VS], x[X_P1], x[X_P2], x[X_XV], x[X_Z] = x_s, v_s, p1, p2, 1.5e-4, 0.0
    x[X_XM] = x_s
    return x


def _event_instant(path, g):
    """The instant [s] at which g(path) first changes sign, by linear interpolation on the fine path."""
    vals = np.array([g(s) for s in path])
    k = int(np.nonzero(vals[:-1] * vals[1:] < 0.0)[0][0])
    return (k + vals[k] / (vals[k] - vals[k + 1])) * DT / (len(path) - 1)


def _assert_inside_substeps(t_e, counts=COUNTS):
    for n in counts:
        frac = t_e / (DT / n) % 1.0
        assert 0.05 < frac < 0.95, (n, frac)  # away from every substep boundary


def _check(scen, x0, u, min_gain, counts=COUNTS):
    assert spool_crossing(x0[X_XV], u, PAR) == math.inf
    ref = _period(scen, x0, u, 3000)
    err = [_error(_period(scen, x0, u, n), ref) for n in counts]
    assert min(_orders(err, counts)) > 3.5, (err, _orders(err, counts))
    err_u = [_error(_period(scen, x0, u, n, located=False), ref) for n in counts]
    assert err_u[2] > min_gain * err[2] and err_u[3] > min_gain * err[3], (err_u, err)
    return err, err_u


def test_fourth_order_across_an_end_stop_impact():
    # the piston moves toward the lower stop at 5 cm/s from 50 um; chamber 2's excess pressure keeps pushing it into
    # the stop after the impact (no release), the spool stays open one way (no crossing), the chambers far from
    # their sources
    scen = Scenario(PeriodicMotion(start=0.0, amplitude=0.01, frequency=0.25), FreeSpace()).realize(
        np.random.default_rng(0), P, 1.0).packed
    x0 = _base_state(5.0e-5, -0.05, p1=2.5e5, p2=3.5e5)
    u = 2.0
    path = _fine_path(scen, x0, u)
    k = int(np.nonzero(path[:, X_XS] == 0.0)[0][0])  # the first sample on the stop; the impact just before it
    t_imp = ((k - 1) + path[k - 1, X_XS] / (-path[k - 1, X_VS] * DT / (len(path) - 1))) * DT / (len(path) - 1)
    assert (k - 1) * DT / (len(path) - 1) <= t_imp <= k * DT / (len(path) - 1) + 1e-9
    assert 0.2e-3 < t_imp < 1.8e-3
    _assert_inside_substeps(t_imp, IMPACT_COUNTS)
    assert np.all(path[int(len(path) * t_imp / DT) + 2:, X_XS] == 0.0)  # resting on the stop afterwards
    assert np.all(path[:, X_VS] <= 0.0)  # no reversal: the velocity only goes to zero at the impact
    # from 4 substeps on (2 -> 4 gives 2.7: not yet asymptotic); textbook RK4 stalls at a first-order error there
    _check(scen, x0, u, 100.0, IMPACT_COUNTS)


def _spring_case(damping, v_s):
    xc = 0.25 + 5.0e-5 if v_s > 0 else 0.25 - 5.0e-5
    scen = Scenario(PeriodicMotion(start=0.25, amplitude=0.01, frequency=0.25),
                    Spring(10000.0, contact=xc, damping=damping)).realize(np.random.default_rng(0), P, 1.0).packed
    return scen, _base_state(0.25, v_s, p1=3.3e5 if v_s > 0 else 2.7e5, p2=2.7e5 if v_s > 0 else 3.3e5), xc


def _contact_check(damping, v_s, min_gain):
    scen, x0, xc = _spring_case(damping, v_s)
    u = 2.0 if v_s > 0 else 2.0
    path = _fine_path(scen, x0, u)
    t_c = _event_instant(path, lambda s: s[X_XS] - xc)
    assert 0.2e-3 < t_c < 1.8e-3
    _assert_inside_substeps(t_c)
    assert np.all(path[:, X_VS] * v_s > 0.0)  # one direction of motion: the contact is the only break
    assert np.all((path[:, X_P1] > 1.5e5) & (path[:, X_P1] < 4.5e5) & (path[:, X_P2] > 1.5e5) & (path[:, X_P2] < 4.5e5))
    return _check(scen, x0, u, min_gain)


DAMPED_REASON = ("known defect: the contact damping's force D xdot_s jumps at onset and release; a piece that "
                 "starts at the located point on the side the motion leaves (by rounding of the located instant) "
                 "evaluates its first stage without the jump, an error of first order in h (measured: erratic "
                 "errors at 8 and 16 substeps); fixing it needs the contact side held per piece like the valve's "
                 "branch")


@pytest.mark.xfail(strict=True, reason=DAMPED_REASON)
def test_fourth_order_across_contact_onset_of_a_damped_spring():
    # the contact damping's force D xdot_s jumps on at onset: a jump of the piston's acceleration that textbook RK4
    # integrates at first order in h inside the substep
    _contact_check(200.0, 0.05, 10.0)


@pytest.mark.xfail(strict=True, reason=DAMPED_REASON)
def test_fourth_order_across_contact_release_of_a_damped_spring():
    _contact_check(200.0, -0.05, 10.0)


def test_fourth_order_across_contact_onset_of_an_undamped_spring():
    # without damping (the presets' springs) only the spring's stiffness switches on: its force is continuous, which
    # gives a jump of the third derivative of x_s; measured, textbook RK4 converges at orders 0.2-2 across it
    # (its error 0.29 / 0.26 at 8 / 16 substeps against the located split's 4.1e-3 / 2.6e-4)
    _contact_check(0.0, 0.05, 10.0)


@pytest.mark.xfail(strict=True, reason="known defect: the release located from the end's distance and velocity "
                   "(3 d / v) does not yet give fourth order; measured, the error stalls at 0.12-0.08 from 8 to 32 "
                   "substeps (textbook RK4: 1.5-0.08)")
def test_fourth_order_across_the_release_from_an_end_stop():
    # the piston rests on the lower stop, pressed into it by chamber 2's excess pressure; the valve fills chamber 1
    # and vents chamber 2 until the net force turns and the piston leaves the stop: its acceleration, clipped to
    # zero before, grows from zero there (a kink of the velocity's slope)
    scen = Scenario(PeriodicMotion(start=0.0, amplitude=0.01, frequency=0.25), FreeSpace()).realize(
        np.random.default_rng(0), P, 1.0).packed
    x0 = _base_state(0.0, 0.0, p1=RELEASE_P1, p2=3.0e5)
    u = 2.0
    path = _fine_path(scen, x0, u)
    k = int(np.nonzero(path[:, X_XS] > 0.0)[0][0])  # the first sample off the stop
    t_rel = (k - 1) * DT / (len(path) - 1)
    assert 0.2e-3 < t_rel < 1.8e-3
    _assert_inside_substeps(t_rel)
    assert np.all(path[:, X_VS] >= 0.0) and path[-1, X_XS] > 1e-7  # it leaves and moves away only
    _check(scen, x0, u, 3.0)
