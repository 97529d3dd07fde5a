"""The limits of what the simulation accepts hold: every allowed parameter set is integrated without unphysical
pressures, what cannot be resolved is refused up front, reset checks what step checks, random profiles reach their
stated peak exactly, and two Python threads may step native vector envs at once."""

import os
import subprocess
import sys

import numpy as np
import pytest

import pneutele_gym  # noqa: F401
from pneutele_gym._indices import X_P1
from pneutele_gym.params import PARAM_RANGES, PneumaticParams
from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS, RK4_RATE_LIMIT, required_substeps, stiffness_rates
from pneutele_gym.scenarios import (
    PRESETS,
    FunctionForce,
    HumanForce,
    PeriodicMotion,
    RandomMotion,
    Scenario,
    Spring,
)
from tests.envs.test_robustness import KINDS, action_sequence, check_episode


def corners():
    """Each field of PneumaticParams at each end of its allowed range, the others at Table 1."""
    out = []
    for name, (lo, hi, _) in PARAM_RANGES.items():
        for v in (lo, hi):
            try:
                out.append((name, v, PneumaticParams().replace(**{name: v})))
            except ValueError:  # e.g. F_s below F_c, alpha above gamma: the pair rule refuses it
                pass
    return out


CORNERS = corners()


def test_table1_and_every_preset_keep_the_default_substeps(make_env):
    # the substep choice must not change any default result: the default count for Table 1 on every preset and mode
    for name in PRESETS:
        for mode in ("direct", "residual"):
            env = make_env(scenario=name, action_mode=mode)
            assert env.unwrapped.substeps == DEFAULT_SUBSTEPS


def test_substeps_rise_with_stiffness_and_keep_h_times_rate_within_the_limit(make_env):
    p = PneumaticParams(V0=1e-6, K_v=1e-3)  # 164 times smaller chambers, 4 times the valve gain: 650 x faster
    rates = stiffness_rates(p)
    n, which = required_substeps(0.002, rates)
    assert which == "chamber" and n > DEFAULT_SUBSTEPS
    assert 0.002 / n * rates["chamber"][0] <= RK4_RATE_LIMIT < 0.002 / (n - 1) * rates["chamber"][0]
    env = make_env(scenario="free-space", params=p)
    assert env.unwrapped.substeps == n


@pytest.mark.parametrize("name,value,params", CORNERS, ids=[f"{n}={v:g}" for n, v, _ in CORNERS])
def test_every_allowed_parameter_corner_keeps_the_physical_invariants(make_env, name, value, params):
    try:
        L = params.L  # the soft-spring preset, scaled to the stroke (identical for L = 0.5 m)
        scen = Scenario(PeriodicMotion(0.2 * L, 0.1 * L, 0.25), Spring(1200.0, contact=0.3 * L))
        env = make_env(scenario=scen, params=params, action_mode="direct", episode_seconds=1.0)
    except ValueError as exc:  # too stiff for MAX_SUBSTEPS: refused naming the parameter, never run
        assert name in str(exc), exc
        return
    rng = np.random.default_rng(0)
    for kind in ("random", "bang-bang"):
        check_episode(env.unwrapped, action_sequence(kind, 300, rng), params)


def test_the_issue_parameters_are_refused_or_run_without_negative_pressure(make_env):
    for change in ({"K_v": 0.3}, {"K_v": 1.0}, {"V0": 1e-7}):
        with pytest.raises(ValueError, match=next(iter(change))):
            PneumaticParams().replace(**change)
    # the largest allowed valve gain, random direct actions in free space
    env = make_env(scenario="free-space", action_mode="direct",
                   params=PneumaticParams(K_v=2e-3), episode_seconds=10.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low = np.inf
    for _ in range(5000):
        info = env.step(rng.uniform(-1, 1, 1))[4]
        low = min(low, info["P1"], info["P2"])
    assert low >= 1e5 * (1 - 1e-5)  # never below the atmosphere it vents to


def test_a_negative_pressure_is_never_emitted(make_env):
    env = make_env(scenario="free-space", action_mode="direct")
    env.reset(seed=0)
    # what an unresolved integration would produce (set_state refuses it, so it goes into the buffer directly)
    env.unwrapped.buffers.x[X_P1] = -1.0
    with pytest.raises(FloatingPointError):
        env.step(np.zeros(1))


@pytest.mark.parametrize("mode", ["push", "resistive", "assistive"])
def test_the_strongest_allowed_human_keeps_the_invariants(make_env, mode):
    params = PneumaticParams()
    scen = Scenario(PeriodicMotion(0.10, 0.05, 0.25), HumanForce(peak=500.0, mode=mode))
    env = make_env(scenario=scen, action_mode="direct", episode_seconds=1.0)
    rng = np.random.default_rng(1)
    for kind in KINDS[:3]:
        check_episode(env.unwrapped, action_sequence(kind, 300, rng), params)


def test_reset_raises_what_step_raises_for_non_finite_force_rates(make_env):
    calls = {"n": 0}

    def force(t):  # finite values at the stage times, NaN in the pair used for the rate
        calls["n"] += 1
        return np.zeros_like(t) if t.size != 2 else np.full(2, np.nan)

    env = make_env(scenario=Scenario(PeriodicMotion(), FunctionForce(force)))
    with pytest.raises(ValueError, match="force_fn must return finite values of shape \\(2,\\)"):
        env.reset(seed=0)


def test_reset_raises_what_step_raises_for_a_state_outside_the_physical_range(make_env):
    huge = Scenario(PeriodicMotion(), FunctionForce(lambda t: np.full_like(t, 1e300)))  # finite, absurd
    env = make_env(scenario=huge)
    with pytest.raises(FloatingPointError, match="left its bound"):
        env.reset(seed=0)


@pytest.mark.parametrize("seconds", [10.0, 3600.0])
def test_random_profiles_reach_their_stated_peak_over_the_whole_episode(seconds):
    from pneutele_gym.scenarios.contacts import HumanForce

    rng = np.random.default_rng(5)
    h = HumanForce(peak=70.0).realize(rng, PneumaticParams(), seconds).H
    x = RandomMotion(start=0.2, amplitude=0.08).realize(rng, PneumaticParams(), seconds).x_d
    t = np.linspace(0.0, seconds, int(seconds * 1000) + 1)  # 1 ms grid, independent of the normalisation
    for prof, peak, offset in ((h, 70.0, 0.0), (x, 0.08, 0.2)):
        vals = np.abs(prof.value(t) - offset)
        d2 = float(np.sum(np.hypot(prof.harmonics[:, 0], prof.harmonics[:, 1]) * prof.harmonics[:, 2] ** 2))
        assert vals.max() <= peak * (1 + 1e-9)
        assert vals.max() >= peak - d2 * (t[1] - t[0]) ** 2 / 8


def test_two_threads_stepping_vector_envs_do_not_abort():
    code = (
        "import threading, numpy as np\n"
        "from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv\n"
        "def run(seed):\n"
        "    env = PneumaticTeleopVectorEnv(num_envs=16, scenario='soft-spring', action_mode='residual',\n"
        "                                   threads=True)\n"  # every step a parallel launch, in both threads
        "    env.reset(seed=seed)\n"
        "    for _ in range(300):\n"
        "        env.step(np.zeros((16, 1), dtype=np.float32))\n"
        "ts = [threading.Thread(target=run, args=(s,)) for s in (0, 100)]\n"
        "[t.start() for t in ts]; [t.join() for t in ts]\n"
        "print('done')\n"
    )
    # under numba's workqueue layer, which aborts on two parallel regions at once: the module's lock must prevent it
    env = dict(os.environ, NUMBA_THREADING_LAYER="workqueue")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "done"
