"""Monitor node: a silent stream and a second publisher show on /diagnostics and the status line."""

import io
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter

from robochlam_nodes.nodes.monitor_node import MonitorNode
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.qos import SENSOR


def _wrench(force: float) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = Time(sec=int(time.time()))
    msg.header.frame_id = "swimmer_body"
    msg.wrench.force.x = force
    return msg


def _monitor(ros, out, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(MonitorNode(out=out, context=ros.context, parameter_overrides=overrides))


def test_a_stream_that_goes_silent_is_reported_and_its_value_shown_stale(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out, period_s=30.0, stall_s=0.3, watch_period_s=0.05)
    pub = ros.node("gauge").create_publisher(WrenchStamped, "/robochlam/thrust/measured", SENSOR)
    ros.wait_for_subscribers(pub)
    ros.spin_until(lambda: (pub.publish(_wrench(1e-3)), monitor.thrust_measured is not None)[1],
                   what="a live thrust")
    assert monitor.diagnostics.level("streams") == diag.OK
    # Silence: the next status line comes from the watchdog, not the 30 s period.
    ros.spin_until(lambda: "thrust/measured silent" in out.getvalue(), timeout_s=10,
                   what="the stall on the status line")
    assert monitor.diagnostics.level("streams") >= diag.WARN
    line = [x for x in out.getvalue().splitlines() if "silent" in x][-1]
    assert "thrust measured   stale" in line and "+1.0000 mN" not in line
    ros.spin_until(lambda: monitor.diagnostics.level("streams") == diag.ERROR, timeout_s=10,
                   what="ERROR after three stall periods")
    ros.spin_until(lambda: (pub.publish(_wrench(1e-3)),
                            monitor.diagnostics.level("streams") == diag.OK)[1],
                   what="OK again once the stream is back")


def test_a_second_publisher_on_a_watched_topic_is_an_error_naming_both(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out, period_s=30.0, watch_period_s=0.05)
    topic = "/robochlam/thrust/measured"
    ros.node("strain_gauge").create_publisher(WrenchStamped, topic, SENSOR)
    ros.spin_for(0.3)
    assert monitor.diagnostics.level("publishers") == diag.OK
    ros.node("impostor").create_publisher(WrenchStamped, topic, SENSOR)
    ros.spin_until(lambda: monitor.diagnostics.level("publishers") == diag.ERROR, timeout_s=10,
                   what="impostor flagged")
    text = monitor.problems["publishers:thrust/measured"][1]
    assert "2 publishers on thrust/measured" in text and "impostor" in text
    assert "strain_gauge" in text
    assert "2 publishers on thrust/measured" in out.getvalue()
