"""Tail calibrations from a bag topic (String YAML or a message decoded by field names)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from robochlam_nodes.analysis.images import (
    CalibrationOutsideFrameError,
    calibration_from_message,
    check_in_frame,
)
from robochlam_nodes.cli.main import build_parser
from robochlam_nodes.cli.record import split_options, split_ros_args
from robochlam_nodes.vision.errors import VisionError

TEXT = "meters_per_pixel: 0.0008\nbase_pixel: [30.0, 80.0]\nrest_direction_deg: 0.0\n" \
       "tail_length_m: 0.2\n"


def test_string_yaml_and_field_messages_give_the_same_calibration() -> None:
    from_text = calibration_from_message(SimpleNamespace(data=TEXT))
    from_array = calibration_from_message(SimpleNamespace(
        meters_per_pixel=8e-4, base_pixel=np.array([30.0, 80.0]), rest_direction_deg=0.0,
        tail_length_m=0.2))
    from_uv = calibration_from_message(SimpleNamespace(
        meters_per_pixel=8e-4, base_pixel=SimpleNamespace(u=30.0, v=80.0),
        rest_direction_deg=0.0, tail_length_m=0.2))
    assert from_text == from_array == from_uv
    with pytest.raises(VisionError, match="lacks the field"):
        calibration_from_message(SimpleNamespace(meters_per_pixel=1e-3))


def test_a_tail_outside_the_frame_is_refused_naming_the_end() -> None:
    cal = calibration_from_message(SimpleNamespace(data=TEXT))
    check_in_frame(cal, 320, 160, "test")
    with pytest.raises(CalibrationOutsideFrameError, match="tail tip outside the 200x160"):
        check_in_frame(cal, 200, 160, "test")


def test_run_record_takes_the_split_options_of_record() -> None:
    parser, _ = build_parser()
    args = parser.parse_args(["run", "--record", "x", "--split-size", "1000",
                              "--split-duration", "2.5"])
    assert split_options(args) == {"split_size_bytes": 1000, "split_duration_s": 2.5}
    assert split_ros_args(args) == ["-p", "split_size_bytes:=1000", "-p",
                                    "split_duration_s:=2.5"]
    bad = parser.parse_args(["record", "x", "--split-duration", "0"])
    with pytest.raises(ValueError, match="--split-duration must be > 0 s"):
        split_options(bad)
