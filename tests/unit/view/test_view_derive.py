"""Markers, compressed frames and the tail in pixels, for the panels and the page."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from robochlam_nodes.bags.messages import deserialize, header, make
from robochlam_nodes.view.derive import (
    COMPRESSED_IMAGE,
    LINE_STRIP,
    MARKER,
    MEASURED_STYLE,
    PREDICTED_STYLE,
    calibration_from_message,
    compressed_image_cdr,
    image_array,
    marker_cdr,
    shape_pixels,
)
from robochlam_nodes.view.errors import DecodeError
from robochlam_nodes.vision.calibration import TailCalibration, pixels_to_tail_base
from robochlam_nodes.vision.errors import CalibrationError


def _shape(valid=True, y=None):
    s = np.linspace(0.0, 0.2, 11)
    return make("robochlam_msgs/msg/TailShape", header=header(3.25, "tail_base"), valid=valid,
                s=s, x=s.copy(), y=0.01 * s if y is None else y)


def test_a_shape_becomes_a_line_strip_in_tail_base_with_its_points():
    shape = _shape()
    marker = deserialize(marker_cdr(shape, PREDICTED_STYLE), MARKER)
    assert marker.type == LINE_STRIP and marker.header.frame_id == "tail_base"
    assert (marker.ns, marker.id) == ("predicted", 1)
    assert marker.header.stamp.sec == 3 and marker.header.stamp.nanosec == 250_000_000
    assert [p.x for p in marker.points] == pytest.approx(list(shape.x))
    assert [p.y for p in marker.points] == pytest.approx(list(shape.y))
    assert marker.pose.orientation.w == 1.0 and marker.scale.x > 0 and marker.color.a == 1.0


def test_invalid_or_non_finite_shapes_make_no_marker():
    assert marker_cdr(_shape(valid=False), MEASURED_STYLE) is None
    bad = np.zeros(11)
    bad[4] = np.inf
    assert marker_cdr(_shape(y=bad), MEASURED_STYLE) is None


def test_a_frame_compresses_to_a_jpeg_of_the_same_size_and_header():
    rng = np.random.default_rng(1)
    pixels = np.tile(np.linspace(0, 255, 72, dtype=np.uint8), (48, 1))
    pixels = np.dstack([pixels, pixels[::-1], np.full_like(pixels, 90)])
    noisy = np.clip(pixels + rng.integers(-2, 3, pixels.shape), 0, 255).astype(np.uint8)
    image = make("sensor_msgs/msg/Image", header=header(7.5, "camera"), height=48, width=72,
                 encoding="bgr8", step=72 * 3, data=noisy.reshape(-1))
    cdr, jpeg = compressed_image_cdr(image, quality=90)
    msg = deserialize(cdr, COMPRESSED_IMAGE)
    assert msg.format == "jpeg" and msg.header.frame_id == "camera"
    assert bytes(msg.data) == jpeg
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (48, 72, 3)
    assert np.abs(decoded.astype(int) - noisy.astype(int)).mean() < 4.0


def test_rgb_images_are_turned_to_bgr_and_bad_images_are_refused():
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red
    image = make("sensor_msgs/msg/Image", height=2, width=3, encoding="rgb8", step=9,
                 data=rgb.reshape(-1))
    assert image_array(image)[0, 0].tolist() == [0, 0, 200]
    with pytest.raises(DecodeError, match="encoding"):
        image_array(make("sensor_msgs/msg/Image", height=2, width=3, encoding="16UC1", step=6,
                         data=np.zeros(12, np.uint8)))
    with pytest.raises(DecodeError, match="does not match"):
        image_array(make("sensor_msgs/msg/Image", height=2, width=3, encoding="mono8", step=3,
                         data=np.zeros(4, np.uint8)))


CAL = {"meters_per_pixel": 0.0005, "base_pixel": [150.0, 240.0], "rest_direction_deg": 10.0,
       "tail_length_m": 0.2}


def test_calibration_comes_from_the_yaml_string_or_from_named_fields():
    text = make("std_msgs/msg/String", data=(
        "meters_per_pixel: 0.0005\nbase_pixel: [150.0, 240.0]\nrest_direction_deg: 10.0\n"
        "tail_length_m: 0.2\n"))
    expected = TailCalibration(0.0005, (150.0, 240.0), 10.0, 0.2)
    assert calibration_from_message(text) == expected
    fields = SimpleNamespace(**{**CAL, "header": None})
    assert calibration_from_message(fields) == expected
    as_point = SimpleNamespace(**{**CAL, "base_pixel": SimpleNamespace(x=150.0, y=240.0, z=0.0)})
    assert calibration_from_message(as_point) == expected


def test_a_bad_calibration_message_says_why():
    with pytest.raises(CalibrationError, match="either 'data'"):
        calibration_from_message(SimpleNamespace(meters_per_pixel=0.001))
    with pytest.raises(CalibrationError, match="meters_per_pixel"):
        calibration_from_message(SimpleNamespace(**{**CAL, "meters_per_pixel": -1.0}))
    with pytest.raises(CalibrationError, match="YAML"):
        calibration_from_message(SimpleNamespace(data="a: [1,"))


def test_shape_pixels_invert_the_calibration_mapping():
    cal = TailCalibration(0.0005, (150.0, 240.0), 10.0, 0.2)
    x = np.linspace(0.0, 0.2, 7)
    y = 0.02 * np.sin(x * 20)
    pixels = np.array(shape_pixels(cal, x, y))
    back_x, back_y = pixels_to_tail_base(cal, pixels[:, 0], pixels[:, 1])
    assert back_x == pytest.approx(x, abs=0.1 * cal.meters_per_pixel)
    assert back_y == pytest.approx(y, abs=0.1 * cal.meters_per_pixel)
    assert pixels[0].tolist() == [150.0, 240.0]
    assert len(shape_pixels(cal, [0.0, np.nan, 0.1], [0.0, 0.0, 0.0])) == 2
