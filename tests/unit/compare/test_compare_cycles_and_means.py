"""Cycle detection from the phase wrap, settle exclusion, period means and their uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.cycles import Cycle, CycleTracker, settled_cycles, wrap_times
from robochlam_nodes.compare.errors import CompareError
from robochlam_nodes.compare.means import (
    combine_cycle_means,
    covered_cycles,
    covered_s,
    cycle_means,
    interval_mean,
    period_mean,
    relative_residual,
)

OMEGA = 1.31
PERIOD = 2 * math.pi / OMEGA


def phase_samples(t0=3.0, periods=6.0, rate=37.0, phase0=0.0):
    t = t0 + np.arange(0.0, periods * PERIOD, 1.0 / rate)
    return t, np.mod(OMEGA * (t - t0) + phase0, 2 * math.pi)


def test_wrap_times_are_interpolated_to_the_phase_crossing():
    t, p = phase_samples(phase0=0.3)
    wraps = wrap_times(t, p)
    expected = 3.0 + (2 * math.pi * np.arange(1, 7) - 0.3) / OMEGA
    expected = expected[expected < t[-1]]
    np.testing.assert_allclose(wraps, expected, atol=1e-9)


def test_settled_cycles_exclude_two_periods_by_default():
    t, p = phase_samples()
    cycles = settled_cycles(wrap_times(t, p), start_s=3.0, period_s=PERIOD)
    # wraps at 1..5 periods after the start; cycles may start from 2 periods on: [2,3], [3,4], [4,5]
    assert len(cycles) == 3
    assert cycles[0].t_start_s == pytest.approx(3.0 + 2 * PERIOD)
    assert all(c.duration_s == pytest.approx(PERIOD) for c in cycles)
    assert len(settled_cycles(wrap_times(t, p), 3.0, PERIOD, settle_periods=0.0)) == 4


def test_tracker_matches_the_array_version_and_reports_new_conditions():
    t, p = phase_samples()
    tracker = CycleTracker()
    closed = []
    news = []
    for ti, pi in zip(t, p, strict=True):
        cycle, new = tracker.update(ti, pi, OMEGA, 0.435)
        news.append(new)
        if cycle is not None:
            closed.append(cycle)
    assert news[0] and not any(news[1:])
    expected = settled_cycles(wrap_times(t, p), 3.0, PERIOD)
    assert len(closed) == len(expected) == 3
    for got, want in zip(closed, expected, strict=True):
        assert got.t_start_s == pytest.approx(want.t_start_s, abs=1e-9)
        assert got.t_end_s == pytest.approx(want.t_end_s, abs=1e-9)


def test_tracker_restarts_settling_on_frequency_change_and_backwards_time():
    tracker = CycleTracker()
    t, p = phase_samples(periods=3.0)
    for ti, pi in zip(t, p, strict=True):
        tracker.update(ti, pi, OMEGA, 0.435)
    assert tracker.settled(t[-1])
    _, new = tracker.update(t[-1] + 0.01, 0.1, OMEGA * 1.1, 0.435)
    assert new and not tracker.settled(t[-1] + 0.02)
    _, new = tracker.update(t[0], 0.1, OMEGA * 1.1, 0.435)
    assert new and tracker.start_s == t[0]


def test_interval_mean_is_the_time_average_even_for_uneven_samples(rng):
    t = np.sort(rng.uniform(0.0, 10.0, 4000))
    v = 2.0 + np.sin(2 * math.pi * t / 2.5)
    # over a whole number of periods of the sine the mean is 2; piecewise-linear error ~ dt^2
    assert interval_mean(t, v, 1.0, 8.5) == pytest.approx(2.0, abs=2e-4)


def test_interval_mean_refuses_intervals_the_data_do_not_cover():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(CompareError, match="cover"):
        interval_mean(t, t, 0.5, 2.0)
    with pytest.raises(CompareError, match="after its start"):
        interval_mean(t, t, 0.5, 0.5)


def test_interval_mean_counts_a_gap_inside_the_interval_as_not_covered():
    # Samples stop for 0.5 s (lost, or a simulation that dropped time): the interpolant's line
    # across the gap is no measurement.
    t = np.concatenate([np.arange(0.0, 1.0, 0.001), np.arange(1.5, 3.0, 0.001)])
    assert covered_s(t, 0.0, 3.0) == pytest.approx(2.498)  # (0, 0.999) and (1.5, 2.999)
    assert covered_s(t, 1.6, 2.9) == pytest.approx(1.3)
    with pytest.raises(CompareError, match=r"cover 2\.5 s of the 3 s interval"):
        interval_mean(t, np.ones_like(t), 0.0, 3.0)
    # A gap of a tenth of the interval or less is sample spacing, not a gap.
    cycles = [Cycle(0.0, 0.9), Cycle(0.9, 1.8), Cycle(1.8, 2.7)]
    assert covered_cycles(t, cycles) == [cycles[0], cycles[2]]  # the second holds the gap
    # After a gap (ending at 1.5 s), the cycles of the next settle periods may be a transient.
    assert covered_cycles(t, cycles, settle_periods=0.5) == [cycles[0]]
    assert covered_cycles(t, cycles, settle_periods=0.3) == [cycles[0], cycles[2]]
    t = np.concatenate([np.arange(0.0, 1.0, 0.001), np.arange(1.5, 6.0, 0.001)])
    assert covered_s(t, 0.0, 5.999) == pytest.approx(5.999)
    assert interval_mean(t, 2.0 * t, 0.0, 5.999) == pytest.approx(5.999)


def test_period_mean_over_cycles_recovers_a_known_mean_with_noise(rng):
    t, p = phase_samples(periods=12, rate=500.0)
    force = 1.6e-3 + 1e-3 * np.sin(2 * p + 0.4) + rng.normal(0.0, 1e-4, t.size)
    cycles = settled_cycles(wrap_times(t, p), 3.0, PERIOD)
    result = period_mean(t, force, cycles, systematic_sigma=0.0)
    assert result.cycles == 9
    # noise 1e-4 N over ~2400 samples per cycle: the mean is good to a few 1e-6 N, and the
    # stated uncertainty (sem of the cycle means) is of that size
    assert result.mean == pytest.approx(1.6e-3, abs=5 * result.uncertainty + 1e-9)
    assert 2e-7 < result.uncertainty < 2e-6


def test_uncertainty_combines_spread_and_systematic_part():
    m = combine_cycle_means([1.0, 1.2, 0.8, 1.0], systematic_sigma=0.3)
    sem = np.std([1.0, 1.2, 0.8, 1.0], ddof=1) / 2.0
    assert m.mean == pytest.approx(1.0)
    assert m.uncertainty == pytest.approx(math.hypot(sem, 0.3))
    single = combine_cycle_means([2.0], systematic_sigma=0.1)
    assert (single.mean, single.uncertainty, single.cycles) == (2.0, 0.1, 1)
    with pytest.raises(CompareError, match="no whole settled cycle"):
        combine_cycle_means([])


def test_cycle_means_per_cycle_and_relative_residual():
    t = np.linspace(0.0, 4.0, 4001)
    v = np.where(t < 2.0, 1.0, 3.0)
    means = cycle_means(t, v, [Cycle(0.0, 1.0), Cycle(2.5, 3.5)])
    np.testing.assert_allclose(means, [1.0, 3.0], atol=1e-12)
    assert relative_residual(1.1, 1.0) == pytest.approx(0.1)
    assert relative_residual(-0.9, -1.0) == pytest.approx(0.1)
    assert relative_residual(1.0, 0.0) is None
