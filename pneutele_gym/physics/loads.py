"""What acts on the system from outside, evaluated inside the compiled kernels.

A scenario (see :mod:`pneutele_gym.scenarios`) is packed into one float64 array ``scen`` whose layout is
given by the ``S_*`` indices below. It holds

* the operator's hand force at the master (F_h of eq. 1):
  ``F_h(t) = A(t) - k_h x_m - b_h xdot_m``, where the time profile ``A(t)`` and the grip gains k_h, b_h
  come from the scripted operator;
* the environment's force at the slave (F_ext of eq. 2):
  ``F_ext = H(t) - K (x_s - x_c)^+ - D xdot_s [x_s > x_c] - R(t) tanh(v / v_ref)``,
  a spring of stiffness K touched at x_c (one-sided: free space before contact; or two-sided linear as in
  the paper's eq. 22), a direct time-varying force H(t), and a velocity-dependent force of signed
  magnitude R(t): v is the slave's velocity xdot_s for a force that resists the slave's motion (R > 0), or the
  master's velocity xdot_m (header flag ``S_R_MASTER``) for a human who assists the operator's intended motion
  (R < 0), so that an assistive force is not a negative damping of the slave.

A time profile is ``c0 + sum_k (a_k sin(w_k t) + b_k cos(w_k t)) + sum_j d_j [t >= t_j]``, stored at its
offset as ``[c0, n_harm, n_steps, (a, b, w) * n_harm, (t_j, d_j) * n_steps]``. Forces that only Python can
compute (users' own functions) enter the kernels as extra samples per RK4 stage (``fh_extra``,
``fe_extra``) and are added to F_h and F_ext.
"""

from __future__ import annotations

import math

from numba import njit

S_K_H = 0  #: operator grip stiffness k_h [N/m]
S_B_H = 1  #: operator grip damping b_h [N s/m]
S_K_ENV = 2  #: spring stiffness K [N/m]
S_X_C = 3  #: spring contact position x_c [m]
S_D_ENV = 4  #: contact damping D [N s/m]
S_ONE_SIDED = 5  #: 1.0: spring acts only for x_s > x_c; 0.0: linear two-sided spring (eq. 22)
S_V_REF = 6  #: velocity scale of the resistive/assistive force [m/s]
S_OFF_A = 7  #: offset of the operator's time profile A(t)
S_OFF_H = 8  #: offset of the direct environment force H(t)
S_OFF_R = 9  #: offset of the resistive magnitude R(t)
S_FM_HELD = 10  #: 1.0: F_m is the held S_FM_VALUE (set when an episode is drawn: the env's rendered_force_held)
S_FM_VALUE = 11  #: the held rendered force [N] when S_FM_HELD is set
S_R_MASTER = 12  #: 1.0: the velocity-dependent force follows the master's velocity (assistive), 0.0: the slave's
S_HEADER = 13


@njit(cache=True, inline="always")
def profile_value(scen, off: int, t: float) -> float:
    """Value of the time profile stored at ``off`` at time ``t``."""
    val = scen[off]
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    p = off + 3
    for _ in range(nh):
        wt = scen[p + 2] * t
        val += scen[p] * math.sin(wt) + scen[p + 1] * math.cos(wt)
        p += 3
    for _ in range(ns):
        if t >= scen[p]:
            val += scen[p + 1]
        p += 2
    return val


@njit(cache=True, inline="always")
def profile_rate(scen, off: int, t: float) -> float:
    """Time derivative of the profile at ``off`` (steps contribute nothing between their instants)."""
    nh = int(scen[off + 1])
    p = off + 3
    val = 0.0
    for _ in range(nh):
        w = scen[p + 2]
        wt = w * t
        val += w * (scen[p] * math.cos(wt) - scen[p + 1] * math.sin(wt))
        p += 3
    return val


@njit(cache=True, inline="always")
def _in_contact(x_s: float, scen) -> bool:
    return scen[S_ONE_SIDED] == 0.0 or x_s > scen[S_X_C]


@njit(cache=True, inline="always")
def time_loads(t: float, scen):
    """The three time profiles at ``t``: (A(t) of the operator, H(t) and R(t) of the environment).

    They depend on time only, so the integrator evaluates them once per distinct stage time and passes
    them to :func:`env_force_at` and :func:`operator_force_at` (the trigonometric terms of the profiles
    are most of the cost of a right-hand side with many harmonics).
    """
    a_t = profile_value(scen, int(scen[S_OFF_A]), t)
    h_t = profile_value(scen, int(scen[S_OFF_H]), t)
    r_t = profile_value(scen, int(scen[S_OFF_R]), t)
    return a_t, h_t, r_t


@njit(cache=True, inline="always")
def env_force_at(x_s: float, v_s: float, v_m: float, h_t: float, r_t: float, scen) -> float:
    """F_ext at the slave [N] from the profile values ``h_t`` = H(t), ``r_t`` = R(t) (without user extras);
    ``v_m`` is the master's velocity (read only by an assistive force, ``S_R_MASTER``)."""
    f = h_t
    if _in_contact(x_s, scen):
        f -= scen[S_K_ENV] * (x_s - scen[S_X_C]) + scen[S_D_ENV] * v_s
    if r_t != 0.0:
        v = v_m if scen[S_R_MASTER] != 0.0 else v_s
        f -= r_t * math.tanh(v / scen[S_V_REF])
    return f


@njit(cache=True, inline="always")
def env_force(t: float, x_s: float, v_s: float, scen, v_m: float = 0.0) -> float:
    """F_ext at the slave [N], positive in the +x_s direction (without user extras); ``v_m`` the master's
    velocity (only an assistive force reads it)."""
    h_t = profile_value(scen, int(scen[S_OFF_H]), t)
    r_t = profile_value(scen, int(scen[S_OFF_R]), t)
    return env_force_at(x_s, v_s, v_m, h_t, r_t, scen)


@njit(cache=True, inline="always")
def env_force_rate(t: float, x_s: float, v_s: float, a_s: float, v_m: float, a_m: float, scen) -> float:
    """dF_ext/dt along the motion [N/s], given the slave and master accelerations ``a_s``, ``a_m``."""
    df = profile_rate(scen, int(scen[S_OFF_H]), t)
    if _in_contact(x_s, scen):
        df -= scen[S_K_ENV] * v_s + scen[S_D_ENV] * a_s
    off_r = int(scen[S_OFF_R])
    r = profile_value(scen, off_r, t)
    dr = profile_rate(scen, off_r, t)
    if r != 0.0 or dr != 0.0:
        vr = scen[S_V_REF]
        if scen[S_R_MASTER] != 0.0:
            v, a = v_m, a_m
        else:
            v, a = v_s, a_s
        th = math.tanh(v / vr)
        df -= dr * th + r * (1.0 - th * th) * a / vr
    return df


@njit(cache=True, inline="always")
def operator_force_at(x_m: float, v_m: float, a_t: float, scen) -> float:
    """F_h at the master [N] from the profile value ``a_t`` = A(t) (without user extras)."""
    return a_t - scen[S_K_H] * x_m - scen[S_B_H] * v_m


@njit(cache=True, inline="always")
def operator_force(t: float, x_m: float, v_m: float, scen) -> float:
    """F_h at the master [N] (without user extras)."""
    return operator_force_at(x_m, v_m, profile_value(scen, int(scen[S_OFF_A]), t), scen)


@njit(cache=True, inline="always")
def operator_force_rate(t: float, v_m: float, a_m: float, scen) -> float:
    """dF_h/dt [N/s], given the master acceleration ``a_m``."""
    return profile_rate(scen, int(scen[S_OFF_A]), t) - scen[S_K_H] * v_m - scen[S_B_H] * a_m
