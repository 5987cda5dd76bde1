"""The zero under provisional thrust: what the gauge readings say about it, and its name."""

from __future__ import annotations

import numpy as np
import pytest

from robochlam_nodes.analysis.no_load import provisional_zero


def _readings(t0: float, t1: float, u0: float, rate: float, trial: int):
    t = np.arange(t0, t1, 1e-3)
    return t, np.hypot(u0, rate * (t - t0)), np.full(t.size, trial)


def test_without_a_tare_the_zero_is_the_calibrations_and_grows_with_the_stated_drift():
    # 1e-6 N/s of stated drift from the gauge's first sample at t = 0
    gauge = _readings(0.0, 60.0, 0.0, 1e-6, 0)
    zero = provisional_zero(gauge, 20.0, 50.0)
    assert zero.sigma_n == pytest.approx(35e-6, rel=1e-3)
    assert zero.drift_counted
    assert zero.basis.startswith("the gauge calibration's zero (no tare in the bag), drift not "
                                 "measured: +-3.5e-05 N")


def test_a_start_tare_is_named_with_its_trial_and_its_bound():
    gauge = _readings(10.0, 40.0, 5e-5, 1e-6, 2)
    zero = provisional_zero(gauge, 20.0, 30.0)
    assert zero.sigma_n == pytest.approx(np.hypot(5e-5, 15e-6), rel=1e-3)
    assert "start tare only (trial 2, no end tare), drift not measured" in zero.basis
    assert "upper bound" in zero.basis


def test_readings_without_a_drift_allowance_say_the_drift_is_not_counted():
    gauge = _readings(0.0, 60.0, 0.0, 0.0, 0)
    zero = provisional_zero(gauge, 20.0, 50.0)
    assert zero.sigma_n == 0.0 and not zero.drift_counted
    assert "drift neither measured nor counted" in zero.basis


def test_without_gauge_readings_the_zero_is_unknown_and_said_so():
    zero = provisional_zero(None, 0.0, 10.0)
    assert zero.sigma_n == 0.0 and "unknown and not counted" in zero.basis
    gauge = _readings(0.0, 5.0, 0.0, 1e-6, 0)
    assert "no gauge reading in the window" in provisional_zero(gauge, 6.0, 9.0).basis
