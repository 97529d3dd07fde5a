"""The default substep count meets the accuracy the convergence study promises (docs/numerics.md)."""

import pytest

from pneutele_gym.physics.integrator import DEFAULT_SUBSTEPS
from pneutele_gym.stability.studies.convergence import convergence_rows


@pytest.fixture(scope="module")
def rows():
    # human-force has the largest error at the default (3) in the full 10 s study on seeds 0-3 (seed 0); 2 s keeps the
    # test fast
    coarse, default = convergence_rows("human-force", seconds=2.0, counts=(2, DEFAULT_SUBSTEPS))
    return coarse, default


def test_default_substeps_within_1um_and_10Pa_of_100x_finer_reference(rows):
    _, default = rows
    assert default.max_position_error <= 1e-6
    assert default.max_pressure_error <= 10.0


def test_coarse_substeps_are_measurably_worse(rows):
    # the comparison can fail: 2 substeps per period (one fewer than the default) miss the position tolerance
    coarse, default = rows
    assert coarse.max_position_error > 1e-6 > default.max_position_error
