"""The actuator's motor, behind one small interface: a table of drive backends.

The actuator node speaks to a :class:`Drive` only. A backend is one entry of :data:`DRIVES`
(``"name": "module:Class"``, imported when chosen, so an SDK is needed only by its users); the
class has a ``from_settings(DriveSettings)`` constructor that opens the device, and the methods
of the protocol below. ``serial`` is the project's motor controller with a Scotch yoke
(:class:`robochlam_nodes.rig.motor_serial.MotorDrive`); a position-controlled servo is added as
one more entry (``"dynamixel": "robochlam_nodes.rig.servo_dynamixel:DynamixelDrive"``,
docs/servo_dynamixel.md). A class may also have ``check_settings(DriveSettings)``, raising
ValueError for settings it cannot use (see :func:`check_settings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from robochlam_nodes.rig.actuation import ActuationSample
from robochlam_nodes.rig.backends import backend_class, open_backend
from robochlam_nodes.rig.errors import RigError


class DriveError(RigError):
    """An unknown drive backend or settings it cannot use."""


class DriveReading(Protocol):
    """What a drive reads back."""

    @property
    def base_angle_rad(self) -> float:
        """The tail's base angle psi(0, t) [rad]."""

    @property
    def t_device_s(self) -> float:
        """The device's clock at the read [s]."""


class Drive(Protocol):
    """A motor that realises the commanded base angle.

    Every method raises ``robochlam_nodes.rig.errors.DeviceError`` (or a subclass) when the
    device fails; a drive that lost its link reconnects by itself on a later call.
    """

    def connect(self) -> str:
        """Identify the device and arm its safety (watchdog); returns its identity."""

    def command(self, sample: ActuationSample) -> bool:
        """Follow one actuation sample; True when a command was sent."""

    def read(self) -> DriveReading:
        """Read the actual base angle."""

    def stop(self) -> None:
        """Stop the motion (after the generator's ramp-down)."""

    def emergency_stop(self) -> None:
        """Stop at once (speed 0 / torque off)."""

    def heartbeat(self) -> bool:
        """Feed the device's watchdog if nothing else did lately; True when sent."""

    def close(self) -> None:
        """Stop and release the device (idempotent)."""


@dataclass(frozen=True, slots=True)
class DriveSettings:
    """What a drive backend needs to open its device (the actuator node's parameters).

    Attributes:
        port: Serial port path or pyserial URL.
        baudrate: Line speed [baud].
        timeout_s: Reply timeout per command [s].
        watchdog_s: Device watchdog timeout [s] (0: off).
        counts_per_rev: Encoder counts per turn.
        crank_radius_m: Scotch-yoke crank radius r [m] (serial).
        lever_length_m: Lever length l [m] (serial).
        motor_id: Bus id of the motor (servo backends; the rig file's and the node's name).
        zero_position: Position at base angle 0 [counts] (servo backends; the serial backend
            takes its zero at connect).
        direction: +1 or -1: the sign of the base angle per position count (servo backends).
        min_angle_rad: Smallest base angle the device may reach [rad] (servo backends).
        max_angle_rad: Largest base angle the device may reach [rad] (servo backends).
        profile_velocity_rad_s: Largest shaft speed of the servo's motion profile [rad/s]
            (servo backends; 0: the servo's own velocity limit).
    """

    port: str
    baudrate: int = 115200
    timeout_s: float = 0.5
    watchdog_s: float = 0.5
    counts_per_rev: int = 4096
    crank_radius_m: float = 0.0
    lever_length_m: float = 0.0
    motor_id: int = 1
    zero_position: int = 2048
    direction: int = 1
    min_angle_rad: float = -math.pi / 2
    max_angle_rad: float = math.pi / 2
    profile_velocity_rad_s: float = 4.0


#: Drive backends: name -> "module:Class" (the class has ``from_settings``).
DRIVES: dict[str, str] = {
    "serial": "robochlam_nodes.rig.motor_serial:MotorDrive",
    "dynamixel": "robochlam_nodes.rig.servo_dynamixel:DynamixelDrive",
}


def drives_a_yoke(backend: str) -> bool:
    """True when the backend's mechanism is a Scotch yoke and lever (``YOKE = True``).

    Its base angle is then atan(tan(a) sin(phase)), not a sin(phase): the actuation it reports
    carries the yoke's harmonics, and the model predicts for them.

    Raises:
        DriveError: For a backend not in :data:`DRIVES`.
    """
    return bool(getattr(backend_class(DRIVES, "drive", backend, DriveError), "YOKE", False))


def check_settings(backend: str, settings: DriveSettings) -> None:
    """Check settings without opening the device (the backend's ``check_settings``, if any).

    Raises:
        DriveError: For a backend not in :data:`DRIVES`.
        ValueError: Naming the setting the backend cannot use and why.
    """
    check = getattr(backend_class(DRIVES, "drive", backend, DriveError), "check_settings", None)
    if check is not None:
        check(settings)


def open_drive(backend: str, settings: DriveSettings) -> Drive:
    """Open the device of a drive backend (not yet connected: call ``connect``).

    Raises:
        DriveError: For a backend not in :data:`DRIVES`.
        DeviceError: When the device cannot be opened.
    """
    drive: Drive = open_backend(DRIVES, "drive", backend, settings, DriveError)
    return drive
