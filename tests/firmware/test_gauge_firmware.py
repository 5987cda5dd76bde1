"""The gauge firmware in simavr, read by the project's AdcStreamReader through the pty.

The harness drives A0 with ref + gain (offset + amplitude sin(2 pi f t)); the test recovers
gain, offset, amplitude and the sample instants from the stream alone, timed by the device
clock (t_us), and checks that no sample is missing.
"""

from __future__ import annotations

import numpy as np
import pytest

from robochlam_nodes.rig.adc_serial import AdcStreamReader

pytestmark = pytest.mark.firmware

OFFSET_UV, AMPLITUDE_UV, FREQUENCY_HZ, GAIN, REF_MV = 300.0, 2000.0, 7.0, 500.0, 2500.0
GAUGE_BAUD = 500_000
N_SAMPLES = 2500
BURST_CENTER_US = 392  # the firmware's t_us offset of a sample from its Timer1 tick


def _fit(t_s: np.ndarray, v: np.ndarray) -> tuple[float, float, float, float]:
    """Least squares v = a + b sin(w t) + c cos(w t): mean, amplitude, delay [s], rms residual."""
    w = 2 * np.pi * FREQUENCY_HZ
    design = np.column_stack([np.ones_like(t_s), np.sin(w * t_s), np.cos(w * t_s)])
    (a, b, c), *_ = np.linalg.lstsq(design, v, rcond=None)
    residual = v - design @ np.array([a, b, c])
    # b sin + c cos = A sin(w (t + delay))
    return float(a), float(np.hypot(b, c)), float(np.arctan2(c, b) / w), \
        float(np.sqrt(np.mean(residual**2)))


def test_reader_recovers_the_injected_bridge_waveform_at_1khz_without_gaps(sim_devices):
    gauge = sim_devices("gauge", "--wait-open", "--offset-uv", str(OFFSET_UV),
                        "--amplitude-uv", str(AMPLITUDE_UV), "--frequency-hz", str(FREQUENCY_HZ),
                        "--gain", str(GAIN), "--ref-mv", str(REF_MV))
    with AdcStreamReader(gauge.port, baudrate=GAUGE_BAUD) as reader:
        assert reader.wait_for(lambda s: s.stats.samples >= N_SAMPLES, timeout_s=90), \
            f"only {reader.status().stats.samples} samples:\n{gauge.output()}"
        samples = reader.drain()
        stats = reader.status().stats
    gauge.stop()

    # the boot banner is the only garbage; no gap, duplicate or restart
    assert stats.garbage_lines == 1
    assert (stats.gaps, stats.missing_samples, stats.duplicates, stats.restarts) == (0, 0, 0, 0)
    seq = np.array([s.seq for s in samples])
    t_us = np.array([s.t_us for s in samples])
    assert seq[0] == 0 and np.all(np.diff(seq) == 1)
    assert t_us[0] == 1000 + BURST_CENTER_US  # tick 1 + the burst centre
    # 1 kHz by the device clock: one sample per Timer1 millisecond
    assert np.all(np.diff(t_us) == 1000)

    t_s = t_us * 1e-6
    v = np.array([s.voltage_v for s in samples])
    mean, amplitude, delay_s, rms = _fit(t_s, v)
    expected_mean_v = (REF_MV + GAIN * OFFSET_UV * 1e-3) * 1e-3
    expected_amplitude_v = GAIN * AMPLITUDE_UV * 1e-6
    lsb_v = 5.0 / 1024
    assert mean == pytest.approx(expected_mean_v, abs=0.2 * lsb_v)  # offset
    assert amplitude == pytest.approx(expected_amplitude_v, rel=1e-3)  # gain x amplitude
    assert rms < 0.4 * lsb_v  # what is left is quantisation (LSB / sqrt(12) = 0.29 LSB)
    # t_us is the mean sample-and-hold instant of each burst on the device clock, which starts
    # with Timer1 at the end of the set-up, 0.50 ms after reset (the boot, a 25-clock first
    # conversion and the banner): the delay to the simulated time since reset; the same at the
    # start and the end (the device clock runs at the simulated 16 MHz)
    assert delay_s == pytest.approx(0.50e-3, abs=20e-6)
    half = len(t_s) // 2
    first, second = _fit(t_s[:half], v[:half])[2], _fit(t_s[half:], v[half:])[2]
    assert abs(first - second) < 10e-6


def test_at_115200_baud_whole_lines_are_dropped_and_counted_as_gaps_never_damaged(sim_devices):
    # 1000 lines/s of about 24 bytes need 24 kB/s; 115200 baud carries 11.5 kB/s (simavr's
    # UART, counting a parity bit, 10.5 kB/s): more than half the samples cannot be sent.
    gauge = sim_devices("gauge", "--wait-open", variant="gauge115200")
    with AdcStreamReader(gauge.port, baudrate=115200) as reader:
        assert reader.wait_for(lambda s: s.stats.samples >= 800, timeout_s=90), gauge.output()
        samples = reader.drain()
        stats = reader.status().stats
    gauge.stop()
    seq = np.array([s.seq for s in samples])
    span = int(seq[-1] - seq[0] + 1)
    assert stats.garbage_lines == 1  # the banner: no line arrives damaged
    assert stats.samples + stats.missing_samples == span  # every loss shows as a gap
    assert 0.4 < stats.missing_samples / span < 0.7
    # the samples that do arrive keep their device time
    assert np.all(np.array([s.t_us for s in samples]) == (seq + 1) * 1000 + BURST_CENTER_US)


def test_bridge_voltage_from_stdin_reaches_the_samples_with_the_stated_noise(sim_devices):
    gain, noise_uv = 1000.0, 20.0  # 20 mV per conversion at A0, 7.1 mV after the 8-average
    gauge = sim_devices("gauge", "--wait-open", "--bridge-stdin", "--gain", str(gain),
                        "--ref-mv", str(REF_MV), "--noise-uv", str(noise_uv), "--seed", "3",
                        stdin=True)
    levels_uv = (0.0, 500.0)
    means, stds = [], []
    with AdcStreamReader(gauge.port, baudrate=GAUGE_BAUD) as reader:
        for level in levels_uv:
            gauge.popen.stdin.write(f"{level}\n".encode())
            gauge.popen.stdin.flush()
            # the harness reads its input every 500 us of simulated time: skip 100 samples
            start = reader.status().stats.samples
            assert reader.wait_for(lambda s, n=start: s.stats.samples >= n + 100, timeout_s=60)
            reader.drain()
            assert reader.wait_for(lambda s, n=start: s.stats.samples >= n + 1100, timeout_s=60)
            v = np.array([s.voltage_v for s in reader.drain()])
            means.append(v.mean())
            stds.append(v.std())
        gauge.popen.stdin.write(b"not-a-number\n")  # counted, ignored: the level is held
        gauge.popen.stdin.close()
        gauge.wait_until(lambda: "bridge input closed: holding 500.000 uV" in gauge.output(),
                         timeout_s=30, what="the harness seeing its input close")
        start = reader.status().stats.samples
        assert reader.wait_for(lambda s: s.stats.samples >= start + 500, timeout_s=60)
        held = np.array([s.voltage_v for s in reader.drain()])
    assert gauge.stop() == 0
    assert "bridge lines=2 bad=1" in gauge.output()
    lsb_v = 5.0 / 1024
    sample_noise_v = gain * noise_uv * 1e-6 / np.sqrt(8)
    for level, mean, std in zip(levels_uv, means, stds, strict=True):
        expected_v = (REF_MV + gain * level * 1e-3) * 1e-3
        # 1000 samples: the mean's standard error is 0.05 LSB; quantisation adds no bias
        assert mean == pytest.approx(expected_v, abs=0.2 * lsb_v)
        # the noise per sample: 7.1 mV plus the quantisation's 1.4 mV in quadrature
        assert std == pytest.approx(np.hypot(sample_noise_v, lsb_v / np.sqrt(12)), rel=0.1)
    assert held.mean() == pytest.approx(means[1], abs=0.5 * lsb_v)
