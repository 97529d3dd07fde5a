"""Open-loop replays of the previous release's episodes (tests/data/replay_d9aeedc.npz).

The file holds, for every preset, the plant parameters, the packed scenario, the initial state, the valve commands
of a 1 s SMC episode and the states at every 5th sample, all from the release at commit d9aeedc (15 RK4 substeps,
sin and cos at every stage, no split at the spool's crossing), written by that release's ``simulate_commands``.
This release integrates the same equations differently, so it cannot repeat those states bit for bit; it must
repeat them within what both integrators promise. Each meets the convergence study's criterion against the same
fine reference (positions within 1e-6 m, pressures within 10 Pa, docs/numerics.md), so by the triangle
inequality the two differ by at most 2e-6 m (4e-6 of the 0.5 m stroke) and 20 Pa (4e-5 of the 5 bar supply).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pneutele_gym._indices import X_P1, X_P2, X_XM, X_XS
from pneutele_gym.params import PneumaticParams
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, simulate_commands
from pneutele_gym.scenarios.presets import PRESETS

DATA = Path(__file__).resolve().parents[1] / "data" / "replay_d9aeedc.npz"
POS_TOL = 2 * 1e-6  # m: the criterion's 1e-6 m for each of the two releases
PRES_TOL = 2 * 10.0  # Pa: the criterion's 10 Pa for each


@pytest.fixture(scope="module")
def recorded():
    with np.load(DATA, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_previous_release_replayed_open_loop_within_both_integrators_error(recorded, name):
    key = name.replace("-", "_")
    packed, scen, x0, u, old = (recorded[f"{key}__{f}"] for f in ("par", "scen", "x0", "u", "states"))
    # the recorded array is that release's layout: the fields, then gamma_bar and sqrt_T. This release derives more
    # entries, so the plant is rebuilt from the fields and packed anew (its first entries equal the recorded ones)
    names = [f.name for f in dataclasses.fields(PneumaticParams)]
    par = PneumaticParams(**{n: float(v) for n, v in zip(names, packed, strict=False)}).as_array()
    assert np.array_equal(par[:len(packed)], packed)
    new = simulate_commands(x0, u, par, scen, 0.002, DEFAULT_SUBSTEPS, True)[::5]
    assert new.shape == old.shape
    pos = np.max(np.abs(new[:, [X_XS, X_XM]] - old[:, [X_XS, X_XM]]))
    prs = np.max(np.abs(new[:, [X_P1, X_P2]] - old[:, [X_P1, X_P2]]))
    assert pos <= POS_TOL and prs <= PRES_TOL, (pos, prs)
