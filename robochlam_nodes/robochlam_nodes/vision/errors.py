"""Typed errors of the vision subpackage."""

from robochlam_nodes.errors import RobochlamError


class VisionError(RobochlamError):
    """A failure of the camera tail tracker or its inputs."""


class CalibrationError(VisionError):
    """A tail calibration file that cannot be read or does not hold the four required keys."""


class FrameError(VisionError):
    """A frame that is not mono8 (HxW uint8) or bgr8 (HxWx3 uint8)."""
