"""Every public constructor, option and function rejects what it cannot use, naming the parameter and range."""

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym.control import SMCPolicy
from pneutele_gym.envs.channel import Channel
from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv
from pneutele_gym.params import PneumaticParams, SMCGains
from pneutele_gym.scenarios import (
    Combined,
    ConstantForce,
    FunctionForce,
    FunctionOperator,
    HumanForce,
    PeriodicMotion,
    Profile,
    RandomMotion,
    Scenario,
    Spring,
    StepSequence,
    make_operator,
    make_scenario,
)
from pneutele_gym.stability.studies.paper_loop import paper_closed_loop


def make(**kw):
    return gym.make("PneumaticTeleop-v0", **kw)


def stepped(action, **kw):
    env = make(scenario="free-space", **kw)
    env.reset(seed=0)
    return env.unwrapped.step(action)


def set_state(state):
    env = make(scenario="free-space")
    env.reset(seed=0)
    env.unwrapped.set_state(state)


def state_with(**entries):
    """A valid state of the free-space env after reset, with some entries replaced."""
    env = make(scenario="free-space")
    env.reset(seed=0)
    state = env.unwrapped.get_state()
    index = {"x_s": 0, "P1": 2, "P2": 3, "u_prev": 9}
    for k, v in entries.items():
        state[index[k]] = v
    return state


def set_time(t):
    env = make(scenario="free-space")
    env.reset(seed=0)
    env.unwrapped.set_time(t)


def vector_reset(seed):
    PneumaticTeleopVectorEnv(num_envs=2, scenario="free-space").reset(seed=seed)


CASES = [
    # parameters
    (lambda: PneumaticParams(M=0.0), ValueError, r"M must be > 0"),
    (lambda: PneumaticParams(A=-1e-3), ValueError, r"A must be > 0"),
    (lambda: PneumaticParams(T=float("nan")), ValueError, r"T must be finite"),
    (lambda: PneumaticParams(P_s=float("inf")), ValueError, r"P_s must be finite"),
    (lambda: PneumaticParams(B="70"), TypeError, r"B must be a real number"),
    (lambda: PneumaticParams(b=1.2), ValueError, r"b .* must be in \(0, 1\)"),
    (lambda: PneumaticParams(gamma=0.9), ValueError, r"gamma .* must be > 1"),
    (lambda: PneumaticParams(P_s=0.5e5), ValueError, r"P_s .* must exceed P_a"),
    (lambda: PneumaticParams(F_s=1.0), ValueError, r"F_s .* must be >= F_c"),
    (lambda: PneumaticParams().replace(mass=1.0), ValueError, r"unknown parameter"),
    (lambda: SMCGains(K_rb=-1.0), ValueError, r"K_rb must be > 0"),
    (lambda: SMCGains(a=float("nan")), ValueError, r"a must be finite"),
    (lambda: SMCGains().replace(gain=1.0), ValueError, r"unknown SMC gain"),
    # profiles, operators, environments, scenarios
    (lambda: Profile(c0=float("nan")), ValueError, r"c0 must be finite"),
    (lambda: Profile(harmonics=np.ones((2, 2))), ValueError, r"harmonics must have shape \(n, 3\)"),
    (lambda: Profile(steps=[[0.0, np.inf]]), ValueError, r"steps must be finite"),
    (lambda: ConstantForce(force=np.inf), ValueError, r"force must be finite"),
    (lambda: PeriodicMotion(frequency=-1.0), ValueError, r"frequency must be > 0"),
    (lambda: PeriodicMotion(grip_stiffness=-1.0), ValueError, r"grip_stiffness must be >= 0"),
    (lambda: PeriodicMotion(amplitude="big"), TypeError, r"amplitude must be a real number"),
    (lambda: RandomMotion(band=(1.0, 0.5)), ValueError, r"band must be \(low, high\) with low < high"),
    (lambda: RandomMotion(n_harmonics=0), ValueError, r"n_harmonics must be an integer in \[1, 100\]"),
    (lambda: RandomMotion(amplitude=0.0), ValueError, r"amplitude must be > 0"),
    (lambda: StepSequence(positions=(0.1,), times=(0.5, 1.0)), ValueError, r"positions and times .* same length"),
    (lambda: StepSequence(positions=(0.1, 0.2), times=(1.0, 0.5)), ValueError, r"times must be increasing"),
    (lambda: StepSequence(positions=(0.1,), times=(-1.0,)), ValueError, r"times\[0\] must be >= 0"),
    (lambda: FunctionOperator(force_fn=3.0), TypeError, r"force_fn must be callable"),
    (lambda: Spring(stiffness=0.0), ValueError, r"stiffness must be > 0"),
    (lambda: Spring(damping=-1.0), ValueError, r"damping must be >= 0"),
    (lambda: Spring(one_sided="yes"), TypeError, r"one_sided must be a bool"),
    (lambda: HumanForce(peak=-70.0), ValueError, r"peak must be > 0"),
    (lambda: HumanForce(mode="shove"), ValueError, r"mode must be one of"),
    (lambda: HumanForce(v_ref=0.0), ValueError, r"v_ref must be > 0"),
    (lambda: FunctionForce(force_fn=None), TypeError, r"force_fn must be callable"),
    (lambda: Combined((Spring(), "spring")), TypeError, r"Combined parts must be SlaveEnvironment"),
    (lambda: Combined((Spring(), Spring())), ValueError, r"at most one Spring"),
    (lambda: Scenario("periodic", Spring()), TypeError, r"operator must be an Operator"),
    (lambda: Scenario(PeriodicMotion(), 1200.0), TypeError, r"environment must be a SlaveEnvironment"),
    (lambda: Scenario(PeriodicMotion(), Spring(), pressure=np.nan), ValueError, r"pressure must be finite"),
    (lambda: make_scenario("lunar"), ValueError, r"unknown scenario 'lunar'; known: \["),
    (lambda: make_scenario(3), TypeError, r"scenario must be a preset name or a Scenario"),
    (lambda: make_operator("psychic"), ValueError, r"unknown operator 'psychic'; known: \["),
    (lambda: make_operator(None), TypeError, r"operator must be a name or an Operator"),
    # environment options
    (lambda: make(action_mode="torque"), ValueError, r"action_mode must be one of \('direct', 'residual'\)"),
    (lambda: make(episode_seconds=-1.0), ValueError, r"episode_seconds must be > 0"),
    (lambda: make(residual_scale=0.0), ValueError, r"residual_scale must be > 0"),
    (lambda: make(reward_weights=[1.0]), TypeError, r"reward_weights must be a dict"),
    (lambda: make(reward_weights={"tracking": np.nan}), ValueError, r"reward_weights\['tracking'\] must be finite"),
    (lambda: make(reward_weights={"effort": 1.0}), ValueError, r"unknown reward weight\(s\) \['effort'\]"),
    (lambda: make(params=[2.0]), TypeError, r"params must be a PneumaticParams"),
    (lambda: make(params={"M": -2.0}), ValueError, r"M must be > 0"),  # a mapping of fields is validated alike
    (lambda: make(gains=(60, 3000, 1e4)), TypeError, r"gains must be an SMCGains"),
    (lambda: make(substeps=2.5), ValueError, r"substeps must be an integer >= 1"),
    (lambda: make(render_mode="rgb_array3d"), ValueError, r"render_mode 'rgb_array3d' is not supported"),
    (lambda: make(scenario=Scenario(PeriodicMotion(start=-0.1), Spring())).reset(seed=0), ValueError,
     r"start position -0.1 m is outside the stroke \[0, 0.5\] m"),
    # environment calls
    (lambda: stepped(np.array([np.nan])), ValueError, r"action must be finite"),
    (lambda: stepped(np.zeros((1, 2))), ValueError, r"action must have shape \(1,\)"),
    (lambda: stepped("left"), TypeError, r"action must be an array of real numbers"),
    (lambda: make().unwrapped.step(np.zeros(1)), RuntimeError, r"call reset\(\) before step\(\)"),
    (lambda: set_state(np.zeros(3)), ValueError, r"state must have shape \(10,\)"),
    (lambda: set_state(np.full(10, np.inf)), ValueError, r"state must be finite"),
    # physical ranges of parameters and gains (docs/model.md)
    (lambda: PneumaticParams(M=1e-6), ValueError, r"M must be in \[0.01, 1000\] kg"),
    (lambda: PneumaticParams(tau=1e-6), ValueError, r"tau must be in \[0.0001, 1\] s"),
    (lambda: PneumaticParams(sigma_0=1e9), ValueError, r"sigma_0 must be in \[1, 1e\+06\] N/m"),
    (lambda: PneumaticParams(k_m=1e9), ValueError, r"k_m must be in"),
    (lambda: PneumaticParams(K_v=0.3), ValueError, r"K_v must be in \[1e-06, 0.002\] m/V"),
    (lambda: PneumaticParams(K_v=1.0), ValueError, r"K_v must be in"),
    (lambda: PneumaticParams(V0=1e-7), ValueError, r"V0 must be in"),
    (lambda: PneumaticParams(subsonic_exponent=1e9), ValueError, r"subsonic_exponent must be in \[0.25, 4\]"),
    (lambda: PneumaticParams(alpha=1.5), ValueError, r"alpha .* must be <= gamma"),
    (lambda: SMCGains(delta=1e300), ValueError, r"delta must be in \[0.01, 10000\] rad/s"),
    # combinations too stiff for the integrator: refused at gym.make naming the parameters
    (lambda: make(params=PneumaticParams(V0=1e-6, K_v=2e-3, w=0.25)), ValueError,
     r"too stiff to simulate: .*chamber .*K_v, w, C, V0"),
    (lambda: make(params=PneumaticParams(F_c=0.01, F_s=0.02)), ValueError, r"too stiff .*bristles .*sigma_0, F_c"),
    (lambda: make(scenario=Scenario(PeriodicMotion(), HumanForce(peak=70.0, mode="resistive", v_ref=0.01,
                                                                   max_damping=7000.0)), substeps=4),
     ValueError, r"substeps = 4 is too few: .*piston damping"),
    # environments, operators, scenarios
    (lambda: HumanForce(peak=1e6, mode="resistive"), ValueError, r"peak must be in \[0, 500\] N"),
    (lambda: HumanForce(band=(1.0,)), ValueError, r"band must be \(low, high\) in Hz, two numbers"),
    (lambda: HumanForce(band=(0.1, 1.0, 5.0)), ValueError, r"band must be \(low, high\) in Hz, two numbers"),
    (lambda: HumanForce(band=(0.1, 100.0)), ValueError, r"band\[1\] must be in \[0, 20\] Hz"),
    (lambda: HumanForce(v_ref=1e-9), ValueError, r"v_ref must be in"),
    (lambda: RandomMotion(n_harmonics=2.7), TypeError, r"n_harmonics must be an integer"),
    (lambda: RandomMotion(band=(0.1,)), ValueError, r"band must be \(low, high\)"),
    (lambda: Spring(stiffness=1e12), ValueError, r"stiffness must be in \[0, 1e\+07\] N/m"),
    (lambda: Spring(contact=-0.1), ValueError, r"contact must be >= 0"),
    (lambda: make(scenario=Scenario(PeriodicMotion(), Spring(contact=0.6))), ValueError,
     r"Spring contact 0.6 m is outside the stroke \[0, 0.5\] m"),
    (lambda: Scenario(PeriodicMotion(), Spring(), start=-5.0), ValueError, r"start must be >= 0"),
    (lambda: Scenario(PeriodicMotion(), Spring(), pressure=-1.0), ValueError, r"pressure must be > 0"),
    (lambda: make(scenario=Scenario(PeriodicMotion(), Spring(), start=5.0)), ValueError,
     r"start position 5.0 m is outside the stroke"),
    (lambda: make(scenario=Scenario(PeriodicMotion(), Spring(), pressure=1e4)), ValueError,
     r"pressure 10000.0 Pa is outside \[P_a, P_s\]"),
    (lambda: Channel(delay_to_slave=100.0), ValueError, r"delay_to_slave must be in \[0, 2\] s"),
    (lambda: Channel(jitter=1e6), ValueError, r"jitter must be in \[0, 2\] s"),
    # environment options beyond their ranges
    (lambda: make(episode_seconds=1e308), ValueError, r"episode_seconds must be in \[0, 100000\] s"),
    (lambda: make(residual_scale=1e308), ValueError, r"residual_scale must be in \[0, 2\]"),
    (lambda: make(reward_weights={"chattering": 1e307}), ValueError,
     r"reward_weights\['chattering'\] must be in \[0, 1e\+06\]"),
    # actions: an array (or list) of shape (1,) of real numbers, nothing else
    (lambda: stepped("0.5"), TypeError, r"action must be an array of real numbers"),
    (lambda: stepped(True), TypeError, r"action must be an array of real numbers"),
    (lambda: stepped(np.array([True])), TypeError, r"action must be an array of real numbers"),
    (lambda: stepped(np.datetime64("2024-01-01")), TypeError, r"action must be an array of real numbers"),
    (lambda: stepped(np.array([0.5 + 0.1j])), TypeError, r"action must be an array of real numbers"),
    (lambda: stepped(np.zeros((1, 1))), ValueError, r"action must have shape \(1,\), got shape \(1, 1\)"),
    (lambda: stepped(np.array(0.5)), ValueError, r"action must have shape \(1,\), got shape \(\)"),
    (lambda: stepped(0.5), ValueError, r"action must have shape \(1,\), got shape \(\)"),
    # reset options, set_state, set_time
    (lambda: make().reset(seed=0, options={"start": 0.1}), ValueError, r"reset takes no options .*\['start'\]"),
    (lambda: make().unwrapped.set_state(np.zeros(10)), RuntimeError, r"call reset\(\) before set_state\(\)"),
    (lambda: set_state(state_with(P1=-1e5)), ValueError, r"state P1 = -100000.0 Pa must be in \(0, 3 P_s\]"),
    (lambda: set_state(state_with(P2=0.0)), ValueError, r"state P2 = 0.0 Pa must be in \(0, 3 P_s\]"),
    (lambda: set_state(state_with(x_s=0.8)), ValueError, r"state x_s = 0.8 m is outside the stroke \[0, 0.5\] m"),
    (lambda: set_state(state_with(u_prev=1000.0)), ValueError, r"state u_prev = 1000.0 V .* must be in \[-5.0, 5.0\]"),
    (lambda: set_time("0.5"), TypeError, r"t must be a real number"),
    (lambda: set_time(True), TypeError, r"t must be a real number"),
    (lambda: set_time(1e308), ValueError, r"t must be a sample time"),
    # vector env seeds
    (lambda: vector_reset(1.5), TypeError, r"seed must be None, an int or a list"),
    (lambda: vector_reset("3"), TypeError, r"seed must be None, an int or a list"),
    (lambda: vector_reset([1.5, 2]), TypeError, r"seed\[0\] must be None or a non-negative int"),
    (lambda: vector_reset([0, "1"]), TypeError, r"seed\[1\] must be None or a non-negative int"),
    # policies and analysis
    (lambda: SMCPolicy().predict(np.full(15, np.nan)), ValueError, r"observation must be finite"),
    (lambda: SMCPolicy("torque"), ValueError, r"action_mode must be 'direct' or 'residual'"),
    (lambda: SMCPolicy().predict(np.zeros(4)), ValueError, r"observation must have shape \(15,\)"),
    (lambda: paper_closed_loop(F_h=np.inf), ValueError, r"F_h must be finite"),
    (lambda: paper_closed_loop(K_ext=0.0), ValueError, r"K_ext must be > 0"),
    (lambda: paper_closed_loop(direction="up"), ValueError, r"direction must be 'spool' or 'command'"),
    (lambda: paper_closed_loop(x0=np.zeros(3)), ValueError, r"x0 must be a finite array of shape \(9,\)"),
    (lambda: paper_closed_loop(tau=0.0), ValueError, r"tau must be > 0"),
    (lambda: paper_closed_loop(Kp=1.0), ValueError, r"unknown override"),
    (lambda: paper_closed_loop().jacobian(np.zeros((9, 1))), ValueError, r"state must have shape \(9,\)"),
    (lambda: paper_closed_loop().simulate(1.0, h=-1e-5), ValueError, r"h must be in \(0, t_final\]"),
    (lambda: paper_closed_loop().simulate(1.0, every=0), ValueError, r"every must be >= 1"),
]


@pytest.mark.parametrize("call,exc,match", CASES, ids=[f"case{i}" for i in range(len(CASES))])
def test_bad_input_is_rejected_with_a_clear_message(call, exc, match):
    with pytest.raises(exc, match=match):
        call()
