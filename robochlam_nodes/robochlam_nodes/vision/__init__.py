"""Camera science: tail calibration and the tail tracker (ROS-free: numpy, scipy, OpenCV)."""

from robochlam_nodes.vision.calibration import (
    TailCalibration,
    load_calibration,
    pixels_to_tail_base,
    save_calibration,
    tail_base_to_pixels,
)
from robochlam_nodes.vision.errors import CalibrationError, FrameError, VisionError
from robochlam_nodes.vision.tracker import (
    REASON_BUDGET,
    REASON_LENGTH_MISMATCH,
    REASON_NO_TAIL,
    REASON_POOR_FIT,
    REASON_TIP_OCCLUDED,
    TailTracker,
    TailTrackerCore,
    TrackerConfig,
    TrackResult,
    as_gray,
    track_frame,
)

__all__ = [
    "REASON_BUDGET",
    "REASON_LENGTH_MISMATCH",
    "REASON_NO_TAIL",
    "REASON_POOR_FIT",
    "REASON_TIP_OCCLUDED",
    "CalibrationError",
    "FrameError",
    "TailCalibration",
    "TailTracker",
    "TailTrackerCore",
    "TrackResult",
    "TrackerConfig",
    "VisionError",
    "as_gray",
    "load_calibration",
    "pixels_to_tail_base",
    "save_calibration",
    "tail_base_to_pixels",
    "track_frame",
]
