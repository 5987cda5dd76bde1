"""The Comparator: period means over settled cycles, residuals, shape difference, resets, status."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.comparator import Comparator, ComparatorConfig, StatusLevel
from robochlam_nodes.records import TailShape

OMEGA = 2.0
AMP = 0.435
PERIOD = 2 * math.pi / OMEGA
MEAN = 1.6e-3


def predicted_force(phase):
    return MEAN + 1.2e-3 * np.sin(2 * phase + 0.7)


def feed(comp: Comparator, t0: float, periods: float, bias: float, rng=None, noise=0.0,
         gap=None, transient=None):
    """Actuation and prediction at 50 Hz, measurement at 400 Hz = prediction * (1 + bias).

    ``gap``: (t0, t1) without measured samples; ``transient(t)``: a factor on the measurement.
    """
    tm = t0 + np.arange(0.0, periods * PERIOD, 1 / 400)
    if gap is not None:
        tm = tm[(tm <= gap[0]) | (tm >= gap[1])]
    ta = t0 + np.arange(0.0, periods * PERIOD, 1 / 50)
    events = [(t, "a") for t in ta] + [(t, "m") for t in tm]
    events.sort(key=lambda e: (e[0], e[1]))
    for t, kind in events:
        phase = (OMEGA * (t - t0)) % (2 * math.pi)
        if kind == "a":
            comp.on_actuation(t, phase, OMEGA, AMP)
            comp.on_predicted(t, float(predicted_force(phase)))
        else:
            f = float(predicted_force(phase)) * (1 + bias)
            if transient is not None:
                f *= transient(t)
            if rng is not None:
                f += rng.normal(0.0, noise)
            comp.on_measured(t, f)


def test_period_means_and_relative_residual_over_settled_cycles(rng):
    comp = Comparator(ComparatorConfig(tolerance_s=0.02))
    feed(comp, 10.0, 7.0, bias=0.1, rng=rng, noise=5e-5)
    r = comp.residuals(10.0 + 7 * PERIOD)
    # 7 periods, 2 excluded, wraps at 1..6 periods: cycles [2,3] .. [5,6] are whole: 4
    assert r.settled and r.cycles == 4
    assert r.predicted_mean_force_n == pytest.approx(MEAN, rel=1e-3)
    assert r.measured_mean_force_n == pytest.approx(1.1 * MEAN, rel=2e-3)
    assert r.relative_mean_residual == pytest.approx(0.1, abs=3e-3)
    assert r.residual_mean_force_n == pytest.approx(0.1 * MEAN, rel=3e-2)
    assert 0.0 < r.measured_mean_force_uncertainty_n < 1e-5
    # instantaneous: the latest measured sample paired with a prediction within 20 ms
    assert r.measured_force_n is not None and r.predicted_force_n is not None
    assert r.residual_force_n == pytest.approx(r.measured_force_n - r.predicted_force_n)


def test_transients_are_excluded_until_two_periods_have_passed():
    comp = Comparator()
    feed(comp, 0.0, 2.9, bias=0.0)
    r = comp.residuals(2.9 * PERIOD)
    assert not r.settled and r.cycles == 0 and r.measured_mean_force_n is None
    level, message = comp.status()
    assert level == StatusLevel.OK and "settling" in message


def test_time_going_backwards_resets_windows_instead_of_mixing():
    comp = Comparator()
    feed(comp, 100.0, 6.0, bias=0.5)  # first pass of a looping bag: measured 50 % high
    assert comp.residuals(0.0).relative_mean_residual == pytest.approx(0.5, abs=1e-2)
    feed(comp, 100.0, 6.0, bias=0.0)  # the loop starts again at the same stamps
    r = comp.residuals(0.0)
    assert comp.stats.resets >= 1
    assert r.cycles == 3
    assert r.relative_mean_residual == pytest.approx(0.0, abs=1e-3)


def test_frequency_change_starts_a_new_condition():
    comp = Comparator()
    feed(comp, 0.0, 6.0, bias=0.2)
    t = 6.0 * PERIOD + 0.01
    comp.on_actuation(t, 0.0, OMEGA * 1.5, AMP)
    assert comp.residuals(t).cycles == 0


def test_buffers_stay_bounded_on_long_runs():
    config = ComparatorConfig(buffer_size=2048, max_cycles=3)
    comp = Comparator(config)
    feed(comp, 0.0, 12.0, bias=0.0)
    assert len(comp._measured.t) <= 2048 and len(comp._predicted.t) <= 2048
    assert comp.residuals(0.0).cycles == 3


def test_cycles_longer_than_the_buffer_are_dropped_and_counted():
    comp = Comparator(ComparatorConfig(buffer_size=256))
    feed(comp, 0.0, 6.0, bias=0.0)  # a period holds ~1260 measured samples
    assert comp.residuals(0.0).cycles == 0
    assert comp.stats.dropped_cycles >= 3
    assert "dropped" in comp.status()[1]


def shape(t, offset, n=41, length=0.2):
    x = np.linspace(0.0, length, n)
    return TailShape(t, x, x, offset + 0.05 * x, length_m=length)


def test_shape_difference_of_paired_frames_and_its_time_average():
    comp = Comparator(ComparatorConfig(tolerance_s=0.01))
    for k in range(10):
        comp.on_shape_predicted(shape(0.1 * k, 0.0))
        comp.on_shape_measured(shape(0.1 * k + 0.002, 1e-3 * (k % 2)))
    comp.on_shape_predicted(shape(1.0, 0.0))
    r = comp.residuals(1.0)
    one = 1e-3 / (0.2 * math.sqrt(41))
    assert r.shape_difference == pytest.approx(one)  # k = 9 is odd
    assert r.mean_shape_difference == pytest.approx(one / 2)


def test_invalid_shapes_are_skipped_and_counted():
    comp = Comparator()
    comp.on_shape_measured(TailShape.invalid(0.0, "tail not found"))
    assert comp.stats.shapes_rejected == 1
    assert comp.residuals(0.0).mean_shape_difference is None


def test_status_levels_follow_the_thresholds():
    config = ComparatorConfig(warn_relative_residual=0.05, error_relative_residual=0.3)
    for bias, level in ((0.01, StatusLevel.OK), (0.1, StatusLevel.WARN), (0.5, StatusLevel.ERROR)):
        comp = Comparator(config)
        feed(comp, 0.0, 6.0, bias=bias)
        got, message = comp.status()
        assert got == level, message
        assert "relative mean residual" in message


def test_status_warns_without_data():
    comp = Comparator()
    assert comp.status() == (StatusLevel.WARN, "no measured thrust received")
    comp.on_measured(0.0, 1.0)
    assert comp.status() == (StatusLevel.WARN, "no predicted thrust received")


def test_non_finite_samples_are_ignored():
    comp = Comparator()
    comp.on_measured(0.0, float("nan"))
    comp.on_predicted(float("inf"), 1.0)
    assert comp.residuals(0.0).measured_force_n is None


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"tolerance_s": -0.1}, "tolerance_s must be >= 0"),
        ({"buffer_size": 3}, "buffer_size must be >= 16"),
        ({"warn_relative_residual": 0.5, "error_relative_residual": 0.2},
         "error_relative_residual"),
        ({"settle_periods": -1.0}, "settle_periods"),
    ],
)
def test_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ComparatorConfig(**kwargs)


def test_shapes_of_the_transient_are_left_out_of_the_time_average():
    comp = Comparator(ComparatorConfig(tolerance_s=0.01, settle_periods=2.0))
    omega = 2 * math.pi  # period 1 s: settled from t = 2 s
    for k in range(40):
        t = 0.1 * k
        comp.on_actuation(t, (omega * t) % (2 * math.pi), omega, 0.435)
        # A large difference while settling, a small one after.
        comp.on_shape_predicted(shape(t, 0.0))
        comp.on_shape_measured(shape(t + 0.002, 1e-2 if t < 2.0 else 1e-3))
    comp.on_shape_predicted(shape(4.0, 0.0))
    r = comp.residuals(4.0)
    assert r.mean_shape_difference == pytest.approx(1e-3 / (0.2 * math.sqrt(41)))


def test_a_gap_in_the_measured_thrust_leaves_its_cycle_and_the_transient_after_it_out():
    """A virtual rig that dropped simulated time: no samples in the span, a transient after."""
    comp = Comparator(ComparatorConfig(tolerance_s=0.02, gap_s=0.1))
    periods, gap = 12.0, (4.3 * PERIOD, 4.6 * PERIOD)
    # The tail restarted at rest: half the thrust for a period after the gap.
    feed(comp, 0.0, periods, bias=0.1, gap=gap,
         transient=lambda t: 0.5 if gap[1] <= t < gap[1] + PERIOD else 1.0)
    r = comp.residuals(periods * PERIOD)
    # Settled whole cycles [2,3] .. [10,11]: 9; [4,5] holds the gap and [5,6], [6,7] start
    # within two periods after it: 6 averaged, and the mean is the untouched one.
    assert r.cycles == 6
    assert r.relative_mean_residual == pytest.approx(0.1, abs=1e-3)
    _, reason = comp.status()
    assert "3 cycles left out at gaps in the measured thrust" in reason

