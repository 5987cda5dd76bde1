import io

from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes.monitor_node import MonitorNode
from robochlam_nodes.ros.qos import STATE

STREAM = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def _monitor(ros, out, period_s=0.2):
    params = [Parameter("period_s", value=period_s)]
    return ros.add(MonitorNode(out=out, context=ros.context, parameter_overrides=params))


def test_monitor_counts_the_streams_and_prints_their_newest_values(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out)
    source = ros.node("stream_source")
    thrust = source.create_publisher(WrenchStamped, "/robochlam/thrust/measured", STREAM)
    reading = source.create_publisher(StrainGauge, "/robochlam/strain_gauge/reading", STREAM)
    joints = source.create_publisher(JointState, "/robochlam/actuator/joint_states", STATE)
    for pub in (thrust, reading, joints):
        ros.wait_for_subscribers(pub)
    n = 300
    for i in range(n):
        msg = WrenchStamped()
        msg.wrench.force.x = 1e-3 * (i + 1)
        thrust.publish(msg)
    reading.publish(StrainGauge(provisional=False))
    joints.publish(JointState(name=["tail_base"], position=[0.25]))
    ros.spin_until(lambda: monitor.counts["thrust/measured"] >= n, what="all samples counted")
    assert monitor.counts["thrust/measured"] == n
    ros.spin_until(lambda: "+0.2500 rad" in out.getvalue(), what="a line with the base angle")
    line = next(x for x in out.getvalue().splitlines() if "+0.2500 rad" in x)
    assert "+300.0000 mN (drift-corrected)" in line


def test_monitor_skips_an_undecodable_stream_message_and_keeps_printing(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out)
    source = ros.node("stream_source")
    thrust = source.create_publisher(WrenchStamped, "/robochlam/thrust/measured", STREAM)
    ros.wait_for_subscribers(thrust)
    monitor._latest["actuator/joint_states"] = b"\x00\x01"  # a truncated JointState
    msg = WrenchStamped()
    msg.wrench.force.x = 0.002
    thrust.publish(msg)
    ros.spin_until(lambda: "+2.0000 mN" in out.getvalue(), what="a line after the bad message")
    assert monitor.base_angle is None
