"""The fixed-point tail of a flow's spectrum: once the state rests on a fixed point ``x*``, the variational
equation ``dQ/dt = J(x*) Q`` has the exact solution ``Q(t) = expm(J(x*) t) Q(0)``, so the tangent frame is
carried on by the matrix exponential, re-orthonormalised every ~10 / (spread of the real parts of the
eigenvalues) seconds. See docs/stability.md.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.frames import qr_update

FloatArray = npt.NDArray[np.float64]


class FixedPointTail:
    """Carries the tangent frame on a fixed point with ``expm(J* t)`` (the variational equation, exactly)."""

    def __init__(self, jm: FloatArray, x: FloatArray, qr_time: float, state_names: tuple[str, ...] | None,
                 t_now: float) -> None:
        n = x.size
        if not np.all(np.isfinite(jm)):
            raise NonFiniteError("jacobian", t_now, x, state_names)
        self.jm = jm
        self.x = x.copy()
        self.t_from = t_now
        self.ev = np.linalg.eigvals(jm)
        spread = float(np.max(self.ev.real) - np.min(self.ev.real)) if n > 1 else abs(float(self.ev.real[0]))
        self.per = max(1, int((10.0 / max(spread, 1e-12)) // qr_time))
        self.qr_time = qr_time
        self._e_full: FloatArray | None = None
        self.trace = float(np.trace(jm))

    def advance(self, q: FloatArray, units: int, logs: FloatArray) -> tuple[FloatArray, float]:
        if self._e_full is None:
            self.per = min(self.per, max(1, units))
            self._e_full = expm(self.jm * (self.per * self.qr_time))
        n_full, rest = divmod(units, self.per)
        for _ in range(n_full):
            q = qr_update(self._e_full @ q, logs)
        if rest:
            q = qr_update(expm(self.jm * (rest * self.qr_time)) @ q, logs)
        return q, self.trace * units * self.qr_time

    def info(self) -> dict[str, Any]:
        return {"fixed_point_from": self.t_from, "fixed_point_qr_interval": self.per * self.qr_time,
                "fixed_point_state": self.x.copy(), "fixed_point_eigenvalues": self.ev}


def expm(a: FloatArray) -> FloatArray:
    """Matrix exponential by scaling and squaring of a degree-18 Taylor polynomial (double precision)."""
    norm = float(np.max(np.sum(np.abs(a), axis=0))) if a.size else 0.0
    s = max(0, int(math.ceil(math.log2(norm / 0.25)))) if norm > 0.25 else 0
    b = a / (2.0**s)
    n = a.shape[0]
    term = np.eye(n)
    out = np.eye(n)
    for i in range(1, 19):
        term = term @ b / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out
