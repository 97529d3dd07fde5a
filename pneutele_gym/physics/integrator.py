"""Fixed-step RK4 over one control period with the valve command held (zero-order hold).

``n_sub`` classical RK4 substeps of ``dt / n_sub`` advance the plant; the end stops are projected after
every substep (see :mod:`pneutele_gym.physics.plant`). A substep that contains the spool's zero crossing (known in
closed form under the held command), a step of the scenario's time profiles, a reversal of the piston's velocity, an
impact on an end stop or the release from one, or a one-sided spring's contact onset or release is split there (the
last four located from a local model after an RK4 step across them), so that every RK4 step integrates a smooth piece
(:func:`rk4_period`). After every RK4 step the
chamber pressures are kept within bounds that the exact solution obeys (:func:`limit_pressures`), which removes
RK4's excursions at the flux's square root where a chamber reaches the pressure it is fed from or vents to. The
default ``n_sub`` comes from the convergence study and the physical invariants in docs/numerics.md
(``scripts/convergence_study.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneutele_gym._indices import (
    N_PARAMS,
    NX,
    P_A,
    P_L,
    P_V0,
    X_P1,
    X_P2,
    X_VS,
    X_XS,
    X_XV,
    P_alpha,
    P_gamma,
    P_K_v,
    P_P_a,
    P_P_s,
    P_tau,
)
from pneutele_gym.physics.jit import compiled
from pneutele_gym.physics.loads import (
    S_K_ENV,
    S_ONE_SIDED,
    S_X_C,
    next_step_time,
    stage_loads,
    time_loads_side,
)
from pneutele_gym.physics.plant import plant_rhs_branch, project_stops

DEFAULT_SUBSTEPS = 3  #: RK4 substeps per 2 ms control period (docs/numerics.md: the study and the invariants)
#: Largest h * rate allowed for the fastest rate of the equations (h = dt / n_sub): RK4 is stable up to 2.78 on
#: the negative real axis and about 2.8 on the imaginary one; at 1 it damps a decaying mode by 0.375 per substep
#: instead of exp(-1) = 0.368 and turns an oscillation by 1 rad with an amplitude error of 0.1 %.
RK4_RATE_LIMIT = 1.0
#: The most substeps the environment chooses on its own; parameters that need more are refused (docs/model.md).
MAX_SUBSTEPS = 500
#: Columns of the stage-time table ``ext`` of :func:`rk4_period` (one row per RK4 stage time of the period): the
#: caller's extra F_h and F_ext samples, then the scenario's profiles A(t), H(t), R(t) (filled by the integrator),
#: then their time derivatives dA/dt, dH/dt, dR/dt, filled in the last row only (the next sample instant).
EXT_FH, EXT_FE, EXT_A, EXT_H, EXT_R, EXT_DA, EXT_DH, EXT_DR = 0, 1, 2, 3, 4, 5, 6, 7
EXT_COLS = 8
#: Rows of the integrator's scratch ``work`` (NX columns): the four RK4 slopes, the stage state, three rows of
#: time samples (columns as ``ext``) at the off-grid stage times of a split substep, the row of counts
#: (:data:`ROW_COUNTS`) and the saved state (:data:`ROW_SAVED`).
WORK_ROWS = 10
#: row of ``work`` whose column 0 counts the RK4 pieces whose pressures were put on their bounds and column 1 every
#: RK4 step taken (4 right-hand sides each; a substep redone at a velocity reversal counts its first attempt too)
ROW_COUNTS = 8
ROW_SAVED = 9  #: row of ``work`` holding the state at a substep's start, to redo it split at a velocity reversal
assert NX >= EXT_COLS  # a scratch row holds one row of time samples


def stiffness_rates(
    params, spring_stiffness: float = 0.0, spring_damping: float = 0.0, velocity_damper: float = 0.0,
    grip_stiffness: float = 0.0, grip_damping: float = 0.0,
) -> dict[str, tuple[float, str]]:
    """Upper estimates of the fastest rates [1/s] of the equations, each with the parameters that set it.

    Linearizations about the worst point of the allowed state (smallest chamber volume, supply pressure, fully
    open valve, fastest piston): the valve (1 / tau), a chamber filling through the open orifice
    (gamma R sqrt(T) C gamma_bar w K_v u_max / V0), the pneumatic spring of the piston
    (sqrt(2 gamma P_s A^2 / (V0 M))), the LuGre bristles (sqrt(sigma_0 / M), sigma_0 v / F_c at the largest speed
    v the pneumatic force can give over the stroke), the viscous terms ((B + sigma_1) / M), the master arm
    (sqrt(k_m / m_m), b_m / m_m) and the scenario's spring, contact damping, velocity-dependent human force
    (``velocity_damper`` = its peak / v_ref [N s/m]) and grip impedance.
    """
    p = params
    f_max = p.A * (p.P_s - p.P_a)
    v_max = min(f_max / p.B, math.sqrt(2.0 * f_max * p.L / p.M))
    m_master = p.m_m
    return {
        "valve": (1.0 / p.tau, "tau"),
        "chamber": (p.gamma * p.R * p.sqrt_T * p.C * p.gamma_bar * p.w * p.K_v * p.u_max / p.V0,
                    "K_v, w, C, V0, T (chamber filling time constant)"),
        "pneumatic spring": (math.sqrt(2.0 * p.gamma * p.P_s * p.A**2 / (p.V0 * p.M)), "P_s, A, V0, M"),
        "bristles": (max(math.sqrt(p.sigma_0 / p.M), p.sigma_0 * v_max / p.F_c), "sigma_0, F_c, M"),
        "piston damping": ((p.B + p.sigma_1 + spring_damping + velocity_damper) / p.M,
                           "B, sigma_1, M and the scenario's damping / velocity-dependent force"),
        "contact spring": (math.sqrt(spring_stiffness / p.M), "the scenario's spring stiffness and M"),
        "master arm": (max(math.sqrt((p.k_m + grip_stiffness) / m_master), (p.b_m + grip_damping) / m_master),
                       "k_m, b_m, m_m and the operator's grip"),
    }


def required_substeps(dt: float, rates: dict[str, tuple[float, str]]) -> tuple[int, str]:
    """The fewest RK4 substeps per ``dt`` that keep h * rate <= :data:`RK4_RATE_LIMIT` for every rate, and the
    name of the rate that decides it."""
    name = max(rates, key=lambda k: rates[k][0])
    n = max(1, math.ceil(dt * rates[name][0] / RK4_RATE_LIMIT))
    return n, name


@njit(cache=True, inline="always")
def spool_crossing(x_v0: float, u_volts: float, par) -> float:
    """Time [s] after the start of a period at which the spool crosses zero under the held command, or ``inf``.

    Under a held command, eq. 11 is linear with a constant input: x_v(s) = K_v u + (x_v0 - K_v u) exp(-s / tau).
    It crosses zero once, at s = tau ln(1 - x_v0 / (K_v u)), if x_v0 and K_v u have opposite signs; never
    otherwise (it then keeps the sign of x_v0, or reaches zero only as s -> inf when u = 0).
    """
    target = par[P_K_v] * u_volts
    if x_v0 * target < 0.0:
        return par[P_tau] * math.log1p(-x_v0 / target)
    return math.inf


@njit(cache=True, inline="always")
def _rk4_piece(x, hp, u_volts, par, scen, s0, i0, s1, i1, s2, i2, stops, forward, work):
    """One classical RK4 step of length ``hp`` on ``x`` (in place) with the valve's branch ``forward`` held, the
    time samples (F_h, F_ext extras, A, H, R in columns 0-4) at its start, middle and end in rows ``s0[i0]``,
    ``s1[i1]``, ``s2[i2]``."""
    xt = work[4]
    for s in range(4):  # stages at t, t + hp/2, t + hp/2, t + hp
        if s == 0:
            for q in range(NX):
                xt[q] = x[q]
            row = s0[i0]
        else:
            c = hp if s == 3 else 0.5 * hp
            kp = work[s - 1]
            for q in range(NX):
                xt[q] = x[q] + c * kp[q]
            row = s2[i2] if s == 3 else s1[i1]
        plant_rhs_branch(xt, u_volts, par, scen, (row[EXT_A], row[EXT_H], row[EXT_R], row[EXT_FH], row[EXT_FE]),
                         stops, forward, work[s])
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    for q in range(NX):
        x[q] += hp / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
    work[ROW_COUNTS, 1] += 1.0


#: :func:`_rk4_piece` compiled once and called, for the pieces of a split substep (four call sites inside
#: :func:`_piece_between`, which is inlined twice): inlined there, its four right-hand sides were compiled four more
#: times. The smooth substep, which runs almost always, inlines :func:`_rk4_piece` itself (a call cost 5 % of a step).
@compiled
def _rk4_piece_called(x, hp, u_volts, par, scen, s0, i0, s1, i1, s2, i2, stops, forward, work):
    _rk4_piece(x, hp, u_volts, par, scen, s0, i0, s1, i1, s2, i2, stops, forward, work)


@njit(cache=True, inline="always")
def _off_grid_row(t0, h, ts, left, scen, ext, j, row) -> None:
    """Time samples at ``ts`` inside the substep whose stage rows are ``ext[j]``, ``ext[j + 1]``, ``ext[j + 2]``
    (times t0, t0 + h/2, t0 + h): the profiles from :func:`time_loads_side` (sin and cos; with ``left`` their limits
    from the left), the user force samples by quadratic interpolation through the substep's three samples (exact for
    compiled scenarios, whose samples are zero)."""
    th = (ts - t0) / h
    l0 = 2.0 * (th - 0.5) * (th - 1.0)
    l1 = -4.0 * th * (th - 1.0)
    l2 = 2.0 * th * (th - 0.5)
    for c in (EXT_FH, EXT_FE):
        row[c] = l0 * ext[j, c] + l1 * ext[j + 1, c] + l2 * ext[j + 2, c]
    row[EXT_A], row[EXT_H], row[EXT_R] = time_loads_side(ts, scen, left)


@njit(cache=True, inline="always")
def _reversal_fraction(v0, a0h, v1) -> float:
    """Where in (0, 1) the velocity, going from ``v0`` to ``v1`` (opposite signs) over a piece with the slope
    ``a0h`` (its acceleration at the start times the piece's length) at its start, is zero: the root of the
    quadratic v0 + a0h th + (v1 - v0 - a0h) th^2 in (0, 1), or of the linear interpolation if the quadratic has
    none there (rounding)."""
    lin = v0 / (v0 - v1)
    q = v1 - v0 - a0h
    disc = a0h * a0h - 4.0 * q * v0
    if q == 0.0 or disc < 0.0:
        return lin
    den = -a0h - math.copysign(math.sqrt(disc), a0h)  # the roots are 2 v0 / den and den / (2 q)
    if den != 0.0:
        r = 2.0 * v0 / den
        if 0.0 < r < 1.0:
            return r
    r = den / (2.0 * q)
    return r if 0.0 < r < 1.0 else lin


@njit(cache=True, inline="always")
def _piece_between(x, lo, h, a, b, end_on_grid, u_volts, par, scen, ext, j, stops, forward, work) -> None:
    """One RK4 step from ``a`` to ``b`` inside the substep [lo, lo + h] whose stage rows are ``ext[j .. j + 2]``:
    its start samples from ``ext[j]`` if it starts at ``lo``, else from ``work[5]``; its middle samples into
    ``work[6]``; its end samples from ``ext[j + 2]`` if ``end_on_grid``, else (from the left of a step at ``b``)
    into ``work[7]``."""
    _off_grid_row(lo, h, 0.5 * (a + b), False, scen, ext, j, work[6])
    if end_on_grid:
        end_rows, end_i = ext, j + 2
    else:
        _off_grid_row(lo, h, b, True, scen, ext, j, work[7])
        end_rows, end_i = work, 7
    if a == lo:
        _rk4_piece_called(x, b - a, u_volts, par, scen, ext, j, work, 6, end_rows, end_i, stops, forward, work)
    else:
        _rk4_piece_called(x, b - a, u_volts, par, scen, work, 5, work, 6, end_rows, end_i, stops, forward, work)


@njit(cache=True, inline="always")
def _spool_forward(x_v0, u_volts, par, s) -> bool:
    """Whether the spool is on eq. 10's forward branch (x_v >= 0) at time ``s`` after the period's start (closed
    form of :func:`spool_crossing`; at x_v = 0 the branch the command drives it into)."""
    target = par[P_K_v] * u_volts
    xv = target + (x_v0 - target) * math.exp(-s / par[P_tau])
    return xv > 0.0 or (xv == 0.0 and target >= 0.0)


@njit(cache=True, inline="always")
def _pressure_bound(p, p0, src, v_start, v_end, v_far, k, upper) -> float:
    """The pressure ``p`` at the end of an RK4 piece, moved onto the bound the exact solution obeys if it lies
    beyond it (:func:`limit_pressures`); ``upper`` selects the side. ``v_far`` is the chamber's largest
    (``upper``) or smallest volume over the piece. Returns ``p`` itself when it is within the bound."""
    if upper:
        # p(t1) <= max(p0 (v_start / v_end)^k, src (v_far / v_end)^k); cheap acceptance first, by Bernoulli's
        # inequality r^k >= 1 + k (r - 1) (k >= 1): p <= src, or p v_end <= p0 (v_end + k (v_start - v_end))
        if p <= src or p * v_end <= p0 * (v_end + k * (v_start - v_end)):
            return p
        bound = max(p0 * (v_start / v_end) ** k, src * (v_far / v_end) ** k)
        return bound if p > bound else p
    # p(t1) >= min(p0 (v_start / v_end)^k, src (v_far / v_end)^k); accept p >= src, or p >= p0 / (1 + k (1/r - 1))
    # >= p0 r^k (Bernoulli's inequality for 1 / r)
    den = v_start + k * (v_end - v_start)
    if p >= src or (den > 0.0 and p * den >= p0 * v_start):
        return p
    bound = min(p0 * (v_start / v_end) ** k, src * (v_far / v_end) ** k)
    return bound if p < bound else p


@njit(cache=True, inline="always")
def limit_pressures(x, xs0, vs0, p10, p20, hp, forward, par) -> bool:
    """Keep both chamber pressures of ``x`` (the state at the end of an RK4 piece of length ``hp`` that started
    at x_s = ``xs0``, xdot_s = ``vs0``, P1 = ``p10``, P2 = ``p20``, integrated on the valve branch ``forward``)
    within the bounds the exact solution obeys; True if one was moved.

    With k = alpha gamma, eqs. 5-8 give d(P_i V_i^k)/dt = +-gamma R T V_i^(k-1) mdot_i: the piston's work
    changes P_i only along the polytrope P V^k = const, and the orifice flow changes Pi_i = P_i V_i^k toward
    P_src V_i^k, where P_src is the pressure the chamber is fed from or vents to on this branch (eq. 10 with the
    spool on the branch's side; its flux is zero at P_src and changes sign there). So Pi_i never leaves
    [min(Pi_i(t0), min_t P_src V_i(t)^k), max(Pi_i(t0), max_t P_src V_i(t)^k)] over the piece, and P_i(t1) lies
    within these bounds divided by V_i(t1)^k. Where RK4 steps across P_src, at which the flux goes to zero like a
    square root, it can overshoot beyond them (by O(h^2)); the pressure is then put on the bound, which moves it
    toward the exact value (never away: the exact value lies within the bound). The piston's own compression or
    expansion (beyond [P_a, P_s] when it is faster than the orifice) is within the bounds and is never touched.
    The volumes over the piece come from the piece's ends and, where xdot_s changes sign within it, the extremum
    of x_s under constant acceleration.
    """
    k = par[P_alpha] * par[P_gamma]
    a = par[P_A]
    v0 = par[P_V0]
    length = par[P_L]
    xs1 = x[X_XS]
    vs1 = x[X_VS]
    x_hi = max(xs0, xs1)
    x_lo = min(xs0, xs1)
    if vs0 * vs1 < 0.0:  # x_s has an extremum inside the piece: where constant acceleration puts it
        dv = vs0 - vs1
        ext = max(xs0 + 0.5 * hp * vs0 * vs0 / dv, xs1 + 0.5 * hp * vs1 * vs1 / dv) if vs0 > 0.0 else min(
            xs0 + 0.5 * hp * vs0 * vs0 / dv, xs1 + 0.5 * hp * vs1 * vs1 / dv)
        x_hi = max(x_hi, ext)
        x_lo = min(x_lo, ext)
    p_s = par[P_P_s]
    p_a = par[P_P_a]
    src1 = p_s if forward else p_a
    src2 = p_a if forward else p_s
    moved = False
    # chamber 1: V1 = V0 + A x_s
    p1 = x[X_P1]
    vst = v0 + a * xs0
    ven = v0 + a * xs1
    q = _pressure_bound(p1, p10, src1, vst, ven, v0 + a * (x_hi if p1 > src1 else x_lo), k, p1 > src1)
    if q != p1:
        x[X_P1] = q
        moved = True
    # chamber 2: V2 = V0 + A (L - x_s)
    p2 = x[X_P2]
    vst = v0 + a * (length - xs0)
    ven = v0 + a * (length - xs1)
    q = _pressure_bound(p2, p20, src2, vst, ven, v0 + a * (length - (x_lo if p2 > src2 else x_hi)), k, p2 > src2)
    if q != p2:
        x[X_P2] = q
        moved = True
    return moved


#: Kinds of the non-smooth points :func:`_first_event` locates inside an RK4 piece.
EV_NONE, EV_REVERSAL, EV_STOP, EV_CONTACT, EV_RELEASE = 0, 1, 2, 3, 4
#: The most pieces a substep is split into at located points (beyond the spool's crossing and profile steps).
MAX_EVENT_SPLITS = 4


@njit(cache=True, inline="always")
def _first_event(s, x, k1, hp, par, scen, stops, skip):
    """(fraction in (0, 1) or inf, kind) of the earliest zero of a switching function over an RK4 piece of length
    ``hp`` from the state ``s`` to ``x`` (before the stops are projected), ``k1`` the slope at its start: the
    piston's velocity (a reversal: LuGre's |v|), its position against a stop it crosses (an impact, ``stops``
    only) and against a one-sided spring's contact point (onset or release). Each zero is that of the quadratic
    through the function's start value, start slope and end value (:func:`_reversal_fraction`). A piston that
    starts the piece at rest on a stop and ends it away from it was released where its clipped acceleration's
    kink is: from the end's distance d and velocity v, 3 d / v before the end (``stops`` only). The function of
    kind ``skip`` is not checked: the piece starts at its located zero, where rounding can leave it on either side."""
    best = math.inf
    kind = EV_NONE
    v0 = s[X_VS]
    v1 = x[X_VS]
    if v0 * v1 < 0.0 and skip != EV_REVERSAL:
        best = _reversal_fraction(v0, hp * k1[X_VS], v1)
        kind = EV_REVERSAL
    x0 = s[X_XS]
    x1 = x[X_XS]
    d0 = hp * k1[X_XS]
    if stops:
        length = par[P_L]
        if x0 > 0.0 and x1 < 0.0:
            f = _reversal_fraction(x0, d0, x1)
            if f < best:
                best, kind = f, EV_STOP
        elif x0 < length and x1 > length:
            f = _reversal_fraction(x0 - length, d0, x1 - length)
            if f < best:
                best, kind = f, EV_STOP
        elif v0 == 0.0 and (x0 == 0.0 and x1 > 0.0 and v1 > 0.0 or x0 == length and x1 < length and v1 < 0.0):
            # released from rest on a stop: the acceleration, clipped to zero while the net force pushes into the
            # stop, grows from zero like c (t - t_r) after the release at t_r, so v = c s^2 / 2 and the distance
            # from the stop c s^3 / 6 at the piece's end (s = its time since t_r): s = 3 (distance) / v
            f = 1.0 - 3.0 * (x1 - x0) / (v1 * hp)
            if 0.0 < f < best:
                best, kind = f, EV_RELEASE
    if scen[S_K_ENV] > 0.0 and scen[S_ONE_SIDED] != 0.0 and skip != EV_CONTACT:
        xc = scen[S_X_C]
        if (x0 - xc) * (x1 - xc) < 0.0:
            f = _reversal_fraction(x0 - xc, d0, x1 - xc)
            if f < best:
                best, kind = f, EV_CONTACT
    return best, kind


@njit(cache=True, inline="always")
def _impact(x, par) -> None:
    """The end stop's perfectly inelastic impact at a located crossing: the piston on the stop it reached, its
    velocity into the stop removed."""
    if x[X_XS] < 0.5 * par[P_L]:
        x[X_XS] = 0.0
        if x[X_VS] < 0.0:
            x[X_VS] = 0.0
    else:
        x[X_XS] = par[P_L]
        if x[X_VS] > 0.0:
            x[X_VS] = 0.0


@compiled
def rk4_period(period, x, u_volts, par, scen, ext, stops, work):
    """Advance ``x`` in place from ``t0`` over ``dt`` with ``n_sub`` RK4 substeps, ``period`` = ``(t0, dt, n_sub)``;
    return the stop-hit count.

    ``ext`` has shape (2 n_sub + 1, :data:`EXT_COLS`): its rows are the RK4 stage times t0 + j h/2
    (j = 0 .. 2 n_sub); columns :data:`EXT_FH`, :data:`EXT_FE` hold the caller's extra (F_h, F_ext) samples,
    columns :data:`EXT_A`, :data:`EXT_H`, :data:`EXT_R` are filled here with the scenario's profiles, and
    :data:`EXT_DA`, :data:`EXT_DH`, :data:`EXT_DR` of the last row with their rates
    (:func:`pneutele_gym.physics.loads.stage_loads`: sin and cos once per harmonic and period, angle addition to
    the stage times). ``work`` is scratch of shape (:data:`WORK_ROWS`, NX).

    Two kinds of non-smooth points are known before the period is integrated, and a substep that contains one is
    split there into RK4 steps that each integrate a smooth piece:

    * the spool's zero crossing (:func:`spool_crossing`), where eq. 10 switches branch: every piece is integrated
      with the branch the spool is on over it (its smooth continuation, even where an RK4 stage predicts x_v
      slightly across zero);
    * the steps of the scenario's time profiles (a step operator's jumps): the piece that ends on a step sees the
      profile's limit from the left at its end, the next one the value after the step.

    Others are found after the fact, as zeros of switching functions over an RK4 piece (a whole substep, or a
    piece of one split as above; :func:`_first_event`): the piston's velocity (a reversal, where LuGre's |v| puts a
    kink into eqs. 2 and 4), its position against an end stop it crosses (an impact, with ``stops``) and against a
    one-sided spring's contact point (onset or release: the spring's stiffness and damping switch on or off), and
    the release of a piston resting on a stop (where the net force stops pushing it into the stop). Where
    one changes sign, the piece is integrated again from its start up to the zero of the quadratic through the
    function's start value, its start slope (the first stage's) and its end value (:func:`_reversal_fraction`),
    then on from there; a zero that the shorter piece still shows inside is located again from it, and a piece
    from a located zero to the next break is checked the same way (at most :data:`MAX_EVENT_SPLITS` located splits
    per substep). At a located impact the piston is put on the stop and its velocity into it removed (the
    inelastic impact of :func:`pneutele_gym.physics.plant.project_stops`, at its instant instead of at the
    substep's end).

    After every piece the chamber pressures are kept within the bounds the exact solution obeys
    (:func:`limit_pressures`; the pieces where one was moved are counted in ``work[ROW_COUNTS, 0]``, which this
    function adds to and never resets), then the end stops are projected. Not located: the flux's square root where
    a chamber's pressure reaches the pressure it is fed from or vents to (bounded by the projection), the
    choked/subsonic switch at the ratio b.
    Every RK4 step taken (with the first attempt of a piece redone at a located point) is counted in
    ``work[ROW_COUNTS, 1]``.
    """
    t0, dt, n_sub = period
    h = dt / n_sub
    half = 0.5 * h
    n_half = 2 * n_sub
    stage_loads(t0, half, n_half, scen, ext, EXT_A, EXT_DA)
    x_v0 = x[X_XV]
    s_c = spool_crossing(x_v0, u_volts, par)
    t_c = t0 + s_c
    fwd0 = x_v0 > 0.0 or (x_v0 == 0.0 and u_volts >= 0.0)  # the branch before the crossing
    cut = h * 1e-9  # a break closer than this to a substep's end is taken at that end (no sliver of a piece)
    t_end = t0 + n_half * half
    has_steps = next_step_time(scen, t0, t_end) < math.inf
    hits = 0
    saved = work[ROW_SAVED]
    for i in range(n_sub):
        j = 2 * i
        lo = t0 + j * half
        hi = t0 + (j + 2) * half
        brk = t_c if lo + cut < t_c < hi - cut else math.inf
        step = next_step_time(scen, lo, hi) if has_steps else math.inf
        t_ev = math.inf
        kind = EV_NONE
        if brk == math.inf and step == math.inf:  # a smooth substep: the stage rows of the table
            forward = fwd0 if t_c >= hi - cut else not fwd0
            xs0, vs0, p10, p20 = x[X_XS], x[X_VS], x[X_P1], x[X_P2]
            for q in range(NX):
                saved[q] = x[q]
            _rk4_piece(x, h, u_volts, par, scen, ext, j, ext, j + 1, ext, j + 2, stops, forward, work)
            frac, kind = _first_event(saved, x, work[0], h, par, scen, stops, EV_NONE)
            t_ev = lo + h * frac
            if not lo + cut < t_ev < hi - cut:
                if limit_pressures(x, xs0, vs0, p10, p20, h, forward, par):
                    work[ROW_COUNTS, 0] += 1.0
                if stops and project_stops(x, par):
                    hits += 1
                continue
            # the substep met a non-smooth point that no formula gives in advance (a velocity reversal, an end
            # stop, contact onset or release): redo it in pieces, split where the point's local model puts it
            for q in range(NX):
                x[q] = saved[q]
        # pieces between the breaks; rows: 5 the piece's start (off-grid), 6 its middle, 7 its end. A piece between
        # two breaks over which a switching function (_first_event) changes sign is integrated again up to its
        # located zero (at most MAX_EVENT_SPLITS times per substep; a located zero that an integration across it
        # still shows inside the piece is located again from the shorter piece)
        a = lo
        hit = False
        splits = 0
        skip = EV_NONE  # the kind of the located point the piece starts at
        while True:
            b = min(t_c if a + cut < t_c < hi - cut else math.inf, next_step_time(scen, a, hi),
                    t_ev if a + cut < t_ev < hi - cut else math.inf)
            on_step = b < math.inf and next_step_time(scen, a, b) == b
            at_event = b == t_ev and not on_step
            if b >= hi - cut:
                b = hi
                at_event = False
            forward = _spool_forward(x_v0, u_volts, par, 0.5 * (a + b) - t0)
            xs0, vs0, p10, p20 = x[X_XS], x[X_VS], x[X_P1], x[X_P2]
            for q in range(NX):
                saved[q] = x[q]
            _piece_between(x, lo, h, a, b, b == hi and not on_step, u_volts, par, scen, ext, j, stops, forward, work)
            while splits < MAX_EVENT_SPLITS:
                frac, k_new = _first_event(saved, x, work[0], b - a, par, scen, stops, skip)
                te = a + (b - a) * frac
                if not a + cut < te < b - cut:
                    break
                for q in range(NX):
                    x[q] = saved[q]
                b = te
                t_ev = te
                kind = k_new
                on_step = False
                at_event = True
                splits += 1
                _piece_between(x, lo, h, a, b, False, u_volts, par, scen, ext, j, stops, forward, work)
            if at_event and kind == EV_STOP and stops:
                lower = x[X_XS] < 0.5 * par[P_L]
                gap = x[X_XS] if lower else par[P_L] - x[X_XS]
                v_in = -x[X_VS] if lower else x[X_VS]
                if gap > 0.0 and v_in > 0.0 and splits < MAX_EVENT_SPLITS and b + cut < b + gap / v_in < hi - cut:
                    t_ev = b + gap / v_in  # short of the stop: the next piece ends where the velocity reaches it
                    splits += 1
                else:  # the impact: on the stop, the velocity into it removed
                    _impact(x, par)
                    hit = True
            if limit_pressures(x, xs0, vs0, p10, p20, b - a, forward, par):
                work[ROW_COUNTS, 0] += 1.0
            if stops and project_stops(x, par):
                hit = True
            if b == hi:
                break
            skip = kind if at_event else EV_NONE
            if on_step:  # the next piece starts after the step
                _off_grid_row(lo, h, b, False, scen, ext, j, work[5])
            else:  # at the spool's crossing or a located point the profiles are continuous
                for c in range(EXT_COLS):
                    work[5, c] = work[7, c]
            a = b
        if hit:
            hits += 1
    return hits


@njit(cache=True)
def simulate_commands(x0, u_seq, par, scen, dt, n_sub, stops):
    """Open-loop run under a recorded command sequence (volts about neutral): states at every sample.

    Used by the convergence study and the tests: the command is held fixed so that the comparison of
    step sizes is not blurred by a closed loop that chatters. Returns an array (len(u_seq) + 1, NX). ``par`` must
    be a parameter array of the present layout (``PneumaticParams.as_array()``): an array of another length (one
    packed by an older release) is refused rather than read past its end.
    """
    if par.shape[0] != N_PARAMS:
        raise ValueError("par must be PneumaticParams.as_array() of the present layout (N_PARAMS entries)")
    n = u_seq.shape[0]
    out = np.empty((n + 1, NX))
    x = x0.copy()
    out[0] = x
    ext = np.zeros((2 * n_sub + 1, EXT_COLS))
    work = np.zeros((WORK_ROWS, NX))
    for k in range(n):
        rk4_period((k * dt, dt, n_sub), x, u_seq[k], par, scen, ext, stops, work)
        out[k + 1] = x
    return out
