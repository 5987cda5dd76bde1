"""The periodic-state test shared by the time-stepped methods (ehd/periodicity.py)."""

import math

import pytest

from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.periodicity import PeriodicState


def test_a_run_is_periodic_once_its_mean_force_settles_after_the_minimum_periods():
    state = PeriodicState("toy run", tolerance=1e-3, min_periods=3, max_periods=10)
    means = [1.0, 1.0, 1.0]  # settled at once, but the first two periods always run
    assert [state.reached(p, m) for p, m in enumerate(means, start=1)] == [False, False, True]
    assert state.change == 0.0


def test_the_change_is_relative_to_the_newest_mean():
    state = PeriodicState("toy run", tolerance=1e-3, min_periods=1, max_periods=10)
    assert not state.reached(1, 2.0) and math.isinf(state.change)
    assert not state.reached(2, 2.1)
    assert state.change == pytest.approx(0.1 / 2.1)
    assert state.reached(3, 2.1001)


def test_a_run_still_changing_at_its_maximum_is_an_error_naming_it():
    state = PeriodicState("toy run", tolerance=1e-6, min_periods=2, max_periods=3)
    assert not state.reached(1, 1.0) and not state.reached(2, 1.5)
    expected = r"toy run not periodic after 3 periods .* 2\.50e-01"
    with pytest.raises(ConvergenceError, match=expected):
        state.reached(3, 2.0)
