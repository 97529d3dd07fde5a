"""The front doors' request records: ``options=`` is the interface, the keywords are shorthand over it."""

from __future__ import annotations

import numpy as np
import pytest

from pneutele_gym.stability import (
    FlowRequest,
    LoopRequest,
    MapRequest,
    TwinRequest,
    closed_loop_spectrum,
    lyapunov_spectrum,
    lyapunov_spectrum_map,
    twin_divergence,
)
from pneutele_gym.stability.core.options import request_of


def linear_flow(x):
    return np.array([-x[0], -2.0 * x[1]])


def test_keywords_apply_over_the_record():
    base = FlowRequest(dt=1e-3, k=1)
    req = request_of(FlowRequest, base, {"k": 2, "sequential": False}, "lyapunov_spectrum")
    assert (req.dt, req.k, req.sequential) == (1e-3, 2, False)
    assert base.k == 1  # the caller's record is not changed
    assert request_of(FlowRequest, None, {}, "lyapunov_spectrum") == FlowRequest()
    assert FlowRequest().replace(dt=0.5).dt == 0.5


@pytest.mark.parametrize("call", [
    lambda: lyapunov_spectrum(linear_flow, [1.0, 1.0], 1.0, dtt=0.01),
    lambda: lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 10, n_transients=1),
    lambda: closed_loop_spectrum(None, None, t_finale=1.0),
    lambda: twin_divergence(None, None, perturbations=1e-5),
])
def test_an_unknown_keyword_is_a_type_error_naming_it(call):
    with pytest.raises(TypeError, match="unexpected keyword argument '(dtt|n_transients|t_finale|perturbations)'"):
        call()


@pytest.mark.parametrize("front, wrong", [(lyapunov_spectrum, MapRequest()), (lyapunov_spectrum_map, FlowRequest())])
def test_a_record_of_another_front_door_is_refused(front, wrong):
    with pytest.raises(TypeError, match="options must be a"):
        front(linear_flow, [1.0, 1.0], 1.0, options=wrong)


def test_loop_records_are_refused_across_front_doors():
    with pytest.raises(TypeError, match="options must be a LoopRequest"):
        closed_loop_spectrum(None, None, options=TwinRequest())
    with pytest.raises(TypeError, match="options must be a TwinRequest"):
        twin_divergence(None, None, options=LoopRequest())


def test_options_and_keywords_give_the_same_run():
    """The same request given as a record or as keywords runs the same flow: exponents equal to the last bit, and
    the linear flow's exponents are its eigenvalues -1 and -2 (to RK4's error at dt = 0.01, ~h^4 / 120)."""
    kw = dict(dt=0.01, sequential=False, fd_scheme="forward", backend="python")
    by_keywords = lyapunov_spectrum(linear_flow, [1.0, 0.5], 20.0, **kw)
    by_record = lyapunov_spectrum(linear_flow, [1.0, 0.5], 20.0, options=FlowRequest(**kw))
    mixed = lyapunov_spectrum(linear_flow, [1.0, 0.5], 20.0, options=FlowRequest(dt=0.01, backend="python"),
                              sequential=False, fd_scheme="forward")
    assert np.array_equal(by_keywords.exponents, by_record.exponents)
    assert np.array_equal(by_keywords.exponents, mixed.exponents)
    assert by_record.exponents == pytest.approx([-1.0, -2.0], abs=1e-6)


def test_a_map_record_sets_the_map_run():
    """``MapRequest(dt=...)`` is read: the contraction x -> x / 2 has exponent ln(1/2) per step, ln(1/2) / dt per
    unit time."""
    per_step = lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 50, options=MapRequest(sequential=False))
    per_time = lyapunov_spectrum_map(lambda x: 0.5 * x, [1.0], 50, options=MapRequest(sequential=False, dt=0.1))
    assert per_step.exponents[0] == pytest.approx(np.log(0.5), abs=1e-9)
    assert per_time.exponents[0] == pytest.approx(np.log(0.5) / 0.1, abs=1e-8)
    assert per_step.units == "1/step" and per_time.units == "1/s"
