"""Camera science: tail calibration and the tail tracker (ROS-free: numpy, scipy, OpenCV)."""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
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

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "CalibrationError": "robochlam_nodes.vision.errors",
    "FrameError": "robochlam_nodes.vision.errors",
    "REASON_BUDGET": "robochlam_nodes.vision.tracker",
    "REASON_LENGTH_MISMATCH": "robochlam_nodes.vision.tracker",
    "REASON_NO_TAIL": "robochlam_nodes.vision.tracker",
    "REASON_POOR_FIT": "robochlam_nodes.vision.tracker",
    "REASON_TIP_OCCLUDED": "robochlam_nodes.vision.tracker",
    "TailCalibration": "robochlam_nodes.vision.calibration",
    "TailTracker": "robochlam_nodes.vision.tracker",
    "TailTrackerCore": "robochlam_nodes.vision.tracker",
    "TrackResult": "robochlam_nodes.vision.tracker",
    "TrackerConfig": "robochlam_nodes.vision.tracker",
    "VisionError": "robochlam_nodes.vision.errors",
    "as_gray": "robochlam_nodes.vision.tracker",
    "load_calibration": "robochlam_nodes.vision.calibration",
    "pixels_to_tail_base": "robochlam_nodes.vision.calibration",
    "save_calibration": "robochlam_nodes.vision.calibration",
    "tail_base_to_pixels": "robochlam_nodes.vision.calibration",
    "track_frame": "robochlam_nodes.vision.tracker",
}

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


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
