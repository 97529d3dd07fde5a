"""The layouts of pneutele_gym.layout: the index constants, the observation kernel and the docs follow them."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401  (registers the environment)
from pneutele_gym import _indices as ix
from pneutele_gym import layout
from pneutele_gym.envs import ACTION_MODES, PneumaticTeleopEnv, kernel
from pneutele_gym.envs.observation import OBS_FIELDS, OBS_NAMES, obs_offset_scale
from pneutele_gym.estimation import EST
from pneutele_gym.params import PARAM_LAYOUT, PneumaticParams, SMCGains
from pneutele_gym.scenarios.presets import PRESETS

ROOT = Path(__file__).resolve().parents[2]


def test_generated_indices_are_what_the_generator_writes():
    """pneutele_gym/_indices.py is regenerated after a change of a layout (python -m pneutele_gym.layout --write)."""
    assert layout.GENERATED == ROOT / "pneutele_gym" / "_indices.py"
    assert layout.GENERATED.read_text(encoding="utf-8") == layout.render(), (
        "pneutele_gym/_indices.py is out of date: run python -m pneutele_gym.layout --write")
    assert layout.main(["--check"]) == 0


def test_every_entry_has_one_constant_and_every_constant_an_entry():
    defined = {n: v for n, v in vars(ix).items() if not n.startswith("_") and type(v) is int}
    assert defined == layout.constants()  # nothing extra in the module, nothing missing
    seen = set()
    for voc in layout.vocabularies().values():
        rule = layout.RULES[voc.rule]
        for i, name in enumerate(voc.names):
            const = voc.prefix + rule(name)
            assert getattr(ix, const) == i, const
            seen.add(const)
        assert getattr(ix, voc.length) == len(voc.names)
        seen.add(voc.length)
    assert seen == set(defined)


def test_the_rules_give_the_documented_names_and_refuse_a_collision():
    # one rule per vocabulary: a physical symbol loses its subscript's underscore, a word is upper-cased, a
    # parameter keeps its field's name (b and B, A and P_a differ by case only)
    assert (ix.X_XS, ix.X_VM, ix.NX) == (layout.STATE_NAMES.index("x_s"), layout.STATE_NAMES.index("v_m"), 8)
    assert ix.SIG_FENVMASTER == layout.SIGNAL_NAMES.index("F_env_master")
    assert ix.SIG_USMCRAW == layout.SIGNAL_NAMES.index("u_smc_raw")
    assert ix.INFO_STOPHITS == layout.INFO_NAMES.index("stop_hits")
    assert ix.C_RESIDUAL_SCALE == layout.CONFIG.index("residual_scale")
    assert ix.P_subsonic_exponent == PARAM_LAYOUT.index("subsonic_exponent")
    assert ix.P_b != ix.P_B and ix.P_A != ix.P_P_a
    clash = {"state": layout.Vocabulary("X_", "NX", "symbol", ("x_s", "xs"), "two names, one constant")}
    with pytest.raises(ValueError, match="X_XS"):
        layout.constants(clash)


def test_parameter_constants_index_the_packed_fields():
    p = PneumaticParams(V0=1.1e-5, b=0.31, B=41.0, P_a=1.01e5, subsonic_exponent=2.5)
    a = p.as_array()
    assert a.shape == (ix.N_PARAMS,) == (len(PARAM_LAYOUT),)
    for f in dataclasses.fields(p):
        assert a[getattr(ix, f"P_{f.name}")] == getattr(p, f.name), f.name


def test_signal_constants_index_what_the_info_row_reports():
    """The kernels write the signals through the SIG_* constants and the info row through INFO_*: after steps, each
    quantity the info dict reports by name is the signal of the same name."""
    env = PneumaticTeleopEnv(scenario="paper-step")
    env.reset(seed=1)
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    sig = env.buffers.sig
    rule = layout.RULES["symbol"]
    shared = [n for n in layout.INFO_NAMES if n in kernel.SIG and not n.startswith("u_")]
    assert len(shared) > 10 and "stop_hits" in shared
    for name in shared:
        assert info[name] == sig[getattr(ix, "SIG_" + rule(name))], name
        assert env.buffers.info[getattr(ix, "INFO_" + rule(name))] == sig[getattr(ix, "SIG_" + rule(name))], name
    assert info["u_smc_raw"] == pytest.approx(env.params.u_max + sig[ix.SIG_USMCRAW], rel=1e-15)
    env.close()


def test_gains_config_and_estimate_layouts():
    g = SMCGains(delta=11.0, K_rb=22.0, a=33.0, phi=44.0).as_array()
    assert (g[ix.G_DELTA], g[ix.G_K_RB], g[ix.G_A], g[ix.G_PHI]) == (11.0, 22.0, 33.0, 44.0)
    assert len(g) == ix.N_GAINS
    weights = {"tracking": 1.0, "chattering": 2.0, "transparency": 3.0}
    scales = {"tracking": 4.0, "chattering": 5.0, "transparency": 6.0}
    cfg = kernel.step_config(0.002, "residual", 0.25, weights, scales)
    assert cfg.shape == (ix.N_CFG,)
    assert cfg[ix.C_DT] == 0.002 and cfg[ix.C_MODE] == kernel.MODE_RESIDUAL and cfg[ix.C_RESIDUAL_SCALE] == 0.25
    assert (cfg[ix.C_W_TRACKING], cfg[ix.C_W_CHATTERING], cfg[ix.C_W_TRANSPARENCY]) == (1.0, 2.0, 3.0)
    assert (cfg[ix.C_S_TRACKING], cfg[ix.C_S_CHATTERING], cfg[ix.C_S_TRANSPARENCY]) == (4.0, 5.0, 6.0)
    assert tuple(EST) == layout.ESTIMATE and EST["dF_ext"] == ix.EST_DFEXT


def _physical(info: dict, p: PneumaticParams) -> dict[str, float]:
    """Each observed quantity from the info dict, by name (SI units, commands about the neutral)."""
    vals = {n: info[n] for n in ("e", "x_m", "v_m", "a_m", "x_s", "v_s", "P1", "P2", "x_v", "F_ext", "S", "int_e")}
    vals["e_dot"] = info["v_s"] - info["v_m"]
    vals["u_smc"] = info["u_smc"] - p.u_max
    vals["u_prev"] = info["u_applied"] - p.u_max
    return vals


@pytest.mark.parametrize("action_mode", ACTION_MODES)
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_observation_is_the_declared_scaling_of_the_named_quantities(preset, action_mode):
    """obs[j] = (value of OBS_NAMES[j] - offset) / scale, the value read from info by name, after reset and steps."""
    env = gym.make("PneumaticTeleop-v0", scenario=preset, action_mode=action_mode, episode_seconds=0.1)
    p = env.unwrapped.controller_params
    off, sc = obs_offset_scale(p)
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        vals = _physical(info, p)
        assert set(vals) == set(OBS_NAMES)
        expected = np.array([(vals[n] - off[j]) / sc[j] for j, n in enumerate(OBS_NAMES)], dtype=np.float32)
        # the info row holds commands in 0-10 V (one rounding away from the kernel's values about the neutral)
        np.testing.assert_allclose(obs, expected, rtol=1e-6, atol=1e-6)
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
    env.close()


def _table_rows(text: str) -> list[list[str]]:
    """Rows ``| idx | name | unit | ... | bound |`` of the observation table in ``text`` (cells stripped)."""
    rows = []
    for line in text.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"\d+", cells[0]) and cells[1] in OBS_NAMES:
            rows.append(cells)
    return rows


def _bound(cell: str) -> float:
    return float(cell.split()[0])


@pytest.mark.parametrize("where", ["docstring", "docs/environment.md"])
def test_observation_tables_equal_the_declaration(where):
    text = (PneumaticTeleopEnv.__doc__ or "") if where == "docstring" else (ROOT / where).read_text()
    rows = _table_rows(text)
    assert len(rows) == len(OBS_FIELDS), f"{where}: {len(rows)} observation rows, the layout has {len(OBS_FIELDS)}"
    for j, (row, (name, unit, _, bound)) in enumerate(zip(rows, OBS_FIELDS, strict=True)):
        assert int(row[0]) == j and row[1] == name and row[2] == unit, (where, row)
        assert _bound(row[-1]) == bound, (where, row)
    if where == "docstring":
        assert f"(-bound, bound, ({len(OBS_FIELDS)},), float32)" in text


def test_no_function_of_envs_takes_more_than_8_positional_parameters():
    """The kernels take named records (StepModel, CopyBuffers, Drive), not long lists of same-typed arrays."""
    import ast

    long = []
    for path in sorted((ROOT / "pneutele_gym" / "envs").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                args = node.args.posonlyargs + node.args.args
                n = len(args) - (1 if args and args[0].arg in ("self", "cls") else 0)
                if n > 8:
                    long.append(f"{path.name}:{node.name} ({n})")
    assert not long, long


def test_loop_state_and_observation_scaling_are_declared_for_every_entry():
    assert tuple(n for n, _ in layout.LOOP_STATE) == layout.STATE_NAMES + ("int_e", "u_prev")
    env = PneumaticTeleopEnv(scenario="paper-step")
    env.reset(seed=0)
    assert env.get_state().shape == env.state_scales().shape == (len(layout.LOOP_STATE),)
    assert set(layout.OBSERVATION_SCALING) == set(OBS_NAMES)
    p = PneumaticParams()
    off, sc = obs_offset_scale(p)
    assert np.all(sc > 0.0)
    # the half-stroke entries map the stroke [0, L] onto [-1, 1], the commands [-u_max, u_max] likewise
    for name in ("x_s", "x_m"):
        j = OBS_NAMES.index(name)
        assert ((0.0 - off[j]) / sc[j], (p.L - off[j]) / sc[j]) == (-1.0, 1.0)
    for name in ("u_smc", "u_prev"):
        j = OBS_NAMES.index(name)
        assert (-p.u_max - off[j]) / sc[j] == -1.0 and (p.u_max - off[j]) / sc[j] == 1.0
