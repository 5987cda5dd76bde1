"""Tail shapes from a bag's camera frames: the calibration (file or topic) and offline tracking.

The calibration comes from a file (``analyze --calibration FILE``, ``track --calibration``)
or from the bag's ``camera/tail_calibration`` topic, as std_msgs/String YAML text (the
virtual rig's) or as a message with the fields ``meters_per_pixel``, ``base_pixel`` (two floats,
or an object with ``u`` and ``v``), ``rest_direction_deg`` and ``tail_length_m`` (decoded by
field names, so any such message type works). Before tracking, the calibration must put the
tail's base and its tip at rest inside the frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robochlam_nodes.analysis.errors import AnalysisError
from robochlam_nodes.records import TailShape
from robochlam_nodes.vision.calibration import (
    TailCalibration,
    calibration_from_dict,
    load_calibration,
)
from robochlam_nodes.vision.errors import VisionError

FIELDS = ("meters_per_pixel", "base_pixel", "rest_direction_deg", "tail_length_m")


class CalibrationOutsideFrameError(AnalysisError):
    """A tail calibration that puts the tail (base or tip at rest) outside the camera frame."""


def read_calibration_file(path: str | Path) -> TailCalibration:
    """A tail calibration file; an unreadable or binary file is an error naming it.

    Raises:
        VisionError: If the file cannot be read, is not text, or is not a calibration.
    """
    path = Path(path)
    try:
        path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise VisionError(f"cannot read tail calibration {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise VisionError(
            f"tail calibration {path} is not a text (YAML) file: it holds binary data"
        ) from None
    return load_calibration(path)


def calibration_from_message(msg: Any) -> TailCalibration:
    """A calibration from a std_msgs/String YAML message or a message with the four fields.

    Raises:
        VisionError: If the message holds no valid calibration.
    """
    if hasattr(msg, "data") and isinstance(msg.data, str) and not hasattr(msg, "base_pixel"):
        try:
            return calibration_from_dict(yaml.safe_load(msg.data))
        except yaml.YAMLError as exc:
            raise VisionError(f"tail calibration text is not valid YAML: {exc}") from None
    missing = [f for f in FIELDS if not hasattr(msg, f)]
    if missing:
        raise VisionError(f"tail calibration message lacks the field(s) {', '.join(missing)}")
    base = msg.base_pixel
    if hasattr(base, "u") and hasattr(base, "v"):
        pixel = [float(base.u), float(base.v)]
    else:
        pixel = [float(x) for x in np.asarray(base, dtype=float).ravel()]
    return calibration_from_dict({
        "meters_per_pixel": float(msg.meters_per_pixel),
        "base_pixel": pixel,
        "rest_direction_deg": float(msg.rest_direction_deg),
        "tail_length_m": float(msg.tail_length_m),
    })


def check_in_frame(cal: TailCalibration, width_px: int, height_px: int, source: str) -> None:
    """Refuse a calibration whose tail base or rest tip lies outside a width x height frame.

    Raises:
        CalibrationOutsideFrameError: Naming the source, the pixels and the frame size.
    """
    u0, v0 = cal.base_pixel
    angle = math.radians(cal.rest_direction_deg)
    length = cal.tail_length_m / cal.meters_per_pixel
    u1, v1 = u0 + length * math.cos(angle), v0 - length * math.sin(angle)
    outside = [
        name for name, (u, v) in (("base", (u0, v0)), ("tip", (u1, v1)))
        if not (0.0 <= u <= width_px - 1 and 0.0 <= v <= height_px - 1)
    ]
    if outside:
        raise CalibrationOutsideFrameError(
            f"calibration {source} puts the tail {' and '.join(outside)} outside the "
            f"{width_px}x{height_px} frame (base pixel ({u0:.1f}, {v0:.1f}), tip at rest "
            f"({u1:.1f}, {v1:.1f})): no frame could be tracked"
        )


def track_frames_checked(
    frames: Iterator[tuple[float, np.ndarray]],
    cal: TailCalibration,
    source: str,
    config: Any = None,
    on_frame: Callable[[int, TailShape], None] | None = None,
    every: int = 1,
) -> list[TailShape]:
    """Track every ``every``-th frame in order, after checking the calibration on the first.

    Args:
        frames: (t [s], mono8 or bgr8 frame) pairs.
        cal: The tail calibration.
        source: Where the calibration came from (named in errors).
        config: TrackerConfig (None: defaults).
        on_frame: Called after each tracked frame with its index and shape.
        every: Track one frame in ``every`` (>= 1).

    Raises:
        CalibrationOutsideFrameError: If the tail is outside the first frame.
        ValueError: If ``every`` < 1.
    """
    from robochlam_nodes.vision.tracker import TailTracker, TrackerConfig

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    tracker = TailTracker(cal, config if config is not None else TrackerConfig())
    shapes: list[TailShape] = []
    for index, (t, frame) in enumerate(frames):
        if index == 0:
            check_in_frame(cal, frame.shape[1], frame.shape[0], source)
        if index % every:
            continue
        shape = tracker.track(frame, t).shape
        shapes.append(shape)
        if on_frame is not None:
            on_frame(index, shape)
    return shapes


def bag_calibration(reader: Any, notes: list[str]) -> TailCalibration | None:
    """The last tail calibration on the bag's camera/tail_calibration topic (None if absent)."""
    topic = next((t for t in reader.topics() if t.rstrip("/").endswith("camera/tail_calibration")),
                 None)
    if topic is None or reader.topics()[topic].count == 0:
        return None
    last = None
    for item in reader.messages([topic]):
        last = item.msg
    try:
        return calibration_from_message(last)
    except VisionError as exc:
        notes.append(f"tail calibration on {topic} not used: {exc}")
        return None


def tracked_shapes(
    reader: Any,
    roles: dict[str, str],
    calibration: TailCalibration | None,
    every: int,
    progress: Callable[[float, str], None] | None,
    notes: list[str],
) -> list[TailShape]:
    """Valid shapes tracked from the bag's camera frames (empty without images or calibration).

    Args:
        reader: An open BagReader.
        roles: Topics by role; "image" is the camera topic.
        calibration: From a file; None takes the bag's camera/tail_calibration topic.
        every: Track one frame in ``every``.
        progress: ``progress(fraction, message)``, fractions 0.6 to 0.8.
        notes: Receives what was tracked or why not.
    """
    from robochlam_nodes.vision.images import frame_from_image

    topic = roles.get("image")
    if topic is None:
        return []
    source = "file"
    if calibration is None and "shape" in roles:
        notes.append(f"camera frames on {topic} not re-tracked: the bag holds the measured shapes "
                     f"of {roles['shape']} (pass --calibration FILE to track the frames instead)")
        return []
    if calibration is None:
        calibration = bag_calibration(reader, notes)
        source = "bag topic camera/tail_calibration"
    if calibration is None:
        notes.append(f"camera frames on {topic} not tracked: no tail calibration (pass "
                     "--calibration FILE)")
        return []
    total = max(1, reader.topics()[topic].count)

    def frames() -> Iterator[tuple[float, np.ndarray]]:
        for item in reader.messages([topic]):
            stamp = item.msg.header.stamp
            t = stamp.sec + stamp.nanosec * 1e-9 if (stamp.sec or stamp.nanosec) else (
                item.t_ns * 1e-9)
            yield t, frame_from_image(item.msg)

    def on_frame(index: int, _shape: TailShape) -> None:
        if progress is not None:
            progress(0.6 + 0.2 * index / total, f"tracking frame {index + 1}/{total}")

    shapes = track_frames_checked(frames(), calibration, source, on_frame=on_frame, every=every)
    valid = [s for s in shapes if s.valid and s.s_m.size >= 2]
    notes.append(f"tracked {len(shapes)} camera frame(s) of {topic} (every {every}, calibration "
                 f"from the {source}): {len(valid)} valid shapes")
    return valid
