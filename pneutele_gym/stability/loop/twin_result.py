"""The result of a renormalised-twin run (:func:`~.twin.twin_divergence`): lambda_1, its interval, the running
estimate and what the run used."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym.stability.core.verdict import STOP_T_FINAL

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TwinResult:
    """Largest Lyapunov exponent from renormalised twin trajectories.

    Attributes:
        exponent: the estimate [1/s].
        stderr: its standard error [1/s] (variogram of the cumulative log-separation).
        ci95: its 95 % interval, shape (2,).
        horizon: accumulation time [s] (after the transient).
        times: (R,) elapsed accumulation time at each record; running: (R,) running estimates.
        lost: renormalisations at which the separation was lost in rounding (twin equal to the nominal state).
        settings: perturbation, renormalisation interval, transient, backend, seed, ...
        wall_time: seconds spent.
    """

    exponent: float
    stderr: float
    ci95: FloatArray
    horizon: float
    times: FloatArray
    running: FloatArray
    lost: int
    settings: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    stop_reason: str = STOP_T_FINAL
    resolutions: tuple[dict[str, Any], ...] = ()

    def summary(self) -> str:
        text = (f"twin divergence: lambda_1 = {self.exponent:.4g} +- {self.stderr:.2g} 1/s "
                f"(95 % [{self.ci95[0]:.4g}, {self.ci95[1]:.4g}]) over {self.horizon:.4g} s, perturbation "
                f"{self.settings.get('perturbation')} x state_scales(), renormalised every "
                f"{self.settings.get('renorm_interval')} samples, transient {self.settings.get('t_transient')} s, "
                f"{self.settings.get('substeps')} substeps; stopped: {self.stop_reason}")
        for r in self.resolutions:
            text += (f"\n  at {r['substeps']:>3} substeps: lambda_1 {r['exponent']:.4g} [{r['ci95'][0]:.4g}, "
                     f"{r['ci95'][1]:.4g}] ({r['stop_reason']}, horizon {r['horizon']:.4g}, {r['wall_time']:.1f} s)")
        if "resolution_check" in self.settings:
            text += f"\nresolution check: {self.settings['resolution_check']}"
        return text

    def to_dict(self) -> dict[str, Any]:
        return {"exponent": self.exponent, "stderr": self.stderr, "ci95": self.ci95.tolist(), "horizon": self.horizon,
                "lost": self.lost, "settings": dict(self.settings), "wall_time": self.wall_time,
                "stop_reason": self.stop_reason, "resolutions": [dict(r) for r in self.resolutions]}
