"""The rig configuration file (``robochlam run --rig CONFIG``): which backend serves each device.

YAML with up to three sections; to :func:`load_rig_config` a missing section means the virtual
rig serves that device, while ``robochlam run --rig`` (:func:`validate_rig_file`) needs all
three (``backend: virtual`` for a simulated device) and checks every file and device path
before anything starts. Each section is its device's one settings dataclass, key by field
(:data:`SECTIONS`: ``rig.drive.DriveSettings``, ``rig.gauge_records.GaugeSettings``,
``rig.camera_source.CameraSettings``), which the backend opens and the node declares as its
parameters. Every section names its ``backend``. Relative file paths are relative to the
configuration file. Unknown keys are errors::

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
      source: /dev/video0          # v4l2: path or index; file: the video
      width: 720
      height: 480
      fps: 30
      mono: true
      calibration_file: tail_calibration.yaml
      camera_info_file: camera_info.yaml   # ROS camera_calibration YAML (K, D, R, P)
      # file backend: source: run.avi, loop: true, realtime: true, rate_factor: 1
      # (older rig files say device: for a v4l2 source and path: for a file; both still read)

The serial protocols are in docs/serial_protocols.md, the gauge calibration procedure in
docs/strain_gauge_calibration.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from robochlam_nodes.errors import RobochlamError
from robochlam_nodes.rig.camera_source import CameraSettings, open_camera
from robochlam_nodes.rig.drive import VIRTUAL, DriveSettings
from robochlam_nodes.rig.errors import RigError
from robochlam_nodes.rig.gauge_source import GaugeSettings, check_gauge_backend
from robochlam_nodes.settings import SettingError


class RigConfigError(RigError):
    """A rig configuration file that cannot be used; the message names the file and key."""


@dataclass(frozen=True, slots=True)
class RigConfig:
    """Which backend serves each device, with its settings; all virtual by default."""

    actuator: DriveSettings = field(default_factory=lambda: DriveSettings(backend=VIRTUAL))
    strain_gauge: GaugeSettings = field(default_factory=lambda: GaugeSettings(backend=VIRTUAL))
    camera: CameraSettings = field(default_factory=lambda: CameraSettings(backend=VIRTUAL))

    @property
    def needs_virtual_rig(self) -> bool:
        """True when any device is served by the virtual rig."""
        return VIRTUAL in (self.actuator.backend, self.strain_gauge.backend,
                           self.camera.backend)


#: Section -> its device's settings dataclass (one per device: the rig file, the backend and
#: the node share it; robochlam_nodes.settings).
SECTIONS: dict[str, type] = {
    "actuator": DriveSettings,
    "strain_gauge": GaugeSettings,
    "camera": CameraSettings,
}
#: Keys a section needs besides ``backend`` unless its backend is virtual.
_REQUIRED = {"actuator": "port", "strain_gauge": "port", "camera": "source"}
#: Older spellings of a key, still read: the camera's ``device`` (v4l2) and ``path`` (file).
_SPELLINGS = {"camera": {"device": "source", "path": "source"}}
_PATH_KEYS = ("calibration_file", "camera_info_file")


def _value(name: str, key: str, default: object, value: object) -> object:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise RigConfigError(f"{name}.{key} must be true or false, got {value!r}")
        return value
    if isinstance(default, int | float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RigConfigError(f"{name}.{key} must be a number, got {value!r}")
        if isinstance(default, int):
            if not float(value).is_integer():
                raise RigConfigError(f"{name}.{key} must be an integer, got {value!r}")
            return int(value)
        return float(value)
    return str(value)


def _section(name: str, kind: type, data: object, base: Path) -> Any:
    if not isinstance(data, Mapping):
        raise RigConfigError(f"{name} must be a mapping, got {type(data).__name__}")
    spellings = _SPELLINGS.get(name, {})
    known = {f.name: f for f in fields(kind)}
    unknown = sorted(str(k) for k in data if k not in known and k not in spellings)
    if unknown:
        raise RigConfigError(f"{name}: unknown keys {unknown}; known: {sorted(known)}")
    renamed = {spellings.get(str(k), str(k)): v for k, v in data.items()}
    for key in set(spellings.values()):
        same = sorted(str(k) for k in data if spellings.get(str(k), str(k)) == key)
        if len(same) > 1:
            raise RigConfigError(f"{name}: {' and '.join(same)} name the same key ({key}): "
                                 "keep one")
    defaults = kind()
    values = {key: _value(name, key, getattr(defaults, key), value)
              for key, value in renamed.items()}
    backend = values.get("backend")
    if not backend:
        raise RigConfigError(f"{name}.backend is required ({VIRTUAL} for a simulated device)")
    # A camera's source is a file path unless it is a V4L2 device (a path or an index as written).
    path_keys = (*_PATH_KEYS, "source") if name == "camera" and backend != "v4l2" else _PATH_KEYS
    for key in path_keys:
        value = values.get(key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            values[key] = str((base / value).resolve())
    try:
        if name == "strain_gauge":
            check_gauge_backend(str(backend))
        settings = kind(**values)
    except SettingError as exc:
        raise RigConfigError(exc.named(f"{name}.{exc.key}")) from None
    except (TypeError, ValueError) as exc:
        raise RigConfigError(f"{name}: {exc}") from None
    required = _REQUIRED[name]
    if backend != VIRTUAL and not values.get(required):
        raise RigConfigError(f"{name}.{required} is required with backend {backend}")
    return settings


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
    unknown = sorted(str(k) for k in data if k not in SECTIONS)
    if unknown:
        raise RigConfigError(f"{path}: unknown sections {unknown}; known: {sorted(SECTIONS)}")
    try:
        sections = {name: _section(name, kind, data[name], path.parent)
                    for name, kind in SECTIONS.items() if name in data}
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


def _check_video(camera: CameraSettings) -> list[str]:
    if not Path(camera.source).is_file():
        return [f"camera.source: {camera.source} does not exist"]
    if Path(camera.source).stat().st_size == 0:
        return [f"camera.source: {camera.source} is empty"]
    try:
        source = open_camera(replace(camera, loop=False, realtime=False))
    except (RobochlamError, ValueError, OSError) as exc:
        return [f"camera.source: {' '.join(str(exc).split())}"]
    try:
        frame = source.read()
    except RobochlamError as exc:
        return [f"camera.source: {camera.source}: {' '.join(str(exc).split())}"]
    finally:
        source.close()
    return [] if frame is not None else [f"camera.source: {camera.source} holds no frame"]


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
        if backend.backend != VIRTUAL and not wait_for_devices and _device_missing(
                backend.port):
            errors.append(f"{name}.port: {backend.port} does not exist (is the device "
                          "plugged in? --wait-for-devices waits for it)")
    gauge = rig.strain_gauge
    if gauge.backend != VIRTUAL:
        errors += _check_file("strain_gauge.calibration_file", gauge.calibration_file,
                              load_gauge_calibration)
    camera = rig.camera
    if camera.backend != VIRTUAL:
        if not camera.fps > 0:
            errors.append(f"camera.fps must be > 0 (the frame rate of the {camera.backend} "
                          f"camera [1/s]), got {camera.fps:g}")
        errors += _check_file("camera.calibration_file", camera.calibration_file,
                              load_calibration)
        errors += _check_file("camera.camera_info_file", camera.camera_info_file,
                              load_camera_intrinsics)
        if camera.backend == "file":
            errors += _check_video(camera)
        elif camera.backend == "v4l2" and not wait_for_devices and not camera.source.isdigit() \
                and _device_missing(camera.source):
            errors.append(f"camera.source: {camera.source} does not exist (is the camera "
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
                      f"({', '.join(SECTIONS)}; backend: virtual for a simulated one). "
                      "Without --rig the whole graph runs on the virtual rig"]
    if not isinstance(data, Mapping):
        return None, [f"{path}: a rig configuration must be a mapping of sections"]
    errors = [f"{path}: unknown section {str(k)!r}; known: {', '.join(SECTIONS)}"
              for k in data if k not in SECTIONS]
    sections: dict[str, Any] = {}
    for name, kind in SECTIONS.items():
        if name not in data:
            errors.append(f"{path}: section {name} missing (every device needs one; "
                          f"'{name}: {{backend: virtual}}' for a simulated one)")
            continue
        try:
            sections[name] = _section(name, kind, data[name], path.parent)
        except RigConfigError as exc:
            errors.append(f"{path}: {exc}")
    if len(sections) < len(SECTIONS):
        return None, errors
    rig = RigConfig(**sections)
    errors += [f"{path}: {e}" for e in check_rig(rig, wait_for_devices=wait_for_devices)]
    return (rig if not errors else None), errors
