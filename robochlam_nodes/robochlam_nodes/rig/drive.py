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
from dataclasses import dataclass, field
from typing import Protocol

from robochlam_nodes.rig.actuation import ActuationSample, ScotchYokeLever
from robochlam_nodes.rig.backends import backend_class, check_backend_setting, open_backend
from robochlam_nodes.rig.errors import RigError
from robochlam_nodes.settings import SettingError, param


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


#: The drive backend of an actuator the virtual rig serves (no motor).
VIRTUAL = "virtual"
#: Watchdog timeouts a controller takes [s]: 0 (off) or this range.
WATCHDOG_RANGE_S = (0.05, 60.0)


@dataclass(frozen=True, slots=True)
class DriveSettings:
    """The actuator's motor settings, described once (the rig file, the backend, the node).

    The rig file's ``actuator`` section (by field name), what a drive backend opens, and the
    actuator node's motor parameters (by the parameter names in their metadata: ``port`` is
    ``motor_port``).

    The checks run at construction: the backend's name against :data:`DRIVES`, the ranges, the
    mechanism, and a backend's own limits (its ``check_settings``).

    Attributes:
        backend: A drive backend of :data:`DRIVES`, or ``virtual`` (no motor).
        port: Serial port path or pyserial URL; empty: no motor.
        baudrate: Line speed [baud].
        timeout_s: Reply timeout per command [s].
        watchdog_s: Device watchdog timeout [s]: 0 (off) or 0.05..60.
        counts_per_rev: Encoder counts per turn.
        crank_radius_m: Scotch-yoke crank radius r [m] (serial: > 0 with a port).
        lever_length_m: Lever pivot to follower distance l [m] (serial: > 0 with a port).
        motor_id: Bus id of the motor (servo backends).
        zero_position: Position at base angle 0 [counts] (servo backends; the serial backend
            takes its zero at connect).
        direction: +1 or -1: the sign of the base angle per position count (servo backends).
        min_angle_rad: Smallest base angle the device may reach [rad] (servo backends).
        max_angle_rad: Largest base angle the device may reach [rad] (servo backends).
        profile_velocity_rad_s: Largest shaft speed of the servo's motion profile [rad/s]
            (servo backends; 0: the servo's own velocity limit); must exceed a0 omega.
    """

    backend: str = field(
        default="serial",
        metadata=param("drive backend (rig.drive.DRIVES)", read_only=True, name="motor_backend"),
    )
    port: str = field(
        default="",
        metadata=param("motor controller serial port; empty: no motor (virtual)", read_only=True,
                       name="motor_port"),
    )
    baudrate: int = field(
        default=115200, metadata=param("motor line speed [baud]", 300, 4_000_000, read_only=True,
                                       name="motor_baudrate"),
    )
    timeout_s: float = field(
        default=0.5, metadata=param("motor reply timeout [s]", 0.01, 10.0, read_only=True,
                                    name="motor_timeout_s"),
    )
    watchdog_s: float = field(
        default=0.5,
        metadata=param("motor watchdog timeout [s]; 0: off", 0.0, 60.0, read_only=True),
    )
    counts_per_rev: int = field(
        default=4096, metadata=param("encoder counts per crank turn", 1, 10_000_000, read_only=True)
    )
    crank_radius_m: float = field(
        default=0.0, metadata=param("Scotch-yoke crank radius r [m]", 0.0, 1.0, read_only=True)
    )
    lever_length_m: float = field(
        default=0.0, metadata=param("lever length l [m]", 0.0, 10.0, read_only=True)
    )
    motor_id: int = field(
        default=1, metadata=param("bus id of the motor (servo backends)", 0, 252, read_only=True)
    )
    zero_position: int = field(
        default=2048,
        metadata=param("servo position at base angle 0 [counts]", 0, 10_000_000, read_only=True,
                       name="servo_zero_position"),
    )
    direction: int = field(
        default=1, metadata=param("+1 or -1: base-angle sign per servo count", -1, 1,
                                  read_only=True, name="servo_direction"),
    )
    min_angle_rad: float = field(
        default=-math.pi / 2,
        metadata=param("smallest base angle the servo may reach [rad]", -3.2, 0.0, read_only=True,
                       name="servo_min_angle_rad"),
    )
    max_angle_rad: float = field(
        default=math.pi / 2,
        metadata=param("largest base angle the servo may reach [rad]", 0.0, 3.2, read_only=True,
                       name="servo_max_angle_rad"),
    )
    profile_velocity_rad_s: float = field(
        default=4.0,
        metadata=param("servo profile velocity [rad/s]; 0: the servo's limit", 0.0, 100.0,
                       read_only=True, name="servo_profile_velocity_rad_s"),
    )

    def __post_init__(self) -> None:
        check_drive_backend(self.backend)
        for key in ("baudrate", "timeout_s", "counts_per_rev"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise SettingError(key, f"must be > 0, got {value}")
        ms = round(self.watchdog_s * 1000) if math.isfinite(self.watchdog_s) else -1
        low, high = WATCHDOG_RANGE_S
        if not (ms == 0 or round(low * 1000) <= ms <= round(high * 1000)):
            raise SettingError("watchdog_s", f"must be 0 (off) or {low:g}..{high:g} s, "
                                             f"got {self.watchdog_s}")
        if self.backend == VIRTUAL and self.port:
            raise SettingError("port", "names a device, but the virtual rig serves this "
                                       f"actuator (backend {VIRTUAL}): remove it or choose a "
                                       "backend")
        if self.has_motor and drives_a_yoke(self.backend):
            for key in ("crank_radius_m", "lever_length_m"):
                if not getattr(self, key) > 0:
                    raise SettingError(key, f"must be > 0 (a {self.backend} drive turns a "
                                            f"Scotch yoke), got {getattr(self, key)}")
        elif self.has_motor and (self.crank_radius_m or self.lever_length_m):
            raise SettingError("crank_radius_m", f"and lever_length_m describe a Scotch yoke; a "
                                                 f"{self.backend} drive turns the tail base "
                                                 "itself: remove them")
        if self.has_motor:
            check_settings(self.backend, self)

    @property
    def has_motor(self) -> bool:
        """True when a device is named (a port and a backend other than ``virtual``)."""
        return bool(self.port) and self.backend != VIRTUAL

    def yoke(self) -> ScotchYokeLever:
        """The Scotch yoke and lever of a yoke drive."""
        return ScotchYokeLever(self.crank_radius_m, self.lever_length_m)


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


def check_drive_backend(name: str) -> None:
    """Raise ValueError unless ``name`` is a backend of :data:`DRIVES` or ``virtual``."""
    check_backend_setting(DRIVES, name, VIRTUAL)


def open_drive(settings: DriveSettings) -> Drive:
    """Open the device of ``settings.backend`` (not yet connected: call ``connect``).

    Raises:
        DriveError: For a backend not in :data:`DRIVES`.
        DeviceError: When the device cannot be opened.
    """
    drive: Drive = open_backend(DRIVES, "drive", settings.backend, settings, DriveError)
    return drive
