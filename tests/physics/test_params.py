"""Table 1 in SI units, immutability, validation."""

import dataclasses
import math

import pytest

from pneutele_gym.params import PneumaticParams, SMCGains


def test_table1_in_si_units():
    p = PneumaticParams()
    # Table 1 values converted: 10.6 cm^2, 0.25 mm/V, 4.2 ms, 22.6 mm^2/mm
    assert p.A == pytest.approx(10.6e-4)
    assert p.K_v == pytest.approx(0.25e-3)
    assert p.tau == pytest.approx(4.2e-3)
    assert p.w == pytest.approx(22.6e-3)
    assert (p.V0, p.L, p.M, p.C, p.b) == (1.64e-4, 0.5, 1.91, 0.7, 0.2)
    assert (p.alpha, p.gamma, p.R, p.T, p.P_a, p.P_s) == (1.2, 1.4, 287.0, 300.0, 1e5, 5e5)
    assert (p.B, p.F_c, p.F_s, p.v_sv, p.sigma_0, p.sigma_1) == (70.0, 32.9, 38.5, 0.02, 4500.0, 93.13)
    assert (p.m_m, p.b_m, p.k_m) == (0.4, 5.0, 1000.0)
    g = SMCGains()
    assert (g.delta, g.K_rb, g.a) == (60.0, 3000.0, 1e4)


def test_gamma_bar_definition():
    p = PneumaticParams()
    expected = math.sqrt(1.4 / 287.0 * (2.0 / 2.4) ** (2.4 / 0.4))
    assert p.gamma_bar == pytest.approx(expected, rel=1e-15)


def test_immutable_and_copy_with_changes():
    p = PneumaticParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.M = 3.0  # type: ignore[misc]
    q = p.replace(M=3.0)
    assert q.M == 3.0 and p.M == 1.91


@pytest.mark.parametrize("name,value", [("M", 0.0), ("M", -1.0), ("V0", float("nan")), ("P_s", float("inf")),
                                        ("tau", -4e-3)])
def test_bad_parameters_rejected_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        PneumaticParams().replace(**{name: value})


def test_inconsistent_parameters_rejected():
    with pytest.raises(ValueError, match="P_s"):
        PneumaticParams(P_s=0.9e5)
    with pytest.raises(ValueError, match="F_s"):
        PneumaticParams(F_s=10.0)
    with pytest.raises(ValueError, match="b"):
        PneumaticParams(b=1.5)
    with pytest.raises(ValueError, match="unknown"):
        PneumaticParams().replace(mass=2.0)
    with pytest.raises(TypeError, match="M"):
        PneumaticParams(M="heavy")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="delta"):
        SMCGains(delta=0.0)


def test_derived_entries_of_the_array_follow_the_fields():
    # the packed array's derived constants are recomputed from the object it packs (a modified copy included)
    from pneutele_gym import _indices as ix

    for p in [PneumaticParams(), PneumaticParams().replace(M=3.0, m_m=0.7, tau=1e-2, v_sv=0.05, C=0.5, b=0.3, T=350.0,
                                                             gamma=1.3, alpha=1.1, A=2e-3, R=300.0)]:
        a = p.as_array()
        assert a.shape == (ix.N_PARAMS,)
        gbar = math.sqrt(p.gamma / p.R * (2.0 / (p.gamma + 1.0)) ** ((p.gamma + 1.0) / (p.gamma - 1.0)))
        assert a[ix.P_gamma_bar] == pytest.approx(gbar, rel=1e-15)
        assert a[ix.P_sqrt_T] == pytest.approx(math.sqrt(p.T), rel=1e-15)
        assert a[ix.P_choked_gain] == pytest.approx(p.C * gbar / math.sqrt(p.T), rel=1e-15)
        assert a[ix.P_subsonic_gain] == pytest.approx(p.C * gbar / math.sqrt(p.T) / (1.0 - p.b), rel=1e-15)
        assert a[ix.P_gamma_RT] == pytest.approx(p.gamma * p.R * p.T, rel=1e-15)
        assert a[ix.P_alpha_gamma_A] == pytest.approx(p.alpha * p.gamma * p.A, rel=1e-15)
        assert a[ix.P_inv_M] * p.M == pytest.approx(1.0, rel=1e-15)
        assert a[ix.P_inv_m_m] * p.m_m == pytest.approx(1.0, rel=1e-15)
        assert a[ix.P_inv_tau] * p.tau == pytest.approx(1.0, rel=1e-15)
        assert a[ix.P_inv_v_sv] * p.v_sv == pytest.approx(1.0, rel=1e-15)
        for f in dataclasses.fields(p):
            assert a[getattr(ix, f"P_{f.name}")] == getattr(p, f.name)
