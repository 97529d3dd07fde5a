"""Fixed-step RK4 over one control period with the valve command held (zero-order hold).

``n_sub`` classical RK4 substeps of ``dt / n_sub`` advance the plant; the end stops are projected after
every substep (see :mod:`pneutele_gym.physics.plant`). The default ``n_sub`` comes from the convergence
study in docs/numerics.md (``scripts/convergence_study.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneutele_gym.physics.jit import kernel
from pneutele_gym.physics.loads import time_loads
from pneutele_gym.physics.plant import plant_rhs_at, project_stops
from pneutele_gym.physics.state import NX

DEFAULT_SUBSTEPS = 15  #: RK4 substeps per 2 ms control period (docs/numerics.md)


@kernel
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
