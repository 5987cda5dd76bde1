"""Strain gauge: calibration fit and file, tare, drift correction, provisional flags."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from robochlam_nodes.compare.cycles import Cycle
from robochlam_nodes.rig.errors import GaugeCalibrationError, TrialError
from robochlam_nodes.rig.strain_gauge import (
    GaugeCalibration,
    NoLoadAccumulator,
    StrainGaugeConverter,
    correct_drift,
    fit_calibration,
    load_gauge_calibration,
    save_gauge_calibration,
    tare,
)


def test_calibration_fit_recovers_known_gain_within_its_standard_error(rng):
    gain, offset = 250.0, 0.012  # N/V, V
    loads = np.repeat(np.linspace(0.0, 0.02, 6), 4)
    sigma = 0.5e-6
    volts = offset + loads / gain + rng.normal(0.0, sigma, loads.size)
    fit = fit_calibration(loads, volts)
    cal = fit.calibration
    assert abs(cal.gain_n_per_v - gain) < 4 * cal.gain_stderr_n_per_v
    assert cal.gain_stderr_n_per_v / gain < 0.01
    assert abs(cal.offset_v - offset) < 4 * cal.offset_stderr_v
    assert fit.residual_std_v == pytest.approx(sigma, rel=0.4)


def test_calibration_standard_error_matches_the_scatter_of_repeated_fits(rng):
    loads = np.repeat(np.linspace(0.0, 0.02, 5), 3)
    fits = [fit_calibration(loads, 0.01 + loads / 250.0 + rng.normal(0, 1e-6, loads.size))
            for _ in range(300)]
    gains = np.array([f.calibration.gain_n_per_v for f in fits])
    stderr = np.mean([f.calibration.gain_stderr_n_per_v for f in fits])
    assert np.std(gains) == pytest.approx(stderr, rel=0.2)


def test_calibration_fit_rejects_degenerate_input():
    with pytest.raises(GaugeCalibrationError, match=">= 3"):
        fit_calibration([0.0, 1.0], [0.0, 1.0])
    with pytest.raises(GaugeCalibrationError, match="not all be equal"):
        fit_calibration([1.0, 1.0, 1.0], [0.1, 0.2, 0.3])


def test_calibration_file_round_trip_and_errors(tmp_path):
    cal = GaugeCalibration(-180.5, 0.0031, 1.2, 4e-6)
    path = tmp_path / "gauge.yaml"
    save_gauge_calibration(cal, path)
    assert load_gauge_calibration(path) == cal
    path.write_text(yaml.safe_dump({"gain_n_per_v": 10.0, "offset_v": 0.0, "colour": 1}))
    with pytest.raises(GaugeCalibrationError, match="unknown: \\['colour'\\]"):
        load_gauge_calibration(path)
    path.write_text(yaml.safe_dump({"gain_n_per_v": 0.0, "offset_v": 0.0}))
    with pytest.raises(GaugeCalibrationError, match="gain_n_per_v must be finite and non-zero"):
        load_gauge_calibration(path)
    with pytest.raises(GaugeCalibrationError, match="cannot read"):
        load_gauge_calibration(tmp_path / "missing.yaml")
    stated = GaugeCalibration(0.5, 0.05, drift_spec_v_per_s=2e-6)
    save_gauge_calibration(stated, path)
    assert load_gauge_calibration(path).drift_spec_v_per_s == 2e-6
    path.write_text(yaml.safe_dump({"gain_n_per_v": 0.5, "offset_v": 0.0,
                                    "drift_spec_v_per_s": -1e-6}))
    with pytest.raises(GaugeCalibrationError, match="drift_spec_v_per_s must be >= 0 V/s"):
        load_gauge_calibration(path)


def test_provisional_samples_carry_the_stated_drift_since_their_zero():
    # 0.5 N/V and a stated drift of 2e-6 V/s: 1e-6 N/s of allowance per second since the zero.
    cal = GaugeCalibration(0.5, 0.05, offset_stderr_v=1e-6, drift_spec_v_per_s=2e-6)
    conv = StrainGaugeConverter(cal)
    # No tare: the calibration's zero, counted from the gauge's first sample.
    first, later = conv.process(10.0, 0.05), conv.process(40.0, 0.05)
    assert first.uncertainty_n == pytest.approx(0.5 * 1e-6)
    assert later.uncertainty_n == pytest.approx(0.5 * math.hypot(1e-6, 2e-6 * 30.0))
    # In a trial: the start tare's noise and standard error, and the drift since its mid-time.
    start = tare(50.0 + np.arange(1000) * 1e-3, 0.05 + 1e-4 * np.sin(np.arange(1000.0)))
    conv.begin_trial(start)
    sample = conv.process(start.t_s + 20.0, 0.06)
    assert sample.uncertainty_n == pytest.approx(
        0.5 * math.sqrt(start.noise_v**2 + start.sem_v**2 + (2e-6 * 20.0) ** 2))
    # No stated drift: no allowance (as before).
    plain = StrainGaugeConverter(GaugeCalibration(0.5, 0.05, offset_stderr_v=1e-6))
    plain.process(0.0, 0.05)
    assert plain.process(100.0, 0.05).uncertainty_n == pytest.approx(0.5e-6)


def test_tare_is_mean_and_std_of_no_load_samples(rng):
    t = np.arange(500) * 1e-3
    v = 0.01 + rng.normal(0.0, 1e-4, t.size)
    reading = tare(t, v)
    assert reading.zero_v == pytest.approx(np.mean(v))
    assert reading.noise_v == pytest.approx(np.std(v, ddof=1))
    assert reading.sem_v == pytest.approx(reading.noise_v / math.sqrt(500))
    assert reading.t_s == pytest.approx(0.2495)


def test_no_load_accumulator_collects_its_window():
    acc = NoLoadAccumulator(1.0, 0.5)
    done = [acc.add(t, 0.1 + t) for t in np.arange(0.9, 1.7, 0.01)]
    assert done.index(True) == 60  # first sample at t >= 1.5
    assert acc.samples == 50
    assert acc.result().t_s == pytest.approx(1.245)


def test_drift_correction_recovers_a_known_linear_drift(rng):
    gain = 200.0
    cal = GaugeCalibration(gain, 0.0)
    noise = 5e-5
    drift_rate = 2e-5  # V/s
    v0 = 0.01

    def zero(t):
        return v0 + drift_rate * t

    t_start = np.arange(0.0, 2.0, 1e-3)
    t_trial = np.arange(2.0, 62.0, 1e-3)
    t_end = np.arange(62.0, 64.0, 1e-3)
    true_force = 1e-3 * (1.0 + np.sin(2.0 * t_trial))
    start = tare(t_start, zero(t_start) + rng.normal(0, noise, t_start.size))
    end = tare(t_end, zero(t_end) + rng.normal(0, noise, t_end.size))
    volts = zero(t_trial) + true_force / gain + rng.normal(0, noise, t_trial.size)
    trial = correct_drift(cal, start, end, t_trial, volts)
    # the drift estimate follows the injected drift within the zero's standard error
    true_drift = zero(t_trial) - zero(start.t_s)
    sigma_zero = math.hypot(start.sem_v, end.sem_v)
    assert np.max(np.abs(trial.drift_v - true_drift)) < 4 * sigma_zero
    period = math.pi  # of sin(2 t)
    m = trial.period_mean([Cycle(2.0 + k * period, 2.0 + (k + 1) * period) for k in range(19)])
    mean, sigma = m.mean, m.uncertainty
    assert abs(mean - np.mean(true_force)) < 4 * sigma
    # without the correction the mean is biased by the mean drift (30 s x rate x gain)
    uncorrected = np.mean(cal.force(volts, start.zero_v))
    assert abs(uncorrected - np.mean(true_force)) > 20 * sigma
    assert np.all(trial.uncertainty_n > gain * noise * 0.99)


def test_converter_flags_live_samples_provisional_and_corrects_at_trial_end(rng):
    cal = GaugeCalibration(100.0, 0.0)
    conv = StrainGaugeConverter(cal)
    outside = conv.process(0.0, 0.001)
    assert outside.provisional and outside.trial == 0
    start = tare(np.arange(10) * 0.01, 0.002 + rng.normal(0, 1e-5, 10))
    assert conv.begin_trial(start) == 1
    with pytest.raises(TrialError, match="still open"):
        conv.begin_trial(start)
    live = [conv.process(0.1 + k * 0.01, 0.003 + 1e-6 * k) for k in range(100)]
    assert all(r.provisional and r.drift_v == 0.0 and r.zero_voltage_v == start.zero_v
               for r in live)
    assert live[0].force_n == pytest.approx(100.0 * (0.003 - start.zero_v))
    early_end = tare(np.array([0.0, 0.01]), np.array([0.002, 0.002]))
    with pytest.raises(TrialError, match="stays open"):
        conv.end_trial(early_end)
    end = tare(1.2 + np.arange(10) * 0.01, 0.0025 + rng.normal(0, 1e-5, 10))
    corrected = conv.end_trial(end)
    assert not conv.in_trial
    readings = corrected.readings()
    assert len(readings) == 100 and not any(r.provisional for r in readings)
    assert readings[-1].drift_v > readings[0].drift_v
    with pytest.raises(TrialError, match="no trial"):
        conv.end_trial(end)
