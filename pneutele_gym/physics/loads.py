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
:func:`stage_profile` evaluates each harmonic's sine and cosine once at t0 with
:func:`~pneutele_gym.physics.trig.sin_cos` (one argument reduction for both, each within 1.05 ulp, an error norm
of the pair within 1.28 units of rounding, up to 1.6e6 rad; ``math.sin``/``math.cos`` beyond), takes the sine and
cosine of the step angle d = w h/2 from their Taylor polynomials (:func:`step_sin_cos`, within 1.07 units of
rounding of the exact values for |d| <= :data:`STEP_ANGLE_MAX`, ``math.sin``/``math.cos`` beyond) and advances the
harmonic to the following stage times by the angle-addition formulas (sin(x + d) = sin x cos d + cos x sin d,
cos(x + d) = cos x cos d - sin x sin d). Each advance adds at most a few units of rounding, so at the period's last
stage the values differ from the exact ones by a bound that grows with the 2 n_sub advances of one period only:
every period starts again from :func:`~pneutele_gym.physics.trig.sin_cos` at its t0 (tests/physics/test_loads.py derives
the bound and checks it against ``math.sin``/``math.cos`` at every stage over a one-hour horizon). The last stage
is the next sample instant: its row also receives the profiles' time derivatives from the same advanced pair, so
the signals at the sample (:func:`pneutele_gym.envs.kernel.fill_signals`) need no sine or cosine of their own;
after a reset or a restored state, :func:`sample_loads` fills that row by direct evaluation instead. The functions
of time (:func:`time_loads`, :func:`profile_value_rate`, ...) evaluate
:func:`~pneutele_gym.physics.trig.sin_cos` directly, for callers at arbitrary instants.
"""

from __future__ import annotations

import math

from numba import njit

from pneutele_gym.physics.elementary import tanh
from pneutele_gym.physics.trig import sin_cos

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
        sn, cs = sin_cos(scen[p + 2] * t)
        val += scen[p] * sn + scen[p + 1] * cs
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
    """(value, time derivative) of the profile at ``off`` at ``t``, from one :func:`~pneutele_gym.physics.trig.sin_cos`
    per harmonic."""
    val = scen[off]
    rate = 0.0
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    p = off + 3
    for _ in range(nh):
        w = scen[p + 2]
        s, c = sin_cos(w * t)
        val += scen[p] * s + scen[p + 1] * c
        rate += w * (scen[p] * c - scen[p + 1] * s)
        p += 3
    for _ in range(ns):
        if t >= scen[p]:
            val += scen[p + 1]
        p += 2
    return val, rate


#: Largest |step angle| d = w h/2 [rad] whose sine and cosine :func:`step_sin_cos` takes from its polynomials
#: (``math.sin``/``math.cos`` above it). The scenarios' highest band (20 Hz) at a single substep per 2 ms gives
#: 2 pi 20 Hz * 1 ms = 0.126; the default 4 substeps, 0.031.
STEP_ANGLE_MAX = 0.2
# The Taylor coefficients (-1)^k / (2k + 1)! and (-1)^k / (2k)!, each rounded to float64 once.
_S3, _S5, _S7, _S9, _S11 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0, -1.0 / 39916800.0
_C2, _C4, _C6, _C8, _C10, _C12 = -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0, 1.0 / 479001600.0


@njit(cache=True, inline="always")
def step_sin_cos(d: float):
    """(sin d, cos d) of a harmonic's step angle d = w h/2, from Taylor polynomials for |d| <= STEP_ANGLE_MAX.

    sin d = d + d^3 Q(d^2) with Q(z) = -1/3! + z/5! - ... - z^4/11! and cos d = 1 + d^2 P(d^2) with
    P(z) = -1/2! + z/4! - ... + z^5/12!, both by Horner's rule. Error bounds for |d| <= 0.2, u = 2^-53, to first
    order in u (sin d >= 0.993 |d|, cos d >= 0.98 there):

    * truncation: the series alternate with terms decreasing in magnitude, so the remainder is below the first
      omitted term: |d|^13/13! <= 0.006 u |sin d| and d^14/14! <= 2e-5 u cos d;
    * rounding of the sine: the computed Q is within u/6 (the coefficient 1/6) + u |Q| (its last addition) +
      6u z/5! (the inner terms, z/5! <= 3.4e-4) <= 2.02 u |Q| of Q(d^2) (|Q| >= 0.166); d^3 as d * fl(d^2) is
      within 2u and the product rounds once more, so y = d^3 Q is off by <= 5.02 u |y| <= 0.84 u |d|^3 <=
      0.035 u |sin d|; the final addition d + y rounds by <= u |sin d|;
    * rounding of the cosine: P's last addition (1/2 is exact) and the inner terms (z/4! <= 1.7e-3) give
      1.02 u |P|, d^2 and the product 2u more: y = d^2 P is off by <= 3.02 u |y| <= 1.51 u d^2 <= 0.062 u cos d;
      the final addition 1 + y rounds by <= u cos d.

    So the computed sine is within 1.05 u |sin d| of sin d and the cosine within 1.07 u cos d of cos d: as close as
    a correctly rounded function's u (tests/physics/test_loads.py checks both against the exact series). Above the
    threshold (or for a non-finite d) ``math.sin``/``math.cos``.
    """
    if abs(d) <= STEP_ANGLE_MAX:
        z = d * d
        s = d + (d * z) * (_S3 + z * (_S5 + z * (_S7 + z * (_S9 + z * _S11))))
        c = 1.0 + z * (_C2 + z * (_C4 + z * (_C6 + z * (_C8 + z * (_C10 + z * _C12)))))
        return s, c
    return math.sin(d), math.cos(d)


@njit(cache=True, inline="always")
def stage_profile(scen, off: int, t0: float, half: float, n_half: int, tab, col: int, dcol: int) -> None:
    """``tab[j, col]`` = the profile at ``off`` at the stage time ``t0 + j half``, for j = 0 .. ``n_half``, and
    ``tab[n_half, dcol]`` its time derivative at the last stage time.

    Each harmonic is evaluated with :func:`~pneutele_gym.physics.trig.sin_cos` at ``t0``, and with the step
    angle's sin/cos from :func:`step_sin_cos`, then advanced stage by stage by angle addition (see the module
    docstring); the rate at the last stage comes from the same advanced pair. Steps switch at the stage times
    ``t0 + j half``.
    """
    c0 = scen[off]
    nh = int(scen[off + 1])
    ns = int(scen[off + 2])
    for j in range(n_half + 1):
        tab[j, col] = c0
    rate = 0.0
    p = off + 3
    for _ in range(nh):
        a = scen[p]
        b = scen[p + 1]
        w = scen[p + 2]
        s, c = sin_cos(w * t0)
        sd, cd = step_sin_cos(w * half)
        for j in range(n_half):
            tab[j, col] += a * s + b * c
            s, c = s * cd + c * sd, c * cd - s * sd
        tab[n_half, col] += a * s + b * c
        rate += w * (a * c - b * s)
        p += 3
    tab[n_half, dcol] = rate
    for _ in range(ns):
        ts = scen[p]
        d = scen[p + 1]
        for j in range(n_half + 1):
            if t0 + j * half >= ts:
                tab[j, col] += d
        p += 2


@njit(cache=True, inline="always")
def stage_loads(t0: float, half: float, n_half: int, scen, tab, col0: int, dcol0: int) -> None:
    """The three time profiles A, H, R (as :func:`time_loads`) at the stage times ``t0 + j half``,
    j = 0 .. ``n_half``, into ``tab[j, col0]``, ``tab[j, col0 + 1]``, ``tab[j, col0 + 2]``, and their time
    derivatives at the last stage time into ``tab[n_half, dcol0]`` .. ``tab[n_half, dcol0 + 2]``
    (:func:`stage_profile`)."""
    stage_profile(scen, int(scen[S_OFF_A]), t0, half, n_half, tab, col0, dcol0)
    stage_profile(scen, int(scen[S_OFF_H]), t0, half, n_half, tab, col0 + 1, dcol0 + 1)
    stage_profile(scen, int(scen[S_OFF_R]), t0, half, n_half, tab, col0 + 2, dcol0 + 2)


@njit(cache=True, inline="always")
def sample_loads(t: float, scen, row, col0: int, dcol0: int) -> None:
    """A, H, R at ``t`` into ``row[col0]`` .. ``row[col0 + 2]`` and their time derivatives into ``row[dcol0]`` ..
    ``row[dcol0 + 2]``, by direct evaluation (:func:`profile_value_rate`): what :func:`stage_loads` leaves in its
    last row, for an instant that no period ended at (a reset, a restored state)."""
    row[col0], row[dcol0] = profile_value_rate(scen, int(scen[S_OFF_A]), t)
    row[col0 + 1], row[dcol0 + 1] = profile_value_rate(scen, int(scen[S_OFF_H]), t)
    row[col0 + 2], row[dcol0 + 2] = profile_value_rate(scen, int(scen[S_OFF_R]), t)


@njit(cache=True, inline="always")
def profile_rate(scen, off: int, t: float) -> float:
    """Time derivative of the profile at ``off`` (steps contribute nothing between their instants)."""
    nh = int(scen[off + 1])
    p = off + 3
    val = 0.0
    for _ in range(nh):
        w = scen[p + 2]
        s, c = sin_cos(w * t)
        val += w * (scen[p] * c - scen[p + 1] * s)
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
        f -= r_t * tanh(v / scen[S_V_REF])
    return f


@njit(cache=True, inline="always")
def env_force(t: float, x_s: float, v_s: float, scen, v_m: float = 0.0) -> float:
    """F_ext at the slave [N], positive in the +x_s direction (without user extras); ``v_m`` the master's
    velocity (only an assistive force reads it)."""
    h_t = profile_value(scen, int(scen[S_OFF_H]), t)
    r_t = profile_value(scen, int(scen[S_OFF_R]), t)
    return env_force_at(x_s, v_s, v_m, h_t, r_t, scen)


@njit(cache=True, inline="always")
def env_force_rate_at(x_s: float, v_s: float, a_s: float, v_m: float, a_m: float, profiles, scen) -> float:
    """dF_ext/dt along the motion [N/s], given the slave and master accelerations ``a_s``, ``a_m`` and the profiles'
    ``profiles`` = ``(dh_t, r_t, dr_t)``: dH/dt, R(t), dR/dt at the instant."""
    dh_t, r_t, dr_t = profiles
    df = dh_t
    if _in_contact(x_s, scen):
        df -= scen[S_K_ENV] * v_s + scen[S_D_ENV] * a_s
    if r_t != 0.0 or dr_t != 0.0:
        vr = scen[S_V_REF]
        if scen[S_R_MASTER] != 0.0:
            v, a = v_m, a_m
        else:
            v, a = v_s, a_s
        th = tanh(v / vr)
        df -= dr_t * th + r_t * (1.0 - th * th) * a / vr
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
def operator_force_rate_at(v_m: float, a_m: float, da_t: float, scen) -> float:
    """dF_h/dt [N/s], given the master acceleration ``a_m`` and the profile's rate ``da_t`` = dA/dt."""
    return da_t - scen[S_K_H] * v_m - scen[S_B_H] * a_m
