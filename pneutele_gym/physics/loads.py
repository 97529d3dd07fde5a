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

Inside a control period the integrator needs the profiles at the RK4 stage times t0 + j h/2 (j = 0 .. 2 n_sub):
:func:`stage_profiles` evaluates each harmonic with ``math.sin``/``math.cos`` once at t0 (and once for the step
angle w h/2) and advances it to the following stage times by the angle-addition formulas
(sin(x + d) = sin x cos d + cos x sin d, cos(x + d) = cos x cos d - sin x sin d). Each advance adds at most a few
units of rounding, so at the period's last stage the values differ from ``math.sin``/``math.cos`` by a bound that
grows with the 2 n_sub advances of one period only: every period starts again from ``math.sin``/``math.cos``
(tests/test_loads.py checks the bound at every stage over a one-hour horizon).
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
    return profile_value_side(scen, off, t, False)


@njit(cache=True, inline="always")
def profile_value_side(scen, off: int, t: float, left: bool) -> float:
    """:func:`profile_value`, or with ``left`` its limit from the left at ``t`` (a step at exactly ``t`` not yet
    taken): the value an integrator needs at the end of a piece that ends on a step."""
    val = scen[off]
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    p = off + 3
    for _ in range(nh):
        wt = scen[p + 2] * t
        val += scen[p] * math.sin(wt) + scen[p + 1] * math.cos(wt)
        p += 3
    for _ in range(ns):
        if t > scen[p] or (t == scen[p] and not left):
            val += scen[p + 1]
        p += 2
    return val


@njit(cache=True, inline="always")
def next_step_time(scen, after: float, upto: float) -> float:
    """The earliest step instant t_j of the three time profiles with ``after < t_j <= upto``, or ``inf``."""
    best = math.inf
    for off_idx in (S_OFF_A, S_OFF_H, S_OFF_R):
        off = int(scen[off_idx])
        ns = int(scen[off + 2])
        p = off + 3 + 3 * int(scen[off + 1])
        for _ in range(ns):
            ts = scen[p]
            if after < ts <= upto and ts < best:
                best = ts
            p += 2
    return best


@njit(cache=True, inline="always")
def profile_value_rate(scen, off: int, t: float):
    """(value, time derivative) of the profile at ``off`` at ``t``, from one sin and one cos per harmonic."""
    val = scen[off]
    rate = 0.0
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    p = off + 3
    for _ in range(nh):
        w = scen[p + 2]
        wt = w * t
        s = math.sin(wt)
        c = math.cos(wt)
        val += scen[p] * s + scen[p + 1] * c
        rate += w * (scen[p] * c - scen[p + 1] * s)
        p += 3
    for _ in range(ns):
        if t >= scen[p]:
            val += scen[p + 1]
        p += 2
    return val, rate


@njit(cache=True, inline="always")
def stage_profile(scen, off: int, t0: float, half: float, n_half: int, tab, col: int) -> None:
    """``tab[j, col]`` = the profile at ``off`` at the stage time ``t0 + j half``, for j = 0 .. ``n_half``.

    Each harmonic is evaluated with sin/cos at ``t0`` and at the step angle ``w half``, then advanced stage by
    stage by angle addition (see the module docstring). Steps switch at the stage times ``t0 + j half``.
    """
    c0 = scen[off]
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    for j in range(n_half + 1):
        tab[j, col] = c0
    p = off + 3
    for _ in range(nh):
        a = scen[p]
        b = scen[p + 1]
        w = scen[p + 2]
        wt = w * t0
        s = math.sin(wt)
        c = math.cos(wt)
        wd = w * half
        sd = math.sin(wd)
        cd = math.cos(wd)
        for j in range(n_half + 1):
            tab[j, col] += a * s + b * c
            s, c = s * cd + c * sd, c * cd - s * sd
        p += 3
    for _ in range(ns):
        ts = scen[p]
        d = scen[p + 1]
        for j in range(n_half + 1):
            if t0 + j * half >= ts:
                tab[j, col] += d
        p += 2


@njit(cache=True, inline="always")
def stage_loads(t0: float, half: float, n_half: int, scen, tab, col0: int) -> None:
    """The three time profiles A, H, R (as :func:`time_loads`) at the stage times ``t0 + j half``,
    j = 0 .. ``n_half``, into ``tab[j, col0]``, ``tab[j, col0 + 1]``, ``tab[j, col0 + 2]``
    (:func:`stage_profile`)."""
    stage_profile(scen, int(scen[S_OFF_A]), t0, half, n_half, tab, col0)
    stage_profile(scen, int(scen[S_OFF_H]), t0, half, n_half, tab, col0 + 1)
    stage_profile(scen, int(scen[S_OFF_R]), t0, half, n_half, tab, col0 + 2)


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

    They depend on time only: callers evaluate them once per instant and pass them to :func:`env_force_at` and
    :func:`operator_force_at`; the integrator takes them at all stage times of a period at once from
    :func:`stage_loads`, without a sin and cos per stage.
    """
    return time_loads_side(t, scen, False)


@njit(cache=True, inline="always")
def time_loads_side(t: float, scen, left: bool):
    """:func:`time_loads`, or with ``left`` the limits from the left at ``t`` (:func:`profile_value_side`)."""
    a_t = profile_value_side(scen, int(scen[S_OFF_A]), t, left)
    h_t = profile_value_side(scen, int(scen[S_OFF_H]), t, left)
    r_t = profile_value_side(scen, int(scen[S_OFF_R]), t, left)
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
    r, dr = profile_value_rate(scen, int(scen[S_OFF_R]), t)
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
