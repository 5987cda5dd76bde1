"""Real-time lag of a simulation: WARN / ERROR bounds, drops of simulated time, their report."""

import math
import re

import numpy as np
import pytest
from manual_clock import ManualClock

from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.rig.realtime import (
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    LagBounds,
    RealTimeLag,
)
from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig

BOUNDS = LagBounds(warn_s=0.25, error_s=1.0, drop_s=2.0, report_s=10.0)


@pytest.fixture
def clock():
    return ManualClock()


def test_bounds_refuse_an_error_bound_below_the_warn_bound_and_non_positive_values():
    with pytest.raises(ValueError, match=re.escape("error_s must be >= warn_s = 0.5 s, got 0.2")):
        LagBounds(warn_s=0.5, error_s=0.2)
    for name in ("warn_s", "error_s", "drop_s", "report_s"):
        with pytest.raises(ValueError, match=f"{name} must be > 0 s"):
            LagBounds(**{name: 0.0})
        with pytest.raises(ValueError, match=f"{name} must be > 0 s"):
            LagBounds(**{name: math.nan})


def test_a_simulation_ahead_of_the_clock_or_slightly_behind_is_ok(clock):
    lag = RealTimeLag(BOUNDS)
    assert lag.status(clock.t + 0.025, clock()).level == LEVEL_OK  # lead_s ahead
    status = lag.status(clock.t - 0.1, clock())
    assert status.level == LEVEL_OK and status.behind_s == pytest.approx(0.1)
    assert "keeping up with real time (100 ms behind at worst)" == status.message


@pytest.mark.parametrize(
    ("behind_s", "level", "words"),
    [(0.5, LEVEL_WARN, "0.50 s behind real time"), (1.5, LEVEL_ERROR, "1.50 s behind real time")],
)
def test_a_lag_past_a_bound_is_reported_with_its_size(clock, behind_s, level, words):
    lag = RealTimeLag(BOUNDS)
    status = lag.status(clock.t - behind_s, clock())
    assert status.level == level
    assert words in status.message
    assert status.behind_s == pytest.approx(behind_s)


def test_a_lag_between_two_reports_is_reported_once_at_its_worst(clock):
    lag = RealTimeLag(BOUNDS)
    lag.observe(clock.t - 1.4, clock())  # inside a long callback
    clock.t += 0.5
    status = lag.status(clock.t, clock())  # caught up by the report
    assert status.level == LEVEL_ERROR and status.behind_s == 0.0
    assert status.worst_behind_s == pytest.approx(1.4)
    assert lag.status(clock.t, clock()).level == LEVEL_OK  # the next period kept up


def test_past_the_drop_bound_a_jump_is_due_and_reported_with_its_length(clock):
    lag = RealTimeLag(BOUNDS)
    sim = clock.t - 1.9
    assert not lag.must_drop(sim, clock())
    clock.t += 0.2
    assert lag.must_drop(sim, clock())
    assert lag.dropped(sim, clock.t - 0.01, clock()) == pytest.approx(2.09)
    status = lag.status(clock.t + 0.015, clock())
    # The worst lag (2.1 s) was before the jump: ERROR this period, with the jump's report.
    assert status.level == LEVEL_ERROR
    assert "dropped 2.1 s of simulated time to catch up (jump 1, 2.1 s in all)" in status.message
    assert (status.jumps, status.dropped_s, status.last_jump_s) == (1, pytest.approx(2.09),
                                                                   pytest.approx(2.09))
    clock.t += 1.0
    status = lag.status(clock.t, clock())
    assert status.level == LEVEL_WARN and status.message.startswith("keeping up again after a jump")
    clock.t += BOUNDS.report_s
    status = lag.status(clock.t, clock())
    assert status.level == LEVEL_OK and status.jumps == 1  # the count stays


def test_commands_older_than_the_drop_bound_are_stale_and_counted(clock):
    lag = RealTimeLag(BOUNDS)
    assert not lag.stale(clock.t - 1.0, clock())
    assert lag.stale(clock.t - 2.5, clock())
    assert lag.stale(clock.t - 3.0, clock())
    assert lag.status(clock.t, clock()).stale_commands == 2


def test_no_simulation_yet_is_no_lag(clock):
    status = RealTimeLag(BOUNDS).status(None, clock())
    assert status.level == LEVEL_OK and status.behind_s == 0.0


def _rig() -> VirtualRig:
    cfg = VirtualRigConfig.from_scene(paper_scene(2.62, 0.435), seed=1, drift_rate_v_per_s=1e-3)
    return VirtualRig(cfg, t0_s=0.0)


def test_a_dropped_span_is_a_gap_in_the_gauge_samples_not_data():
    rig = _rig()
    before = [rig.advance(round(0.01 * k, 9), 0.435 * math.sin(2.62 * 0.01 * k))
              for k in range(1, 51)]
    assert rig.skip_to(5.0, 0.435 * math.sin(2.62 * 5.0)) == pytest.approx(4.5)
    after = [rig.advance(round(5.0 + 0.01 * k, 9), 0.435 * math.sin(2.62 * (5.0 + 0.01 * k)))
             for k in range(0, 21)]
    index = np.concatenate([b.index for b in before + after])
    voltage = np.concatenate([b.voltage_v for b in before + after])
    gaps = np.flatnonzero(np.diff(index) != 1)
    # One gap, from the last sample before the jump to the first at its end: no sample inside.
    assert gaps.size == 1 and (index[gaps[0]], index[gaps[0] + 1]) == (500, 5000)
    assert np.all(np.isfinite(voltage))
    # The drift keeps its timeline across the jump (1e-3 V/s): 4.5 s later, 4.5 mV more.
    t = np.concatenate([b.t_s for b in before + after])
    assert rig.drift_v(t[gaps[0] + 1]) - rig.drift_v(t[gaps[0]]) == pytest.approx(4.5e-3)
    assert rig.time_s == pytest.approx(5.2)


def test_skip_to_refuses_time_going_backwards():
    rig = _rig()
    rig.advance(1.0, 0.1)
    with pytest.raises(ValueError, match="must be finite and >= the rig time"):
        rig.skip_to(0.5, 0.0)
    with pytest.raises(ValueError, match="base_angle_rad must be finite"):
        rig.skip_to(2.0, math.nan)
