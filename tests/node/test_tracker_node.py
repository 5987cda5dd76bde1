import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.nodes.actuator_node import ActuatorNode
from robochlam_nodes.nodes.tracker_node import TrackerNode
from robochlam_nodes.nodes.virtual_rig_node import VirtualRigNode
from robochlam_nodes.ros.qos import SENSOR

DEEP = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def test_tracker_follows_the_virtual_rig_tail_from_its_published_calibration(ros):
    ros.add(ActuatorNode(context=ros.context))
    rig = ros.add(VirtualRigNode(context=ros.context))
    tracker = ros.add(TrackerNode(context=ros.context))
    shapes = ros.collect(TailShapeMsg, "/robochlam/tail/shape/measured", DEEP)
    ros.spin_until(lambda: len(shapes) >= 15, timeout_s=60, what="15 tracked shapes")
    valid = [s for s in shapes if s.valid]
    assert len(valid) >= 0.9 * len(shapes)
    last = valid[-1]
    assert last.header.frame_id == "tail_base" and last.source == "camera"
    assert last.s[-1] == pytest.approx(0.20, rel=0.02)
    # The tracked tip lies where the simulated tail's tip was, to well under a millimetre
    # more than the motion during one frame (the rig keeps moving between frames).
    _, x, y = rig.rig.shape()
    tip = np.hypot(last.x[-1] - x[-1], last.y[-1] - y[-1])
    assert tip < 0.02
    assert tracker.frames >= len(shapes)


def test_malformed_image_is_counted_not_fatal(ros):
    ros.add(ActuatorNode(context=ros.context))
    ros.add(VirtualRigNode(context=ros.context, parameter_overrides=[]))
    tracker = ros.add(TrackerNode(context=ros.context))
    ros.spin_until(lambda: tracker.tracker is not None, timeout_s=30, what="calibration")
    pub = ros.node("bad_camera").create_publisher(Image, "/robochlam/camera/image_raw", SENSOR)
    ros.wait_for_subscribers(pub)
    bad = Image(height=10, width=10, encoding="mono8", step=10, data=bytes(7))
    bad.header.stamp.sec = 1
    ros.spin_until(
        lambda: (pub.publish(bad), tracker.diagnostics.rejected_on("camera/image_raw") > 0)[1],
        timeout_s=30,
        what="malformed image counted",
    )
