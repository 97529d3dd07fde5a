"""Convergence of the fixed-step integrator, with the valve command held to a recorded sequence.

A closed loop that chatters can amplify any difference between two step sizes into a different
trajectory, which says nothing about the integrator. So the study first records the valve commands of one
closed-loop episode (SMC at the default substep count), then replays that same command sequence open
loop at several substep counts and compares each to a reference of :data:`REFERENCE_SUBSTEPS` substeps per
period (100 times the first default, 15; h = 1.33 us).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pneutele_gym.physics.integrator import simulate_commands
from pneutele_gym.physics.state import X_P1, X_P2, X_XM, X_XS

REFERENCE_SUBSTEPS = 1500  #: substeps per period of the reference trajectory


@dataclass(frozen=True)
class ConvergenceRow:
    scenario: str
    substeps: int
    max_position_error: float  #: max over the episode of |x_s - x_s,ref| and |x_m - x_m,ref| [m]
    max_pressure_error: float  #: max of |P_i - P_i,ref| [Pa]


def record_commands(scenario: str, seconds: float, seed: int = 0):
    """Run SMC (direct mode) on ``scenario`` and return (env, realization, initial state, commands [V])."""
    import gymnasium as gym

    import pneutele_gym  # noqa: F401  (registers the env)
    from pneutele_gym.control.smc import SMCPolicy
    from pneutele_gym.envs.rollout import rollout

    env = gym.make("PneumaticTeleop-v0", scenario=scenario, episode_seconds=seconds, action_mode="direct")
    episode = rollout(env, SMCPolicy("direct"), seed=seed)
    base: Any = env.unwrapped
    real = base.realization
    x0 = real.initial_state.copy()
    umax = base.params.u_max
    return base, real, x0, episode.info["u_applied"][1:] - umax


def convergence_rows(
    scenario: str, seconds: float = 10.0, counts: tuple[int, ...] = (2, 3, 4, 6, 8, 10, 15, 20),
    ref_substeps: int = REFERENCE_SUBSTEPS, seed: int = 0,
) -> list[ConvergenceRow]:
    """Errors against a reference of ``ref_substeps`` substeps per period, for each substep count."""
    env, real, x0, cmds = record_commands(scenario, seconds, seed)
    if real.has_python_forces:
        raise ValueError("the convergence study replays compiled scenarios only")
    par = env.params.as_array()
    dt = env.dt
    ref = simulate_commands(x0, cmds, par, real.packed, dt, ref_substeps, True)
    rows = []
    for n in counts:
        traj = simulate_commands(x0, cmds, par, real.packed, dt, n, True)
        pos = max(np.max(np.abs(traj[:, X_XS] - ref[:, X_XS])), np.max(np.abs(traj[:, X_XM] - ref[:, X_XM])))
        prs = max(np.max(np.abs(traj[:, X_P1] - ref[:, X_P1])), np.max(np.abs(traj[:, X_P2] - ref[:, X_P2])))
        rows.append(ConvergenceRow(scenario, n, float(pos), float(prs)))
    return rows
