"""``robochlam track VIDEO --calibration FILE --out SHAPES.json``: offline tail tracking.

The frame source is any iterable of (t [s], frame) pairs; `video_frames` reads a video file with
OpenCV. SHAPES.json (docs/formats.md) is a list of frames
``{"t", "valid", "s", "x", "y", "confidence", "reason"}`` with s, x, y in meters in tail_base.

A calibration that puts the tail outside the frame is refused before any frame is tracked; an
unreadable or binary calibration file is an error naming it; SHAPES.json is written to a
temporary file renamed into place, so a failed run never overwrites a previous output. ROS 1
``.bag`` files are read through rosbags, like rosbag2 bags.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from robochlam_nodes.bags.errors import BagError
from robochlam_nodes.bags.messages import stamp_seconds
from robochlam_nodes.records import TailShape
from robochlam_nodes.vision.calibration import TailCalibration
from robochlam_nodes.vision.errors import VisionError
from robochlam_nodes.vision.images import frame_from_image
from robochlam_nodes.vision.tracker import POLARITIES, TailTracker, TrackerConfig

MAX_SAMPLES = 10_000


class VideoError(VisionError):
    """A video file that cannot be opened or decoded."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``robochlam track``."""
    parser.add_argument(
        "video",
        type=Path,
        help="video file (any format OpenCV reads), or a rosbag2 or ROS 1 bag with "
        "camera/image_raw",
    )
    parser.add_argument(
        "--calibration", type=Path, required=True, help="tail calibration YAML (docs/formats.md)"
    )
    parser.add_argument("--out", type=Path, required=True, help="SHAPES.json to write")
    parser.add_argument(
        "--samples",
        type=int,
        default=TrackerConfig().n_samples,
        help="arc-length samples per shape (default %(default)s)",
    )
    parser.add_argument(
        "--polarity",
        choices=POLARITIES,
        default="auto",
        help="wire darker or brighter than the background (default %(default)s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


class ProgressBar:
    """A one-line text progress bar on a stream (stderr by default)."""

    def __init__(
        self, total: int | None, label: str = "track", stream: TextIO | None = None, width: int = 30
    ) -> None:
        self.total = total if total and total > 0 else None
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.count = 0

    def update(self, count: int, note: str = "") -> None:
        """Show ``count`` items done."""
        self.count = count
        if self.total:
            done = min(count, self.total)
            fill = round(self.width * done / self.total)
            bar = "#" * fill + "." * (self.width - fill)
            text = f"\r{self.label} [{bar}] {done}/{self.total} {note}"
        else:
            text = f"\r{self.label} {count} {note}"
        self.stream.write(text)
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        self.stream.write("\n")
        self.stream.flush()


def is_bag(path: Path) -> bool:
    """True for a bag: a rosbag2 folder (closed or not), an .mcap / .db3 file or a ROS 1 .bag."""
    return path.is_dir() or path.suffix in (".mcap", ".db3", ".bag")


def bag_frames(path: Path) -> tuple[Iterator[tuple[float, np.ndarray]], int | None]:
    """Frames of the camera/image_raw topic of a bag, with their header stamps [s].

    Raises:
        VideoError: When the bag holds no sensor_msgs/Image camera/image_raw topic.
        robochlam_nodes.bags.errors.BagError: When the bag cannot be read.
    """
    from robochlam_nodes.bags.integrity import require_intact
    from robochlam_nodes.bags.reader import BagReader

    require_intact(path)
    reader = BagReader(path).open()
    topic = reader.find_topic("camera/image_raw", "sensor_msgs/msg/Image")
    if topic is None:
        reader.close()
        raise VideoError(f"bag {path} has no camera/image_raw (sensor_msgs/msg/Image) topic")
    count = reader.topics()[topic].count

    def generate() -> Iterator[tuple[float, np.ndarray]]:
        try:
            for item in reader.messages([topic]):
                yield stamp_seconds(item.msg.header.stamp), frame_from_image(item.msg)
        finally:
            reader.close()

    return generate(), count


def video_frames(path: Path) -> tuple[Iterator[tuple[float, np.ndarray]], int | None]:
    """Frames of a video file with their times [s] (frame index / fps, or the decoder's stamp).

    Returns:
        The (t, bgr8 frame) iterator and the frame count if the container states it.

    Raises:
        VideoError: When the file cannot be opened.
    """
    if not path.is_file():
        raise VideoError(f"video {path} does not exist")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoError(f"cannot open video {path}")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)

    def generate() -> Iterator[tuple[float, np.ndarray]]:
        index = 0
        try:
            while True:
                stamp_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
                ok, frame = cap.read()
                if not ok:
                    break
                t = index / fps if fps > 0.0 and math.isfinite(fps) else stamp_ms * 1e-3
                yield t, frame
                index += 1
        finally:
            cap.release()

    return generate(), (count if count > 0 else None)


def shape_to_json(shape: TailShape) -> dict[str, object]:
    """One SHAPES.json entry (meters, tail_base)."""
    finite = bool(
        np.all(np.isfinite(shape.s_m))
        and np.all(np.isfinite(shape.x_m))
        and np.all(np.isfinite(shape.y_m))
    )
    return {
        "t": float(shape.t_s),
        "valid": bool(shape.valid),
        "s": shape.s_m.tolist() if finite else [],
        "x": shape.x_m.tolist() if finite else [],
        "y": shape.y_m.tolist() if finite else [],
        "confidence": float(shape.confidence),
        "reason": shape.reason,
    }


def track_frames(
    frames: Iterable[tuple[float, np.ndarray]],
    cal: TailCalibration,
    config: TrackerConfig | None = None,
    on_frame: Callable[[int, TailShape], None] | None = None,
) -> list[TailShape]:
    """Track every frame of a source in order (temporal continuity between frames).

    Args:
        frames: (t [s], mono8 or bgr8 frame) pairs.
        cal: The tail calibration.
        config: Tracker tuning.
        on_frame: Called after each frame with its index and shape (progress hook).

    Returns:
        One TailShape per frame.
    """
    tracker = TailTracker(cal, config if config is not None else TrackerConfig())
    shapes: list[TailShape] = []
    for index, (t, frame) in enumerate(frames):
        shape = tracker.track(frame, t).shape
        shapes.append(shape)
        if on_frame is not None:
            on_frame(index, shape)
    return shapes


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def run(args: argparse.Namespace) -> int:
    """Run ``robochlam track``; returns the exit code (1 with ``ERROR: ...`` on failure)."""
    from robochlam_nodes.analysis.errors import AnalysisError
    from robochlam_nodes.analysis.images import read_calibration_file, track_frames_checked

    if not 2 <= args.samples <= MAX_SAMPLES:
        print(f"ERROR: --samples must be in [2, {MAX_SAMPLES}], got {args.samples}",
              file=sys.stderr)
        return 1
    bar: ProgressBar | None = None
    try:
        cal = read_calibration_file(args.calibration)
        config = TrackerConfig(n_samples=args.samples, polarity=args.polarity)
        frames, total = bag_frames(args.video) if is_bag(args.video) else video_frames(args.video)
        bar = None if args.quiet else ProgressBar(total)
        n_valid = 0

        def on_frame(index: int, shape: TailShape) -> None:
            nonlocal n_valid
            n_valid += int(shape.valid)
            if bar is not None:
                bar.update(index + 1, f"({n_valid} valid)")

        shapes = track_frames_checked(frames, cal, str(args.calibration), config, on_frame)
        if bar is not None:
            bar.close()
    except (VisionError, BagError, AnalysisError, ValueError) as exc:
        if bar is not None:
            bar.close()
        print(f"ERROR: {exc}", file=sys.stderr)
        return 1
    if not shapes:
        print(f"ERROR: no frame could be read from {args.video}", file=sys.stderr)
        return 1
    try:
        _write_atomic(args.out, json.dumps([shape_to_json(s) for s in shapes]))
    except OSError as exc:
        print(f"ERROR: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 1
    print(f"{len(shapes)} frames, {n_valid} valid -> {args.out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (the robochlam dispatcher calls `add_arguments` and `run`)."""
    parser = argparse.ArgumentParser(prog="robochlam track", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))
