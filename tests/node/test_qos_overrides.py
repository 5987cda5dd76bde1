"""The standard ROS 2 QoS override parameters on the publishers (ros/qos.py::create_publisher)."""

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy

from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeNode
from robochlam_nodes.ros.qos import SENSOR

THRUST = "/robochlam/thrust/measured"
READING = "/robochlam/strain_gauge/reading"


def _override(topic: str, policy: str, value: object) -> Parameter:
    return Parameter(f"qos_overrides.{topic}.publisher.{policy}", value=value)


def _offered(probe, topic: str):
    infos = probe.get_publishers_info_by_topic(topic)
    assert len(infos) == 1, infos
    return infos[0].qos_profile


def test_a_reliability_override_makes_the_packed_thrust_publisher_reliable(ros, tmp_path):
    link = tmp_path / "adc"
    device = PtyAdcDevice(link, microvolts=lambda seq: 50_000 + 10 * seq)
    device.connect()
    node = ros.add(StrainGaugeNode(context=ros.context, parameter_overrides=[
        Parameter("port", value=str(link)),
        _override(THRUST, "reliability", "reliable"),
        _override(THRUST, "depth", 40),
    ]))
    probe = ros.node("qos_probe")
    try:
        assert _offered(probe, THRUST).reliability == ReliabilityPolicy.RELIABLE
        # only the topic named is changed, and the shared SENSOR profile is left as it was
        assert _offered(probe, READING).reliability == ReliabilityPolicy.BEST_EFFORT
        assert SENSOR.reliability == ReliabilityPolicy.BEST_EFFORT and SENSOR.depth == 5
        assert node.get_parameter(
            f"qos_overrides.{THRUST}.publisher.depth").value == 40
        # a default-QoS (reliable, depth 10) subscriber now gets the serialized wrenches
        thrust = ros.collect(WrenchStamped, THRUST, 10)
        ros.spin_until(lambda: node.lifecycle_state == "active", timeout_s=30, what="active")
        ros.spin_until(lambda: node._thrust_pub.get_subscription_count() == 1, timeout_s=30,
                       what="the default-QoS subscriber matched")

        def delivered() -> bool:
            device.emit(5)
            return len(thrust) >= 20

        ros.spin_until(delivered, timeout_s=30, what="thrust on a default-QoS subscription",
                       poll_s=0.05)
    finally:
        device.disconnect()
    assert all(m.header.frame_id == "swimmer_body" for m in thrust)


def test_without_an_override_the_thrust_stays_best_effort(ros):
    ros.add(StrainGaugeNode(context=ros.context, parameter_overrides=[
        Parameter("activate_at_start", value=False)]))
    probe = ros.node("qos_probe")
    assert _offered(probe, THRUST).reliability == ReliabilityPolicy.BEST_EFFORT


@pytest.mark.parametrize(("policy", "value", "says"), [
    ("reliability", "bogus", "reliability: 'bogus' is not one of"),
    ("history", "keep_some", "history: 'keep_some' is not one of"),
    ("depth", -3, "depth must be >= 0, got -3"),
])
def test_a_bad_override_is_refused_with_one_line_naming_the_parameter(ros, policy, value, says):
    with pytest.raises(ValueError) as refused:
        StrainGaugeNode(context=ros.context, parameter_overrides=[
            Parameter("activate_at_start", value=False), _override(THRUST, policy, value)])
    message = str(refused.value)
    assert message.startswith(f"qos_overrides.{THRUST}.publisher"), message
    assert says in message and "\n" not in message
    if policy == "reliability":
        assert "reliable" in message and "best_effort" in message
