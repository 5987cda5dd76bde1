"""DeviceClockCheck: a device clock that freezes, runs at half rate or fast is a fault once it
has held 2 s, with its length; a good clock with latency jitter, or a node draining a backlog,
is none."""

import math

import numpy as np
import pytest

from robochlam_nodes.rig.device_clock import DeviceClockCheck, DeviceClockConfig

DT = 0.05  # one batch every 50 ms


def _feed(check, device, t0=0.0, t1=30.0, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(round((t1 - t0) / DT)):
        host = t0 + k * DT
        latency = 0.002 + 0.02 * rng.random()  # serial latency and batching jitter
        out.append((host, check.update(host + latency, device(host))))
    return out


def test_a_good_clock_with_jitter_is_never_a_fault():
    assert all(f is None for _, f in _feed(DeviceClockCheck(), lambda t: 100.0 + t))


@pytest.mark.parametrize(("name", "device", "word"), [
    ("frozen", lambda t: 100.0 + min(t, 10.0), "frozen"),
    ("half rate", lambda t: 100.0 + (t if t < 10.0 else 10.0 + 0.5 * (t - 10.0)), "0.50 x"),
    ("fast", lambda t: 100.0 + (t if t < 10.0 else 10.0 + 1.1 * (t - 10.0)), "1.10 x"),
])
def test_a_frozen_slow_or_fast_clock_is_a_fault_with_its_length(name, device, word):
    out = _feed(DeviceClockCheck(), device)
    faults = [(t, f) for t, f in out if f is not None]
    assert faults, name
    first_t, first = faults[0]
    assert not first.ended
    assert 10.0 + 2.0 <= first_t <= 10.0 + 5.0 + 2.0 + DT  # held 2 s (rate: a 5 s window)
    last = faults[-1][1]
    assert last.length_s == pytest.approx(30.0 - first.start_s, abs=2 * DT)
    assert word in last.describe()


def test_a_node_draining_a_backlog_after_a_stop_is_no_clock_fault():
    check = DeviceClockCheck()
    out = []
    for k in range(round(30.0 / DT)):
        host = k * DT
        # Stopped from 10 s to 20 s; then 0.5 s of catching up through the backlog.
        if 10.0 <= host < 20.0:
            continue
        behind = max(0.0, 10.0 * (1.0 - (host - 20.0) / 0.5)) if host >= 20.0 else 0.0
        out.append(check.update(host + 0.005, 100.0 + host - behind))
    assert all(f is None for f in out)


def test_a_fault_that_ends_is_reported_ended_once_with_its_length():
    check = DeviceClockCheck(DeviceClockConfig(window_s=2.0))
    # 10 % fast from 5 s to 15 s, then the right rate again.
    out = _feed(check, lambda t: 100.0 + t + 0.1 * min(max(t - 5.0, 0.0), 10.0), t1=25.0)
    ended = [(t, f) for t, f in out if f is not None and f.ended]
    assert len(ended) == 1
    t_end, fault = ended[0]
    assert 15.0 <= t_end <= 15.0 + 2.0 + DT  # the window no longer spans the fast part
    assert 5.0 <= fault.start_s <= 6.0
    assert fault.length_s == pytest.approx(t_end - fault.start_s, abs=0.05)
    assert all(f is None for t, f in out if t > t_end)


def test_thresholds_must_be_finite_and_positive():
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="persist_s"):
            DeviceClockConfig(persist_s=bad)
