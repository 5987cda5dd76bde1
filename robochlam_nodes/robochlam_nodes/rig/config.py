"""The rig configuration file (``robochlam run --rig CONFIG``): which backend serves each device.

YAML with up to three sections; to :func:`load_rig_config` a missing section means the virtual
rig serves that device, while ``robochlam run --rig`` (:func:`validate_rig_file`) needs all
three (``backend: virtual`` for a simulated device) and checks every file and device path
before anything starts. Relative file paths are relative to the configuration file. Unknown
keys are errors::

    actuator:
      backend: serial              # serial | dynamixel | virtual
      port: /dev/serial/by-id/usb-robochlam-motor-if00
      baudrate: 115200
      timeout_s: 0.5
      watchdog_s: 0.5              # the controller stops the motor after this silence
      counts_per_rev: 4096
      crank_radius_m: 0.0093       # Scotch yoke crank radius r
      lever_length_m: 0.02         # lever pivot to follower distance l
      # dynamixel (docs/servo_dynamixel.md): motor_id, zero_position, direction,
      # min_angle_rad, max_angle_rad, profile_velocity_rad_s; no crank or lever
    strain_gauge:
      backend: serial              # a gauge backend of rig.gauge_source.GAUGES | virtual
      port: /dev/serial/by-id/usb-robochlam-adc-if00
      baudrate: 115200
      calibration_file: gauge_calibration.yaml
    camera:
      backend: v4l2                # a camera backend of rig.camera_source.CAMERAS | virtual
      device: /dev/video0          # v4l2: path or index
      width: 720
      height: 480
      fps: 30
      mono: true
      calibration_file: tail_calibration.yaml
      camera_info_file: camera_info.yaml   # ROS camera_calibration YAML (K, D, R, P)
      # file backend: path: run.avi, loop: true, realtime: true

The serial protocols are in docs/serial_protocols.md, the gauge calibration procedure in
docs/strain_gauge_calibration.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from robochlam_nodes.errors import RobochlamError
from robochlam_nodes.rig.actuation import ScotchYokeLever
from robochlam_nodes.rig.camera_source import CAMERAS, CameraSettings, FrameSource, open_camera
from robochlam_nodes.rig.drive import DRIVES, DriveSettings, check_settings
from robochlam_nodes.rig.errors import RigError
from robochlam_nodes.rig.gauge_source import GAUGES, GaugeSettings


class RigConfigError(RigError):
    """A rig configuration file that cannot be used; the message names the file and key."""


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0, got {value}")


@dataclass(frozen=True, slots=True)
class ActuatorBackend:
    """Actuator backend.

    Attributes:
        backend: A drive backend of ``rig.drive.DRIVES`` ("serial": the motor controller,
            "dynamixel": a position-controlled servo) or "virtual".
        port: Serial port path or pyserial URL (not virtual).
        baudrate: Line speed [baud], > 0.
        timeout_s: Reply timeout [s], > 0.
        watchdog_s: Controller watchdog timeout [s]: 0 (off) or 0.05..60.
        counts_per_rev: Encoder counts per turn, > 0.
        crank_radius_m: Scotch-yoke crank radius r [m] (serial: > 0).
        lever_length_m: Lever pivot to follower distance l [m] (serial: > 0).
        motor_id: Bus id of the motor (servo backends).
        zero_position: Servo position at base angle 0 [counts] (dynamixel).
        direction: +1 or -1, the sign of the base angle per servo count (dynamixel).
        min_angle_rad: Smallest base angle the servo may reach [rad], < 0 (dynamixel).
        max_angle_rad: Largest base angle the servo may reach [rad], > 0 (dynamixel).
        profile_velocity_rad_s: Servo profile velocity [rad/s] (dynamixel; 0: its own
            limit); must exceed the peak base rate a0 omega.
    """

    backend: str = "virtual"
    port: str = ""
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

    def __post_init__(self) -> None:
        _choice("actuator.backend", self.backend, (*sorted(DRIVES), "virtual"))
        _positive("actuator.baudrate", self.baudrate)
        _positive("actuator.timeout_s", self.timeout_s)
        _positive("actuator.counts_per_rev", self.counts_per_rev)
        ms = round(self.watchdog_s * 1000) if math.isfinite(self.watchdog_s) else -1
        if not (ms == 0 or 50 <= ms <= 60000):
            raise ValueError(
                f"actuator.watchdog_s must be 0 (off) or 0.05..60 s, got {self.watchdog_s}"
            )
        if self.backend != "virtual" and not self.port:
            raise ValueError(f"actuator.port is required with backend {self.backend}")
        if self.backend == "serial":
            _positive("actuator.crank_radius_m", self.crank_radius_m)
            _positive("actuator.lever_length_m", self.lever_length_m)
        if self.backend == "dynamixel":
            if self.crank_radius_m or self.lever_length_m:
                raise ValueError(
                    "actuator.crank_radius_m and lever_length_m describe a Scotch yoke; a "
                    "dynamixel servo turns the tail base itself: remove them")
            try:
                check_settings(self.backend, self.drive_settings())
            except ValueError as exc:
                raise ValueError(f"actuator: {exc}") from None

    def drive_settings(self) -> DriveSettings:
        """The drive settings of this section (not virtual)."""
        return DriveSettings(
            port=self.port, baudrate=self.baudrate, timeout_s=self.timeout_s,
            watchdog_s=self.watchdog_s, counts_per_rev=self.counts_per_rev,
            crank_radius_m=self.crank_radius_m, lever_length_m=self.lever_length_m,
            motor_id=self.motor_id, zero_position=self.zero_position,
            direction=self.direction, min_angle_rad=self.min_angle_rad,
            max_angle_rad=self.max_angle_rad,
            profile_velocity_rad_s=self.profile_velocity_rad_s,
        )

    def yoke(self) -> ScotchYokeLever:
        """The mechanism (serial backend)."""
        return ScotchYokeLever(self.crank_radius_m, self.lever_length_m)


@dataclass(frozen=True, slots=True)
class StrainGaugeBackend:
    """Strain-gauge backend.

    Attributes:
        backend: A gauge backend of ``rig.gauge_source.GAUGES`` ("serial": an ADC stream) or
            "virtual".
        port: Device path (not virtual; for serial a stable /dev/serial/by-id path).
        baudrate: Line speed [baud], > 0.
        calibration_file: Gauge calibration YAML (absolute after loading; "" = the node's).
    """

    backend: str = "virtual"
    port: str = ""
    baudrate: int = 115200
    calibration_file: str = ""

    def __post_init__(self) -> None:
        _choice("strain_gauge.backend", self.backend, (*sorted(GAUGES), "virtual"))
        _positive("strain_gauge.baudrate", self.baudrate)
        if self.backend != "virtual" and not self.port:
            raise ValueError(f"strain_gauge.port is required with backend {self.backend}")

    def settings(self) -> GaugeSettings:
        """What the gauge backend opens (``rig.gauge_source.open_gauge``)."""
        return GaugeSettings(port=self.port, baudrate=self.baudrate)


@dataclass(frozen=True, slots=True)
class CameraBackend:
    """Camera backend.

    Attributes:
        backend: A camera backend of ``rig.camera_source.CAMERAS`` ("v4l2", "file") or
            "virtual".
        device: V4L2 device path or index (as text: "0" means /dev/video0).
        path: Video file (file backend).
        loop: Restart the file at its end.
        realtime: Pace the file at its frame rate.
        width: Requested width [px] (v4l2; 0 keeps the driver's).
        height: Requested height [px] (v4l2; 0 keeps the driver's).
        fps: Requested (v4l2) or assumed (file without a rate) frame rate [1/s] (0: the
            source's).
        mono: Publish mono8 instead of bgr8.
        calibration_file: Tail calibration YAML (docs/formats.md; "" = none).
        camera_info_file: Camera calibration YAML as ROS camera_calibration writes it
            ("" = none: camera_info then holds the image size only).
    """

    backend: str = "virtual"
    device: str = ""
    path: str = ""
    loop: bool = False
    realtime: bool = True
    width: int = 0
    height: int = 0
    fps: float = 0.0
    mono: bool = True
    calibration_file: str = ""
    camera_info_file: str = ""

    def __post_init__(self) -> None:
        _choice("camera.backend", self.backend, (*sorted(CAMERAS), "virtual"))
        for name in ("width", "height", "fps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"camera.{name} must be >= 0, got {value}")
        if self.backend == "v4l2" and not self.device:
            raise ValueError("camera.device is required with backend v4l2")
        if self.backend == "file" and not self.path:
            raise ValueError("camera.path is required with backend file")

    @property
    def source(self) -> str:
        """What the backend opens: the device (v4l2) or the file (the other backends)."""
        return self.device if self.backend == "v4l2" else self.path

    def settings(self, clock: Callable[[], float] | None = None) -> CameraSettings:
        """What the camera backend opens, with ``clock`` for timestamps or pacing."""
        return CameraSettings(source=self.source, width=self.width, height=self.height,
                              fps=self.fps, mono=self.mono, loop=self.loop,
                              realtime=self.realtime, clock=clock)

    def open(self, clock: Callable[[], float]) -> FrameSource:
        """Open the frame source of the backend with ``clock`` for timestamps or pacing.

        Raises:
            RigConfigError: For the virtual backend (the virtual rig renders its own frames).
            FrameSourceError: When the source does not open.
        """
        if self.backend == "virtual":
            raise RigConfigError(
                "the virtual camera has no frame source: the virtual rig renders"
            )
        return open_camera(self.backend, self.settings(clock))


@dataclass(frozen=True, slots=True)
class RigConfig:
    """Which backend serves each device; all virtual by default."""

    actuator: ActuatorBackend = field(default_factory=ActuatorBackend)
    strain_gauge: StrainGaugeBackend = field(default_factory=StrainGaugeBackend)
    camera: CameraBackend = field(default_factory=CameraBackend)

    @property
    def needs_virtual_rig(self) -> bool:
        """True when any device is served by the virtual rig."""
        return "virtual" in (self.actuator.backend, self.strain_gauge.backend,
                             self.camera.backend)


_SECTIONS: dict[str, type] = {
    "actuator": ActuatorBackend,
    "strain_gauge": StrainGaugeBackend,
    "camera": CameraBackend,
}
_PATH_KEYS = ("calibration_file", "camera_info_file", "path")


def _section(name: str, kind: type, data: object, base: Path) -> Any:
    if not isinstance(data, Mapping):
        raise RigConfigError(f"{name} must be a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(kind)}
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise RigConfigError(f"{name}: unknown keys {unknown}; known: {sorted(known)}")
    values: dict[str, Any] = {}
    for key, value in data.items():
        default = known[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise RigConfigError(f"{name}.{key} must be true or false, got {value!r}")
        elif isinstance(default, int | float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise RigConfigError(f"{name}.{key} must be a number, got {value!r}")
            if isinstance(default, int):
                if not float(value).is_integer():
                    raise RigConfigError(f"{name}.{key} must be an integer, got {value!r}")
                value = int(value)
            else:
                value = float(value)
        else:
            value = str(value)
            if key in _PATH_KEYS and value and not Path(value).is_absolute():
                value = str((base / value).resolve())
        values[key] = value
    try:
        return kind(**values)
    except (TypeError, ValueError) as exc:
        raise RigConfigError(str(exc)) from None


def load_rig_config(path: str | Path) -> RigConfig:
    """Read a rig configuration YAML (see the module docstring).

    Raises:
        RigConfigError: Missing file, invalid YAML, unknown section or key, invalid value.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RigConfigError(f"cannot read rig configuration {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise RigConfigError(f"rig configuration {path} is not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise RigConfigError(f"{path}: a rig configuration must be a mapping of sections")
    unknown = sorted(str(k) for k in data if k not in _SECTIONS)
    if unknown:
        raise RigConfigError(f"{path}: unknown sections {unknown}; known: {sorted(_SECTIONS)}")
    try:
        sections = {name: _section(name, kind, data[name], path.parent)
                    for name, kind in _SECTIONS.items() if name in data}
    except RigConfigError as exc:
        raise RigConfigError(f"{path}: {exc}") from None
    return RigConfig(**sections)


#: Port names that are no device path (pyserial URLs: ``socket://``, ``rfc2217://``, ...).
_URL = "://"


def _device_missing(port: str) -> bool:
    return _URL not in port and not Path(port).exists()


def _check_file(label: str, path: str, load: Callable[[str], object]) -> list[str]:
    if not path:
        return [f"{label} is required (the file this device's data is read with)"]
    try:
        load(path)
    except (RobochlamError, ValueError, TypeError, KeyError, OSError) as exc:
        return [f"{label}: {' '.join(str(exc).split())}"]
    return []


def _check_video(camera: CameraBackend) -> list[str]:
    import time

    if not Path(camera.path).is_file():
        return [f"camera.path: {camera.path} does not exist"]
    if Path(camera.path).stat().st_size == 0:
        return [f"camera.path: {camera.path} is empty"]
    try:
        source = replace(camera, loop=False, realtime=False).open(time.monotonic)
    except (RobochlamError, ValueError, OSError) as exc:
        return [f"camera.path: {' '.join(str(exc).split())}"]
    try:
        frame = source.read()
    except RobochlamError as exc:
        return [f"camera.path: {camera.path}: {' '.join(str(exc).split())}"]
    finally:
        source.close()
    return [] if frame is not None else [f"camera.path: {camera.path} holds no frame"]


def check_rig(rig: RigConfig, *, wait_for_devices: bool = False) -> list[str]:
    """Everything a real device of ``rig`` needs, checked without opening a device.

    Calibrations parse, the video file opens and has a frame, the camera's frame rate is
    given, and (unless ``wait_for_devices``) every device path exists.

    Returns:
        One sentence per problem, naming the key (empty: the rig can start).
    """
    from robochlam_nodes.rig.strain_gauge import load_gauge_calibration
    from robochlam_nodes.vision.calibration import load_calibration, load_camera_intrinsics

    errors: list[str] = []
    for name in ("actuator", "strain_gauge"):
        backend = getattr(rig, name)
        if backend.backend != "virtual" and not wait_for_devices and _device_missing(
                backend.port):
            errors.append(f"{name}.port: {backend.port} does not exist (is the device "
                          "plugged in? --wait-for-devices waits for it)")
    gauge = rig.strain_gauge
    if gauge.backend != "virtual":
        errors += _check_file("strain_gauge.calibration_file", gauge.calibration_file,
                              load_gauge_calibration)
    camera = rig.camera
    if camera.backend != "virtual":
        if not camera.fps > 0:
            errors.append(f"camera.fps must be > 0 (the frame rate of the {camera.backend} "
                          f"camera [1/s]), got {camera.fps:g}")
        errors += _check_file("camera.calibration_file", camera.calibration_file,
                              load_calibration)
        errors += _check_file("camera.camera_info_file", camera.camera_info_file,
                              load_camera_intrinsics)
        if camera.backend == "file":
            errors += _check_video(camera)
        elif camera.backend == "v4l2" and not wait_for_devices and not camera.device.isdigit() \
                and _device_missing(camera.device):
            errors.append(f"camera.device: {camera.device} does not exist (is the camera "
                          "plugged in? --wait-for-devices waits for it)")
    return errors


def validate_rig_file(
    path: str | Path, *, wait_for_devices: bool = False
) -> tuple[RigConfig | None, list[str]]:
    """A rig file for ``robochlam run --rig``, checked whole before anything starts.

    Unlike :func:`load_rig_config` (a parser that lets the virtual rig serve a missing
    section), a rig file run on real devices must name every section (``backend: virtual``
    for a simulated device): an empty file is an error, not the virtual rig in disguise.

    Returns:
        The configuration (None when it does not parse) and one line per problem, each naming
        the file and the key.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        return None, [f"cannot read rig configuration {path}: {exc.strerror}"]
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = " ".join(str(exc).split())
        return None, [f"rig configuration {path} is not valid YAML: {first}"]
    if data is None or data == {}:
        return None, [f"{path}: the rig file is empty; it names the backend of every device "
                      f"({', '.join(_SECTIONS)}; backend: virtual for a simulated one). "
                      "Without --rig the whole graph runs on the virtual rig"]
    if not isinstance(data, Mapping):
        return None, [f"{path}: a rig configuration must be a mapping of sections"]
    errors = [f"{path}: unknown section {str(k)!r}; known: {', '.join(_SECTIONS)}"
              for k in data if k not in _SECTIONS]
    sections: dict[str, Any] = {}
    for name, kind in _SECTIONS.items():
        if name not in data:
            errors.append(f"{path}: section {name} missing (every device needs one; "
                          f"'{name}: {{backend: virtual}}' for a simulated one)")
            continue
        try:
            sections[name] = _section(name, kind, data[name], path.parent)
        except RigConfigError as exc:
            errors.append(f"{path}: {exc}")
    if len(sections) < len(_SECTIONS):
        return None, errors
    rig = RigConfig(**sections)
    errors += [f"{path}: {e}" for e in check_rig(rig, wait_for_devices=wait_for_devices)]
    return (rig if not errors else None), errors
