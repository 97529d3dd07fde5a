"""The error a spectrum run raises when its state, Jacobian or tangent frame stops being finite."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class NonFiniteError(FloatingPointError):
    """The state or the Jacobian became non-finite during a Lyapunov computation.

    Attributes:
        time: the time (or iteration) at which it happened.
        state: the state at which the right-hand side, map or Jacobian was evaluated.
        what: ``"state"``, ``"jacobian"`` or ``"tangent"``.
    """

    def __init__(self, what: str, time: float, state: FloatArray, names: tuple[str, ...] | None = None):
        self.what = what
        self.time = float(time)
        self.state = np.array(state, dtype=np.float64, copy=True)
        self.names = names
        if names is not None and len(names) == self.state.size:
            shown = ", ".join(f"{n}={v:.6g}" for n, v in zip(names, self.state, strict=True))
        else:
            shown = np.array2string(self.state, precision=6, max_line_width=200)
        super().__init__(f"non-finite {what} at t = {self.time:.9g} (state: {shown})")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # rebuilt from its own arguments, so it crosses process boundaries (a map's worker pool) intact
        return (type(self), (self.what, self.time, self.state, self.names))
