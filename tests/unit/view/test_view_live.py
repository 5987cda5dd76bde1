"""The dashboard state: bounded series, per-client cursors, Fig. 2 points, worst diagnostics."""

from types import SimpleNamespace

import numpy as np
import pytest
from manual_clock import ManualClock

from robochlam_nodes.bags.messages import header, make
from robochlam_nodes.view.live import BinnedSeries, Cursor, LiveState


def test_series_average_into_bins_and_keep_only_the_window():
    series = BinnedSeries(window_s=2.0, bin_s=0.01)
    t = np.arange(0, 60.0, 0.001)  # one minute at 1 kHz
    for ti in t:
        series.add(float(ti), float(np.sin(ti)))
    assert len(series) <= series.max_points == 201
    ts, vs = series.since(0)
    assert ts[-1] - ts[0] <= 2.0
    # each point is the mean of its ten samples, stamped at the middle of its bin
    k = len(ts) // 2
    samples = np.sin(np.arange(round(ts[k] / 0.001) - 5, round(ts[k] / 0.001) + 5) * 0.001)
    assert vs[k] == pytest.approx(samples.mean(), abs=1e-9)


def test_series_skip_non_finite_samples_and_restart_when_time_goes_back():
    series = BinnedSeries(window_s=5.0, bin_s=0.1)
    for i in range(30):
        series.add(i * 0.05, float("nan") if i == 3 else 1.0)
    assert all(v == 1.0 for v in series.since(0)[1])
    epoch = series.epoch
    series.add(0.0, 2.0)  # a replay starting over
    assert series.epoch == epoch + 1 and len(series) == 0


def test_a_cursor_gets_each_thrust_point_once_and_a_reset_after_a_restart():
    state = LiveState(window_s=20.0, bin_s=0.01)
    cursor = Cursor()
    for i in range(100):
        state.add_thrust("measured", 10.0 + i * 0.001, 1e-3)
    first = state.update_for(cursor)
    assert first["reset"] and len(first["measured"]["t"]) == 9  # the tenth bin is still open
    for i in range(100, 200):
        state.add_thrust("measured", 10.0 + i * 0.001, 2e-3)
    second = state.update_for(cursor)
    assert not second["reset"]
    assert second["measured"]["t"][0] > first["measured"]["t"][-1]
    assert state.update_for(cursor)["measured"]["t"] == []
    state.add_thrust("measured", 1.0, 0.0)
    assert state.update_for(cursor)["reset"]


def test_an_update_says_how_far_the_newest_measured_thrust_is_behind_the_clock():
    clock = ManualClock(1000.0)
    state = LiveState(clock=clock)
    assert state.snapshot()["measured_behind_s"] is None  # nothing measured yet
    for i in range(100):
        state.add_thrust("measured", 900.0 + i * 0.001, 1e-3)
        state.add_thrust("predicted", 1000.0 + i * 0.001, 1e-3)
    update = state.snapshot()
    assert update["measured_behind_s"] == pytest.approx(1000.0 - 900.099)
    # The measured series keeps its own last window: the page can draw it on its time axis.
    assert len(update["measured"]["t"]) == 9 and update["measured"]["t"][-1] < 900.1
    clock.t = 900.0  # on time (or ahead, by a lead): never negative
    assert state.snapshot()["measured_behind_s"] == 0.0


def test_a_client_that_misses_frames_counts_them_as_skipped():
    state = LiveState()
    cursor = Cursor()
    assert state.frame_for(cursor) is None
    state.set_frame(1.0, b"\xff\xd8a")
    assert state.frame_for(cursor).jpeg == b"\xff\xd8a"
    assert state.frame_for(cursor) is None  # already had it
    for k in range(5):
        state.set_frame(2.0 + k, b"\xff\xd8b")
    assert state.frame_for(cursor).seq == 6
    assert (cursor.frames_sent, cursor.frames_skipped) == (2, 4)


def _prediction(mean_n, calf, amplitude=0.435, omega=1.31, ell=2.2):
    return make("robochlam_msgs/msg/ThrustPrediction", header=header(1.0), method="nonlinear",
                mean_force=mean_n, dimensionless_length=ell, dimensionless_force=calf,
                amplitude=amplitude, angular_frequency=omega, converged=True)


def _residuals(mean_n, sigma_n, cycles=3, settled=True):
    return make("robochlam_msgs/msg/Residuals", header=header(2.0), measured_mean_force=mean_n,
                measured_mean_force_uncertainty=sigma_n, predicted_mean_force=1.6e-3,
                cycles=cycles, settled=settled)


def test_period_means_become_fig2_points_scaled_like_the_prediction():
    state = LiveState()
    state.set_prediction(_prediction(1.6e-3, 0.24))
    state.set_residuals(_residuals(1.7e-3, 0.02e-3, settled=False))
    assert state.update_for(Cursor())["points"] == []  # transients are not a point
    state.set_residuals(_residuals(1.7e-3, 0.02e-3))
    (point,) = state.update_for(Cursor())["points"]
    assert point["measured"] == pytest.approx(1.7e-3 * 0.24 / 1.6e-3)
    assert point["uncertainty"] == pytest.approx(0.02e-3 * 0.24 / 1.6e-3)
    assert point["dimensionless_length"] == 2.2 and point["cycles"] == 3
    state.set_prediction(_prediction(1.0e-3, 0.20, omega=0.5, ell=1.73))
    state.set_residuals(_residuals(1.1e-3, 0.0))
    state.set_residuals(_residuals(1.2e-3, 0.0, cycles=4))  # the same condition, more cycles
    points = state.update_for(Cursor())["points"]
    assert [p["angular_frequency"] for p in points] == [0.5, 1.31]
    assert points[0]["measured"] == pytest.approx(0.24) and points[0]["cycles"] == 4


def test_worst_diagnostics_come_first_and_old_entries_expire():
    state = LiveState(diagnostics_max_age_s=30.0)
    status = lambda level, name: SimpleNamespace(level=bytes([level]), name=name,  # noqa: E731
                                                 message=f"{name} says", hardware_id="")
    state.set_diagnostics([status(0, "a"), status(2, "b"), status(1, "c")], now_s=100.0)
    state.set_diagnostics([status(1, "d")], now_s=125.0)
    names = [d["name"] for d in state.worst_diagnostics(n=3, now_s=126.0)]
    assert names == ["b", "c", "d"]
    assert [d["name"] for d in state.worst_diagnostics(now_s=140.0)] == ["d"]
    assert state.worst_diagnostics(now_s=140.0)[0]["level_name"] == "WARN"


def test_a_frame_gets_the_shapes_of_its_own_time():
    state = LiveState()
    for k in range(10):
        state.set_shape("measured", 5.0 + k / 30, [[float(k), 0.0]], True)
        state.set_shape("predicted", 5.0 + k / 100, [[float(k), 1.0]], True)
    near = state.shapes_near(5.0 + 4 / 30)
    assert near["measured"]["pixels"] == [[4.0, 0.0]]
    assert near["predicted"]["stamp"] == pytest.approx(5.09)  # the newest is the closest
    assert "predicted" not in state.shapes_near(5.3)  # none within 0.1 s
    assert state.shapes_near(99.0) == {}
