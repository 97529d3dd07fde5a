"""The Lyapunov-exponent stability evaluator: spectra of flows, maps and closed loops under a policy.

    from pneutele_gym.stability import lyapunov_spectrum
    res = lyapunov_spectrum(f, x0, dt=1e-3, jacobian=J)        # runs until its verdict is decided
    print(res.summary()); res.exponents; res.ci95; res.verdict; res.stop_reason

See docs/stability.md for the method, the options, the verdict rules and the calibration of the errors.
"""

from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.jacobians import fd_jacobian, select_fd_steps, torch_functions
from pneutele_gym.stability.core.record import LyapunovResult, kaplan_yorke
from pneutele_gym.stability.flows.flow import FlowRequest, NumbaSystem, lyapunov_spectrum
from pneutele_gym.stability.loop.closed_loop import EnvMap, closed_loop_spectrum
from pneutele_gym.stability.loop.options import LoopRequest, TwinRequest
from pneutele_gym.stability.loop.twin import twin_divergence
from pneutele_gym.stability.loop.twin_result import TwinResult
from pneutele_gym.stability.maps.iterated_map import MapRequest, lyapunov_spectrum_map
from pneutele_gym.stability.plot import convergence_plot

__all__ = [
    "EnvMap",
    "FlowRequest",
    "LoopRequest",
    "MapRequest",
    "TwinRequest",
    "LyapunovResult",
    "NonFiniteError",
    "NumbaSystem",
    "closed_loop_spectrum",
    "convergence_plot",
    "fd_jacobian",
    "kaplan_yorke",
    "lyapunov_spectrum",
    "lyapunov_spectrum_map",
    "select_fd_steps",
    "torch_functions",
    "TwinResult",
    "twin_divergence",
]
