"""Cycle detection from the phase wrap, settle exclusion, period means and their uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.cycles import Cycle, CycleTracker, settled_cycles, wrap_times
from robochlam_nodes.compare.errors import CompareError
from robochlam_nodes.compare.means import (
    chi2_survival,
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


def test_tracker_starts_a_condition_at_the_last_idle_sample_like_the_offline_conditions():
    # RUNNING reported one command after the wrap the protocol measures from: the first
    # settled cycle still starts on that wrap, live (tracker) and offline (settled_cycles).
    t, p = phase_samples(periods=5.0)
    dt = t[1] - t[0]
    tracker = CycleTracker()
    tracker.idle(t[0])
    closed = [c for ti, pi in zip(t[1:], p[1:], strict=True)
              if (c := tracker.update(ti, pi, OMEGA, 0.435)[0]) is not None]
    assert tracker.start_s == t[0]
    assert closed[0].t_start_s == pytest.approx(3.0 + 2 * PERIOD, abs=dt)
    # an idle sample a period or more before says nothing about the start
    tracker.idle(t[0] - 2 * PERIOD)
    tracker.update(t[0], p[0], OMEGA, 0.435)
    assert tracker.start_s == t[0]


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


def test_sample_noise_gives_the_white_noise_error_of_the_mean_over_many_trials(rng):
    # 500 trials of 3 cycles of a periodic signal with white noise 1e-4 N at 60 samples per
    # cycle: the stated uncertainty is sigma / sqrt(m), and 68 % of the means lie within it
    # (binomial 1-sigma of the fraction over 500 trials: 2 %; 5 % allowed).
    t, p = phase_samples(periods=5, rate=60.0 / PERIOD)
    cycles = settled_cycles(wrap_times(t, p), 3.0, PERIOD)
    assert len(cycles) == 3
    clean = 1.6e-3 + 1e-3 * np.sin(2 * p + 0.4) + 3e-4 * np.cos(4 * p)
    truth = period_mean(t, clean, cycles).mean
    inside, sigmas = 0, []
    for _ in range(500):
        m = period_mean(t, clean + rng.normal(0.0, 1e-4, t.size), cycles, sample_noise=True)
        inside += abs(m.mean - truth) < m.uncertainty
        sigmas.append(m.uncertainty)
        assert not m.scatter_exceeds_noise or m.scatter_p_value < 0.01
    assert np.median(sigmas) == pytest.approx(1e-4 / math.sqrt(3 * 60), rel=0.05)
    assert inside / 500 == pytest.approx(0.683, abs=0.05)


def test_one_cycle_has_a_statistical_uncertainty_from_its_samples(rng):
    t, p = phase_samples(periods=4, rate=200.0 / PERIOD)
    cycles = settled_cycles(wrap_times(t, p), 3.0, PERIOD)[:1]
    force = 1e-3 * np.sin(2 * p) + rng.normal(0.0, 1e-4, t.size)
    m = period_mean(t, force, cycles, systematic_sigma=2e-6, sample_noise=True)
    assert m.cycles == 1 and m.scatter_p_value is None
    assert m.noise_sigma == pytest.approx(1e-4, rel=0.15)
    assert m.statistical == pytest.approx(1e-4 / math.sqrt(m.samples), rel=0.15)
    assert m.uncertainty == pytest.approx(math.hypot(m.statistical, 2e-6))
    # the cycle means alone know nothing of the noise of one cycle
    assert period_mean(t, force, cycles, systematic_sigma=2e-6).uncertainty == 2e-6


def test_cycle_means_scattering_beyond_the_noise_are_flagged_and_widen_the_error(rng):
    t, p = phase_samples(periods=9, rate=100.0 / PERIOD)
    cycles = settled_cycles(wrap_times(t, p), 3.0, PERIOD)
    # a mean that jumps between cycles (not steady) by 50x the noise's error of a cycle mean
    level = 1e-3 + 5e-4 * (np.floor((t - 3.0) / PERIOD) % 2)
    m = period_mean(t, level + rng.normal(0.0, 1e-4, t.size), cycles, sample_noise=True)
    assert m.scatter_exceeds_noise and m.scatter_p_value < 1e-6
    sem = np.std(m.cycle_means, ddof=1) / math.sqrt(m.cycles)
    assert m.statistical == pytest.approx(sem)


def test_chi2_survival_matches_the_tabulated_quantiles():
    # chi^2 tables: P(chi^2_k >= x) = 0.05 at x = 3.841 (k=1), 5.991 (2), 7.815 (3), 18.307 (10)
    for k, x in ((1, 3.841), (2, 5.991), (3, 7.815), (10, 18.307)):
        assert chi2_survival(x, k) == pytest.approx(0.05, abs=2e-4)
    assert chi2_survival(0.0, 5) == 1.0
    with pytest.raises(ValueError, match="dof"):
        chi2_survival(1.0, 0)
