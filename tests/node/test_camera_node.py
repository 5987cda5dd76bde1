import cv2
import numpy as np
import pytest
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


def test_calibration_files_give_the_tail_calibration_camera_info_k_and_static_frames(
    ros, tmp_path
):
    from pathlib import Path

    from tf2_msgs.msg import TFMessage

    from robochlam_msgs.msg import TailCalibration
    from robochlam_nodes.ros.qos import LATCHED

    example = Path(__file__).resolve().parents[2] / "docs" / "rig_example"
    video = _video(tmp_path / "tail.avi", frames=40, size=(720, 480))
    infos = ros.collect(CameraInfo, "/robochlam/camera/camera_info", DEEP)
    calibrations = ros.collect(TailCalibration, "/robochlam/camera/tail_calibration", LATCHED)
    frames = ros.collect(TFMessage, "/tf_static", LATCHED)
    ros.add(
        CameraNode(
            context=ros.context,
            parameter_overrides=[
                Parameter("source", value=str(video)),
                Parameter("loop", value=True),
                Parameter("calibration_file", value=str(example / "tail_calibration.yaml")),
                Parameter("camera_info_file", value=str(example / "camera_info.yaml")),
            ],
        )
    )
    ros.spin_until(lambda: infos and calibrations and frames, timeout_s=30,
                   what="camera info, tail calibration and frames")
    info = infos[-1]
    assert list(info.k) == [1200.0, 0.0, 359.5, 0.0, 1200.0, 239.5, 0.0, 0.0, 1.0]
    assert info.distortion_model == "plumb_bob" and list(info.d) == [0.0] * 5
    assert len(info.p) == 12 and info.p[0] == 1200.0
    cal = calibrations[-1]
    assert (cal.base_pixel_u, cal.base_pixel_v, cal.tail_length_m) == (150.0, 240.0, 0.2)
    transforms = {(t.header.frame_id, t.child_frame_id): t for t in frames[-1].transforms}
    assert set(transforms) == {("swimmer_body", "tail_base"), ("tail_base", "camera")}
    camera = transforms[("tail_base", "camera")].transform
    # above the principal point's pixel, at f * meters_per_pixel = 0.5 m, looking down
    assert camera.translation.z == pytest.approx(0.5)
    assert camera.translation.x == pytest.approx((359.5 - 150.0) * 0.2 / 480)
    assert (camera.rotation.x, camera.rotation.w) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_a_node_left_to_the_lifecycle_services_streams_only_once_activated(ros, tmp_path):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    video = _video(tmp_path / "tail.avi")
    images = ros.collect(Image, "/robochlam/camera/image_raw", DEEP)
    node = ros.add(
        CameraNode(
            context=ros.context,
            parameter_overrides=[
                Parameter("source", value=str(video)),
                Parameter("loop", value=True),
                Parameter("activate_at_start", value=False),
            ],
        )
    )
    client = ros.node("lifecycle_client").create_client(
        ChangeState, "/robochlam/camera/change_state"
    )
    ros.spin_until(client.service_is_ready, what="the change_state service")
    ros.spin_for(0.3)
    assert node.lifecycle_state == "unconfigured" and not images
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
        ros.spin_until(future.done, what="a transition")
        assert future.result().success
    ros.spin_until(lambda: len(images) >= 3, timeout_s=30, what="frames once active")
    future = client.call_async(
        ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE))
    )
    ros.spin_until(future.done, what="deactivate")
    assert future.result().success and node.lifecycle_state == "inactive"
    assert node._thread is None


def test_without_calibration_files_only_the_body_frame_and_the_image_size_are_published(
    ros, tmp_path
):
    from tf2_msgs.msg import TFMessage

    from robochlam_nodes.ros.qos import LATCHED

    video = _video(tmp_path / "tail.avi")
    infos = ros.collect(CameraInfo, "/robochlam/camera/camera_info", DEEP)
    frames = ros.collect(TFMessage, "/tf_static", LATCHED)
    ros.add(CameraNode(context=ros.context, parameter_overrides=[
        Parameter("source", value=str(video)), Parameter("loop", value=True)]))
    ros.spin_until(lambda: infos and frames, timeout_s=30, what="camera info and frames")
    assert [(t.header.frame_id, t.child_frame_id) for t in frames[-1].transforms] == [
        ("swimmer_body", "tail_base")
    ]
    rotation = frames[-1].transforms[0].transform.rotation
    assert (rotation.z, rotation.w) == (1.0, 0.0)  # tail_base x = -swimmer_body x
    assert (infos[-1].width, infos[-1].height) == (160, 120) and list(infos[-1].k) == [0.0] * 9


def test_a_bad_camera_calibration_file_fails_the_configure_with_its_reason(ros, tmp_path):
    video = _video(tmp_path / "tail.avi")
    bad = tmp_path / "ost.yaml"
    bad.write_text("image_width: 160\n")
    node = ros.add(CameraNode(context=ros.context, parameter_overrides=[
        Parameter("source", value=str(video)), Parameter("camera_info_file", value=str(bad))]))
    ros.spin_until(node.finished.is_set, what="the failed configure")
    assert node.diagnostics.level("source") == 2
    assert node.lifecycle_state == "unconfigured"
