"""Tail tracker node: camera frames -> tail/shape/measured (robochlam_msgs/TailShape).

The science is ``robochlam_nodes.vision.tracker.TailTracker`` (sub-pixel centreline, auto
polarity, temporal continuity). The calibration comes from ``calibration_file`` or, when that is
empty, from the latched camera/tail_calibration topic (robochlam_msgs/TailCalibration, published
by the camera node or the virtual rig).

Each frame is tracked within a time budget of ``budget_fraction`` of the frame period, so the
executor is never blocked for longer than a frame. Nothing is dropped silently: frames that were
skipped upstream (gaps in the stamps), frames over budget, invalid frames (with their reason)
and malformed images are counted on /diagnostics, with the fraction of frames measured along
the shape predicted from the last frames (the tracker's fast path, ``fast_path_fraction``).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
from rclpy.node import Node
from sensor_msgs.msg import Image

from robochlam_msgs.msg import TailCalibration as TailCalibrationMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import read_image
from robochlam_nodes.ros.convert import (
    msg_to_calibration,
    msg_to_image,
    shape_to_bytes,
)
from robochlam_nodes.ros.guard import (
    RejectedMessage,
    checked_stamp_fields,
    clock_seconds,
    guarded,
)
from robochlam_nodes.ros.memory import retain_freed_memory
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import create_publisher
from robochlam_nodes.vision.calibration import TailCalibration, load_calibration
from robochlam_nodes.vision.errors import VisionError
from robochlam_nodes.vision.tracker import POLARITIES, TailTracker, TrackerConfig

#: A gap between two frame stamps beyond this is a new stream, not skipped frames [s].
MAX_FRAME_GAP_S = 60.0


@dataclass(frozen=True, slots=True)
class TrackerParams:
    """Parameters of the tracker node."""

    calibration_file: str = field(
        default="",
        metadata=param("tail calibration YAML; empty: camera/tail_calibration", read_only=True),
    )
    polarity: str = field(default="auto", metadata=param("dark, bright or auto", read_only=True))
    n_samples: int = field(
        default=101, metadata=param("arc-length samples per shape", 2, 2001, read_only=True)
    )
    budget_fraction: float = field(
        default=0.8, metadata=param("tracking time budget / frame period [1]", 0.05, 1.0)
    )
    nominal_frame_rate_hz: float = field(
        default=30.0,
        metadata=param("frame rate assumed before two frames arrived [Hz]", 1.0, 1000.0),
    )

    def __post_init__(self) -> None:
        if self.polarity not in POLARITIES:
            raise ValueError(
                f"polarity must be one of {', '.join(POLARITIES)}, got {self.polarity!r}"
            )


class TrackerNode(Node):
    """Publishes the measured tail shape of every camera frame."""

    def __init__(self, **kwargs) -> None:
        super().__init__("tail_tracker", namespace=NAMESPACE, **kwargs)
        # This node's OpenCV work is small per call (patch remaps, one frame's render): OpenCV's
        # thread pool costs more CPU than it saves on 2 cores (tracking 5.3 -> 3.7 ms per frame).
        cv2.setNumThreads(1)
        # Every frame allocates and frees frame-sized buffers (the message rclpy builds, the
        # tracker's arrays): kept by the allocator, not faulted back in at the next frame.
        retain_freed_memory()
        self.params = ParameterBinding(self, TrackerParams)
        p = self.params.value
        self.diagnostics = diag.Diagnostics(self, hardware_id="tail_tracker")
        self.diagnostics.set("tracking", diag.WARN, "waiting for the tail calibration")
        self.tracker: TailTracker | None = None
        self.reasons: Counter[str] = Counter()
        self.frames = 0
        self.fast_frames = 0
        self._last_stamp: float | None = None
        self._period = 1.0 / p.nominal_frame_rate_hz
        self._pub = create_publisher(
            self, TailShapeMsg, topics.SHAPE_MEASURED.name, topics.SHAPE_MEASURED.qos()
        )
        if p.calibration_file:
            self._use(load_calibration(Path(p.calibration_file)))
        else:
            self.create_subscription(
                TailCalibrationMsg,
                topics.TAIL_CALIBRATION.name,
                guarded(self.diagnostics, topics.TAIL_CALIBRATION.name, self._on_tail_calibration,
                        TailCalibrationMsg),
                topics.TAIL_CALIBRATION.qos(),
            )
        # Raw: the frame is read in place from the serialized bytes (ros.cdr.read_image), not
        # converted into an rclpy message and copied again (about 0.4 ms a 720x480 frame).
        self.create_subscription(
            Image,
            topics.IMAGE_RAW.name,
            guarded(self.diagnostics, topics.IMAGE_RAW.name, self._on_image_raw, Image),
            topics.IMAGE_RAW.qos(),
            raw=True,
        )

    def _use(self, calibration: TailCalibration) -> None:
        p = self.params.value
        config = TrackerConfig(n_samples=p.n_samples, polarity=p.polarity)
        self.tracker = TailTracker(calibration, config)
        self.diagnostics.set("tracking", diag.OK, "calibrated")

    def _on_tail_calibration(self, msg: TailCalibrationMsg) -> None:
        try:
            self._use(msg_to_calibration(msg))
        except (TypeError, ValueError) as error:
            self.diagnostics.reject(topics.TAIL_CALIBRATION.name,
                                    f"bad tail calibration: {error}", "bad_calibration")
            self.diagnostics.set("tracking", diag.ERROR, f"bad tail calibration: {error}")

    def _on_image_raw(self, raw: bytes) -> None:
        if self.tracker is None:
            self.diagnostics.count("frames_before_calibration")
            return
        try:
            msg = read_image(raw)
        except ValueError as error:
            raise RejectedMessage(f"undecodable Image: {error}", "undecodable") from None
        # A rejected stamp (counted by guarded) must not count as billions of skipped frames
        # nor become the reference of the next gap.
        t = checked_stamp_fields(msg.sec, msg.nanosec, clock_seconds(self))
        if self._last_stamp is not None:
            gap = t - self._last_stamp
            if gap <= 0 or gap > MAX_FRAME_GAP_S:
                # Time went backwards (a looping replay) or jumped: a new stream.
                self.tracker.reset()
                if gap > MAX_FRAME_GAP_S:
                    self.diagnostics.count("stamp_jumps")
            elif gap > 1.5 * self._period:
                self.diagnostics.count("skipped_frames", max(1, round(gap / self._period) - 1))
            else:
                self._period = 0.9 * self._period + 0.1 * gap
        self._last_stamp = t
        try:
            frame = msg_to_image(msg)
            budget = self.params.value.budget_fraction * self._period
            result = self.tracker.track(frame, t, clock=time.perf_counter, budget_s=budget)
        except (ValueError, VisionError) as error:
            raise RejectedMessage(f"frame not tracked: {error}", "frame_not_tracked") from None
        self.frames += 1
        self.fast_frames += result.fast_path
        shape = result.shape
        if not shape.valid:
            self.reasons[shape.reason] += 1
            self.diagnostics.count(f"invalid: {shape.reason}")
        self._pub.publish(shape_to_bytes(shape))
        valid = self.frames - sum(self.reasons.values())
        self.diagnostics.set(
            "tracking",
            diag.OK if shape.valid else diag.WARN,
            "tracking" if shape.valid else f"last frame invalid: {shape.reason}",
            frames=self.frames,
            valid_fraction=f"{valid / self.frames:.3f}",
            fast_path_fraction=f"{self.fast_frames / self.frames:.3f}",
            confidence=f"{shape.confidence:.2f}",
        )


#: The node class of this module (``robochlam run`` composes it).
NODE = TrackerNode


def main(args: list[str] | None = None) -> int:
    """Run the tracker node alone."""
    return node_main(TrackerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
