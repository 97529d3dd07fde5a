"""The paper's continuous-time closed loop (eq. 31): plant + SMC in the paper's 9 states (eq. 29).

    x = [x_s, xdot_s, P1, P2, x_v, z, int e, e, edot],   x_m = x_1 - x_8,  xdot_m = x_2 - x_9   (eq. 30)

The right-hand side is assembled from the same compiled functions as the environment (plant,
:func:`pneutele_gym.control.smc.smc_law`); the master's acceleration and jerk are those of eqs. 34, 35 by
construction. Differences from the printed equations are listed in docs/errata.md. By default the system
is exactly eq. 31: no end stops, a linear two-sided spring F_ext = -K_ext x_s (eq. 22), the valve command
not saturated, and P_x evaluated with the sign of the spool position as eq. 39 writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from pneutele_gym._indices import NX, X_VM, X_VS, P_u_max
from pneutele_gym.control.smc import DIRECTION_COMMAND, DIRECTION_SPOOL, SMCLaw, smc_law
from pneutele_gym.params import PneumaticParams, SMCGains
from pneutele_gym.physics.plant import plant_rhs
from pneutele_gym.scenarios.contacts import Spring
from pneutele_gym.scenarios.operators import ConstantForce
from pneutele_gym.scenarios.scenario import pack
from pneutele_gym.stability.core.jacobians import select_fd_steps

#: Entries of the closed loop's ``switches`` array (:func:`closed_loop_rhs`).
SW_SATURATE, SW_DIRECTION, SW_STOPS = 0, 1, 2

STATE_NAMES = ("x_s", "v_s", "P1", "P2", "x_v", "z", "int_e", "e", "e_dot")
#: Typical magnitude of each state (for scaled finite differences and error norms).
STATE_SCALES = np.array([1e-3, 1e-2, 1e5, 1e5, 1e-4, 1e-5, 1e-5, 1e-4, 1e-3])


@njit(cache=True)
def closed_loop_rhs(x, par, gains, scen, switches, out, work):
    """dx/dt of eq. 31 for the 9-state vector ``x`` (paper order), written into ``out``; returns (u, S).

    ``switches`` is the int array ``[saturate, direction, stops]`` (:data:`SW_SATURATE`, :data:`SW_DIRECTION`,
    :data:`SW_STOPS`): whether the command is clipped to +-u_max, the SMC's flow-direction rule, whether the plant
    (and the law's model of it) has the end stops. (An array, not a named tuple: numba types an array argument
    from Python in its fast path, a named tuple in Python, which doubled the cost of a call of :meth:`rhs`.)

    ``work`` is scratch of shape (2, NX), zeroed when allocated: row 0 is the plant state built from ``x``, whose
    entries beyond those of eq. 31 (none today; any a grown state layout adds) stay zero.
    """
    xp = work[0]
    dx = work[1]
    for i in range(6):
        xp[i] = x[i]
    xp[6] = x[0] - x[7]
    xp[7] = x[1] - x[8]
    law = SMCLaw(gains, switches[SW_DIRECTION], switches[SW_STOPS] != 0)
    u, S = smc_law(0.0, xp, x[6], par, scen, law, (0.0, 0.0, 0.0, 0.0), dx)
    if switches[SW_SATURATE] != 0:
        umax = par[P_u_max]
        u = min(max(u, -umax), umax)
    plant_rhs(0.0, xp, u, par, scen, (0.0, 0.0), law.stops, dx)
    for i in range(6):
        out[i] = dx[i]
    out[6] = x[7]
    out[7] = x[8]
    out[8] = dx[X_VS] - dx[X_VM]
    return u, S


@njit(cache=True)
def closed_loop_rhs_out(x, par, gains, scen, switches, work, out):
    """:func:`closed_loop_rhs` with the output last: the ``rhs(x, *args, out)`` form of compiled solvers."""
    closed_loop_rhs(x, par, gains, scen, switches, out, work)


@njit(cache=True)
def closed_loop_jacobian_fd(x, par, gains, scen, switches, scales, rel, jac):
    """Central-difference Jacobian with per-state steps rel_j * max(|x_j|, scale_j)."""
    n = x.shape[0]
    fp = np.empty(n)
    fm = np.empty(n)
    work = np.zeros((2, NX))
    xx = x.copy()
    for j in range(n):
        h = (x[j] + rel[j] * max(abs(x[j]), scales[j])) - x[j]
        xx[j] = x[j] + h
        closed_loop_rhs(xx, par, gains, scen, switches, fp, work)
        xx[j] = x[j] - h
        closed_loop_rhs(xx, par, gains, scen, switches, fm, work)
        xx[j] = x[j]
        for i in range(n):
            jac[i, j] = (fp[i] - fm[i]) / (2.0 * h)


@njit(cache=True)
def integrate_closed_loop(x0, t_final, h, par, gains, scen, switches, every):
    """Classical RK4 with step ``h`` from ``x0``; returns samples every ``every`` steps (incl. t = 0)."""
    n_steps = int(round(t_final / h))
    n_out = n_steps // every + 1
    out = np.empty((n_out, x0.shape[0]))
    x = x0.copy()
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    work = np.zeros((2, NX))
    out[0] = x
    j = 1
    for k in range(n_steps):
        closed_loop_rhs(x, par, gains, scen, switches, k1, work)
        for i in range(n):
            xt[i] = x[i] + 0.5 * h * k1[i]
        closed_loop_rhs(xt, par, gains, scen, switches, k2, work)
        for i in range(n):
            xt[i] = x[i] + 0.5 * h * k2[i]
        closed_loop_rhs(xt, par, gains, scen, switches, k3, work)
        for i in range(n):
            xt[i] = x[i] + h * k3[i]
        closed_loop_rhs(xt, par, gains, scen, switches, k4, work)
        for i in range(n):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if (k + 1) % every == 0 and j < n_out:
            out[j] = x
            j += 1
    return out


@dataclass(frozen=True)
class PaperClosedLoop:
    """The 9-state closed loop of eq. 31 as an autonomous system dx/dt = rhs(x).

    Attributes:
        params, gains: the plant parameters and SMC gains in use.
        F_h: the operator's constant hand force [N]; K_ext: spring stiffness [N/m].
        x0: the paper's initial state [0, 0, 3e5, 3e5, 0, 0, 0, 0, 0] (or the override).
        state_names, state_scales: names and typical magnitudes of the 9 states.
        saturate: whether the valve command is clipped to +-u_max (the paper's eq. 31 does not).
        direction: "spool" (eq. 39: P_x from the sign of x_v) or "command".
    """

    params: PneumaticParams
    gains: SMCGains
    F_h: float
    K_ext: float
    x0: np.ndarray
    saturate: bool = False
    direction: str = "spool"
    state_names: tuple[str, ...] = STATE_NAMES
    state_scales: np.ndarray = field(default_factory=lambda: STATE_SCALES.copy())
    _par: np.ndarray = field(init=False, repr=False)
    _scen: np.ndarray = field(init=False, repr=False)
    _gains: np.ndarray = field(init=False, repr=False)
    _switches: np.ndarray = field(init=False, repr=False)
    _fd_rel: np.ndarray | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_par", self.params.as_array())
        scen = pack(
            ConstantForce(self.F_h).realize(np.random.default_rng(0), self.params, 1.0),
            Spring(self.K_ext, contact=0.0, one_sided=False).realize(np.random.default_rng(0), self.params, 1.0),
        )
        object.__setattr__(self, "_scen", scen)
        direction = DIRECTION_SPOOL if self.direction == "spool" else DIRECTION_COMMAND
        object.__setattr__(self, "_gains", self.gains.as_array())
        object.__setattr__(self, "_switches", np.array([int(self.saturate), direction, 0], dtype=np.int64))

    @property
    def dim(self) -> int:
        return 9

    def _check(self, x: Any) -> np.ndarray:
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape != (9,):
            raise ValueError(f"state must have shape (9,), got {arr.shape}")
        return arr

    def rhs(self, x: np.ndarray) -> np.ndarray:
        """dx/dt at ``x`` (shape (9,))."""
        out = np.empty(9)
        closed_loop_rhs(self._check(x), self._par, self._gains, self._scen, self._switches, out, np.zeros((2, NX)))
        return out

    def control(self, x: np.ndarray) -> tuple[float, float]:
        """(u [V about neutral], S [m/s^2]) at ``x``."""
        out = np.empty(9)
        u, S = closed_loop_rhs(self._check(x), self._par, self._gains, self._scen, self._switches, out,
                               np.zeros((2, NX)))
        return float(u), float(S)

    @property
    def fd_steps(self) -> np.ndarray:
        """Relative central-difference steps per state, chosen once where the quotients are stable.

        One step for all states fails here: tanh(a S) with a = 1e4 is steep, and a relative step of 6e-6 on a
        3e5 Pa pressure moves a S by about 10, which saturates the tanh and makes the fast mode look
        unstable. The steps are picked by :func:`pneutele_gym.stability.core.jacobians.select_fd_steps` at an
        equilibrium of eq. 40 (where S = 0 and tanh is steepest), see docs/stability.md.
        """
        if self._fd_rel is None:
            object.__setattr__(self, "_fd_rel", np.asarray(paper_fd_steps(self), dtype=np.float64))
        assert self._fd_rel is not None
        return self._fd_rel

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """d rhs / dx at ``x`` (9 x 9) by scaled central differences with the steps :attr:`fd_steps`.

        The right-hand side is not differentiable at the nonsmooth instants of Appendix 2 (x_2 = 0, the
        sonic/subsonic switch, x_5 = 0); there the difference quotient straddles the switch and returns a
        mean of the two one-sided Jacobians.
        """
        jac = np.empty((9, 9))
        closed_loop_jacobian_fd(self._check(x), self._par, self._gains, self._scen, self._switches, self.state_scales,
                                self.fd_steps, jac)
        return jac

    def numba_system(self) -> tuple[Any, tuple[Any, ...]]:
        """``(rhs, args)`` with a compiled ``rhs(x, *args, out)`` for compiled solvers (the stability evaluator)."""
        return closed_loop_rhs_out, (self._par, self._gains, self._scen, self._switches, np.zeros((2, NX)))

    def simulate(self, t_final: float, h: float = 2.0e-6, every: int = 500, x0: np.ndarray | None = None):
        """RK4 trajectory: (times, states) sampled every ``every`` steps of size ``h`` [s]."""
        if not (np.isfinite(t_final) and t_final > 0):
            raise ValueError(f"t_final must be a positive finite time, got {t_final!r}")
        if not (np.isfinite(h) and 0 < h <= t_final):
            raise ValueError(f"h must be in (0, t_final], got {h!r}")
        if int(every) < 1:
            raise ValueError(f"every must be >= 1, got {every!r}")
        start = self.x0 if x0 is None else self._check(x0)
        xs = integrate_closed_loop(start.copy(), float(t_final), float(h), self._par, self._gains, self._scen,
                                   self._switches, int(every))
        return np.arange(len(xs)) * h * every, xs

    def steady_position(self) -> float:
        """x_s at the equilibrium of eq. 40 (corrected, errata): F_h / (k_m + K_fs K_ext) [m]."""
        return self.F_h / (self.params.k_m + self.params.K_fs * self.K_ext)


def paper_closed_loop(
    *,
    params: PneumaticParams | None = None,
    gains: SMCGains | None = None,
    F_h: float = 1.0,
    K_ext: float = 100.0,
    x0: np.ndarray | None = None,
    saturate: bool = False,
    direction: str = "spool",
    **overrides: float,
) -> PaperClosedLoop:
    """The closed loop of eq. 31 with the paper's values; keyword overrides change any of them.

    ``overrides`` may name any field of :class:`~pneutele_gym.params.PneumaticParams` (e.g. ``K_fs=0.02``)
    or of :class:`~pneutele_gym.params.SMCGains` (``delta``, ``K_rb``, ``a``).
    """
    from pneutele_gym.params import check_finite, check_positive

    p = params if params is not None else PneumaticParams()
    g = gains if gains is not None else SMCGains()
    pfields = set(PneumaticParams.__dataclass_fields__)
    gfields = set(SMCGains.__dataclass_fields__)
    unknown = set(overrides) - pfields - gfields
    if unknown:
        raise ValueError(f"unknown override(s) {sorted(unknown)}; known: {sorted(pfields | gfields)}")
    p = p.replace(**{k: v for k, v in overrides.items() if k in pfields})
    g = g.replace(**{k: v for k, v in overrides.items() if k in gfields})
    check_finite("F_h", F_h)
    check_positive("K_ext", K_ext)
    if direction not in ("spool", "command"):
        raise ValueError(f"direction must be 'spool' or 'command', got {direction!r}")
    if x0 is None:
        start = np.array([0.0, 0.0, 3.0e5, 3.0e5, 0.0, 0.0, 0.0, 0.0, 0.0])
    else:
        start = np.asarray(x0, dtype=np.float64)
        if start.shape != (9,) or not np.all(np.isfinite(start)):
            raise ValueError(f"x0 must be a finite array of shape (9,), got {start!r}")
    return PaperClosedLoop(p, g, float(F_h), float(K_ext), start, bool(saturate), direction)


def equilibrium_probe(system: PaperClosedLoop, pressure: float = 3.05e5) -> np.ndarray:
    """A state on the equilibrium set of eq. 31 (eq. 40, corrected: errata E8), nudged off the switches.

    x_1 = F_h / (k_m + K_fs K_ext), x_6 = 0, P1 - P2 = K_ext x_1 / A (eq. 41) around ``pressure``; the
    velocity and the spool are set to tiny non-zero values so that no difference quotient straddles the
    LuGre kink or the spool-sign switch. There S = 0: tanh(a S) is in its steep linear range, where the
    finite-difference steps are hardest to choose.
    """
    p = system.params
    x1 = system.F_h / (p.k_m + p.K_fs * system.K_ext)
    dp = system.K_ext * x1 / p.A
    x = np.zeros(9)
    x[0] = x1
    x[1] = 1e-7
    x[2] = pressure + 0.5 * dp
    x[3] = pressure - 0.5 * dp
    x[4] = 1e-9
    return x


def paper_fd_steps(system: PaperClosedLoop) -> np.ndarray:
    """Relative central-difference steps for eq. 31, chosen by :func:`select_fd_steps` at an equilibrium."""
    rel, _ = select_fd_steps(system.rhs, equilibrium_probe(system), np.asarray(system.state_scales, dtype=np.float64))
    return rel
