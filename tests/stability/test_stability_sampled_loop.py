"""The compiled tangent path of the sampled loop against the reference (environment) path; kinks; twins."""

from __future__ import annotations

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import pneutele_gym.envs  # noqa: E402,F401  (registers the environment)
from pneutele_gym.control import SMCPolicy  # noqa: E402
from pneutele_gym.envs.observation import OBS_INDEX  # noqa: E402
from pneutele_gym.scenarios.contacts import Spring  # noqa: E402
from pneutele_gym.scenarios.operators import ConstantForce  # noqa: E402
from pneutele_gym.scenarios.scenario import Scenario  # noqa: E402
from pneutele_gym.stability import closed_loop_spectrum, twin_divergence  # noqa: E402


class PythonSMC:
    """The SMC evaluated in Python (not recognised by the kernel): exercises the batched-predict path."""

    def __init__(self, mode: str) -> None:
        self.inner = SMCPolicy(mode)

    def predict(self, obs, deterministic=True):
        return self.inner.predict(obs, deterministic=deterministic)


class ObsFeedback:
    """A residual that feeds back a few observation entries (a smooth stand-in for a learned policy)."""

    def predict(self, obs, deterministic=True):
        o = np.asarray(obs, dtype=np.float64)
        a = np.tanh(0.3 * o[..., OBS_INDEX["e"]] - 0.05 * o[..., OBS_INDEX["e_dot"]])
        return a[..., None].astype(np.float32), None


class ReversedP:
    """The sign-reversed P law a = +e / 1 cm (drives the piston onto its end stop)."""

    def predict(self, obs, deterministic=True):
        o = np.asarray(obs)
        return np.clip(o[..., [OBS_INDEX["e"]]], -1.0, 1.0).astype(np.float32), None


def make(mode="direct", seconds=5.0, scenario="paper-step"):
    return gym.make("PneumaticTeleop-v0", scenario=scenario, action_mode=mode, episode_seconds=seconds)


@pytest.mark.parametrize("mode,policy", [("direct", SMCPolicy("direct")), ("residual", SMCPolicy("residual")),
                                         ("direct", PythonSMC("direct")), ("residual", ObsFeedback())])
def test_compiled_jacobian_path_equals_the_reference(mode, policy):
    """Same n + 1 coordinate steps: the compiled batch step reproduces the environment path's exponents."""
    env = make(mode)
    kw = dict(t_final=0.5, sequential=False, kink_guard=False, seed=1)
    ref = closed_loop_spectrum(env, policy, backend="environment", **kw)
    fast = closed_loop_spectrum(env, policy, backend="compiled", tangent="jacobian", **kw)
    assert ref.settings["backend"] == "environment" and fast.settings["backend"] == "compiled"
    fin = np.isfinite(ref.exponents)
    np.testing.assert_array_equal(np.isfinite(fast.exponents), fin)
    np.testing.assert_allclose(fast.exponents[fin], ref.exponents[fin], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(fast.final_state, ref.final_state)
    assert fast.trace_average == pytest.approx(ref.trace_average, rel=1e-9)


def test_shipped_ppo_compiled_path_equals_the_reference(make_env):
    """The shipped residual PPO (batched predict on the compiled path, single predict on the reference)."""
    from pathlib import Path

    from pneutele_gym.policies import load_policy

    run = Path(__file__).resolve().parents[2] / "agents" / "trained" / "ppo-residual-mixed" / "seed0"
    if not (run / "config.yml").exists():
        pytest.skip("the shipped PPO run is not there")
    loaded = load_policy(run)

    class RowByRow:
        """The loaded policy evaluated one observation at a time: torch rounds the last bit of a batched float32
        matrix product differently from a single row's, so batching alone changes the actions by ~1e-7."""

        def predict(self, obs, deterministic=True):
            o = np.asarray(obs)
            if o.ndim == 1:
                return loaded.predict(o, deterministic=deterministic)
            return np.stack([loaded.predict(r, deterministic=deterministic)[0] for r in o]), None

    env = make_env(scenario="paper-step", episode_seconds=1.0, **loaded.eval_env_kwargs())
    kw = dict(t_final=0.3, sequential=False, kink_guard=False, k=4)
    ref = closed_loop_spectrum(env, RowByRow(), backend="environment", **kw)
    fast = closed_loop_spectrum(env, RowByRow(), backend="compiled", tangent="jacobian", **kw)
    np.testing.assert_allclose(fast.exponents, ref.exponents, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(fast.final_state, ref.final_state)
    batched = closed_loop_spectrum(env, loaded, backend="compiled", tangent="jacobian", **kw)
    np.testing.assert_array_equal(batched.final_state, ref.final_state)  # the nominal row is evaluated alone


def test_directional_tangent_agrees_with_the_jacobian_tangent():
    """k + 1 directional steps and n + 1 coordinate steps estimate the same exponents (within their intervals)."""
    env = make("direct")
    kw = dict(t_final=20.0, sequential=False, seed=0)
    jac = closed_loop_spectrum(env, SMCPolicy("direct"), backend="compiled", tangent="jacobian", **kw)
    dirn = closed_loop_spectrum(env, SMCPolicy("direct"), k=3, **kw)
    retaken = dirn.settings["kink_backward"] + dirn.settings["kink_central"]
    assert dirn.settings["tangent"] == "directional" and dirn.settings["env_steps"] == 4 * 10000 + retaken
    for i in range(3):
        half = 0.5 * ((jac.ci95[i, 1] - jac.ci95[i, 0]) + (dirn.ci95[i, 1] - dirn.ci95[i, 0]))
        assert abs(dirn.exponents[i] - jac.exponents[i]) <= half


def test_compiled_path_leaves_the_env_on_the_nominal_trajectory():
    env = make("direct")
    res = closed_loop_spectrum(env, SMCPolicy("direct"), t_final=0.4, sequential=False, k=2, seed=3,
                               resolve=False)  # the single run at the env's own count steps the env itself
    x_lyap = env.unwrapped.get_state()
    env.reset(seed=3)
    obs = env.unwrapped.observe()
    for _ in range(200):
        obs, *_ = env.unwrapped.step(SMCPolicy("direct").predict(obs)[0])
    np.testing.assert_array_equal(env.unwrapped.get_state(), x_lyap)
    np.testing.assert_array_equal(res.final_state, x_lyap)


def parked_env():
    scen = Scenario(ConstantForce(260.0), Spring(100.0, contact=0.25), start=0.25)
    return gym.make("PneumaticTeleop-v0", scenario=scen, action_mode="direct", episode_seconds=30.0)


@pytest.mark.parametrize("tangent", ["directional", "jacobian"])
def test_parked_loop_is_not_chaotic(tangent):
    """Parked on the end stop with a chamber at supply pressure, the loop is at rest: lambda_1 <= ~0.

    (The integral of e is not fed back by a P law, so one exponent is exactly 0; the others are negative.)
    Forward steps there cross the supply pressure and the end stop; the guard re-takes them."""
    env = parked_env()
    res = closed_loop_spectrum(env, ReversedP(), t_final=20.0, k=3 if tangent == "directional" else None,
                               tangent=tangent, max_seconds=30.0)
    assert res.ci95[0, 0] <= 0.05
    assert res.verdict in ("marginal", "exponentially stable", "inconclusive")
    assert res.verdict not in ("chaotic", "unstable")
    if tangent == "jacobian":
        assert res.settings["kink_samples"] > 0
        assert res.settings["kink_backward"] + res.settings["kink_central"] >= res.settings["kink_samples"]


def test_horizon_longer_than_the_episode_both_backends():
    env = make("direct", seconds=0.2)
    kw = dict(t_final=0.6, sequential=False, kink_guard=False)
    ref = closed_loop_spectrum(env, SMCPolicy("direct"), backend="environment", **kw)
    fast = closed_loop_spectrum(env, SMCPolicy("direct"), backend="compiled", tangent="jacobian", **kw)
    assert ref.settings["t_final"] == pytest.approx(0.6) and fast.settings["t_final"] == pytest.approx(0.6)
    assert not ref.settings["environment_left_at_final_state"]
    fin = np.isfinite(ref.exponents)
    np.testing.assert_allclose(fast.exponents[fin], ref.exponents[fin], rtol=1e-9, atol=1e-9)
    tw = twin_divergence(env, SMCPolicy("direct"), t_final=0.6, t_transient=0.1, renorm_interval=5)
    assert tw.settings["t_final"] == pytest.approx(0.6)


def test_sequential_run_stops_on_a_budget_and_says_so():
    env = make("direct")
    res = closed_loop_spectrum(env, SMCPolicy("direct"), t_final=1.0, k=1)
    assert res.stop_reason in ("t_final", "decided")
    if res.stop_reason == "t_final":
        assert res.verdict == "inconclusive" or res.decided


@pytest.mark.parametrize("kwargs,name", [
    (dict(t_final=-1.0), "t_final"), (dict(t_final=1.0, t_transient=2.0), "t_transient"),
    (dict(resolution=0.0), "resolution"), (dict(max_seconds=0), "max_seconds"),
    (dict(backend="gpu"), "backend"), (dict(tangent="full"), "tangent"), (dict(kink_guard="yes"), "kink_guard"),
    (dict(sequential=False), "t_final"), (dict(fd_step=[1e-5] * 3), "fd_step"),
    (dict(fd_step=np.full(10, 1e-5) * np.arange(1, 11)), "fd_step"), (dict(qr_interval=0), "qr_interval"),
    (dict(backend="compiled", fd_scheme="central"), "fd_scheme"), (dict(seed=1.5), "seed"),
    (dict(t_final=None, max_seconds=math.inf), "max_seconds"), (dict(min_horizon=-1.0), "min_horizon"),
    (dict(k=0), "k"), (dict(k=11), "k"), (dict(fd_step=0.0), "fd_step"), (dict(fd_step="big"), "fd_step"),
])
def test_bad_arguments_are_named_before_the_run(kwargs, name):
    env = make("direct")
    with pytest.raises(ValueError, match=name):
        closed_loop_spectrum(env, SMCPolicy("direct"), **kwargs)


def test_policy_with_a_wrong_batch_shape_is_refused():
    class Scalar:
        def predict(self, obs, deterministic=True):
            return np.zeros(1, dtype=np.float32), None

    with pytest.raises(ValueError, match="predict"):
        closed_loop_spectrum(make("direct"), Scalar(), t_final=0.1, sequential=False, k=2)


def test_twin_on_a_linear_map_recovers_its_eigenvalue():
    from tests.stability.test_stability_closed_loop import Gain, LinearEnv

    env = LinearEnv(np.array([[1.001, 0.0], [0.0, 0.99]]), np.zeros((2, 1)))
    res = twin_divergence(env, Gain([[0.0, 0.0]]), t_final=4.0, t_transient=2.0)  # transient: e^-22 of the other
    assert res.settings["backend"] == "environment"
    assert res.exponent == pytest.approx(math.log(1.001) / 0.002, rel=1e-4)


def test_twin_compiled_equals_twin_environment():
    env = make("direct")
    kw = dict(t_final=2.0, t_transient=0.5)
    a = twin_divergence(env, SMCPolicy("direct"), backend="compiled", **kw)
    b = twin_divergence(env, SMCPolicy("direct"), backend="environment", **kw)
    c = twin_divergence(env, PythonSMC("direct"), backend="compiled", **kw)
    assert a.exponent == pytest.approx(b.exponent, rel=1e-12)
    assert c.exponent == pytest.approx(a.exponent, rel=1e-12)
    assert a.ci95[0] <= a.exponent <= a.ci95[1]


def test_twin_bad_arguments():
    env = make("direct")
    for kw, name in ((dict(perturbation=0.0), "perturbation"), (dict(renorm_interval=0), "renorm_interval"),
                     (dict(t_final=1.0, t_transient=1.0), "t_transient"), (dict(backend="x"), "backend"),
                     (dict(t_final=0.05, t_transient=0.0), "renormalisations")):
        with pytest.raises(ValueError, match=name):
            twin_divergence(env, SMCPolicy("direct"), **kw)
