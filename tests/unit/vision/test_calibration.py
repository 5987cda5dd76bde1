"""Tail calibration: file format, validation, pixel <-> tail_base conversions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from robochlam_nodes.vision.calibration import (
    TailCalibration,
    load_calibration,
    pixels_to_tail_base,
    save_calibration,
    tail_base_to_pixels,
)
from robochlam_nodes.vision.errors import CalibrationError


def _cal(direction: float = 0.0) -> TailCalibration:
    return TailCalibration(4e-4, (100.0, 240.0), direction, 0.2)


def test_save_then_load_round_trips_exactly_four_keys(tmp_path):
    cal = TailCalibration(3.5e-4, (12.5, 300.25), 37.0, 0.25)
    path = tmp_path / "cal.yaml"
    save_calibration(cal, path)
    data = yaml.safe_load(path.read_text())
    assert set(data) == {"meters_per_pixel", "base_pixel", "rest_direction_deg", "tail_length_m"}
    assert data["base_pixel"] == [12.5, 300.25]
    assert load_calibration(path) == cal


def test_load_rejects_missing_and_unknown_keys(tmp_path):
    path = tmp_path / "cal.yaml"
    path.write_text("meters_per_pixel: 0.0004\nbase_pixel: [1, 2]\ntail_length_m: 0.2\nfoo: 1\n")
    with pytest.raises(CalibrationError, match="rest_direction_deg"):
        load_calibration(path)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "absent.yaml")


def test_calibration_validation_names_the_field():
    with pytest.raises(ValueError, match="meters_per_pixel"):
        TailCalibration(-1e-4, (0.0, 0.0), 0.0, 0.2)
    with pytest.raises(ValueError, match="tail_length_m"):
        TailCalibration(1e-4, (0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ValueError, match="base_pixel"):
        TailCalibration(1e-4, (math.nan, 0.0), 0.0, 0.2)
    with pytest.raises(ValueError, match="rest_direction_deg"):
        TailCalibration(1e-4, (0.0, 0.0), 1000.0, 0.2)


@pytest.mark.parametrize("direction", [0.0, 33.0, 90.0, 180.0, -120.0])
def test_pixel_tail_base_round_trip(direction, rng):
    cal = _cal(direction)
    u = rng.uniform(0, 720, 50)
    v = rng.uniform(0, 480, 50)
    x, y = pixels_to_tail_base(cal, u, v)
    u2, v2 = tail_base_to_pixels(cal, x, y)
    np.testing.assert_allclose(u2, u, atol=1e-9)
    np.testing.assert_allclose(v2, v, atol=1e-9)


def test_rest_direction_zero_points_right_and_y_points_up_on_screen():
    cal = _cal(0.0)
    u, v = tail_base_to_pixels(cal, 0.04, 0.0)
    assert (float(u), float(v)) == pytest.approx((200.0, 240.0))
    u, v = tail_base_to_pixels(cal, 0.0, 0.04)  # +y: +x turned CCW on screen = up = -v
    assert (float(u), float(v)) == pytest.approx((100.0, 140.0))


def test_rest_direction_ninety_points_up_and_y_points_left_on_screen():
    cal = _cal(90.0)
    u, v = tail_base_to_pixels(cal, 0.04, 0.0)
    assert (float(u), float(v)) == pytest.approx((100.0, 140.0))
    u, v = tail_base_to_pixels(cal, 0.0, 0.04)
    assert (float(u), float(v)) == pytest.approx((0.0, 240.0))


@pytest.mark.parametrize("direction", [0.0, 71.0, 200.0])
def test_tail_base_frame_is_right_handed_on_screen(direction):
    # The screen cross product (v down) of e_x and e_y is negative for a CCW turn.
    cal = _cal(direction)
    u0, v0 = tail_base_to_pixels(cal, 0.0, 0.0)
    ux, vx = tail_base_to_pixels(cal, 1e-3, 0.0)
    uy, vy = tail_base_to_pixels(cal, 0.0, 1e-3)
    cross = (ux - u0) * (vy - v0) - (vx - v0) * (uy - u0)
    assert cross == pytest.approx(-(1e-3 / 4e-4) ** 2)
