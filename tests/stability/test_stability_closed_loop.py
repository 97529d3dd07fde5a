"""The closed loop under a policy: a fake environment with known exponents, and the real environment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutele_gym.stability import NonFiniteError
from pneutele_gym.stability.loop.closed_loop import closed_loop_spectrum


class LinearEnv:
    """x_{k+1} = A x_k + B u_k, observation = x, with the state-access methods of PneumaticTeleopEnv."""

    dt = 0.002

    def __init__(self, a, b, blow_up_after=None):
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self._k = 0
        self.x = np.zeros(self.a.shape[0])
        self.blow_up_after = blow_up_after

    @property
    def unwrapped(self):
        return self

    @property
    def time(self):
        return self._k * self.dt

    def reset(self, seed=None):
        self._k = 0
        self.x = np.ones(self.a.shape[0])
        return self.observe(), {}

    def get_state(self):
        return self.x.copy()

    def set_state(self, state):
        self.x = np.array(state, dtype=float)

    def set_time(self, t):
        self._k = int(round(t / self.dt))

    def observe(self):
        return self.x.astype(np.float32)

    def state_scales(self):
        return np.ones(self.a.shape[0])

    def step(self, action):
        self.x = self.a @ self.x + self.b @ np.atleast_1d(action)
        if self.blow_up_after is not None and self._k >= self.blow_up_after:
            raise FloatingPointError("observation left its bound")
        self._k += 1
        return self.observe(), 0.0, False, False, {}


class Gain:
    def __init__(self, k):
        self.k = np.asarray(k, dtype=float)

    def predict(self, obs, deterministic=True):
        return -self.k @ np.asarray(obs, dtype=float), None


def test_linear_closed_loop_exponents():
    a = np.array([[0.99, 0.002], [0.0, 0.98]])
    b = np.array([[0.0], [0.002]])
    k = np.array([[5.0, 2.0]])
    env = LinearEnv(a, b)
    res = closed_loop_spectrum(env, Gain(k), t_final=3.0, t_transient=1.0, fd_scheme="central", fd_step=1e-3,
                               sequential=False)
    expected = np.sort(np.log(np.abs(np.linalg.eigvals(a - b @ k))))[::-1] / env.dt  # ~ (-5.0, -10.1) 1/s
    # float32 observations limit the Jacobian to ~1e-7 relative
    np.testing.assert_allclose(res.exponents, expected, atol=0.02)
    assert res.units == "1/s" and res.kind == "map"
    assert res.verdict == "exponentially stable"
    assert res.settings["env_steps"] == 1500 * 5
    assert env.time == pytest.approx(3.0)


def test_unstable_closed_loop_is_detected():
    a = np.array([[1.001, 0.0], [0.0, 0.99]])
    env = LinearEnv(a, np.zeros((2, 1)))
    res = closed_loop_spectrum(env, Gain([[0.0, 0.0]]), t_final=11.0, t_transient=1.0, n_records=50)
    assert res.exponents[0] == pytest.approx(math.log(1.001) / 0.002, abs=1e-3)
    assert not res.stable


def test_closed_loop_error_names_time():
    env = LinearEnv(np.eye(2), np.zeros((2, 1)), blow_up_after=40)
    with pytest.raises(NonFiniteError) as info:
        closed_loop_spectrum(env, Gain([[0.0, 0.0]]), t_final=1.0)
    assert info.value.time == pytest.approx(40 * 0.002)


def test_closed_loop_bad_arguments():
    env = LinearEnv(np.eye(2), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="predict"):
        closed_loop_spectrum(env, object(), t_final=1.0)
    with pytest.raises(ValueError, match="t_final"):
        closed_loop_spectrum(env, Gain([[0.0, 0.0]]), t_final=0.0)
    with pytest.raises(ValueError, match="fd_step"):
        closed_loop_spectrum(env, Gain([[0.0, 0.0]]), t_final=1.0, fd_step=[1.0])
    with pytest.raises(ValueError, match="get_state"):
        closed_loop_spectrum(object(), Gain([[0.0, 0.0]]), t_final=1.0)


@pytest.fixture(scope="module")
def paper_env():
    gym = pytest.importorskip("gymnasium")
    import pneutele_gym.envs  # noqa: F401  (registers the environment)

    return gym.make("PneumaticTeleop-v0", scenario="paper-step", action_mode="direct", episode_seconds=5.0)


def test_real_env_leaves_the_nominal_trajectory_untouched(paper_env):
    """The perturbed steps must not disturb the trajectory: compare with a plain rollout of the policy."""
    from pneutele_gym.control import SMCPolicy

    policy = SMCPolicy.for_env(paper_env)
    # resolve=False: the single run at the env's own count steps the env itself (a resolution-checked run steps
    # copies rebuilt at the evaluator's counts and leaves the env at its reset)
    res = closed_loop_spectrum(paper_env, policy, t_final=0.4, n_records=20, seed=3, resolve=False)
    x_lyap = paper_env.unwrapped.get_state()
    paper_env.reset(seed=3)
    obs = paper_env.unwrapped.observe()
    for _ in range(200):
        obs, *_ = paper_env.unwrapped.step(policy.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(paper_env.unwrapped.get_state(), x_lyap)
    assert res.exponents.shape == (x_lyap.size,)
    assert np.all(np.isfinite(res.exponents[:-1]))
    assert res.settings["t_final"] == pytest.approx(0.4)


def test_real_env_residual_policy(make_env, paper_env):
    """A residual policy (zero residual on top of the SMC) runs through the same path."""
    pytest.importorskip("gymnasium")
    from pneutele_gym.control import SMCPolicy

    env = make_env(scenario="paper-step", action_mode="residual", episode_seconds=1.0)
    res = closed_loop_spectrum(env, SMCPolicy.for_env(env), t_final=0.2, n_records=10)
    assert res.settings["policy"] == "SMCPolicy"
    assert res.exponents.size == env.unwrapped.get_state().size


def test_result_records_the_integrators_substeps(make_env):
    """A long-horizon verdict of a chattering loop depends on the integrator's resolution (docs/stability.md), so
    the result says which one it was computed with, in its settings and its summary."""
    pytest.importorskip("gymnasium")
    from pneutele_gym.control import SMCPolicy

    env = make_env(scenario="paper-step", action_mode="direct", episode_seconds=1.0, substeps=7)
    res = closed_loop_spectrum(env, SMCPolicy.for_env(env), t_final=0.2, n_records=10, resolve=False)
    assert res.settings["substeps"] == 7
    assert "substeps=7" in res.summary()


def test_cli_closed_loop_writes_table_plot_and_json(tmp_path, capsys, paper_env):
    import json

    from pneutele_gym.stability.cli import main

    png = tmp_path / "le.png"
    out = tmp_path / "le.json"
    assert main(["closed-loop", "--seconds", "1.0", "--out", str(png), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict:" in text and "lambda_i" in text
    assert "twin divergence: lambda_1" in text  # the independent estimate beside the spectrum
    assert png.stat().st_size > 1000
    data = json.loads(out.read_text())
    assert len(data["exponents"]) == 3 and data["units"] == "1/s"  # -k 3 by default
    assert len(data["twin"]["ci95"]) == 2
    assert main(["closed-loop", "--seconds", "0.2", "-k", "0", "--no-twin", "--out", "", "--json", str(out)]) == 0
    assert len(json.loads(out.read_text())["exponents"]) == 10
    with pytest.raises(SystemExit) as exc:
        main(["closed-loop", "--resolution", "-1", "--out", ""])
    assert exc.value.code == 2 and "argument --resolution" in capsys.readouterr().err  # a usage error


def test_cli_without_target_prints_help(capsys):
    from pneutele_gym.stability.cli import main

    assert main([]) == 2
    assert "closed-loop" in capsys.readouterr().out


class BoundedLinearEnv(LinearEnv):
    """A linear map whose state must stay at or below 1 in its first entry, as a saturated command must stay at
    u_max: ``set_state`` refuses a state beyond it, as the environment refuses a state outside its margins."""

    def set_state(self, state):
        if state[0] > 1.0:
            raise ValueError(f"state[0] = {state[0]!r} is above its bound 1")
        super().set_state(state)


def test_a_forward_step_refused_at_a_bound_is_taken_backward():
    """The state sits on its bound (x_0 = 1 kept there by a fixed point of the map): the forward difference of that
    column is refused, the backward one gives the same Jacobian of this linear map, so the exponents are exact."""
    from pneutele_gym.stability.loop.closed_loop import EnvMap

    a = np.array([[0.5, 0.0], [0.0, 0.8]])
    env = BoundedLinearEnv(a, np.zeros((2, 1)))
    env.x = np.array([1.0, 0.5])
    emap = EnvMap(env, Gain(np.zeros((1, 2))))
    _, _, jac = emap.advance(np.array([1e-6, 1e-6]), "forward")
    assert emap.n_bound_retries == 1
    np.testing.assert_allclose(jac, a, rtol=1e-8, atol=1e-10)
