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

from pneutele_gym._indices import X_P1, X_P2, X_XM, X_XS
from pneutele_gym.physics.integrator import simulate_commands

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


# --- the order of the one-period map ----------------------------------------------------------------------------

ORDER_REFERENCE_SUBSTEPS = 960  #: substeps per period of the reference map of the order study (h = 2.08 us)
#: Scales of the state's groups in the order study's combined error: the convergence study's tolerances for
#: positions (1e-6 m) and pressures (10 Pa), and 1e-5 m/s (1e-6 m over 0.1 s) for velocities.
ORDER_SCALES = {"position": 1e-6, "velocity": 1e-5, "pressure": 10.0}


@dataclass(frozen=True)
class MapErrorRow:
    """The error of the sampled map over ``periods`` control periods at ``substeps``, from every start state of a
    reference trajectory, against the reference map (:data:`ORDER_REFERENCE_SUBSTEPS`)."""

    scenario: str
    substeps: int
    periods: int
    position: float  #: max over the starts of |x_s - x_s,ref| and |x_m - x_m,ref| [m]
    velocity: float  #: the same of the velocities [m/s]
    pressure: float  #: the same of P1, P2 [Pa]
    worst_start: int  #: index of the start (period) with the largest combined error (:data:`ORDER_SCALES`)
    rk4_steps: float  #: RK4 steps per period (pieces, a piece redone at a reversal counting twice)


def reference_trajectory(scenario: str, seconds: float, seed: int = 0,
                         ref_substeps: int = ORDER_REFERENCE_SUBSTEPS):
    """SMC's commands on ``scenario`` (:func:`record_commands`) replayed at ``ref_substeps``: (env, realization,
    reference states (len(cmds) + 1, NX), commands [V])."""
    env, real, x0, cmds = record_commands(scenario, seconds, seed)
    if real.has_python_forces:
        raise ValueError("the order study replays compiled scenarios only")
    ref = simulate_commands(x0, cmds, env.params.as_array(), real.packed, env.dt, ref_substeps, True)
    return env, real, ref, cmds


def map_errors(env, real, ref, cmds, counts, periods: int = 1,
               t_start: float = 0.0) -> tuple[list[MapErrorRow], dict[int, np.ndarray]]:
    """The ``periods``-period map's error at each substep count from the reference states ``ref[k]``, k a multiple
    of ``periods``, against ``ref[k + periods]`` (the reference map from the same state), under the recorded
    commands (``ref[0]`` at the time ``t_start``). Returns the rows and, per count, the combined error of every
    start (scaled by :data:`ORDER_SCALES`, the largest group)."""
    from pneutele_gym._indices import NX, X_VM, X_VS
    from pneutele_gym.physics.integrator import EXT_COLS, ROW_COUNTS, WORK_ROWS, rk4_period
    from pneutele_gym.physics.jit import compiled_entry

    par = env.params.as_array()
    scen = real.packed
    dt = env.dt
    starts = range(0, len(cmds) - periods + 1, periods)
    rows = []
    per_start = {}
    for n in counts:
        ext = np.zeros((2 * n + 1, EXT_COLS))
        work = np.zeros((WORK_ROWS, NX))
        err = np.empty((len(starts), NX))
        # looked up once: numba would type the (t0, dt, n_sub) tuple in Python at every call
        step = compiled_entry(rk4_period, (0.0, dt, n), ref[0].copy(), 0.0, par, scen, ext, True, work)
        for i, k in enumerate(starts):
            x = ref[k].copy()
            for j in range(k, k + periods):
                step((t_start + j * dt, dt, n), x, float(cmds[j]), par, scen, ext, True, work)
            err[i] = np.abs(x - ref[k + periods])
        pos = np.maximum(err[:, X_XS], err[:, X_XM])
        vel = np.maximum(err[:, X_VS], err[:, X_VM])
        prs = np.maximum(err[:, X_P1], err[:, X_P2])
        comb = np.maximum.reduce([pos / ORDER_SCALES["position"], vel / ORDER_SCALES["velocity"],
                                  prs / ORDER_SCALES["pressure"]])
        per_start[n] = comb
        rows.append(MapErrorRow(real.scenario.name, n, periods, float(pos.max()), float(vel.max()),
                                float(prs.max()), int(list(starts)[int(np.argmax(comb))]),
                                float(work[ROW_COUNTS, 1]) / (len(starts) * periods)))
    return rows, per_start


def fitted_order(counts, errors) -> float:
    """-slope of the least-squares line through (log n, log error)."""
    return float(-np.polyfit(np.log(np.asarray(counts, float)), np.log(np.asarray(errors, float)), 1)[0])


EVENT_NAMES = ("spool", "reversal", "source", "choke", "contact", "stop", "profile step")


def period_events(env, real, x0, u_volts: float, t0: float, fine: int = 480) -> set[str]:
    """The non-smooth points of the right-hand side that the solution meets over one period from ``x0`` under
    ``u_volts``, from a fine solution sampled ``fine`` times: the spool's zero crossing, a velocity reversal, a
    chamber's pressure crossing (or resting at) the pressure it is fed from or vents to (ratio 1), an orifice
    switching between choked and subsonic flow (ratio b), contact onset or release of a one-sided spring, the
    piston on an end stop, a step of a time profile."""
    from pneutele_gym._indices import NX, X_VS, X_XV
    from pneutele_gym.physics.integrator import EXT_COLS, WORK_ROWS, rk4_period
    from pneutele_gym.physics.loads import S_K_ENV, S_ONE_SIDED, S_X_C, next_step_time

    p = env.params
    par = p.as_array()
    scen = real.packed
    dt = env.dt
    h = dt / fine
    ext = np.zeros((5, EXT_COLS))
    work = np.zeros((WORK_ROWS, NX))
    xs = np.empty((fine + 1, NX))
    x = np.asarray(x0, float).copy()
    xs[0] = x
    for i in range(fine):
        rk4_period((t0 + i * h, h, 2), x, u_volts, par, scen, ext, True, work)
        xs[i + 1] = x
    ev: set[str] = set()

    def changes(s: np.ndarray) -> bool:
        return bool(np.any(s[:-1] * s[1:] < 0.0))

    if changes(xs[:, X_XV]):
        ev.add("spool")
    if changes(xs[:, X_VS]):
        ev.add("reversal")
    fwd = xs[:, X_XV] >= 0.0
    src1 = np.where(fwd, p.P_s, p.P_a)
    src2 = np.where(fwd, p.P_a, p.P_s)
    d1 = xs[:, X_P1] - src1
    d2 = xs[:, X_P2] - src2
    if changes(d1) or changes(d2) or np.min(np.abs(d1)) < 1.0 or np.min(np.abs(d2)) < 1.0:
        ev.add("source")
    for pa, pb in ((src1, xs[:, X_P1]), (src2, xs[:, X_P2])):
        up, down = np.maximum(pa, pb), np.minimum(pa, pb)
        if changes(down - p.b * up):
            ev.add("choke")
    if scen[S_K_ENV] > 0.0 and scen[S_ONE_SIDED] != 0.0 and changes(xs[:, X_XS] - scen[S_X_C]):
        ev.add("contact")
    if np.any(xs[:, X_XS] <= 0.0) or np.any(xs[:, X_XS] >= p.L):
        ev.add("stop")
    if next_step_time(scen, t0, t0 + dt) < np.inf:
        ev.add("profile step")
    return ev


def closed_loop_reference(scenario: str, seconds: float, skip: float = 0.0, seed: int = 0,
                          ref_substeps: int = ORDER_REFERENCE_SUBSTEPS):
    """The SMC (direct) closed loop itself at ``ref_substeps``: (env, realization, states at the samples from
    ``skip`` on (len(cmds) + 1, NX), the commands held over the periods [V]), for the order study of the loop's own
    map late in an episode (a replay of recorded commands drifts away from the loop without its feedback)."""
    import gymnasium as gym

    import pneutele_gym  # noqa: F401  (registers the env)
    from pneutele_gym.control.smc import SMCPolicy

    env = gym.make("PneumaticTeleop-v0", scenario=scenario, episode_seconds=skip + seconds, action_mode="direct",
                   substeps=ref_substeps)
    policy = SMCPolicy("direct")
    obs, _ = env.reset(seed=seed)
    base: Any = env.unwrapped
    if base.realization.has_python_forces:
        raise ValueError("the order study replays compiled scenarios only")
    umax = base.params.u_max
    k0 = int(round(skip / base.dt))
    xs = [base._x.copy()] if k0 == 0 else []
    us = []
    k = 0
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        k += 1
        if k > k0:
            us.append(float(info["u_applied"]) - umax)
        if k >= k0:
            xs.append(base._x.copy())
        if terminated or truncated:
            break
    return base, base.realization, np.array(xs), np.array(us)
