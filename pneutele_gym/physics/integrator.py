"""Fixed-step RK4 over one control period with the valve command held (zero-order hold).

``n_sub`` classical RK4 substeps of ``dt / n_sub`` advance the plant; the end stops are projected after
every substep (see :mod:`pneutele_gym.physics.plant`). The default ``n_sub`` comes from the convergence
study in docs/numerics.md (``scripts/convergence_study.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneutele_gym.physics.jit import compiled
from pneutele_gym.physics.loads import time_loads
from pneutele_gym.physics.plant import plant_rhs_at, project_stops
from pneutele_gym.physics.state import NX

DEFAULT_SUBSTEPS = 15  #: RK4 substeps per 2 ms control period (docs/numerics.md)
#: Largest h * rate allowed for the fastest rate of the equations (h = dt / n_sub): RK4 is stable up to 2.78 on
#: the negative real axis and about 2.8 on the imaginary one; at 1 it damps a decaying mode by 0.375 per substep
#: instead of exp(-1) = 0.368 and turns an oscillation by 1 rad with an amplitude error of 0.1 %.
RK4_RATE_LIMIT = 1.0
#: The most substeps the environment chooses on its own; parameters that need more are refused (docs/model.md).
MAX_SUBSTEPS = 500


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


@compiled
def rk4_period(t0, x, u_volts, par, scen, dt, n_sub, ext, stops, work):
    """Advance ``x`` in place from ``t0`` over ``dt`` with ``n_sub`` RK4 substeps; return the stop-hit count.

    ``ext`` has shape (2 n_sub + 1, 2): extra (F_h, F_ext) samples at the RK4 stage times
    t0 + j h/2 (j = 0 .. 2 n_sub). ``work`` is scratch of shape (5, NX).

    Each substep evaluates the right-hand side four times, at x, x + h/2 k1, x + h/2 k2 and x + h k3. The time
    profiles of the scenario depend on time only: they are evaluated once per distinct stage time (t, t + h/2,
    t + h; the end of a substep is, to the bit, usually the start of the next one).
    """
    h = dt / n_sub
    xt = work[4]
    hits = 0
    t_loads = math.nan  # the stage time of the profile values a_t, h_t, r_t
    a_t = h_t = r_t = 0.0
    for i in range(n_sub):
        t = t0 + i * h
        j = 2 * i
        for s in range(4):  # stages at t, t + h/2, t + h/2, t + h
            if s == 0:
                for q in range(NX):
                    xt[q] = x[q]
            else:
                c = h if s == 3 else 0.5 * h
                kp = work[s - 1]
                for q in range(NX):
                    xt[q] = x[q] + c * kp[q]
            ts = t if s == 0 else (t + h if s == 3 else t + 0.5 * h)
            if ts != t_loads:
                a_t, h_t, r_t = time_loads(ts, scen)
                t_loads = ts
            e = j + (s + 1) // 2  # row of ext at this stage's time
            plant_rhs_at(xt, u_volts, par, scen, a_t, h_t, r_t, ext[e, 0], ext[e, 1], stops, work[s])
        k1 = work[0]
        k2 = work[1]
        k3 = work[2]
        k4 = work[3]
        for q in range(NX):
            x[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        if stops and project_stops(x, par):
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
    ext = np.zeros((2 * n_sub + 1, 2))
    work = np.empty((5, NX))
    for k in range(n):
        rk4_period(k * dt, x, u_seq[k], par, scen, dt, n_sub, ext, stops, work)
        out[k + 1] = x
    return out
