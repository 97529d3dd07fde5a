"""Model uncertainty: the controller's model apart from the plant, plant randomization per episode, the
boundary-layer SMC, and the human force's physical limits.

Expected values come from the definitions: the plant integrates with ``params`` whatever the controller believes;
zero spreads draw nothing (so the episodes are today's, bit for bit); a drawn factor lies within its spread; the
vector environment's copy i equals a single environment seeded ``seed + i``; a sat(S / phi) is S / phi inside the
layer and +-1 outside; a human's switch never adds more damping than ``max_damping``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym.control.smc import switching
from pneutele_gym.params import RANDOMIZED_FIELDS, PlantRandomization, PneumaticParams, SMCGains
from pneutele_gym.physics.loads import env_force
from pneutele_gym.scenarios import ConstantForce, HumanForce, PeriodicMotion, Scenario, pack
from pneutele_gym.scenarios.presets import PRESETS
from tests.envs.test_vector_env import assert_same_as_singles

PRESET_NAMES = sorted(PRESETS)
MODES = ("direct", "residual")
SPREADS = PlantRandomization(mass=0.1, lugre=0.15, viscous=0.15, discharge=0.1, valve_gain=0.1, valve_tau=0.15,
                             dead_volume=0.1, supply_pressure=0.05, temperature=0.03)


def episodes(env, n_episodes, steps, seed, actions_seed=1):
    rng = np.random.default_rng(actions_seed)
    out = []
    for ep in range(n_episodes):
        obs, info = env.reset(seed=seed if ep == 0 else None)
        rows = [np.concatenate([obs, [info["u_smc"], info["x_s"]]])]
        for _ in range(steps):
            a = rng.uniform(-1, 1, 1).astype(np.float32)
            obs, r, _, _, info = env.step(a)
            rows.append(np.concatenate([obs, [r, info["u_smc"], info["x_s"], info["P1"]]]))
        out.append(np.concatenate(rows))
    return np.concatenate(out)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("scenario", PRESET_NAMES)
def test_default_options_reproduce_the_unrandomized_episodes(scenario, mode):
    base = episodes(gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode=mode), 2, 30, seed=3)
    same = gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode=mode, controller_params=PneumaticParams(),
                    plant_randomization=PlantRandomization())
    assert np.array_equal(base, episodes(same, 2, 30, seed=3))


def test_plant_follows_params_whatever_the_controller_believes():
    """Direct mode, the same valve commands: the plant's trajectory is the same, only the SMC's command moves."""
    wrong = PneumaticParams().replace(M=2.5, F_c=45.0, F_s=50.0, K_v=2.0e-4)
    kw = {"scenario": "soft-spring", "action_mode": "direct"}
    envs = [gym.make("PneumaticTeleop-v0", **kw), gym.make("PneumaticTeleop-v0", controller_params=wrong, **kw)]
    infos: list[list[dict]] = [[], []]
    for j, env in enumerate(envs):
        env.reset(seed=0)
        for k in range(200):
            infos[j].append(env.step(np.array([0.3 * math.sin(0.05 * k)], dtype=np.float32))[4])
    for key in ("x_s", "v_s", "P1", "P2", "x_m", "F_ext"):
        assert [i[key] for i in infos[0]] == [i[key] for i in infos[1]]
    du = np.abs(np.array([i["u_smc_raw"] for i in infos[0]]) - np.array([i["u_smc_raw"] for i in infos[1]]))
    assert du.max() > 0.01  # the wrong model commands something else


def test_controller_model_is_what_the_smc_uses():
    """Exact model with the plant set to the controller's parameters: the SMC's command is a function of the
    (ideally sensed) state and the model; the same model in both roles means the same command."""
    other = PneumaticParams().replace(M=2.3)
    a = gym.make("PneumaticTeleop-v0", scenario="free-space", action_mode="direct", params=other)
    b = gym.make("PneumaticTeleop-v0", scenario="free-space", action_mode="direct", params=other,
                 controller_params=other)
    assert np.array_equal(episodes(a, 1, 50, seed=2), episodes(b, 1, 50, seed=2))


def test_randomized_plant_is_drawn_per_episode_within_its_spreads():
    nominal = PneumaticParams()
    env = gym.make("PneumaticTeleop-v0", plant_randomization=SPREADS).unwrapped
    ref = gym.make("PneumaticTeleop-v0").unwrapped
    plants = []
    for ep in range(6):
        env.reset(seed=11 if ep == 0 else None)
        ref.reset(seed=11 if ep == 0 else None)
        plants.append(env.plant_params)
        if ep == 0:  # the scenario's draws come first: the same episode, another plant
            assert np.array_equal(env.realization.packed, ref.realization.packed)
    for p in plants:
        for entry, names in RANDOMIZED_FIELDS.items():
            s = getattr(SPREADS, entry)
            factors = {getattr(p, n) / getattr(nominal, n) for n in names}
            assert max(factors) - min(factors) < 1e-12  # one factor per entry
            assert 1 - s - 1e-12 <= factors.pop() <= 1 + s + 1e-12
    assert len({p.M for p in plants}) == len(plants)  # a new draw each episode
    env.reset(seed=11)
    assert env.plant_params == plants[0]  # seeded


def test_randomized_plant_changes_the_episode_not_the_controller():
    kw = {"scenario": "soft-spring", "action_mode": "direct"}
    a = gym.make("PneumaticTeleop-v0", **kw)
    b = gym.make("PneumaticTeleop-v0", plant_randomization={"mass": 0.3, "lugre": 0.3}, **kw)
    assert b.unwrapped.controller_params == PneumaticParams()
    assert not np.array_equal(episodes(a, 1, 100, seed=4), episodes(b, 1, 100, seed=4))


@pytest.mark.parametrize("mode", MODES)
def test_vector_env_draws_the_same_plants_as_single_envs(mode):
    assert_same_as_singles(3, 40, seed=21, scenario="mixed", action_mode=mode, episode_seconds=0.03,
                           plant_randomization=SPREADS, controller_params=PneumaticParams().replace(B=60.0))


def test_vector_env_plants_equal_single_env_plants():
    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        plant_randomization=SPREADS)
    venv.reset(seed=5)
    for i, plant in enumerate(venv.unwrapped.plant_params):
        single = gym.make("PneumaticTeleop-v0", plant_randomization=SPREADS).unwrapped
        single.reset(seed=5 + i)
        assert single.plant_params == plant


@pytest.mark.parametrize(("bad", "match"), [
    ({"mass": -0.1}, "mass must be >= 0"), ({"lugre": 0.8}, r"lugre spread must be in \[0, 0.5\]"),
    ({"masss": 0.1}, "unknown plant_randomization"),
])
def test_bad_randomization_is_named(bad, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PneumaticTeleop-v0", plant_randomization=bad)


def test_mappings_are_accepted_for_params_gains_and_controller():
    env = gym.make("PneumaticTeleop-v0", params={"M": 2.0}, gains={"K_rb": 1000.0},
                   controller_params={"M": 1.8}).unwrapped
    assert env.params.M == 2.0 and env.gains.K_rb == 1000.0 and env.controller_params.M == 1.8
    with pytest.raises(ValueError, match="gains: unknown field"):
        gym.make("PneumaticTeleop-v0", gains={"Krb": 1.0})


# ---------------------------------------------------------------- boundary-layer SMC

def test_boundary_layer_switching_is_a_saturation():
    g = SMCGains(phi=2.0).as_array()
    assert switching(1.0, g) == 0.5 and switching(-1.5, g) == -0.75
    assert switching(5.0, g) == 1.0 and switching(-40.0, g) == -1.0
    paper = SMCGains().as_array()
    assert switching(1e-4, paper) == math.tanh(1e4 * 1e-4)


def test_boundary_layer_smc_is_a_different_controller():
    a = gym.make("PneumaticTeleop-v0", scenario="soft-spring", action_mode="residual")
    b = gym.make("PneumaticTeleop-v0", scenario="soft-spring", action_mode="residual", gains=SMCGains(phi=1.0))
    assert not np.array_equal(episodes(a, 1, 100, seed=0), episodes(b, 1, 100, seed=0))
    with pytest.raises(ValueError, match="phi must be >= 0"):
        SMCGains(phi=-1.0)


# ---------------------------------------------------------------- the human at the slave

def realize(env, seed=0):
    rng = np.random.default_rng(seed)
    p = PneumaticParams()
    return pack(ConstantForce(0.0).realize(rng, p, 10.0), env.realize(rng, p, 10.0))


def test_assistive_force_follows_the_master_not_the_slave():
    scen = realize(HumanForce(peak=60.0, mode="assistive"), seed=3)
    for t in np.linspace(0.0, 10.0, 41):
        for v_m in (-0.3, -0.02, 0.02, 0.3):
            forces = [env_force(t, 0.1, v_s, scen, v_m) for v_s in (-0.5, 0.0, 0.5)]
            assert forces[0] == forces[1] == forces[2]  # no dependence on the slave's own velocity
            assert forces[0] * v_m >= 0.0 and abs(forces[0]) <= 60.0 + 1e-9  # along the operator's motion


@pytest.mark.parametrize("mode", ["resistive", "assistive"])
@pytest.mark.parametrize("peak", [20.0, 70.0, 90.0])
def test_human_switch_adds_no_more_damping_than_a_human(mode, peak):
    human = HumanForce(peak=peak, mode=mode)
    scen = realize(human, seed=1)
    h = 1e-6
    worst = 0.0
    for t in np.linspace(0.0, 10.0, 201):
        if mode == "resistive":
            slope = -(env_force(t, 0.1, h, scen) - env_force(t, 0.1, -h, scen)) / (2 * h)
        else:
            slope = (env_force(t, 0.1, 0.0, scen, h) - env_force(t, 0.1, 0.0, scen, -h)) / (2 * h)
        assert slope >= 0.0
        worst = max(worst, slope)
    assert worst <= human.max_damping * (1 + 1e-6)  # R(t) <= peak, slope R / v_ref <= peak / v_ref = max_damping
    assert worst > 0.3 * human.max_damping  # and the force is not negligible either


def test_human_v_ref_beyond_a_human_is_refused():
    with pytest.raises(ValueError, match="max_damping"):
        HumanForce(peak=90.0, mode="assistive", v_ref=0.01)
    assert HumanForce(peak=90.0, mode="resistive", v_ref=0.01, max_damping=9000.0).velocity_scale == 0.01


def test_assistive_human_runs_in_the_environment():
    scen = Scenario(PeriodicMotion(0.10, 0.05, 0.25), HumanForce(peak=60.0, mode="assistive"))
    env = gym.make("PneumaticTeleop-v0", scenario=scen, action_mode="direct", episode_seconds=1.0)
    from pneutele_gym.control import SMCPolicy
    from pneutele_gym.envs.rollout import rollout

    err = rollout(env, SMCPolicy("direct"), seed=0).info["e"][1:]  # the 500 steps of the 1 s episode
    assert err.size == 500
    assert np.sqrt(np.mean(np.square(err))) < 2e-3  # the SMC tracks it to within millimetres
