"""A lower bound on the tracking part of the reward on the benchmark's ``steps-stiff-human`` scenario.

    .venv/bin/python -m scripts.steps_bound                 # the bound, the check of its assumption, the controllers
    .venv/bin/python -m scripts.steps_bound --seeds 900000  # one evaluation seed (the human's force profile)

The reward's tracking term is the mean over the episode's 5000 samples of (e / 1 mm)^2, e = x_s - x_m. At each of
the five steps the hand's force jumps by k_m times the step (60-100 N) and the master (m_m 0.4 kg, b_m 5 N s/m,
k_m 1 kN/m: 8 Hz, damping ratio 0.125) swings past its new level by 67 % of the step within ~60 ms. The slave
(1.91 kg) can only follow as fast as the valve's flow builds the chamber pressures, against its friction, the
70 N resistive human and, above 0.18 m, the 8 kN/m spring; the error of that first swing is what every
controller pays. The bound, computed with the model itself (the benchmark's environment, nominal plant):

1. For each step i, the loop is run under the tuned SMC up to the step's instant t_i: the slave is then at rest
   at the master's position (|e| < 0.1 mm) -- the best state a controller can be in when the step comes,
   because nothing in its observation announces the step (the operator's next move is unknown).
2. From that state, with every chamber pressure level that holds the same force (both pressures shifted
   together, within [P_a, P_s]) and every pre-load within the static-friction band (|sigma_0 z| <= F_s, the
   pressures adjusted to hold it), the valve is opened fully in the step's direction (10 V up, 0 V down) and held:
   the fastest the flow can move the slave. X(t) is the highest (lowest, for a step down) position that any of
   these runs has reached by time t, a running maximum over runs and time.
3. While the master is beyond X(t) in the step's direction, |e(t)| >= |x_m(t) - X(t)| for any controller
   (x_m taken as the least excursion among the runs: the master feels K_fs F_ext). Summed over the 0.25 s after
   each step, and the five steps, over the episode's 5000 samples: a lower bound on the mean (e / 1 mm)^2, hence
   on minus the reward (the chattering term only adds).

Its assumption is step 2's: that no command sequence moves the slave further, sooner, than holding the valve fully
open. The script checks it with other commands from the same states (half and 0.8 of the full opening, an opening
delayed by 2 and 10 ms, bang-bang pulses, an early brake, the tuned SMC itself), puts them into the envelope too
(a command that gets further only lowers the bound) and prints by how much they moved it: at most 0.12 mm
(pulses that pre-charge the chamber), against gaps of 45-120 mm. The slave's start, |e| = 0.25 mm from the master
(the tuned SMC's steady error in the spring), is counted in its favour. Not counted (so the bound stays below the
least cost): the first 2 ms in which no controller has seen the step, the master's swing back and its later
oscillations, and everything between the steps.
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

import pneutele_gym  # noqa: F401  (registers the environment)
from baselines.suite import HELD_OUT
from pneutele_gym._indices import X_P1, X_P2, X_VS, X_XM, X_XS, X_Z
from pneutele_gym.control import SMCPolicy, base_gains

ENV_ID = "PneumaticTeleop-v0"
WINDOW = 0.25  #: seconds after each step over which the bound is summed
BENCH = next(b for b in HELD_OUT if b.name == "steps-stiff-human")


def make_env(gains: Any = None) -> gym.Env:
    kw: dict[str, Any] = {"action_mode": "direct", **BENCH.env_kwargs}
    if gains is not None:
        kw["gains"] = gains
    return gym.make(ENV_ID, scenario=BENCH.scenario, episode_seconds=BENCH.seconds, **kw)


def state_before(env: gym.Env, seed: int, t_step: float) -> tuple[np.ndarray, float]:
    """The tuned SMC's loop state at the sample t_step (before the hand's step acts), and its |e| [m]."""
    policy = SMCPolicy("direct")
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    for _ in range(int(round(t_step / base.dt))):
        action, _ = policy.predict(obs)
        obs, _, _, _, info = env.step(action)
    s = base.get_state()
    return s, abs(float(s[X_XS] - s[X_XM]))


def start_states(env: gym.Env, s0: np.ndarray, levels: int = 9, preloads: int = 5) -> list[np.ndarray]:
    """States of rest at the same position holding the same force with other pressure levels and pre-loads."""
    p = env.unwrapped.params
    out = []
    for f in np.linspace(-0.999 * p.F_s, 0.999 * p.F_s, preloads):
        dp = (f - p.sigma_0 * s0[X_Z]) / p.A  # the extra pressure difference the bristles hold
        lo = p.P_a - min(s0[X_P1] + dp / 2, s0[X_P2] - dp / 2)
        hi = p.P_s - max(s0[X_P1] + dp / 2, s0[X_P2] - dp / 2)
        for shift in np.linspace(lo, hi, levels) if hi >= lo else []:
            s = s0.copy()
            s[X_P1] += dp / 2 + shift
            s[X_P2] += -dp / 2 + shift
            s[X_Z] = f / p.sigma_0
            s[X_VS] = 0.0
            out.append(s)
    return out


def run_from(env: gym.Env, state: np.ndarray, t: float, commands: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """x_s and x_m [m] over ``n`` samples from ``state`` at time ``t`` under ``commands`` (k -> action, or a
    policy with ``predict``)."""
    base = env.unwrapped
    base.set_time(t)
    base.set_state(state)
    obs = base.observe()
    xs, xm = np.empty(n), np.empty(n)
    for k in range(n):
        if hasattr(commands, "predict"):
            a, _ = commands.predict(obs)
        else:
            a = np.array([commands(k)], dtype=np.float32)
        obs, _, _, _, info = env.step(a)
        xs[k], xm[k] = info["x_s"], info["x_m"]
    return xs, xm


ALTERNATIVES: tuple[Any, ...] = (
    lambda k, s: 0.5 * s, lambda k, s: 0.8 * s,  # a fraction of the full opening
    lambda k, s: s * (1.0 if k >= 1 else 0.0), lambda k, s: s * (1.0 if k >= 5 else 0.0),  # delayed by 2, 10 ms
    lambda k, s: s * (1.0 if (k // 3) % 2 == 0 else -1.0), lambda k, s: s * (1.0 if (k // 10) % 3 else -1.0),
    lambda k, s: s if k < 15 else -s,  # bang-bang pulses, an early brake
)


def step_bound(env: gym.Env, seed: int, i: int, check: bool = True) -> dict[str, float]:
    """The bound's share [sum of (e / 1 mm)^2 over the window] of step ``i``, and how much the other commands of
    the check moved the envelope (they are part of it: a command that gets further only lowers the bound)."""
    op = BENCH.scenario.operator
    t_step, level = op.times[i], op.positions[i]
    prev = op.positions[i - 1] if i > 0 else op.start
    sgn = 1.0 if level > prev else -1.0
    n = int(round(WINDOW / env.unwrapped.dt))
    s0, e0 = state_before(env, seed, t_step)
    runs_xs, runs_xm = [], []
    for s in start_states(env, s0):
        xs, xm = run_from(env, s, t_step, lambda k: sgn, n)
        runs_xs.append(xs)
        runs_xm.append(xm)
    full = np.max(np.maximum.accumulate(sgn * np.array(runs_xs), axis=1), axis=0)  # sgn * X(t), full opening
    reach = full.copy()
    if check:
        commands: list[Any] = [(lambda k, c=c: c(k, sgn)) for c in ALTERNATIVES]
        commands.append(SMCPolicy("direct"))  # the environment's SMC: the tuned one
        for s in start_states(env, s0, levels=3, preloads=3):
            for c in commands:
                xs, xm = run_from(env, s, t_step, c, n)
                reach = np.maximum(reach, np.maximum.accumulate(sgn * xs))
                runs_xm.append(xm)
    master = np.min(sgn * np.array(runs_xm), axis=0)  # sgn * least master excursion among the runs
    # the slave started |e0| from the master (the tuned SMC's residual error): counted in the slave's favour
    gap = np.maximum(master - reach - e0, 0.0) * 1e3  # [mm]
    return {"share": float(np.sum(gap ** 2)), "peak_gap_mm": float(gap.max()), "e_at_step_mm": 1e3 * e0,
            "violation_mm": float(np.max(reach - full)) * 1e3}


def measured(names: tuple[str, ...], seeds: list[int]) -> dict[str, tuple[float, float]]:
    """(mean reward, mean (e / 1 mm)^2) per step of benchmark policies on the scenario's benchmark episodes."""
    from baselines.benchmark import make_policy
    from pneutele_gym.envs.metrics import Trace
    from pneutele_gym.envs.rollout import rollout

    out = {}
    for name in names:
        bp = make_policy(name)
        if bp is None:
            continue
        env = gym.make(ENV_ID, scenario=BENCH.scenario, episode_seconds=BENCH.seconds,
                       **{**bp.env_kwargs, **BENCH.env_kwargs})
        rew, trk = [], []
        for _label, pol in bp.members:
            for s in seeds:
                tr = Trace.of(rollout(env, pol, seed=s), env)
                rew.append(float(np.mean(tr.rewards)))
                trk.append(float(np.mean((1e3 * tr["e"]) ** 2)))
        env.close()
        out[name] = (float(np.mean(rew)), float(np.mean(trk)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[900000, 900001, 900002],
                    help="evaluation seeds (the benchmark's: 900000-900002)")
    ap.add_argument("--no-check", action="store_true", help="skip the check of the full opening's assumption")
    ap.add_argument("--no-measure", action="store_true", help="do not run the controllers' episodes")
    args = ap.parse_args(argv)
    env = make_env(base_gains("tuned-smc"))
    n_samples = int(round(BENCH.seconds / env.unwrapped.dt))
    op = BENCH.scenario.operator
    bounds = []
    for seed in args.seeds:
        shares = [step_bound(env, seed, i, check=not args.no_check) for i in range(len(op.times))]
        b = sum(s["share"] for s in shares) / n_samples
        bounds.append(b)
        print(f"seed {seed}: mean (e / 1 mm)^2 >= {b:.2f}; per step "
              + ", ".join(f"{s['share'] / n_samples:.1f} (gap <= {s['peak_gap_mm']:.0f} mm)" for s in shares))
        print("   |e| at the step under the tuned SMC [mm]: "
              + ", ".join(f"{s['e_at_step_mm']:.3f}" for s in shares)
              + ("" if args.no_check else "; the other commands moved X(t) by at most [mm]: "
                 + ", ".join(f"{s['violation_mm']:.3f}" for s in shares)))
    env.close()
    bound = float(np.mean(bounds))
    print(f"=> on steps-stiff-human every controller's mean reward is <= -{bound:.2f} per step "
          f"(mean over seeds {args.seeds}; tracking term alone)")
    if not args.no_measure:
        res = measured(("smc", "smc-tuned", "bl-smc", "pid", "flagship"), args.seeds)
        print("measured on the same episodes: reward / tracking term per step, and the reward's distance to the "
              "bound")
        for name, (rew, trk) in res.items():
            print(f"  {name:10s} {rew:9.2f} / {trk:9.2f}   {-rew / bound:.2f}x the bound")
        if "smc" in res:
            paper = res["smc"][0]
            verdict = "out of reach" if bound > -paper / 2 else "not excluded by this bound"
            print(f"2x the paper's SMC needs a reward >= {paper / 2:.2f}; no controller can beat -{bound:.2f}: "
                  f"{verdict} (the best any controller could reach is {paper / -bound:.2f}x the paper's SMC)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
