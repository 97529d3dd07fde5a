"""The spectrum engine (bounded calls, wall budgets that hold) and the resolution-checked sampled-loop verdicts."""

from __future__ import annotations

import faulthandler
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from pneutele_gym.stability import lyapunov_spectrum, lyapunov_spectrum_map
from pneutele_gym.stability.flows import systems as S
from pneutele_gym.stability.loop import resolution as rs
from pneutele_gym.stability.maps import iterated_map as imap

gym = pytest.importorskip("gymnasium")

import pneutele_gym.envs  # noqa: E402,F401  (registers the environment)
from pneutele_gym.control import SMCPolicy  # noqa: E402
from pneutele_gym.physics.jit import compile_seconds  # noqa: E402
from pneutele_gym.stability import closed_loop_spectrum, twin_divergence  # noqa: E402

#: A hang would block inside a compiled kernel, where no Python-level timeout reaches: a watchdog thread ends the
#: test process after this many seconds instead.
WATCHDOG_S = 300


@pytest.fixture
def watchdog():
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def paper(substeps=None, seconds=5.0):
    return gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct", episode_seconds=seconds,
                    substeps=substeps)


# ------------------------------------------------------------------------------------------------ the engine
def test_cutting_records_into_calls_leaves_the_exponents_unchanged(monkeypatch):
    """The engine cuts a record into calls of at most ``max_call`` units (for the budget checks); a QR interval of 3
    and calls of 9 iterations must give the very same numbers as one call per record."""
    kw = dict(jacobian=S.henon_jacobian, n_transient=100, qr_interval=3, sequential=False, backend="python")
    whole = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 30_000, **kw)
    monkeypatch.setattr(imap, "MAX_CALL_PYTHON", 9)
    cut = lyapunov_spectrum_map(S.henon, [0.1, 0.1], 30_000, **kw)
    np.testing.assert_array_equal(cut.exponents, whole.exponents)
    np.testing.assert_array_equal(cut.stderr, whole.stderr)


def test_flow_budget_holds_for_an_endless_horizon():
    """A fixed-horizon flow whose records are longer than the budget stops on the budget (checked inside a record)."""
    t0 = time.perf_counter()
    res = lyapunov_spectrum(S.lorenz, [1.0, 1.0, 20.0], 1e9, dt=0.01, jacobian=S.lorenz_jacobian,
                            sequential=False, max_seconds=1.0, max_steps=10**12)
    assert time.perf_counter() - t0 < 1.0 + res.settings.get("compile_s", 0.0) + 20.0
    assert res.stop_reason == "max_seconds" and res.settings["t_final"] < 1e9
    assert res.verdict in ("chaotic", "inconclusive")  # judged on what it computed (Lorenz: lambda_1 = 0.906)


# --------------------------------------------------------------------------------------- budgets that hold
def test_closed_loop_endless_fixed_horizon_stops_on_its_budget(watchdog):
    """``t_final=1e12, sequential=False, max_seconds=2`` used to hang (the budget was checked only between records
    whose length grows with the horizon): it stops on the budget, resolution check included."""
    env = paper()
    c0 = compile_seconds()
    t0 = time.perf_counter()
    res = closed_loop_spectrum(env, SMCPolicy("direct"), t_final=1e12, sequential=False, max_seconds=2.0)
    wall = time.perf_counter() - t0
    compile_s = compile_seconds() - c0  # numba's own compile time in this call (cold caches), outside the budget
    assert wall - compile_s < 2.0 + 15.0  # the budget, plus loading cached kernels and a loaded machine's slack
    assert res.resolutions[0]["stop_reason"] == "max_seconds"
    assert res.stop_reason in ("max_seconds", "resolution") and res.verdict == "inconclusive"
    once = closed_loop_spectrum(env, SMCPolicy("direct"), t_final=1e12, sequential=False, max_seconds=1.0,
                                resolve=False)
    assert once.stop_reason == "max_seconds" and once.wall_time - once.settings["compile_s"] < 1.0 + 5.0


def test_twin_endless_horizon_stops_on_its_budget(watchdog):
    """The twin had no budget at all: ``t_final=1e12`` ran forever. It now stops within ``max_seconds``."""
    t0 = time.perf_counter()
    tw = twin_divergence(paper(), SMCPolicy("direct"), t_final=1e12, max_seconds=2.0, resolve=False)
    assert time.perf_counter() - t0 - tw.settings["compile_s"] < 2.0 + 5.0
    assert tw.stop_reason == "max_seconds" and tw.horizon > 0


@pytest.mark.slow
def test_cli_endless_fixed_horizon_returns(tmp_path):
    """``pneutele stability closed-loop --fixed-horizon --seconds 1e12 --max-seconds 5`` returns (it hung)."""
    cmd = [sys.executable, "-m", "pneutele_gym.cli", "stability", "closed-loop", "--fixed-horizon", "--seconds",
           "1e12", "--max-seconds", "5", "--out", str(tmp_path / "plot.png")]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=WATCHDOG_S)
    assert out.returncode == 0, out.stderr
    assert "inconclusive" in out.stdout


# ------------------------------------------------------------------------------------------ resolution check
def test_rebuilt_loop_steps_like_an_env_made_at_that_count():
    """``loop_at_substeps`` gives the loop an env made with ``substeps=n`` has, from the same state."""
    a, b = paper(substeps=3).unwrapped, paper(substeps=12).unwrapped
    a.reset(seed=2)
    b.reset(seed=2)
    c = rs.loop_at_substeps(a, 12)
    assert c.substeps == 12 and a.substeps == 3
    for _ in range(50):
        act = SMCPolicy("direct").predict(c.observe())[0]
        c.step(act)
        b.step(act)
    np.testing.assert_array_equal(c.get_state(), b.get_state())


def test_the_envs_own_count_does_not_decide_the_result():
    """Envs made at 3, 4, 6 and 12 substeps give one and the same resolution-checked run: the loop is rebuilt at the
    evaluator's counts on the same initial state."""
    runs = [closed_loop_spectrum(paper(substeps=n), SMCPolicy("direct"), t_final=1.0, sequential=False, k=2)
            for n in (3, 4, 6, 12)]
    for r in runs:
        assert [x["substeps"] for x in r.resolutions] == [rs.RESOLVED_SUBSTEPS, 2 * rs.RESOLVED_SUBSTEPS]
        assert r.settings["substeps"] == 2 * rs.RESOLVED_SUBSTEPS
        np.testing.assert_array_equal(r.exponents, runs[0].exponents)
        assert r.verdict == runs[0].verdict
    d = runs[0].to_dict()
    assert [x["substeps"] for x in d["resolutions"]] == [12, 24]
    assert "at  12 substeps" in runs[0].summary() and "resolution check" in runs[0].summary()


def test_resolve_false_is_the_single_run_at_the_envs_count():
    """``resolve=False`` runs once at the env's own count; on an env made at 12 it reproduces, bit for bit, the
    first count of the resolution-checked run (which rebuilt a 3-substep env at 12)."""
    kw = dict(t_final=1.0, sequential=False, k=2)
    once = closed_loop_spectrum(paper(substeps=12), SMCPolicy("direct"), resolve=False, **kw)
    checked = closed_loop_spectrum(paper(substeps=3), SMCPolicy("direct"), **kw)
    assert once.resolutions == () and once.settings["substeps"] == 12
    np.testing.assert_array_equal(once.exponents, checked.resolutions[0]["exponents"])
    own = closed_loop_spectrum(paper(substeps=3), SMCPolicy("direct"), resolve=False, **kw)
    assert own.settings["substeps"] == 3


def _map_result(rate: float, seed: int = 0):
    """A run whose exponent is ``rate`` [1/s] with an honest interval: 400 one-second records of log-stretch
    ``rate`` plus independent noise of sd 0.4 (standard error ~0.02), judged at the default resolution."""
    from pneutele_gym.stability.core.accumulator import AccumulatorSettings, SpectrumAccumulator

    logs = rate + 0.4 * np.random.default_rng(seed).standard_normal((400, 1))
    acc = SpectrumAccumulator(1, resolution=0.05, sequential=False, kind="map", units="1/s", n_state=1,
                              settings=AccumulatorSettings(max_chunks=400))
    for row in logs:
        acc.add(row, 1.0, 0.0, 0.0)
    return acc.result(stop_reason="t_final", final_state=np.zeros(1), settings={}, wall_time=0.0)


def test_counts_that_keep_disagreeing_end_inconclusive_naming_the_resolution():
    """A synthetic loop whose verdict flips with every refinement ("chaotic" at one count, "exponentially stable" at
    the next): the check never confirms, and the result says it is the resolution."""
    def run_at(n: int, left: float):
        return _map_result(0.3 if (n // rs.RESOLVED_SUBSTEPS) % 3 == 1 else -0.3, seed=n)

    first = (rs.RESOLVED_SUBSTEPS, run_at(rs.RESOLVED_SUBSTEPS, 10.0))
    runs, agreed = rs.refine(first, run_at, rs.intervals_agree, budget=1e6)
    assert not agreed and [n for n, _ in runs][-1] * rs.REFINE_FACTOR > rs.MAX_RESOLVED_SUBSTEPS
    res = rs.combine(runs, agreed, 1.0)
    assert res.verdict == "inconclusive" and res.stop_reason == "resolution"
    assert "resolution" in res.decision_reason and len(res.resolutions) == len(runs)


def test_counts_that_agree_give_the_decided_verdict():
    def run_at(n: int, left: float):
        return _map_result(-0.3 - 0.1 / n, seed=n)  # converges with the count; every count "exponentially stable"

    first = (12, run_at(12, 10.0))
    runs, agreed = rs.refine(first, run_at, rs.intervals_agree, budget=1e6)
    res = rs.combine(runs, agreed, 1.0)
    assert agreed and [n for n, _ in runs] == [12, 24]
    assert res.verdict == "exponentially stable" and res.stop_reason == first[1].stop_reason


def test_no_budget_for_the_refined_count_is_not_a_decision():
    def run_at(n: int, left: float):
        return _map_result(-0.3)

    first = (12, run_at(12, 10.0))
    runs, agreed = rs.refine(first, run_at, rs.intervals_agree, budget=0.0)
    res = rs.combine(runs, agreed, 1.0)
    assert len(runs) == 1 and res.verdict == "inconclusive" and res.stop_reason == "resolution"


def test_twin_and_tangent_that_exclude_each_other_are_inconclusive():
    from pneutele_gym.stability.loop.twin_result import TwinResult

    res = _map_result(-0.3)
    assert res.verdict == "exponentially stable"

    def twin(lam: float, half: float) -> TwinResult:
        return TwinResult(lam, half / 1.96, np.array([lam - half, lam + half]), 1.0, np.ones(1), np.ones(1), 0)

    assert rs.reconcile_twin(res, twin(-0.3, 0.01)).verdict == "exponentially stable"
    out = rs.reconcile_twin(res, twin(0.5, 0.01))
    assert out.verdict == "inconclusive" and "disagree" in out.decision_reason
    assert out.settings["twin_agrees"] is False
    nan = rs.reconcile_twin(res, twin(0.5, math.nan))  # a twin without an interval is not a disagreement
    assert nan.verdict == "exponentially stable" and nan.settings["twin_agrees"] is None


def test_twin_is_resolution_checked_by_default():
    tw = twin_divergence(paper(substeps=4), SMCPolicy("direct"), t_final=1.0, t_transient=0.1)
    assert [r["substeps"] for r in tw.resolutions][:2] == [12, 24]
    assert tw.settings["substeps"] == tw.resolutions[-1]["substeps"]
    assert "at  12 substeps" in tw.summary()


@pytest.mark.slow
@pytest.mark.parametrize("substeps", [3, 4, 6])
def test_default_call_decides_marginal_whatever_the_envs_count(substeps, watchdog):
    """The library's default call on the paper's loop: 3 substeps used to say "exponentially stable" (-0.072), 4-6
    "chaotic" (0.2-0.3 1/s); rebuilt at the evaluator's counts it is zero within the resolution (docs/stability.md's
    study: from 12 substeps on lambda_1 stays within 0.035 of 0) and says so, or is inconclusive, never decisive
    otherwise."""
    res = closed_loop_spectrum(paper(substeps=substeps), SMCPolicy("direct"))
    assert res.verdict in ("marginal", "inconclusive")
    if res.verdict == "marginal":
        assert abs(res.exponents[0]) <= 0.05 and len(res.resolutions) >= 2
