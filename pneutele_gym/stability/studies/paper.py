"""Reproduction of the paper's LE computations: Appendix 1 (mass-spring-damper) and Table 2 (eq. 31).

The closed loop comes from :func:`pneutele_gym.stability.studies.paper_loop.paper_closed_loop` (the single source of its
equations, its compiled form and its finite-difference steps; :func:`equilibrium_probe` and
:func:`paper_fd_steps` are re-exported from there); this module only decides how to run the evaluator on
it. See docs/reproduction.md for the
numbers, the settings and the causes of the differences from the paper.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.record import LyapunovResult
from pneutele_gym.stability.flows.flow import NumbaSystem, lyapunov_spectrum
from pneutele_gym.stability.flows.systems import msd, msd_jacobian, msd_jacobian_paper
from pneutele_gym.stability.studies.paper_loop import equilibrium_probe, paper_closed_loop, paper_fd_steps

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "PAPER_A1_EXPONENTS", "PAPER_A5_X1", "PAPER_A6_PSI1", "PAPER_TABLE2", "Appendix1", "Table2", "appendix1",
    "equilibrium_probe", "format_table2", "paper_fd_steps", "paper_numba_system", "rk4_augmented_step", "table2",
]

#: Table 2 of the paper (bilateral step tracking task), largest first [1/s].
PAPER_TABLE2 = (0.0, 0.0, -0.13, -0.14, -5.34, -5.35, -46.19, -46.26, -228.57)
#: Appendix 1: state and principal axes after the first 0.01 s step, final exponents after 100 s.
PAPER_A5_X1 = (0.0212, 3.9009)
PAPER_A6_PSI1 = ((0.2383, 0.9499), (-1.5777, -3.6920))
PAPER_A1_EXPONENTS = (-13.25, -34.75)


# ------------------------------------------------------------------------------------------- Appendix 1
def rk4_augmented_step(x: FloatArray, psi: FloatArray, h: float, jac: Any) -> tuple[FloatArray, FloatArray]:
    """One classical RK4 step of eq. A.3 together with the variational eq. (stage Jacobians ``jac``)."""

    def g(xx: FloatArray, pp: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.asarray(msd(xx)), np.asarray(jac(xx)) @ pp

    k1, l1 = g(x, psi)
    k2, l2 = g(x + h / 2 * k1, psi + h / 2 * l1)
    k3, l3 = g(x + h / 2 * k2, psi + h / 2 * l2)
    k4, l4 = g(x + h * k3, psi + h * l3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), psi + h / 6 * (l1 + 2 * l2 + 2 * l3 + l4)


@dataclass(frozen=True)
class Appendix1:
    """Our numbers for Appendix 1 with the correct Jacobian and with the printed eq. A.4."""

    x1_single_step: FloatArray
    x1_accurate: FloatArray
    psi1_correct: FloatArray
    psi1_paper_jacobian: FloatArray
    result_correct: LyapunovResult
    result_paper_jacobian: LyapunovResult
    equilibrium_eigenvalues_correct: FloatArray
    equilibrium_eigenvalues_paper: FloatArray


def appendix1(t_final: float = 100.0, dt: float = 0.01, resolution: float | None = None) -> Appendix1:
    """Recompute Appendix 1: the first 0.01 s step (A.5, A.6) and the exponents after ``t_final`` s.

    ``resolution`` [1/s] is the verdict's (default: the flows' default, 0.01 1/s)."""
    from pneutele_gym.stability.flows.systems import msd_equilibrium

    x0 = np.zeros(2)
    eye = np.eye(2)
    x1, psi_c = rk4_augmented_step(x0, eye, 0.01, msd_jacobian)
    _, psi_p = rk4_augmented_step(x0, eye, 0.01, msd_jacobian_paper)
    xa = x0.copy()
    for _ in range(1000):
        xa, _unused = rk4_augmented_step(xa, eye, 1e-5, msd_jacobian)
    # the paper's fixed horizon: run it whole (no early stop, no wall-clock limit)
    common: dict[str, Any] = {"dt": dt, "q0": eye, "backend": "python", "sequential": False,
                              "max_seconds": math.inf, "resolution": resolution}
    res_c = lyapunov_spectrum(lambda x: np.asarray(msd(x)), x0, t_final, jacobian=lambda x: np.asarray(msd_jacobian(x)),
                              **common)
    res_p = lyapunov_spectrum(lambda x: np.asarray(msd(x)), x0, t_final,
                              jacobian=lambda x: np.asarray(msd_jacobian_paper(x)), **common)
    xe = np.array([msd_equilibrium(), 0.0])
    ev_c = np.sort(np.linalg.eigvals(np.asarray(msd_jacobian(xe))).real)[::-1]
    ev_p = np.sort(np.linalg.eigvals(np.asarray(msd_jacobian_paper(xe))).real)[::-1]
    return Appendix1(x1, xa, psi_c, psi_p, res_c, res_p, ev_c, ev_p)


# --------------------------------------------------------------------------------------------- Table 2
def paper_numba_system(system: Any) -> NumbaSystem | None:
    """A :class:`NumbaSystem` for a ``paper_closed_loop`` object, or ``None`` if it cannot be built.

    Uses ``system.numba_system()`` (the compiled right-hand side of :mod:`pneutele_gym.stability.studies.paper_loop`
    in the ``rhs(x, *args, out)`` form). ``None``, for an object without that method, means the caller should
    use the Python methods ``system.rhs``/``system.jacobian`` instead (slower).
    """
    hook = getattr(system, "numba_system", None)
    if not callable(hook):
        return None
    made = hook()
    if isinstance(made, NumbaSystem):
        return made
    fn, args = made
    return NumbaSystem(fn, tuple(args))


@dataclass(frozen=True)
class Table2:
    """Our Table 2: the Benettin result and the spectrum of the Jacobian at the limit point."""

    result: LyapunovResult
    limit_state: FloatArray
    limit_eigenvalues: npt.NDArray[np.complex128]
    one_sided: dict[str, FloatArray] = field(default_factory=dict)
    fd_steps: FloatArray | None = None
    wall_time: float = 0.0


@dataclass(frozen=True)
class Table2Numerics:
    """How :func:`table2` integrates and differentiates: the fixed-point test that switches the tangent to its
    closed form (``fixed_point_tol``), the finite-difference steps relative to the state scales (``fd_steps``;
    None: :func:`~pneutele_gym.stability.studies.paper_loop.paper_fd_steps`) and scheme, and the records kept."""

    fixed_point_tol: float = 1e-9
    fd_steps: Any = None
    fd_scheme: str = "forward"
    n_records: int = 500


def table2(
    *,
    t_final: float = 5000.0,
    dt: float = 4e-6,
    system: Any = None,
    one_sided: bool = True,
    resolution: float | None = None,
    numerics: Table2Numerics = Table2Numerics(),
) -> Table2:
    """Reproduce Table 2: the LE spectrum of eq. 31 from the paper's initial state, run to ``t_final``.

    Benettin's method with the RK4 tangent integration at step ``dt`` along the whole transient; once the
    trajectory has reached its equilibrium (``numerics.fixed_point_tol``), the tangent is carried on in closed form
    (see :func:`~pneutele_gym.stability.flows.flow.lyapunov_spectrum`). ``one_sided`` adds the spectra of the
    one-sided Jacobians at the limit point (it lies on the LuGre switching surface x_2 = 0). ``resolution``
    [1/s] is the verdict's (default: the flows' default, 0.01 1/s).
    """
    wall0 = _time.perf_counter()
    if system is None:
        system = paper_closed_loop()
    scales = np.asarray(system.state_scales, dtype=np.float64)
    rel = paper_fd_steps(system) if numerics.fd_steps is None else np.asarray(numerics.fd_steps, dtype=np.float64)
    ns = paper_numba_system(system)
    f: Any = ns if ns is not None else system.rhs
    res = lyapunov_spectrum(f, system.x0, t_final, dt=dt, scale=scales, fd_step=rel, fd_scheme=numerics.fd_scheme,
                            fixed_point_tol=numerics.fixed_point_tol, n_records=numerics.n_records, sequential=False,
                            max_seconds=math.inf, state_names=tuple(system.state_names), resolution=resolution)
    xl = res.final_state
    jac = _central_jacobian(system.rhs, xl, scales, rel)
    ev = np.linalg.eigvals(jac)
    sides: dict[str, FloatArray] = {}
    if one_sided:
        for s2 in (1.0, -1.0):
            for s5 in (1.0, -1.0):
                xx = xl.copy()
                base = np.maximum(np.abs(xl), scales) * rel
                xx[1] = s2 * 10.0 * base[1]
                xx[4] = s5 * 10.0 * base[4]
                jj = _central_jacobian(system.rhs, xx, scales, rel)
                key = f"x2{'>' if s2 > 0 else '<'}0, x5{'>' if s5 > 0 else '<'}0"
                sides[key] = np.sort(np.linalg.eigvals(jj).real)[::-1]
                sides[key + " trace"] = np.array([np.trace(jj)])
    return Table2(res, xl, np.asarray(ev, dtype=np.complex128), sides, rel, _time.perf_counter() - wall0)


def _central_jacobian(f: Any, x: FloatArray, scale: FloatArray, rel: FloatArray) -> FloatArray:
    from pneutele_gym.stability.core.jacobians import fd_jacobian

    return fd_jacobian(f, x, scale, rel_step=rel, scheme="central")


def format_table2(t2: Table2) -> str:
    """Paper vs ours, side by side (plain text)."""
    r = t2.result
    lim = np.sort(t2.limit_eigenvalues.real)[::-1]
    lines = [f"{'':>4} {'paper':>10} {'ours (Benettin)':>16} {'stderr':>9} {'Re eig J(x*)':>13}"]
    for i, p in enumerate(PAPER_TABLE2):
        lines.append(f"l{i + 1:<3} {p:>10.2f} {r.exponents[i]:>16.4f} {r.stderr[i]:>9.2g} {lim[i]:>13.4f}")
    lines.append(f"sum  {sum(PAPER_TABLE2):>10.2f} {r.sum_exponents:>16.4f} {'':>9} {float(np.sum(lim)):>13.4f}")
    lines.append(f"time average of trace J: {r.trace_average:.4f}; verdict: {r.verdict}")
    lines.append(f"wall time {t2.wall_time:.1f} s; settings: dt={r.settings.get('dt')}, "
                 f"fixed point from t={r.settings.get('fixed_point_from')}, n_steps={r.settings.get('n_steps')}")
    return "\n".join(lines)
