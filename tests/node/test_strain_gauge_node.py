"""The strain-gauge node against a fake ADC on a pseudo-terminal: garbage, lost bytes, unplug."""

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.time import Time

from robochlam_msgs.msg import StrainGauge, ThrustBatch
from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.nodes.strain_gauge_node import (
    READERS_REFRESH_S,
    StrainGaugeNode,
    reading_to_msg,
)
from robochlam_nodes.rig.device_clock import OFFSET_SLEW
from robochlam_nodes.rig.gauge_records import AdcSample
from robochlam_nodes.rig.strain_gauge import StrainGaugeConverter
from robochlam_nodes.ros.convert import stamp_to_seconds, thrust_to_wrench

DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def test_node_publishes_every_intact_sample_and_reports_damage_and_reconnects(ros, tmp_path):
    link = tmp_path / "adc"
    device = PtyAdcDevice(link, microvolts=lambda seq: 50_000 + 10 * seq)
    device.connect()
    node = ros.add(
        StrainGaugeNode(
            context=ros.context,
            parameter_overrides=[
                Parameter("port", value=str(link)),
                Parameter("reliable", value=True),
            ],
        )
    )
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", DEEP)
    try:
        ros.spin_until(
            lambda: node.lifecycle_state == "active"
            and node.reader.status().state.value == "connected",
            timeout_s=30,
            what="reader connected",
        )
        intact = device.emit(50, drop_byte_in=frozenset({10, 20}))
        device.emit_raw(b"#### garbage ####\n")
        ros.spin_until(lambda: len(readings) >= len(intact), timeout_s=30, what="first block")
        device.disconnect()
        ros.spin_until(
            lambda: node.reader.status().state.value != "connected",
            timeout_s=30,
            what="link loss noticed",
        )
        device.connect()
        ros.spin_until(
            lambda: node.reader.status().state.value == "connected",
            timeout_s=30,
            what="reconnected",
        )
        intact += device.emit(30)
        ros.spin_until(lambda: len(readings) >= len(intact), timeout_s=30, what="second block")
        ros.spin_for(0.2)
    finally:
        device.disconnect()
    assert len(readings) == len(intact) == 78  # 50 - 2 damaged + 30: nothing intact lost
    volts = [r.voltage for r in readings]
    assert volts == [s.voltage_v for s in intact]
    status = node.reader.status()
    assert status.reconnects >= 1
    assert status.stats.garbage_lines + status.stats.partial_lines >= 3
    # calibration of the virtual rig: 0.5 N/V about 0.05 V
    assert abs(readings[0].force - 0.5 * (readings[0].voltage - 0.05)) < 1e-12
    assert all(r.provisional for r in readings)


class _Batches:
    """A gauge source handing over prepared batches, one per drain."""

    def __init__(self, batches):
        self.batches = list(batches)

    def drain(self, max_samples=None):
        return self.batches.pop(0) if self.batches else []


class _Clock:
    """A clock read once per drain: the receive times [s] of the batches."""

    def __init__(self, times_s):
        self.times_ns = [round(t * 1e9) for t in times_s]

    def now(self):
        return Time(nanoseconds=self.times_ns.pop(0))


class _Recorder:
    def __init__(self, readers=1):
        self.sent, self.readers = [], readers

    def get_subscription_count(self):
        return self.readers

    def publish(self, data):
        self.sent.append(data)


def test_each_sample_is_stamped_by_the_smallest_offset_so_far_and_converted_in_order(ros):
    node = ros.add(StrainGaugeNode(
        context=ros.context, parameter_overrides=[Parameter("activate_at_start", value=False)]))
    # Device clock from 1 s, 1 kHz; batches received 2-9 ms after their last sample, so the
    # offset falls, then holds; a non-finite voltage (a source other than the ADC) is skipped.
    batches, times = [], []
    seq = 0
    for k, (size, lag_ms) in enumerate([(10, 9.0), (1, 4.0), (10, 7.0), (25, 2.0), (3, 5.0)]):
        batch = [AdcSample(seq + i, 1_000_000 + 1000 * (seq + i), 0.05 + 1e-5 * (seq + i))
                 for i in range(size)]
        if k == 2:
            batch[4] = AdcSample(batch[4].seq, batch[4].t_us, math.nan)
        seq += size
        batches.append(batch)
        times.append(batch[-1].t_s + 1000.0 + 1e-3 * lag_ms)
    node.reader = _Batches(batches)
    clock = _Clock(times)
    node.get_clock = lambda: clock
    node._reading_pub, node._thrust_pub, node._batch_pub = _Recorder(), _Recorder(), _Recorder()
    for _ in batches:
        node._publish_ready()
    node.reader = None
    # The contract, spelled out one sample at a time.
    converter = StrainGaugeConverter(node.converter.calibration)
    # A falling offset is followed at most OFFSET_SLEW of the device time between two samples,
    # so no stamp goes back (9 -> 4 ms at the second batch, 1 ms after the first one's last).
    offset, shift, previous, want_readings, want_thrusts = None, None, 0.0, [], []
    for batch, now in zip(batches, times, strict=True):
        now = round(now * 1e9) * 1e-9
        if offset is None or now - batch[-1].t_s < offset:  # the batch's newest sample
            offset = now - batch[-1].t_s
        for sample in batch:
            shift = offset if shift is None else max(
                offset, shift - OFFSET_SLEW * (sample.t_s - previous))
            previous = sample.t_s
            if math.isfinite(sample.voltage_v):
                t = sample.t_s + shift
                want_readings.append(reading_to_msg(converter.process(t, sample.voltage_v), t))
                want_thrusts.append(thrust_to_wrench(t, want_readings[-1].force))
    got_readings = [deserialize_message(b, StrainGauge) for b in node._reading_pub.sent]
    got_thrusts = [deserialize_message(b, WrenchStamped) for b in node._thrust_pub.sent]
    assert len(got_readings) == len(got_thrusts) == node.samples == 48
    assert got_readings == want_readings
    assert got_thrusts == want_thrusts
    assert node._non_finite == 1
    # the first batch keeps the device's 1 ms spacing (not all of it at its receive time)
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got_thrusts])
    assert np.all(np.diff(stamps[:9]) == pytest.approx(1e-3, abs=2e-9))
    assert np.all(np.diff(stamps) > 0.0)
    # The same samples in batches, one once the samples read span the batch period (20 ms):
    # the first four drains (received over 28 ms) make one, the last three samples wait.
    got_batches = [deserialize_message(b, ThrustBatch) for b in node._batch_pub.sent]
    assert len(got_batches) == 1
    batch = got_batches[0]
    # each stamp as thrust/measured's, which rounds it to the nanosecond
    assert np.allclose(batch.t, [stamp_to_seconds(w.header.stamp) for w in want_thrusts[:45]],
                       rtol=0.0, atol=1e-9)
    assert batch.force.tolist() == [w.wrench.force.x for w in want_thrusts[:45]]
    assert batch.header.stamp == want_thrusts[44].header.stamp
    assert batch.header.frame_id == "swimmer_body" and batch.provisional
    assert len(node._batch_t) == 3


def test_a_topic_without_readers_is_not_packed_but_every_sample_is_converted(ros):
    node = ros.add(StrainGaugeNode(
        context=ros.context, parameter_overrides=[Parameter("activate_at_start", value=False)]))
    node.reader = _Batches([[AdcSample(i, 1000 * i, 0.05 + 1e-5 * i) for i in range(k, k + 5)]
                            for k in (0, 5, 10)])
    node._reading_pub, node._thrust_pub = _Recorder(readers=0), _Recorder(readers=2)
    node._batch_pub = _Recorder(readers=0)  # no batch reader: nothing collected
    node._publish_ready()
    node._reading_pub.readers = 1  # a reader came: it gets the samples once counted again
    node._readers_counted_at -= READERS_REFRESH_S  # (the counts are READERS_REFRESH_S old)
    node._publish_ready()
    node._thrust_pub.readers = 0  # the last reader left
    node._readers_counted_at -= READERS_REFRESH_S
    node._publish_ready()
    node.reader = None
    readings = [deserialize_message(b, StrainGauge) for b in node._reading_pub.sent]
    thrusts = [deserialize_message(b, WrenchStamped) for b in node._thrust_pub.sent]
    assert [r.voltage for r in readings] == [0.05 + 1e-5 * i for i in range(5, 15)]
    assert [w.wrench.force.x for w in thrusts] == [
        node.converter.process(0.0, 0.05 + 1e-5 * i).force_n for i in range(10)]
    assert node.samples == 15
    assert node._batch_pub.sent == [] and node._batch_t == []


def test_the_sample_topics_readers_are_counted_once_per_refresh_not_per_read(ros):
    node = ros.add(StrainGaugeNode(
        context=ros.context, parameter_overrides=[Parameter("activate_at_start", value=False)]))
    node.reader = _Batches([[AdcSample(k, 1000 * k, 0.05)] for k in range(20)])
    counts = []

    class Counted(_Recorder):
        def get_subscription_count(self):
            counts.append(self)
            return self.readers

    node._reading_pub, node._thrust_pub, node._batch_pub = Counted(0), Counted(1), Counted(0)
    for _ in range(10):  # ten reads of the port within a few milliseconds: one count of each
        node._publish_ready()
    assert len(counts) == 3
    node._thrust_pub.readers = 0  # a change shows at the next count, not before
    node._publish_ready()
    assert len(node._thrust_pub.sent) == 11
    node._readers_counted_at -= READERS_REFRESH_S
    node._publish_ready()
    node.reader = None
    assert len(counts) == 6 and len(node._thrust_pub.sent) == 11
    assert node.samples == 12


def _tare_node(ros, tmp_path):
    """A gauge node on a fake ADC streaming at 1 kHz, and an actuation publisher for it."""
    from robochlam_msgs.msg import Actuation
    from robochlam_msgs.srv import Tare
    from robochlam_nodes.ros import topics

    link = tmp_path / "adc"
    device = PtyAdcDevice(link, microvolts=lambda seq: 50_000)
    device.connect()
    device.start_streaming(1000.0)
    node = ros.add(StrainGaugeNode(context=ros.context,
                                   parameter_overrides=[Parameter("port", value=str(link))]))
    probe = ros.node("tare_probe")
    actuation = probe.create_publisher(Actuation, "/robochlam/actuator/actuation",
                                       topics.ACTUATION.qos())
    client = probe.create_client(Tare, "/robochlam/strain_gauge/tare")
    ros.spin_until(lambda: node.lifecycle_state == "active" and node.samples > 100
                   and client.service_is_ready(), timeout_s=30, what="gauge streaming")
    return node, device, actuation, client


def _request(client, duration, end=False):
    from robochlam_msgs.srv import Tare

    return client.call_async(Tare.Request(duration=duration, end_of_trial=end))


def _reply(ros, future, timeout_s=15.0):
    ros.spin_until(future.done, timeout_s=timeout_s, what="tare reply")
    return future.result()


def test_a_tare_the_node_cannot_take_is_refused_with_its_reason_and_the_service_lives_on(
        ros, tmp_path):
    _, device, _, client = _tare_node(ros, tmp_path)
    try:
        # Each would have waited its whole window (or forever): the reason says it did not.
        for duration, end, reason in [
            (math.inf, False, "duration inf s is not a number"),
            (math.nan, False, "duration nan s is not a number"),
            (-1.0, False, "duration -1 s is outside 0.01..600 s"),
            (700.0, False, "duration 700 s is outside 0.01..600 s"),
            (0.2, True, "no trial is open"),
        ]:
            reply = _reply(ros, _request(client, duration, end))
            assert not reply.success and reply.message.startswith("tare refused: "), reply
            assert reason in reply.message, reply.message
        start = _reply(ros, _request(client, 0.2))
        assert start.success and start.samples > 100, start.message
        reply = _reply(ros, _request(client, 0.2))
        assert not reply.success and "trial 1 is open" in reply.message
        end = _reply(ros, _request(client, 0.0, end=True))  # 0: tare_duration_s (1 s)
        assert end.success and end.samples > 500, end.message
    finally:
        device.disconnect()


def test_a_second_tare_is_refused_while_the_first_one_waits_for_its_window(ros, tmp_path):
    node, device, _, client = _tare_node(ros, tmp_path)
    try:
        first = _request(client, 5.0)
        ros.spin_until(lambda: node._tare is not None, timeout_s=15, what="first tare running")
        second = _reply(ros, _request(client, 0.2))
        assert not first.done(), "the second reply came first: it did not wait behind the first"
        assert not second.success and "already in progress" in second.message
        assert _reply(ros, first, timeout_s=30).success
    finally:
        device.disconnect()


def test_a_no_load_tare_is_refused_while_the_actuator_moves_the_tail(ros, tmp_path):
    from robochlam_msgs.msg import Actuation

    node, device, actuation, client = _tare_node(ros, tmp_path)
    try:
        for state, name in [(Actuation.STATE_RAMPING, "ramping"),
                            (Actuation.STATE_RUNNING, "running"),
                            (Actuation.STATE_STOPPING, "stopping")]:
            actuation.publish(Actuation(state=state))
            ros.spin_until(lambda s=state: node._actuator_state == s, timeout_s=15,
                           what="the actuation state")
            for end in (False, True):
                reply = _reply(ros, _request(client, 0.2, end))
                assert not reply.success and f"the tail moves (actuator {name})" in reply.message
        actuation.publish(Actuation(state=Actuation.STATE_IDLE))
        ros.spin_until(lambda: node._actuator_state == Actuation.STATE_IDLE, timeout_s=15,
                       what="the actuator idle")
        assert _reply(ros, _request(client, 0.2)).success
    finally:
        device.disconnect()


def test_a_tare_callback_that_raises_answers_the_failure_and_the_next_tare_is_served(
        ros, tmp_path, monkeypatch):
    node, device, _, client = _tare_node(ros, tmp_path)
    try:
        def broken(duration, end_of_trial):
            raise ValueError("broken on purpose")

        monkeypatch.setattr(node, "tare_refusal", broken)
        reply = _reply(ros, _request(client, 0.2))
        assert not reply.success and "broken on purpose" in reply.message
        monkeypatch.undo()
        assert _reply(ros, _request(client, 0.2)).success
    finally:
        device.disconnect()


def test_a_frozen_device_clock_and_lost_samples_are_reported_with_their_length(ros, tmp_path):
    from robochlam_nodes.rig.adc_serial import format_adc_sample
    from robochlam_nodes.ros import diagnostics as diag

    link = tmp_path / "adc"
    device = PtyAdcDevice(link)
    device.connect()
    node = ros.add(StrainGaugeNode(context=ros.context,
                                   parameter_overrides=[Parameter("port", value=str(link))]))
    try:
        ros.spin_until(lambda: node.lifecycle_state == "active"
                       and node.reader.status().state.value == "connected",
                       timeout_s=30, what="reader connected")
        seq = [0]
        t0 = time.monotonic()

        def emit(until_s: float, frozen_at_us: int | None = None, skip: int = 0) -> None:
            # 1 kHz samples, paced by the host clock and written every 20 ms; the device time
            # is the sample's (seq * 1 ms), or frozen.
            seq[0] += skip
            while time.monotonic() - t0 < until_s:
                while seq[0] < 1000 * (time.monotonic() - t0):
                    t_us = frozen_at_us if frozen_at_us is not None else 1000 * seq[0]
                    device.emit_raw(format_adc_sample(seq[0], t_us, 50_000))
                    seq[0] += 1
                ros.spin_for(0.02)

        emit(3.0)
        assert node.diagnostics.level("clock") == diag.STALE  # never a fault
        emit(4.0, skip=500)  # 500 samples the device numbered but the host never got
        ros.spin_until(lambda: node.diagnostics.level("samples") == diag.WARN, timeout_s=10,
                       what="the lost samples reported")
        assert "500 samples lost (0.50 s of data)" in node.diagnostics.message("samples")
        frozen = 1000 * seq[0]
        t_freeze = time.monotonic()
        emit(9.0, frozen_at_us=frozen)
        ros.spin_until(lambda: node.diagnostics.level("clock") == diag.ERROR, timeout_s=10,
                       what="the frozen clock reported")
        text = node.diagnostics.message("clock")
        assert "device clock frozen" in text
        length = float(text.split("for ")[-1].split(" s")[0])
        # Lagging from about max_lag_s (1 s) after the freeze; reported once it held 2 s.
        assert 2.0 <= length <= time.monotonic() - t_freeze
    finally:
        device.stop()
