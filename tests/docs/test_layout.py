"""The layouts of pneutele_gym.layout: the index constants, the observation kernel and the docs follow them."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pneutele_gym  # noqa: F401  (registers the environment)
from pneutele_gym import layout
from pneutele_gym.control import smc
from pneutele_gym.envs import ACTION_MODES, PneumaticTeleopEnv, kernel
from pneutele_gym.envs.observation import OBS_FIELDS, OBS_NAMES, obs_offset_scale
from pneutele_gym.estimation import EST
from pneutele_gym.params import PneumaticParams, SMCGains
from pneutele_gym.physics import state
from pneutele_gym.scenarios.presets import PRESETS

ROOT = Path(__file__).resolve().parents[2]


def test_state_indices_follow_the_declaration():
    names = {"x_s": state.X_XS, "v_s": state.X_VS, "P1": state.X_P1, "P2": state.X_P2, "x_v": state.X_XV,
             "z": state.X_Z, "x_m": state.X_XM, "v_m": state.X_VM}
    assert set(names) == set(layout.STATE_NAMES)
    for name, i in names.items():
        assert layout.STATE_NAMES[i] == name
    assert state.NX == len(layout.STATE_NAMES)


def test_signal_indices_follow_the_declaration():
    assert kernel.SIG_NAMES == layout.SIGNAL_NAMES
    assert len(set(kernel.SIG_NAMES)) == kernel.N_SIG
    private = {"_S_XS": "x_s", "_S_VS": "v_s", "_S_AS": "a_s", "_S_P1": "P1", "_S_P2": "P2", "_S_XV": "x_v",
               "_S_Z": "z", "_S_XM": "x_m", "_S_VM": "v_m", "_S_AM": "a_m", "_S_FEXT": "F_ext", "_S_FM": "F_m",
               "_S_FH": "F_h", "_S_FENVM": "F_env_master", "_S_USMC": "u_smc", "_S_URAW": "u_smc_raw", "_S_S": "S",
               "_S_INTE": "int_e", "_S_E": "e", "_S_HITS": "stop_hits", "_S_EDOT": "e_dot", "_S_UPREV": "u_prev"}
    for const, name in private.items():
        assert getattr(kernel, const) == kernel.SIG[name], const
    assert sorted(private.values()) == sorted(kernel.SIG_NAMES)  # every signal has its constant


def test_gains_config_and_estimate_layouts():
    g = SMCGains(delta=11.0, K_rb=22.0, a=33.0, phi=44.0).as_array()
    assert (g[smc.G_DELTA], g[smc.G_K_RB], g[smc.G_A], g[smc.G_PHI]) == (11.0, 22.0, 33.0, 44.0)
    assert len(g) == len(layout.GAINS)
    weights = {"tracking": 1.0, "chattering": 2.0, "transparency": 3.0}
    scales = {"tracking": 4.0, "chattering": 5.0, "transparency": 6.0}
    cfg = kernel.step_config(0.002, "residual", 0.25, weights, scales)
    assert cfg.shape == (len(layout.CONFIG),)
    c = layout.index(layout.CONFIG)
    assert cfg[c["dt"]] == 0.002 and cfg[c["mode"]] == kernel.MODE_RESIDUAL and cfg[c["residual_scale"]] == 0.25
    for key in ("tracking", "chattering", "transparency"):
        assert cfg[c["w_" + key]] == weights[key] and cfg[c["s_" + key]] == scales[key]
    assert tuple(EST) == layout.ESTIMATE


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
