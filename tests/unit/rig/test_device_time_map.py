"""DeviceTimeMap: sample stamps keep the device spacing, never go back when the offset falls
(late first batches on a loaded machine), converge on the smallest offset, and start afresh
when the device clock goes back."""

import numpy as np
import pytest

from robochlam_nodes.rig.device_clock import OFFSET_SLEW, DeviceTimeMap

PERIOD = 0.001  # a 1 kHz ADC


def _stream(latencies_s, per_batch=20, device_t0=5.0, host_t0=100.0):
    """Stamps of batches of ``per_batch`` samples, batch k received ``latencies_s[k]`` late."""
    time_map, stamps, device_t = DeviceTimeMap(), [], device_t0
    for latency in latencies_s:
        times = device_t + PERIOD * np.arange(per_batch)
        device_t = times[-1] + PERIOD
        time_map.batch(host_t0 - device_t0 + times[-1] + latency, times[-1])
        stamps += [time_map.stamp(t) for t in times]
    return np.array(stamps), time_map


def test_a_falling_offset_never_stamps_a_sample_before_the_last_one():
    # 80 ms late at first, then 2 ms: applied at once, the fall would step the stamps 78 ms back.
    stamps, time_map = _stream([0.080, 0.060, 0.002] + [0.002 + 0.003 * (k % 3) for k in range(50)])
    steps = np.diff(stamps)
    assert steps.min() >= (1.0 - OFFSET_SLEW) * PERIOD - 1e-12
    assert time_map.offset == pytest.approx(100.0 - 5.0 + 0.002)
    # Caught up: the last samples are stamped with the smallest offset and the device spacing.
    assert stamps[-1] == pytest.approx(100.0 + 53 * 20 * PERIOD - PERIOD + 0.002)
    assert steps[-20:] == pytest.approx(PERIOD)


def test_steady_latency_keeps_the_device_spacing_exactly():
    stamps, _ = _stream([0.004] * 10)
    assert np.diff(stamps) == pytest.approx(PERIOD, abs=1e-9)


def test_a_restarted_device_starts_the_offset_afresh_and_stamps_do_not_go_back():
    time_map = DeviceTimeMap()
    time_map.batch(100.010, 50.0)
    old = [time_map.stamp(50.0 - PERIOD * k) for k in (2, 1, 0)]
    time_map.batch(100.030, 0.002)  # the replugged device counts from 0 again
    new = [time_map.stamp(t) for t in (0.0, 0.001, 0.002)]
    assert time_map.offset == pytest.approx(100.028)
    assert new[-1] == pytest.approx(100.030)
    assert np.all(np.diff(old + new) >= 0.0)
