import cv2
import numpy as np
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from robochlam_nodes.nodes.camera_node import CameraNode
from robochlam_nodes.ros.convert import msg_to_image
from robochlam_nodes.ros.qos import SENSOR

# Best effort like the publisher, but deep enough that a busy test loop loses nothing.
DEEP = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def _video(path, frames=12, size=(160, 120), fps=30.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for k in range(frames):
        image = np.full((size[1], size[0], 3), 200, np.uint8)
        cv2.line(image, (10, 60), (10 + 10 * k, 60 + k), (20, 20, 20), 2)
        writer.write(image)
    writer.release()
    return path


def test_file_source_publishes_every_frame_with_info_and_stops_at_the_end(ros, tmp_path):
    video = _video(tmp_path / "tail.avi")
    images = ros.collect(Image, "/robochlam/camera/image_raw", DEEP)
    infos = ros.collect(CameraInfo, "/robochlam/camera/camera_info", DEEP)
    probe = ros.node("probe")
    sub = probe.create_subscription(Image, "/robochlam/camera/image_raw", lambda m: None, SENSOR)
    node = ros.add(
        CameraNode(
            context=ros.context,
            parameter_overrides=[
                Parameter("source", value=str(video)),
                Parameter("rate_factor", value=10.0),
            ],
        )
    )
    ros.wait_for_publishers(sub)
    ros.spin_until(node.finished.is_set, timeout_s=30, what="end of the file")
    ros.spin_for(0.2)
    assert node.frames == 12
    assert len(images) == 12 and len(infos) == 12
    frame = msg_to_image(images[-1])
    assert frame.shape == (120, 160) and images[-1].encoding == "mono8"
    assert infos[-1].width == 160


def test_missing_device_is_reported_not_raised(ros):
    node = ros.add(
        CameraNode(
            context=ros.context, parameter_overrides=[Parameter("source", value="/dev/video97")]
        )
    )
    ros.spin_until(node.finished.is_set, what="the failed configure")
    assert node.diagnostics.level("source") == 2
    assert node.lifecycle_state == "unconfigured"
