"""The strain-gauge node against a fake ADC on a pseudo-terminal: garbage, lost bytes, unplug."""

import math

from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.time import Time

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeNode, reading_to_msg
from robochlam_nodes.rig.gauge_records import AdcSample
from robochlam_nodes.rig.strain_gauge import StrainGaugeConverter
from robochlam_nodes.ros.convert import thrust_to_wrench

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
    node._reading_pub, node._thrust_pub = _Recorder(), _Recorder()
    for _ in batches:
        node._publish_ready()
    node.reader = None
    # The contract, spelled out one sample at a time.
    converter = StrainGaugeConverter(node.converter.calibration)
    offset, want_readings, want_thrusts = None, [], []
    for batch, now in zip(batches, times, strict=True):
        now = round(now * 1e9) * 1e-9
        for sample in batch:
            if offset is None or now - sample.t_s < offset:
                offset = now - sample.t_s
            if math.isfinite(sample.voltage_v):
                t = sample.t_s + offset
                want_readings.append(reading_to_msg(converter.process(t, sample.voltage_v), t))
                want_thrusts.append(thrust_to_wrench(t, want_readings[-1].force))
    got_readings = [deserialize_message(b, StrainGauge) for b in node._reading_pub.sent]
    got_thrusts = [deserialize_message(b, WrenchStamped) for b in node._thrust_pub.sent]
    assert len(got_readings) == len(got_thrusts) == node.samples == 48
    assert got_readings == want_readings
    assert got_thrusts == want_thrusts
    assert node._non_finite == 1


def test_a_topic_without_readers_is_not_packed_but_every_sample_is_converted(ros):
    node = ros.add(StrainGaugeNode(
        context=ros.context, parameter_overrides=[Parameter("activate_at_start", value=False)]))
    node.reader = _Batches([[AdcSample(i, 1000 * i, 0.05 + 1e-5 * i) for i in range(k, k + 5)]
                            for k in (0, 5, 10)])
    node._reading_pub, node._thrust_pub = _Recorder(readers=0), _Recorder(readers=2)
    node._publish_ready()
    node._reading_pub.readers = 1  # a reader came: it gets the next batch
    node._publish_ready()
    node._thrust_pub.readers = 0  # the last reader left
    node._publish_ready()
    node.reader = None
    readings = [deserialize_message(b, StrainGauge) for b in node._reading_pub.sent]
    thrusts = [deserialize_message(b, WrenchStamped) for b in node._thrust_pub.sent]
    assert [r.voltage for r in readings] == [0.05 + 1e-5 * i for i in range(5, 15)]
    assert [w.wrench.force.x for w in thrusts] == [
        node.converter.process(0.0, 0.05 + 1e-5 * i).force_n for i in range(10)]
    assert node.samples == 15
