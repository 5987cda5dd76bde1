"""The strain-gauge node against a fake ADC on a pseudo-terminal: garbage, lost bytes, unplug."""

from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeNode
from robochlam_nodes.rig.adc_serial import PtyAdcDevice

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
