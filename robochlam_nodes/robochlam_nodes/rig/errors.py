"""Typed errors of the rig backends (``robochlam_nodes.rig``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class RigError(RobochlamError):
    """A failure of a rig backend (actuator, strain gauge, camera, virtual rig)."""


class ActuationLimitError(RigError):
    """A requested actuation outside the configured limits; the message names the limit."""


class DeviceError(RigError):
    """A serial device that cannot be opened, disappeared, or answered something unusable."""


class DeviceTimeoutError(DeviceError):
    """A serial device that did not answer within the timeout."""


class WatchdogTrippedError(DeviceError):
    """The device's own watchdog stopped the motor (its host fell silent for longer than it)."""


class DeviceReplyError(DeviceError):
    """A serial device that answered ``ERR <reason>``; ``reason`` holds the device's words."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class GaugeCalibrationError(RigError):
    """A strain-gauge calibration file or fit that cannot be used."""


class TrialError(RigError):
    """A strain-gauge trial used out of order (samples before the start zero, a second end...)."""


class FrameSourceError(RigError):
    """A camera or video source that cannot be opened or read."""
