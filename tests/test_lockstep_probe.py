"""scripts/lockstep_probe.py: its lockstep re-implementation of the plant's right-hand side equals the package's
scalar ``plant_rhs_branch`` bit for bit, on env states and on every branch of the orifice law, the stops and the
contact; and its piece statistics are the block arithmetic they claim to be."""

from __future__ import annotations

import importlib.util
import pathlib
import sys

import numpy as np
import pytest

from pneutele_gym.params import P_A, P_L, P_V0, P_alpha_gamma_A, P_b, P_b_m, P_inv_m_m, P_k_m, P_P_a, P_P_s
from pneutele_gym.physics.loads import S_FM_HELD, S_FM_VALUE, S_ONE_SIDED, S_X_C
from pneutele_gym.physics.state import X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, X_XV, X_Z

# compiling the probe's variants takes a minute or more on a fresh machine: outside the default run (make test runs it)
pytestmark = pytest.mark.heavy

_PATH = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "lockstep_probe.py"


@pytest.fixture(scope="module")
def probe_mod():
    spec = importlib.util.spec_from_file_location("lockstep_probe", _PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["lockstep_probe"] = mod  # numba's cache finds the module of a cached function by its name
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def env_inputs(probe_mod):
    return probe_mod.collect_inputs(16, 40, 8, seed=3)


def _edge_cases(inp):
    """The env's inputs with copies moved onto the law's branch points: a chamber at supply or exhaust pressure
    (zero flux), above supply (reversed flow), exactly at the choked/subsonic boundary p_down = b p_up, the spool at
    zero on either branch, the piston on either stop pushed into it or at rest, contact on and off, R(t) zero and
    not, a held rendered force."""
    inp = {k: v.copy() for k, v in inp.items()}
    X, ROWS, FWD, PAR, SCEN = inp["X"], inp["ROWS"], inp["FWD"], inp["PAR"], inp["SCEN"]
    ps, pa, b, length = PAR[0, P_P_s], PAR[0, P_P_a], PAR[0, P_b], PAR[0, P_L]
    r = 0  # round 0: one edge case per copy
    X[r, 0, X_P1] = ps  # forward: supply -> chamber 1 at equal pressures
    X[r, 1, X_P2] = pa  # forward: chamber 2 -> atmosphere at equal pressures
    X[r, 2, X_P1] = 1.2 * ps  # chamber 1 above supply: the flow reverses
    X[r, 3, X_P1] = b * ps  # choked/subsonic boundary, p_down = b p_up exactly (b p_up rounded as the law does)
    X[r, 4, X_P1] = np.nextafter(ps, 0.0)  # one unit in the last place below supply: subsonic, tiny flux
    X[r, 5, X_XV] = 0.0
    FWD[r, 5] = True
    X[r, 6, X_XV] = 0.0
    FWD[r, 6] = False
    FWD[r, 0:5] = True  # the flows above: supply -> chamber 1, chamber 2 -> atmosphere
    # on the lower and the upper stop, pushed into it by the pressures alone (no contact, no external or user
    # force, bristles relaxed)
    X[r, 7, [X_XS, X_VS, X_P1, X_P2, X_Z]] = [0.0, 0.0, pa, ps, 0.0]
    X[r, 8, [X_XS, X_VS, X_P1, X_P2, X_Z]] = [length, 0.0, ps, pa, 0.0]
    for i, xc in ((7, 0.5 * length), (8, length)):
        SCEN[i, S_ONE_SIDED] = 1.0
        SCEN[i, S_X_C] = xc
        ROWS[r, i, 1:3] = 0.0  # H(t) = R(t) = 0
        ROWS[r, i, 4] = 0.0  # no user force at the slave
    X[r, 9, [X_XS, X_VS]] = [0.0, 0.0]  # on the lower stop at rest, force either way
    X[r, 10, X_VS] = 0.0  # at rest: |v| = 0 in LuGre
    SCEN[11, S_ONE_SIDED] = 1.0
    X[r, 11, X_XS] = SCEN[11, S_X_C]  # exactly at the contact point (not in contact: x_s > x_c is false)
    X[r, 12, X_XS] = np.nextafter(SCEN[12, S_X_C], np.inf) if SCEN[12, S_ONE_SIDED] else X[r, 12, X_XS]
    ROWS[:, 13, 2] = 0.0  # R(t) = 0: no tanh
    ROWS[:, 14, 2] = 3.0  # R(t) != 0
    X[:, 14, X_VM] = -0.05
    SCEN[15, S_FM_HELD] = 1.0
    SCEN[15, S_FM_VALUE] = -7.25
    return inp


def _check_all(mod, inp):
    probe = mod.Probe(inp)
    assert np.all(probe.inp["FWD"] == inp["FWD"])
    bits = mod.check_bits(probe)
    ref_dx, ref_f = probe.results("scalar")
    assert np.all(np.isfinite(ref_dx)) and np.any(ref_dx != 0.0)
    return bits


def test_lockstep_equals_scalar_bit_for_bit_on_env_states(probe_mod, env_inputs):
    bits = _check_all(probe_mod, env_inputs)
    assert set(bits) == set(probe_mod.SCALAR) - {"scalar"} | set(probe_mod.CHAINED) | set(probe_mod.LOCKSTEP)
    assert all(bits.values()), bits


def test_lockstep_equals_scalar_bit_for_bit_on_branch_points(probe_mod, env_inputs):
    inp = _edge_cases(env_inputs)
    bits = _check_all(probe_mod, inp)
    assert all(bits.values()), bits
    # the edge cases reach the branches they were built for
    probe = probe_mod.Probe(inp)
    probe.run("scalar", 1)
    dx, f = probe.results("scalar")
    assert dx[0, 7, X_VS] == 0.0 and dx[0, 8, X_VS] == 0.0  # the stops carry the force
    par, x = inp["PAR"][15], inp["X"][0, 15]
    # the rendered force is the held value, not K_fs F_ext (eq. 1 with F_m held)
    f_m = inp["SCEN"][15, S_FM_VALUE]
    assert dx[0, 15, X_VM] == pytest.approx((f[0, 15, 1] + f_m - par[P_b_m] * x[X_VM] - par[P_k_m] * x[X_XM])
                                            * par[P_inv_m_m], rel=1e-12)
    assert dx[0, 0, X_P1] == pytest.approx(-inp["PAR"][0, P_alpha_gamma_A] * inp["X"][0, 0, X_VS]
                                           * inp["X"][0, 0, X_P1] / (inp["PAR"][0, P_V0]
                                                                     + inp["PAR"][0, P_A]
                                                                     * inp["X"][0, 0, X_XS]), rel=1e-12, abs=1e-9)


def test_piece_stats_block_arithmetic(probe_mod):
    # two periods of 8 copies; a 0 (a reset step, nothing integrated) leaves its block out
    counts = np.array([[3, 3, 3, 5, 3, 4, 3, 3],
                       [3, 6, 3, 3, 0, 3, 3, 3]], dtype=float)
    st = probe_mod.piece_stats(counts, (4,))
    valid = counts[counts > 0]
    assert st["mean"] == pytest.approx(valid.mean())
    assert st["periods"] == 15
    assert st["hist"] == {3: pytest.approx(12 / 15), 4: pytest.approx(1 / 15), 5: pytest.approx(1 / 15),
                          6: pytest.approx(1 / 15)}
    # blocks kept: (3,3,3,5) max 5, (3,4,3,3) max 4, (3,6,3,3) max 6; their mean count 42/12
    assert st["worst/mean 4"] == pytest.approx((5 + 4 + 6) / 3 / (42 / 12))
