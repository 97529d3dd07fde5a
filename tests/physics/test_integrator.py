"""The RK4 period: the spool's zero crossing in closed form and the substep split there.

Under a held command the spool obeys the linear eq. 11, tau dx_v/dt = K_v u - x_v, so its crossing time is known;
the period's substep that contains it is split there and every RK4 step integrates one branch of the flow law
(eq. 10). On a period where that crossing is the only kink, RK4 then converges at its fourth order; without the
split the kink inside a substep limits it to a lower order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from pneutele_gym._indices import NX, X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, X_XV, X_Z
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import EXT_COLS, ROW_COUNTS, WORK_ROWS, rk4_period, spool_crossing
from pneutele_gym.physics.loads import time_loads
from pneutele_gym.physics.plant import plant_rhs_at
from pneutele_gym.scenarios import PRESETS

P = PneumaticParams()
PAR = P.as_array()
DT = 0.002


def test_spool_crossing_matches_a_fine_numerical_solution_of_the_spool_ode():
    tau, kv = P.tau, P.K_v
    for x0, u, expect_cross in ((1.5e-4, -3.0, True), (-4e-4, 2.0, True), (-1e-4, 4.9, True), (2e-4, 1.0, False),
                                (2e-4, 0.0, False), (0.0, -1.0, False), (-3e-4, -5.0, False)):
        s_c = spool_crossing(x0, u, PAR)
        # RK4 with 1e5 steps over 5 tau on the linear ODE, sign change located by linear interpolation
        n, hh = 100_000, 5 * tau / 100_000
        x, s, found = x0, 0.0, math.inf
        target = kv * u
        for _ in range(n):
            k1 = (target - x) / tau
            k2 = (target - (x + 0.5 * hh * k1)) / tau
            k3 = (target - (x + 0.5 * hh * k2)) / tau
            k4 = (target - (x + hh * k3)) / tau
            xn = x + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if x != 0.0 and x * xn <= 0.0:
                found = s + hh * x / (x - xn)
                break
            x, s = xn, s + hh
        if expect_cross:
            assert math.isfinite(s_c) and abs(s_c - found) <= 1e-9 * tau
        else:
            assert s_c == math.inf and found == math.inf


@njit
def _rk4_unsplit(t0, x, u, par, scen, dt, n_sub, work, stops=False):
    """The textbook RK4 period without the split (and without the pressure limiter): the flow law's branch from the
    sign of each stage's x_v."""
    h = dt / n_sub
    xt = work[4]
    for i in range(n_sub):
        t = t0 + i * h
        for s in range(4):
            c = 0.0 if s == 0 else (h if s == 3 else 0.5 * h)
            for q in range(NX):
                xt[q] = x[q] + (c * work[s - 1][q] if s > 0 else 0.0)
            a_t, h_t, r_t = time_loads(t + c, scen)
            plant_rhs_at(xt, u, par, scen, (a_t, h_t, r_t, 0.0, 0.0), stops, work[s])
        for q in range(NX):
            x[q] += h / 6.0 * (work[0][q] + 2.0 * work[1][q] + 2.0 * work[2][q] + work[3][q])


def _smooth_case():
    """A free-space period whose only kink is the spool's crossing at 0.7 ms: the piston moves one way throughout,
    both chambers stay subsonic on both branches, nothing touches a stop."""
    real = PRESETS["free-space"].realize(np.random.default_rng(0), P, 1.0)
    x = np.zeros(NX)
    x[X_XS], x[X_VS], x[X_P1], x[X_P2], x[X_XV], x[X_Z] = 0.25, 0.05, 3.5e5, 2.5e5, 1.5e-4, 0.0
    x[X_XM], x[X_VM] = 0.25, 0.05
    s_c = 0.7e-3
    u = x[X_XV] / (P.K_v * (1.0 - math.exp(s_c / P.tau)))  # the command whose spool crosses zero at s_c
    assert abs(u) < P.u_max and abs(spool_crossing(x[X_XV], u, PAR) - s_c) < 1e-15
    return real.packed, x, u


def _period(scen, x0, u, n_sub, split=True, stops=False, work=None):
    x = x0.copy()
    work = np.zeros((WORK_ROWS, NX)) if work is None else work
    if split:
        rk4_period((0.0, DT, n_sub), x, u, PAR, scen, np.zeros((2 * n_sub + 1, EXT_COLS)), stops, work)
    else:
        _rk4_unsplit(0.0, x, u, PAR, scen, DT, n_sub, work, stops)
    return x


def _orders(errors, counts):
    return [math.log(errors[i] / errors[i + 1]) / math.log(counts[i + 1] / counts[i]) for i in range(len(errors) - 1)]


def test_split_rk4_converges_at_fourth_order_across_the_spool_crossing():
    scen, x0, u = _smooth_case()
    ref = _period(scen, x0, u, 3000)
    # the case is smooth apart from the crossing: one direction of motion, and pressures within 1.5-4.5 bar keep
    # every orifice subsonic with r > b = 0.2 and below its upstream pressure (checked at 40 instants)
    x = x0.copy()
    for k in range(40):
        rk4_period((k * DT / 40, DT / 40, 100), x, u, PAR, scen, np.zeros((201, EXT_COLS)), False,
                   np.zeros((WORK_ROWS, NX)))
        assert x[X_VS] > 0.0 and 1.5e5 < x[X_P1] < 4.5e5 and 1.5e5 < x[X_P2] < 4.5e5
    assert np.allclose(x, ref, rtol=1e-9, atol=1e-12)
    counts = [2, 4, 8, 16]
    err_p = [max(abs(_period(scen, x0, u, n)[X_P1] - ref[X_P1]), abs(_period(scen, x0, u, n)[X_P2] - ref[X_P2]))
             for n in counts]
    err_x = [abs(_period(scen, x0, u, n)[X_XS] - ref[X_XS]) for n in counts]
    assert min(_orders(err_p, counts)) > 3.5, (err_p, _orders(err_p, counts))
    assert min(_orders(err_x, counts)) > 3.5, (err_x, _orders(err_x, counts))
    # without the split the same period converges at a lower order and is far less accurate at 16 substeps
    err_u = [max(abs(_period(scen, x0, u, n, False)[X_P1] - ref[X_P1]), abs(_period(scen, x0, u, n, False)[X_P2]
                                                                              - ref[X_P2])) for n in counts]
    assert max(_orders(err_u, counts)) < 3.0, (err_u, _orders(err_u, counts))
    assert err_u[-1] > 10.0 * err_p[-1]


@pytest.mark.parametrize("u", [-3.0, 0.0, 2.0])
def test_the_spool_follows_its_closed_form_through_the_split_period(u):
    # x_v's own equation is linear: an RK4 step of length h multiplies x_v - K_v u by the Taylor polynomial of
    # exp(-h / tau) to 4th order, off by at most (h / tau)^5 / 120; 16 such steps at most (one substep split)
    scen, x0, _ = _smooth_case()
    n_sub = 15
    x = _period(scen, x0, u, n_sub)
    gap = x0[X_XV] - P.K_v * u
    exact = P.K_v * u + gap * math.exp(-DT / P.tau)
    z = DT / n_sub / P.tau
    assert abs(x[X_XV] - exact) <= (n_sub + 1) * z**5 / 120 * abs(gap) + 1e-15


def test_split_rk4_converges_at_fourth_order_across_a_step_of_the_operator_force():
    # the hand's equilibrium jumps at 0.7 ms, inside a substep for every count below: A(t) jumps by k_m * 0.05 m.
    # The spool does not cross zero (command and spool of one sign), so the step is the only break of the period.
    from pneutele_gym.scenarios import FreeSpace, Scenario, StepSequence

    scen = Scenario(StepSequence(start=0.25, positions=(0.30,), times=(0.7e-3,)), FreeSpace())
    packed = scen.realize(np.random.default_rng(0), P, 1.0).packed
    _, x0, _ = _smooth_case()
    u = 1.0
    assert spool_crossing(x0[X_XV], u, PAR) == math.inf
    ref = _period(packed, x0, u, 3000)
    counts = [2, 4, 8, 16]
    err = [max(abs(_period(packed, x0, u, n)[q] - ref[q]) for q in (X_XM, X_VM)) for n in counts]
    assert min(_orders(err, counts)) > 3.5, (err, _orders(err, counts))
    # the textbook period evaluates the force after the step at stages that lie before it (or the reverse): an
    # error of first order in h whose size depends on where the step falls among the stages, far above the split's
    err_u = [max(abs(_period(packed, x0, u, n, False)[q] - ref[q]) for q in (X_XM, X_VM)) for n in counts]
    assert all(eu > 100.0 * e for eu, e in zip(err_u, err, strict=True)), (err_u, err)


def _near_source_case(v_s, u):
    """Chamber 1 50 Pa below the supply, chamber 2 50 Pa above the atmosphere, the spool open toward the command's
    side (so it does not cross zero), the piston mid-stroke at velocity ``v_s``: where the flux's square root
    decides the pressures."""
    x = np.zeros(NX)
    x[X_XS], x[X_VS], x[X_XV] = 0.25, v_s, P.K_v * u
    x[X_P1], x[X_P2] = (P.P_s - 50.0, P.P_a + 50.0) if u > 0 else (P.P_a + 50.0, P.P_s - 50.0)
    x[X_XM], x[X_VM] = 0.25, 0.0
    return PRESETS["free-space"].realize(np.random.default_rng(0), P, 1.0).packed, x


def _bounds_of_the_exact_solution(x0, traj, u):
    """Eqs. 5-8 with k = alpha gamma: P_i V_i^k changes only through the flux, toward P_src V_i^k. So over the
    trajectory (rows: states at instants from x0 on) P_i V_i^k stays within [min(Pi_0, P_src min V_i^k),
    max(Pi_0, P_src max V_i^k)]. Returns, per chamber, (lower, upper) bounds of P_i at the last instant."""
    k = P.alpha * P.gamma
    vols = np.stack([P.V0 + P.A * traj[:, X_XS], P.V0 + P.A * (P.L - traj[:, X_XS])])
    v_start = np.array([P.V0 + P.A * x0[X_XS], P.V0 + P.A * (P.L - x0[X_XS])])
    src = (P.P_s, P.P_a) if u > 0 else (P.P_a, P.P_s)
    out = []
    for i, col in enumerate((X_P1, X_P2)):
        pi0 = x0[col] * v_start[i] ** k
        lo = min(pi0, src[i] * np.min(vols[i]) ** k)
        hi = max(pi0, src[i] * np.max(vols[i]) ** k)
        out.append((lo / vols[i, -1] ** k, hi / vols[i, -1] ** k))
    return out


@pytest.mark.parametrize("v_s", [-0.3, 0.0, 0.3])
@pytest.mark.parametrize("u", [4.0, -4.0])
def test_the_fine_solution_obeys_the_bounds_the_pressure_limiter_projects_on(v_s, u):
    # the comparison principle behind the limiter, checked on a fine solution (3000 substeps per period, sampled
    # at 200 instants), from states where the pressures start 50 Pa from their sources
    scen, x0 = _near_source_case(v_s, u)
    x = x0.copy()
    traj = [x0.copy()]
    for k in range(200):
        rk4_period((k * DT / 200, DT / 200, 15), x, u, PAR, scen, np.zeros((31, EXT_COLS)), False,
                   np.zeros((WORK_ROWS, NX)))
        traj.append(x.copy())
    traj_a = np.array(traj)
    for (lo, hi), col in zip(_bounds_of_the_exact_solution(x0, traj_a, u), (X_P1, X_P2), strict=True):
        assert lo * (1 - 1e-12) <= x[col] <= hi * (1 + 1e-12)


def test_the_limiter_keeps_a_pressure_from_rising_where_nothing_compresses_the_chamber():
    # chamber 1 50 Pa above the supply it is connected to, the piston resting on the stop the pressures push it
    # onto (the volumes are constant), the spool opening: the exact P1 falls to P_s, arrives in finite time (the
    # flux vanishes like a square root) and stays. Textbook RK4 stalls short of P_s, at an offset that grows with
    # the opening, so its P1 rises again: unphysical. The limited period never lets it rise or cross P_s, and ends
    # closer to the fine solution.
    scen, x0 = _near_source_case(0.0, 5.0)
    x0[X_XS], x0[X_P1], x0[X_P2], x0[X_XV] = P.L, P.P_s + 50.0, P.P_a - 50.0, 2e-5
    steps = 5
    for n in (3, 4, 5):
        plain, x, fine = x0.copy(), x0.copy(), x0.copy()
        work = np.zeros((WORK_ROWS, NX))
        plain_rise = 0.0
        for i in range(steps * n):  # substep by substep, over 5 periods
            before, before_plain = x[X_P1], plain[X_P1]
            _rk4_unsplit(i * DT / n, plain, 5.0, PAR, scen, DT / n, 1, work, True)
            rk4_period((i * DT / n, DT / n, 1), x, 5.0, PAR, scen, np.zeros((3, EXT_COLS)), True, work)
            rk4_period((i * DT / n, DT / n, 1000), fine, 5.0, PAR, scen, np.zeros((2001, EXT_COLS)), True,
                       np.zeros((WORK_ROWS, NX)))
            plain_rise = max(plain_rise, plain[X_P1] - before_plain)
            assert x[X_XS] == P.L and P.P_s <= x[X_P1] <= before
        assert plain_rise > 0.01, (n, plain_rise)
        assert work[ROW_COUNTS, 0] >= 1
        assert P.P_s <= fine[X_P1] < P.P_s + 1e-3  # arrived
        assert abs(x[X_P1] - fine[X_P1]) < abs(plain[X_P1] - fine[X_P1])


def test_the_limiter_keeps_the_pistons_compression_beyond_the_supply():
    # the piston driven into chamber 1 at 0.3 m/s while it is fed from the supply: over the first 0.5 ms the exact
    # P1 rises above P_s (the orifice cannot vent it as fast), which is physics: the limited RK4 keeps it, to RK4's
    # accuracy
    scen, x0 = _near_source_case(-0.3, 4.0)

    def run(n):
        x = x0.copy()
        work = np.zeros((WORK_ROWS, NX))
        rk4_period((0.0, DT / 4, n), x, 4.0, PAR, scen, np.zeros((2 * n + 1, EXT_COLS)), False, work)
        return x, work[ROW_COUNTS, 0]

    ref = run(3000)[0]
    assert ref[X_P1] > P.P_s + 100.0
    for n in (1, 2, 3, 5):
        x, limited = run(n)
        plain = x0.copy()
        # stops passed, not left to its default: an omitted argument is another signature, a second compilation
        _rk4_unsplit(0.0, plain, 4.0, PAR, scen, DT / 4, n, np.zeros((WORK_ROWS, NX)), False)
        assert limited == 0 and x[X_P1] > P.P_s + 100.0
        assert abs(x[X_P1] - plain[X_P1]) < 1e-6 and abs(x[X_P1] - ref[X_P1]) < 2.0


def test_split_rk4_converges_at_fourth_order_across_a_velocity_reversal():
    # the piston moving into chamber 1 at 5 cm/s against 1 bar of pressure difference: it stops and reverses about
    # 1 ms into the period, where LuGre's |v| (eq. 4) puts a kink into the piston's equation. The spool does not
    # cross zero (command and spool of one sign) and the orifices stay subsonic, so the reversal is the only break.
    scen, x0, _ = _smooth_case()
    x0[X_VS] = -0.05
    u = 2.0
    assert spool_crossing(x0[X_XV], u, PAR) == math.inf
    ref = _period(scen, x0, u, 3000)
    assert ref[X_VS] > 0.0
    counts = [2, 4, 8, 16]
    err = [max(abs(_period(scen, x0, u, n)[X_XS] - ref[X_XS]) * 1e4, abs(_period(scen, x0, u, n)[X_VS] - ref[X_VS]))
           for n in counts]
    assert min(_orders(err, counts)) > 3.5, (err, _orders(err, counts))
    # the textbook period steps across the kink: an error whose size depends on where the reversal falls among
    # the stages, far above the split's
    err_u = [max(abs(_period(scen, x0, u, n, False)[X_XS] - ref[X_XS]) * 1e4,
                 abs(_period(scen, x0, u, n, False)[X_VS] - ref[X_VS])) for n in counts]
    assert _orders([err_u[1], err_u[3]], [4, 16])[0] < 3.0, (err_u, err)
    assert err_u[2] > 5.0 * err[2] and err_u[3] > 5.0 * err[3], (err_u, err)


def test_split_rk4_converges_at_fourth_order_across_a_reversal_inside_a_substep_split_at_the_spool_crossing():
    # the reversal case above (the piston reverses 0.865 ms into the period) with a command whose spool crosses zero
    # at 0.87 ms: for every count below the crossing and the reversal fall into the same substep, which is split at
    # the crossing; its first piece is integrated again, split at the reversal
    scen, x0, _ = _smooth_case()
    x0[X_VS] = -0.05
    s_c = 0.87e-3
    u = x0[X_XV] / (P.K_v * (1.0 - math.exp(s_c / P.tau)))
    assert abs(spool_crossing(x0[X_XV], u, PAR) - s_c) < 1e-15
    fine = x0.copy()
    t_rev = math.inf
    for k in range(2000):  # the reversal's instant, from a fine solution
        v0 = fine[X_VS]
        rk4_period((k * DT / 2000, DT / 2000, 2), fine, u, PAR, scen, np.zeros((5, EXT_COLS)), False,
                   np.zeros((WORK_ROWS, NX)))
        if v0 < 0.0 <= fine[X_VS]:
            t_rev = (k + v0 / (v0 - fine[X_VS])) * DT / 2000
            break
    counts = [2, 4, 8, 16]
    assert all(int(t_rev // (DT / n)) == int(s_c // (DT / n)) for n in counts) and t_rev < s_c
    ref = _period(scen, x0, u, 3000)
    err = [max(abs(_period(scen, x0, u, n)[X_XS] - ref[X_XS]) * 1e4, abs(_period(scen, x0, u, n)[X_VS] - ref[X_VS]))
           for n in counts]
    assert min(_orders(err, counts)) > 3.5, (err, _orders(err, counts))
    err_u = [max(abs(_period(scen, x0, u, n, False)[X_XS] - ref[X_XS]) * 1e4,
                 abs(_period(scen, x0, u, n, False)[X_VS] - ref[X_VS])) for n in counts]
    assert err_u[2] > 5.0 * err[2] and err_u[3] > 5.0 * err[3], (err_u, err)


def test_the_reversal_is_located_by_the_quadratic_through_the_start_value_slope_and_end_value():
    # exact for a velocity quadratic in time; for v(th) = v0 + a th + c th^2 + d th^3 the quadratic through v(0),
    # v'(0) and v(1) misses the root by about |d| th (1 - th) th / |v'(th)|, the linear interpolation by the whole
    # curvature's c-term as well
    from pneutele_gym.physics.integrator import _reversal_fraction

    for v0, a, c in ((-0.05, 0.02, 0.06), (0.04, -0.01, -0.06), (-0.01, -0.02, 0.08)):
        v1 = v0 + a + c
        disc = a * a - 4.0 * c * v0
        roots = [r for r in ((-a + math.sqrt(disc)) / (2 * c), (-a - math.sqrt(disc)) / (2 * c)) if 0.0 < r < 1.0]
        assert len(roots) == 1
        assert abs(_reversal_fraction(v0, a, v1) - roots[0]) < 1e-14
    v0, a, c, d = -0.05, 0.03, 0.03, 0.01  # a cubic: the root's slope is about 0.09
    v1 = v0 + a + c + d
    th = 0.5
    for _ in range(60):  # the cubic's root by Newton
        th -= (v0 + a * th + c * th**2 + d * th**3) / (a + 2 * c * th + 3 * d * th**2)
    quad = _reversal_fraction(v0, a, v1)
    lin = v0 / (v0 - v1)
    slope = a + 2 * c * th + 3 * d * th**2
    assert abs(quad - th) < 1.2 * abs(d) * th * (1 - th) * th / slope
    assert abs(lin - th) > 5.0 * abs(quad - th)


def test_simulate_commands_refuses_a_parameter_array_of_another_layout():
    """An array packed by an older release (fewer derived entries) would be read past its end: it is refused."""
    from pneutele_gym.physics.integrator import simulate_commands

    params = PneumaticParams()
    par = params.as_array()
    real = PRESETS["paper-step"].realize(np.random.default_rng(0), params, 0.1)
    u = np.zeros(2)
    assert np.isfinite(simulate_commands(real.initial_state, u, par, real.packed, 2e-3, 3, True)).all()
    with pytest.raises(ValueError, match="present layout"):
        simulate_commands(real.initial_state, u, par[:29], real.packed, 2e-3, 3, True)
