"""Camera calibration files (ROS camera_calibration YAML) and the camera's pose in tail_base."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.vision.calibration import (
    CameraIntrinsics,
    TailCalibration,
    camera_pose_in_tail_base,
    load_camera_intrinsics,
    quaternion_from_matrix,
    save_camera_intrinsics,
    tail_base_to_pixels,
    virtual_intrinsics,
)
from robochlam_nodes.vision.errors import CalibrationError

OST = """image_width: 640
image_height: 480
camera_name: lab_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [800.0, 0.0, 321.5, 0.0, 801.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [790.0, 0.0, 320.0, 0.0, 0.0, 795.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def _rotation(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_ros_camera_calibration_file_is_read_with_every_matrix(tmp_path):
    path = tmp_path / "ost.yaml"
    path.write_text(OST)
    cam = load_camera_intrinsics(path)
    assert (cam.width, cam.height, cam.camera_name) == (640, 480, "lab_camera")
    assert cam.k == (800.0, 0.0, 321.5, 0.0, 801.0, 239.5, 0.0, 0.0, 1.0)
    assert cam.d == (-0.1, 0.01, 0.0, 0.0, 0.0)
    assert cam.p[0] == 790.0 and len(cam.p) == 12
    save_camera_intrinsics(cam, tmp_path / "copy.yaml")
    assert load_camera_intrinsics(tmp_path / "copy.yaml") == cam


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("camera_matrix:", "camera_matrx:"), "unknown: \\['camera_matrx'\\]"),
        (lambda t: t.replace("rows: 3\n  cols: 4", "rows: 4\n  cols: 3"), "must be 3x4"),
        (lambda t: t.replace("[800.0,", "[-800.0,"), "focal lengths"),
        (lambda t: t.replace("image_width: 640", "image_width: 0"), "width must be"),
        (lambda t: t + "extra: 1\n", "unknown: \\['extra'\\]"),
    ],
)
def test_bad_camera_calibration_files_name_the_problem(tmp_path, edit, message):
    path = tmp_path / "ost.yaml"
    path.write_text(edit(OST))
    with pytest.raises(CalibrationError, match=message):
        load_camera_intrinsics(path)


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 90.0, -135.0, 180.0])
def test_camera_pose_projects_tail_points_onto_the_calibrations_pixels(direction_deg):
    cal = TailCalibration(4e-4, (150.0, 240.0), direction_deg, 0.2)
    cam = CameraIntrinsics(720, 480, (1250.0, 0.0, 359.5, 0.0, 1250.0, 239.5, 0.0, 0.0, 1.0))
    pose = camera_pose_in_tail_base(cal, cam)
    rotation = _rotation(pose.rotation)
    assert rotation @ rotation.T == pytest.approx(np.eye(3), abs=1e-12)
    assert rotation[:, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)  # looking down
    points = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.1, 0.03, 0.0], [0.05, -0.04, 0.0]])
    for p in points:
        camera = rotation.T @ (p - np.array(pose.translation))
        u = cam.k[0] * camera[0] / camera[2] + cam.k[2]
        v = cam.k[4] * camera[1] / camera[2] + cam.k[5]
        expected = tail_base_to_pixels(cal, p[0], p[1])
        assert (u, v) == pytest.approx((float(expected[0]), float(expected[1])), abs=1e-9)


def test_virtual_camera_is_a_pinhole_at_its_height_with_the_renderers_scale():
    cal = TailCalibration(0.2 / 480, (150.0, 240.0), 0.0, 0.2)
    cam = virtual_intrinsics(cal, 720, 480)
    assert cam.fx == pytest.approx(0.5 / cal.meters_per_pixel)
    assert cam.principal_point == (359.5, 239.5)
    assert camera_pose_in_tail_base(cal, cam).translation[2] == pytest.approx(0.5)


def test_quaternion_of_half_turns_and_a_general_rotation():
    assert quaternion_from_matrix(np.diag([-1.0, -1.0, 1.0])) == pytest.approx((0, 0, 1, 0))
    assert quaternion_from_matrix(np.diag([1.0, -1.0, -1.0])) == pytest.approx((1, 0, 0, 0))
    a = 0.7
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    assert quaternion_from_matrix(rz) == pytest.approx((0, 0, math.sin(a / 2), math.cos(a / 2)))
