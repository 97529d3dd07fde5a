"""Fixed-step RK4 over one control period with the valve command held (zero-order hold).

``n_sub`` classical RK4 substeps of ``dt / n_sub`` advance the plant; the end stops are projected after
every substep (see :mod:`pneutele_gym.physics.plant`). A substep that contains the spool's zero crossing (known in
closed form under the held command) or a step of the scenario's time profiles is split there, so that every RK4
step integrates a smooth piece (:func:`rk4_period`). The default ``n_sub`` comes from the convergence study and
the physical invariants in docs/numerics.md (``scripts/convergence_study.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneutele_gym.params import P_K_v, P_tau
from pneutele_gym.physics.jit import compiled
from pneutele_gym.physics.loads import next_step_time, stage_loads, time_loads_side
from pneutele_gym.physics.plant import plant_rhs_branch, project_stops
from pneutele_gym.physics.state import NX, X_XV

DEFAULT_SUBSTEPS = 9  #: RK4 substeps per 2 ms control period (docs/numerics.md: the study and the invariants)
#: Largest h * rate allowed for the fastest rate of the equations (h = dt / n_sub): RK4 is stable up to 2.78 on
#: the negative real axis and about 2.8 on the imaginary one; at 1 it damps a decaying mode by 0.375 per substep
#: instead of exp(-1) = 0.368 and turns an oscillation by 1 rad with an amplitude error of 0.1 %.
RK4_RATE_LIMIT = 1.0
#: The most substeps the environment chooses on its own; parameters that need more are refused (docs/model.md).
MAX_SUBSTEPS = 500
#: Columns of the stage-time table ``ext`` of :func:`rk4_period` (one row per RK4 stage time of the period): the
#: caller's extra F_h and F_ext samples, then the scenario's profiles A(t), H(t), R(t) (filled by the integrator).
EXT_FH, EXT_FE, EXT_A, EXT_H, EXT_R = 0, 1, 2, 3, 4
EXT_COLS = 5
#: Rows of the integrator's scratch ``work`` (NX columns): the four RK4 slopes, the stage state, and three rows of
#: time samples (columns as ``ext``) at the off-grid stage times of a substep split at the spool's crossing.
WORK_ROWS = 8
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
        plant_rhs_branch(xt, u_volts, par, scen, row[EXT_A], row[EXT_H], row[EXT_R], row[EXT_FH], row[EXT_FE],
                         stops, forward, work[s])
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    for q in range(NX):
        x[q] += hp / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])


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
def _spool_forward(x_v0, u_volts, par, s) -> bool:
    """Whether the spool is on eq. 10's forward branch (x_v >= 0) at time ``s`` after the period's start (closed
    form of :func:`spool_crossing`; at x_v = 0 the branch the command drives it into)."""
    target = par[P_K_v] * u_volts
    xv = target + (x_v0 - target) * math.exp(-s / par[P_tau])
    return xv > 0.0 or (xv == 0.0 and target >= 0.0)


@compiled
def rk4_period(t0, x, u_volts, par, scen, dt, n_sub, ext, stops, work):
    """Advance ``x`` in place from ``t0`` over ``dt`` with ``n_sub`` RK4 substeps; return the stop-hit count.

    ``ext`` has shape (2 n_sub + 1, :data:`EXT_COLS`): its rows are the RK4 stage times t0 + j h/2
    (j = 0 .. 2 n_sub); columns :data:`EXT_FH`, :data:`EXT_FE` hold the caller's extra (F_h, F_ext) samples,
    columns :data:`EXT_A`, :data:`EXT_H`, :data:`EXT_R` are filled here with the scenario's profiles
    (:func:`pneutele_gym.physics.loads.stage_loads`: sin and cos once per harmonic and period, angle addition to
    the stage times). ``work`` is scratch of shape (:data:`WORK_ROWS`, NX).

    Two kinds of non-smooth points are known before the period is integrated, and a substep that contains one is
    split there into RK4 steps that each integrate a smooth piece:

    * the spool's zero crossing (:func:`spool_crossing`), where eq. 10 switches branch: every piece is integrated
      with the branch the spool is on over it (its smooth continuation, even where an RK4 stage predicts x_v
      slightly across zero);
    * the steps of the scenario's time profiles (a step operator's jumps): the piece that ends on a step sees the
      profile's limit from the left at its end, the next one the value after the step.

    The end stops are projected after every piece. Nothing else is split: contact onset, LuGre's |v| and the flux's
    square root at equal pressures stay inside the substeps.
    """
    h = dt / n_sub
    half = 0.5 * h
    n_half = 2 * n_sub
    stage_loads(t0, half, n_half, scen, ext, EXT_A)
    x_v0 = x[X_XV]
    s_c = spool_crossing(x_v0, u_volts, par)
    t_c = t0 + s_c
    fwd0 = x_v0 > 0.0 or (x_v0 == 0.0 and u_volts >= 0.0)  # the branch before the crossing
    cut = h * 1e-9  # a break closer than this to a substep's end is taken at that end (no sliver of a piece)
    t_end = t0 + n_half * half
    has_steps = next_step_time(scen, t0, t_end) < math.inf
    hits = 0
    for i in range(n_sub):
        j = 2 * i
        lo = t0 + j * half
        hi = t0 + (j + 2) * half
        brk = t_c if lo + cut < t_c < hi - cut else math.inf
        step = next_step_time(scen, lo, hi) if has_steps else math.inf
        if brk == math.inf and step == math.inf:  # a smooth substep: the stage rows of the table
            forward = fwd0 if t_c >= hi - cut else not fwd0
            _rk4_piece(x, h, u_volts, par, scen, ext, j, ext, j + 1, ext, j + 2, stops, forward, work)
            if stops and project_stops(x, par):
                hits += 1
            continue
        # pieces between the breaks; rows: 5 the piece's start (off-grid), 6 its middle, 7 its end
        a = lo
        hit = False
        while True:
            b = min(t_c if a + cut < t_c < hi - cut else math.inf, next_step_time(scen, a, hi))
            on_step = b < math.inf and next_step_time(scen, a, b) == b
            if b >= hi - cut:
                b = hi
            forward = _spool_forward(x_v0, u_volts, par, 0.5 * (a + b) - t0)
            _off_grid_row(lo, h, 0.5 * (a + b), False, scen, ext, j, work[6])
            if b == hi and not on_step:
                end_rows, end_i = ext, j + 2
            else:
                _off_grid_row(lo, h, b, True, scen, ext, j, work[7])
                end_rows, end_i = work, 7
            if a == lo:
                _rk4_piece(x, b - a, u_volts, par, scen, ext, j, work, 6, end_rows, end_i, stops, forward, work)
            else:
                _rk4_piece(x, b - a, u_volts, par, scen, work, 5, work, 6, end_rows, end_i, stops, forward, work)
            if stops and project_stops(x, par):
                hit = True
            if b == hi:
                break
            if on_step:  # the next piece starts after the step
                _off_grid_row(lo, h, b, False, scen, ext, j, work[5])
            else:  # at the spool's crossing the profiles are continuous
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
    step sizes is not blurred by a closed loop that chatters. Returns an array (len(u_seq) + 1, NX).
    """
    n = u_seq.shape[0]
    out = np.empty((n + 1, NX))
    x = x0.copy()
    out[0] = x
    ext = np.zeros((2 * n_sub + 1, EXT_COLS))
    work = np.empty((WORK_ROWS, NX))
    for k in range(n):
        rk4_period(k * dt, x, u_seq[k], par, scen, dt, n_sub, ext, stops, work)
        out[k + 1] = x
    return out
