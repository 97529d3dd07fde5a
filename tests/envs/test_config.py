"""TeleopConfig: the environment's options as one frozen, validated record, and every env made from it.

The reference for every "same env" check is the keyword path ``gym.make(ID, **kwargs)``: the config path must give
the same observations, rewards and infos bit for bit (``np.array_equal``), since both build the same records for
the same compiled step.
"""

from __future__ import annotations

import ast
import dataclasses
import pickle
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401  (registers the environment)
from pneutele_gym.envs import PneumaticTeleopEnv, TeleopConfig
from pneutele_gym.envs.channel import Channel
from pneutele_gym.envs.config import RewardWeights
from pneutele_gym.envs.realism import RealisticLoop
from pneutele_gym.envs.sb3_vec import SB3VecEnv
from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv
from pneutele_gym.estimation import EstimatorSettings, SensorModel
from pneutele_gym.params import PlantRandomization, PneumaticParams, SMCGains
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS
from pneutele_gym.scenarios import PRESETS, PeriodicMotion, Scenario, Spring

ID = "PneumaticTeleop-v0"
ROOT = Path(__file__).resolve().parents[2]
FIELDS = [f.name for f in dataclasses.fields(TeleopConfig)]

#: One bad value per field, and what its message must contain (the field's name).
BAD = {
    "scenario": ("moon-landing", ValueError, r"unknown scenario"),
    "operator": ("telepathy", ValueError, r"unknown operator"),
    "episode_seconds": (0.001, ValueError, r"episode_seconds must be at least one control period"),
    "action_mode": ("torque", ValueError, r"action_mode must be one of"),
    "residual_scale": (2.5, ValueError, r"residual_scale must be in \[0, 2\]"),
    "reward_weights": ({"tracking": -1.0}, ValueError, r"reward_weights\['tracking'\] must be >= 0"),
    "params": ("table-1", TypeError, r"params must be a PneumaticParams"),
    "gains": ({"Krb": 1.0}, ValueError, r"gains: unknown field"),
    "controller_params": (3, TypeError, r"controller_params must be a PneumaticParams"),
    "plant_randomization": ({"masss": 0.1}, ValueError, r"unknown plant_randomization"),
    "substeps": (0, ValueError, r"substeps must be an integer >= 1"),
    "render_mode": ("vr", ValueError, r"render_mode 'vr' is not supported"),
    "sensors": ("noisy", TypeError, r"sensors must be a SensorModel"),
    "estimator": ("fast", TypeError, r"estimator must be an EstimatorSettings"),
    "channel": ("slow", TypeError, r"channel must be a Channel"),
    "observation": ("maybe", ValueError, r"observation must be one of"),
}


# ------------------------------------------------------------------------------------------ validation
def test_every_field_has_a_bad_value_case():
    assert list(BAD) == FIELDS


@pytest.mark.parametrize("name", FIELDS)
def test_a_bad_value_is_refused_naming_the_field(name):
    value, exc, match = BAD[name]
    with pytest.raises(exc, match=match):
        TeleopConfig(**{name: value})
    # the keyword path and replace refuse it the same way
    with pytest.raises(exc, match=match):
        TeleopConfig.from_kwargs(**{name: value})
    with pytest.raises(exc, match=match):
        TeleopConfig().replace(**{name: value})


def test_fields_are_checked_together():
    # Table 1's LuGre bristles need 2 substeps per 2 ms (docs/environment.md): 1 is too few, and the message names
    # the rate that decides
    with pytest.raises(ValueError, match=r"substeps = 1 is too few: .*bristles"):
        TeleopConfig(scenario="paper-step", substeps=1)
    with pytest.raises(ValueError, match=r"Spring contact 0.6 m is outside the stroke \[0, 0.4\] m"):
        TeleopConfig(scenario=Scenario(PeriodicMotion(), Spring(contact=0.6)), params=PneumaticParams(L=0.4))
    with pytest.raises(ValueError, match="estimator settings need sensors"):
        TeleopConfig(estimator=EstimatorSettings())
    # T = 500 K drawn 50 % high is 750 K, beyond the 600 K the plant's parameters admit
    with pytest.raises(ValueError, match=r"plant_randomization\.temperature = 0.5 can draw T x 1.5"):
        TeleopConfig(plant_randomization={"temperature": 0.5}, params=PneumaticParams(T=500.0))


def test_replace_validates_again_and_leaves_the_original():
    cfg = TeleopConfig(scenario="soft-spring")
    with pytest.raises(ValueError, match="action_mode"):
        cfg.replace(action_mode="torque")
    new = cfg.replace(action_mode="direct", substeps=12)
    assert (new.action_mode, new.resolved_substeps, new.scenario) == ("direct", 12, "soft-spring")
    assert cfg.action_mode == "residual" and cfg.resolved_substeps == DEFAULT_SUBSTEPS
    assert new.replace(substeps=None).resolved_substeps == cfg.auto_substeps == DEFAULT_SUBSTEPS


def test_unknown_and_renamed_keywords_are_type_errors():
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['speed'\]"):
        TeleopConfig.from_kwargs(speed=1.0)
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['speed'\]"):
        TeleopConfig().replace(speed=1.0)
    with pytest.raises(TypeError, match="now called observation="):
        TeleopConfig.from_kwargs(observe="estimated")
    with pytest.raises(TypeError, match="config must be a TeleopConfig"):
        PneumaticTeleopEnv("soft-spring")  # type: ignore[arg-type]


def test_mappings_and_none_become_the_records():
    cfg = TeleopConfig.from_kwargs(params={"M": 2.0}, gains=None, reward_weights={"chattering": 0.5},
                                   plant_randomization={"mass": 0.1}, channel=None)
    assert cfg.params == PneumaticParams(M=2.0) and cfg.gains == SMCGains()
    assert cfg.reward_weights == RewardWeights(chattering=0.5)
    assert cfg.plant_randomization == PlantRandomization(mass=0.1) and cfg.channel == Channel()
    assert cfg == TeleopConfig(params=PneumaticParams(M=2.0), reward_weights=RewardWeights(chattering=0.5),
                               plant_randomization=PlantRandomization(mass=0.1))
    assert cfg.model_params is cfg.params  # no controller_params: the SMC's model is the plant
    assert TeleopConfig.from_kwargs(**cfg.to_kwargs()) == cfg


def test_frozen_hashable_and_readable():
    cfg = TeleopConfig(scenario="soft-spring", action_mode="direct")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.action_mode = "residual"  # type: ignore[misc]
    same = TeleopConfig.from_kwargs(action_mode="direct", scenario="soft-spring")
    assert same == cfg and hash(same) == hash(cfg) and len({cfg, same, TeleopConfig()}) == 2
    for name in PRESETS:  # every preset, as a name or as its object, makes a hashable config
        hash(TeleopConfig(scenario=name))
        hash(TeleopConfig(scenario=PRESETS[name]))
    assert repr(TeleopConfig()) == "TeleopConfig()"
    assert repr(cfg) == "TeleopConfig(scenario='soft-spring', action_mode='direct')"
    assert eval(repr(cfg), {"TeleopConfig": TeleopConfig}) == cfg
    assert pickle.loads(pickle.dumps(cfg)) == cfg


# ------------------------------------------------------------------------------------------ same envs
def episode(env: gym.Env, seed: int) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Observations, rewards and infos of one whole episode under seeded random actions."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    truncated = False
    while not truncated:
        obs, reward, _, truncated, info = env.step(rng.uniform(-1.0, 1.0, (1,)).astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
    return np.array(observations), np.array(rewards), infos


@pytest.mark.parametrize("mode", ["direct", "residual"])
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_kwargs_path_and_config_path_make_the_same_env(preset, mode):
    kwargs = dict(scenario=preset, action_mode=mode, episode_seconds=1.0)
    a = gym.make(ID, **kwargs)
    b = gym.make(ID, config=TeleopConfig(**kwargs))
    ref = episode(a, 3)
    assert a.unwrapped.config == b.unwrapped.config == TeleopConfig.from_kwargs(**kwargs)
    for env in (b, gym.make(ID, config=a.unwrapped.config)):  # env.config makes the env again
        got = episode(env, 3)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
        assert got[2] == ref[2]
    assert len(ref[1]) == 500


def test_keywords_besides_a_config_replace_its_fields():
    cfg = TeleopConfig(scenario="soft-spring", episode_seconds=0.1)
    env = gym.make(ID, config=cfg, render_mode="rgb_array", substeps=6).unwrapped
    assert env.config == cfg.replace(render_mode="rgb_array", substeps=6)
    assert (env.render_mode, env.substeps, env.max_steps) == ("rgb_array", 6, 50)


def test_vector_env_and_sb3_adapter_from_a_config_equal_the_kwargs_path():
    kwargs = dict(scenario="mixed", action_mode="direct", episode_seconds=0.05,
                  plant_randomization={"mass": 0.1})
    cfg = TeleopConfig.from_kwargs(**kwargs)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (60, 3, 1))
    runs = []
    for venv in (PneumaticTeleopVectorEnv(3, **kwargs), PneumaticTeleopVectorEnv(3, config=cfg),
                 gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point", config=cfg)):
        assert venv.unwrapped.config == cfg
        obs, _ = venv.reset(seed=7)
        steps = [obs] + [venv.step(a)[0] for a in actions]  # 25 steps per episode: two autoresets
        runs.append(np.array(steps))
    np.testing.assert_array_equal(runs[1], runs[0])
    np.testing.assert_array_equal(runs[2], runs[0])
    sb3 = []
    for venv in (SB3VecEnv(num_envs=3, **kwargs), SB3VecEnv(num_envs=3, config=cfg)):
        venv.seed(7)
        out = [venv.reset()]
        for a in actions:
            venv.step_async(a)
            out.append(venv.step_wait()[0])
        sb3.append(np.array(out))
    np.testing.assert_array_equal(sb3[1], sb3[0])
    with pytest.raises(ValueError, match="not both"):
        SB3VecEnv(PneumaticTeleopVectorEnv(1), config=cfg)
    with pytest.raises(ValueError, match="does not render"):
        PneumaticTeleopVectorEnv(2, config=cfg.replace(render_mode="rgb_array"))
    # a pickled vector env is rebuilt from its config
    back = pickle.loads(pickle.dumps(PneumaticTeleopVectorEnv(2, config=cfg)))
    assert back.config == cfg


def test_realistic_loop_from_a_config_or_its_keywords():
    cfg = TeleopConfig(scenario="soft-spring", channel=Channel(delay_to_slave=0.004))
    env = PneumaticTeleopEnv(config=cfg)
    assert env.realism is not None and env.realism.channel == cfg.channel
    loop = RealisticLoop(env, None, None, Channel(delay_to_slave=0.004), "true")
    assert loop.channel == env.realism.channel and loop.to_slave.n == env.realism.to_slave.n
    with pytest.raises(ValueError, match="not both"):
        RealisticLoop(env, channel=Channel(), config=cfg)
    with pytest.raises(TypeError, match="sensors must be a SensorModel"):
        RealisticLoop(env, "noisy")  # type: ignore[arg-type]
    assert PneumaticTeleopEnv(config=cfg.replace(channel=None)).realism is None


# ------------------------------------------------------------------------------------------ with_config
def _steps(env: PneumaticTeleopEnv, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([env.step(rng.uniform(-1.0, 1.0, (1,)))[0] for _ in range(n)])


@pytest.mark.parametrize("extra", [{}, {"channel": Channel(delay_to_slave=0.004, delay_to_master=0.002)},
                                   {"sensors": SensorModel()}])
def test_with_config_continues_the_episode(extra):
    """A copy made mid-episode at the same count steps on exactly as the original (the same plant, loop state,
    channel contents, filter and generator state); the original is not changed."""
    env = PneumaticTeleopEnv(scenario="mixed", plant_randomization={"mass": 0.1}, **extra)
    env.reset(seed=4)
    _steps(env, 40, 0)
    copy = env.with_config(substeps=env.substeps)
    assert copy is not env and copy.time == env.time and copy.config == env.config.replace(substeps=env.substeps)
    np.testing.assert_array_equal(copy.observe(), env.observe())
    np.testing.assert_array_equal(_steps(copy, 60, 1), _steps(env, 60, 1))


def test_with_config_at_another_count_is_the_env_made_at_that_count():
    fine = PneumaticTeleopEnv(scenario="paper-step", substeps=12)
    coarse = PneumaticTeleopEnv(scenario="paper-step")
    fine.reset(seed=2)
    coarse.reset(seed=2)
    rebuilt = coarse.with_config(substeps=12)
    assert (rebuilt.substeps, coarse.substeps, rebuilt.model.n_sub) == (12, DEFAULT_SUBSTEPS, 12)
    np.testing.assert_array_equal(_steps(rebuilt, 50, 5), _steps(fine, 50, 5))
    np.testing.assert_array_equal(rebuilt.get_state(), fine.get_state())


def test_with_config_before_reset_is_a_new_env_and_after_reset_keeps_the_episode_or_refuses():
    env = PneumaticTeleopEnv(scenario="soft-spring")
    other = env.with_config(scenario="paper-step", action_mode="direct")
    assert other.config == TeleopConfig(scenario="paper-step", action_mode="direct")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"keeps the present episode, which \['params'\] would change"):
        env.with_config(params=PneumaticParams(M=2.0))
    with pytest.raises(ValueError, match="action_mode"):
        env.with_config(action_mode="torque")


# ------------------------------------------------------------------------------------------ docs and imports
def test_docs_configuration_table_lists_the_fields():
    text = (ROOT / "docs" / "environment.md").read_text()
    section = text.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    names = [m.group(1) for m in re.finditer(r"^\| `(\w+)` \|", section, flags=re.M)]
    assert names == FIELDS


def test_no_import_cycle_between_modules_of_envs_even_for_type_checking():
    """Every import between modules of envs/ counts here (also those under TYPE_CHECKING and inside functions)."""
    pkg = ROOT / "pneutele_gym" / "envs"
    mods = {p.stem for p in pkg.glob("*.py")} - {"__init__"}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m in mods:
        for node in ast.walk(ast.parse((pkg / f"{m}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pneutele_gym.envs."):
                graph[m].add(node.module.rsplit(".", 1)[1])
    assert "realism" in graph["teleop_env"] and "config" in graph["realism"]  # the finder reads the imports

    def reaches(a: str, b: str, seen: set[str]) -> bool:
        return any(n == b or (n not in seen and reaches(n, b, seen | {n})) for n in graph.get(a, ()))

    cycles = sorted(m for m in mods if reaches(m, m, set()))
    assert not cycles, f"modules of envs/ on an import cycle: {cycles}"
