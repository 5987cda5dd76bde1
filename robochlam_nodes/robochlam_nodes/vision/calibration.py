"""Tail calibration: the mapping between camera pixels and the ``tail_base`` frame.

The calibration file (YAML, docs/formats.md) holds exactly four keys::

    meters_per_pixel: 0.0004
    base_pixel: [120.0, 240.0]
    rest_direction_deg: 0.0
    tail_length_m: 0.2

Pixel coordinates are (u, v) with u to the right and v growing downwards. The undeflected
tail points along the unit vector ``e_x = (cos d, -sin d)`` in pixels (d = rest_direction_deg,
0 = +u, 90 = up on screen). ``tail_base`` +y is +x turned 90 degrees counter-clockwise as seen on
screen, i.e. ``e_y = (-sin d, -cos d)`` in pixels. So a pixel is
``(u, v) = base_pixel + (x e_x + y e_y) / meters_per_pixel``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.vision.errors import CalibrationError

CALIBRATION_KEYS = ("meters_per_pixel", "base_pixel", "rest_direction_deg", "tail_length_m")


@dataclass(frozen=True, slots=True)
class TailCalibration:
    """Camera-to-tail calibration.

    Attributes:
        meters_per_pixel: Image scale [m/px], in (0, 1].
        base_pixel: Tail base in the image (u, v) [px], finite.
        rest_direction_deg: Direction of the undeflected tail on screen [deg], in [-360, 360]
            (0 = +u, 90 = up on screen).
        tail_length_m: Tail length L [m], in (0, 10].
    """

    meters_per_pixel: float
    base_pixel: tuple[float, float]
    rest_direction_deg: float
    tail_length_m: float

    def __post_init__(self) -> None:
        mpp = float(self.meters_per_pixel)
        if not (math.isfinite(mpp) and 0.0 < mpp <= 1.0):
            raise ValueError(
                f"meters_per_pixel must be in (0, 1] m/px, got {self.meters_per_pixel}"
            )
        try:
            u, v = (float(c) for c in self.base_pixel)
        except (TypeError, ValueError):
            raise ValueError(
                f"base_pixel must be a pair (u, v) of pixels, got {self.base_pixel!r}"
            ) from None
        if not (math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"base_pixel must be finite (u, v) px, got {self.base_pixel!r}")
        d = float(self.rest_direction_deg)
        if not (math.isfinite(d) and -360.0 <= d <= 360.0):
            raise ValueError(
                f"rest_direction_deg must be in [-360, 360] deg, got {self.rest_direction_deg}"
            )
        length = float(self.tail_length_m)
        if not (math.isfinite(length) and 0.0 < length <= 10.0):
            raise ValueError(f"tail_length_m must be in (0, 10] m, got {self.tail_length_m}")
        object.__setattr__(self, "meters_per_pixel", mpp)
        object.__setattr__(self, "base_pixel", (u, v))
        object.__setattr__(self, "rest_direction_deg", d)
        object.__setattr__(self, "tail_length_m", length)

    @property
    def tail_length_px(self) -> float:
        """Tail length in pixels [px]."""
        return self.tail_length_m / self.meters_per_pixel

    def axes_px(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit vectors of tail_base +x and +y in pixel coordinates (u, v).

        Returns:
            ``(e_x, e_y)``, each an array of shape (2,) [px per px].
        """
        d = math.radians(self.rest_direction_deg)
        e_x = np.array([math.cos(d), -math.sin(d)])
        e_y = np.array([-math.sin(d), -math.cos(d)])
        return e_x, e_y


def pixels_to_tail_base(
    cal: TailCalibration, u: np.ndarray | float, v: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Map pixel coordinates to tail_base coordinates.

    Args:
        cal: The calibration.
        u: Pixel column(s) [px] (right).
        v: Pixel row(s) [px] (down).

    Returns:
        ``(x, y)`` in tail_base [m], arrays of the broadcast shape of u and v.
    """
    e_x, e_y = cal.axes_px()
    du = np.asarray(u, dtype=float) - cal.base_pixel[0]
    dv = np.asarray(v, dtype=float) - cal.base_pixel[1]
    x = (du * e_x[0] + dv * e_x[1]) * cal.meters_per_pixel
    y = (du * e_y[0] + dv * e_y[1]) * cal.meters_per_pixel
    return x, y


def tail_base_to_pixels(
    cal: TailCalibration, x: np.ndarray | float, y: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Map tail_base coordinates to pixel coordinates (the inverse of `pixels_to_tail_base`).

    Args:
        cal: The calibration.
        x: tail_base x [m].
        y: tail_base y [m].

    Returns:
        ``(u, v)`` [px], arrays of the broadcast shape of x and y.
    """
    e_x, e_y = cal.axes_px()
    xp = np.asarray(x, dtype=float) / cal.meters_per_pixel
    yp = np.asarray(y, dtype=float) / cal.meters_per_pixel
    u = cal.base_pixel[0] + xp * e_x[0] + yp * e_y[0]
    v = cal.base_pixel[1] + xp * e_x[1] + yp * e_y[1]
    return u, v


def calibration_to_dict(cal: TailCalibration) -> dict[str, object]:
    """The four keys of the calibration file, as plain Python values."""
    return {
        "meters_per_pixel": cal.meters_per_pixel,
        "base_pixel": [cal.base_pixel[0], cal.base_pixel[1]],
        "rest_direction_deg": cal.rest_direction_deg,
        "tail_length_m": cal.tail_length_m,
    }


def calibration_from_dict(data: object) -> TailCalibration:
    """Build a calibration from a mapping holding exactly the four keys.

    Raises:
        CalibrationError: When keys are missing or unknown, or a value is out of range.
    """
    if not isinstance(data, dict):
        raise CalibrationError(
            f"a tail calibration must be a mapping of {', '.join(CALIBRATION_KEYS)}, "
            f"got {type(data).__name__}"
        )
    missing = [k for k in CALIBRATION_KEYS if k not in data]
    unknown = sorted(str(k) for k in data if k not in CALIBRATION_KEYS)
    if missing or unknown:
        raise CalibrationError(
            f"a tail calibration holds exactly {', '.join(CALIBRATION_KEYS)}; "
            f"missing: {missing or 'none'}, unknown: {unknown or 'none'}"
        )
    base = data["base_pixel"]
    if not isinstance(base, list | tuple) or len(base) != 2:
        raise CalibrationError(f"base_pixel must be a list [u, v] of pixels, got {base!r}")
    try:
        return TailCalibration(
            meters_per_pixel=float(data["meters_per_pixel"]),
            base_pixel=(float(base[0]), float(base[1])),
            rest_direction_deg=float(data["rest_direction_deg"]),
            tail_length_m=float(data["tail_length_m"]),
        )
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"invalid tail calibration: {exc}") from None


def _pair(value: Any) -> tuple[float, float]:
    if hasattr(value, "x") and hasattr(value, "y"):
        return float(value.x), float(value.y)
    if hasattr(value, "u") and hasattr(value, "v"):
        return float(value.u), float(value.v)
    items = [float(v) for v in value]
    if len(items) != 2:
        raise CalibrationError(f"base_pixel must hold two values (u, v), got {len(items)}")
    return items[0], items[1]


def calibration_from_message(msg: Any) -> TailCalibration:
    """The tail calibration carried by a decoded ``camera/tail_calibration`` message.

    One decoder for rclpy and rosbags messages alike (fields matched by name): the project's
    robochlam_msgs/TailCalibration (``base_pixel_u``, ``base_pixel_v``), another lab's message
    with ``base_pixel`` (two values, or a point with x, y), or std_msgs/String whose ``data``
    holds the calibration YAML file (older bags).

    Raises:
        CalibrationError: For a message of neither form or values out of range.
    """
    if hasattr(msg, "base_pixel_u") and hasattr(msg, "base_pixel_v"):
        base = (float(msg.base_pixel_u), float(msg.base_pixel_v))
    elif hasattr(msg, "base_pixel"):
        base = _pair(msg.base_pixel)
    else:
        base = None
    scalars = [key for key in CALIBRATION_KEYS if key != "base_pixel"]
    if base is not None and all(hasattr(msg, key) for key in scalars):
        try:
            return TailCalibration(
                meters_per_pixel=float(msg.meters_per_pixel),
                base_pixel=base,
                rest_direction_deg=float(msg.rest_direction_deg),
                tail_length_m=float(msg.tail_length_m),
            )
        except (TypeError, ValueError) as error:
            raise CalibrationError(f"invalid tail calibration message: {error}") from None
    if hasattr(msg, "data") and isinstance(msg.data, str):
        try:
            data = yaml.safe_load(msg.data)
        except yaml.YAMLError as error:
            raise CalibrationError(f"tail calibration text is not YAML: {error}") from None
        return calibration_from_dict(data)
    missing = [key for key in scalars if not hasattr(msg, key)] + ([] if base else ["base_pixel"])
    raise CalibrationError(
        "a tail calibration message holds either 'data' (the YAML file) or the fields "
        + ", ".join(CALIBRATION_KEYS)
        + f": this one lacks the field(s) {', '.join(missing)}"
    )


def load_calibration(path: str | Path) -> TailCalibration:
    """Read a tail calibration YAML file (docs/formats.md).

    Raises:
        CalibrationError: When the file is missing, not YAML, or not a valid calibration.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"cannot read tail calibration {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"tail calibration {path} is not valid YAML: {exc}") from None
    try:
        return calibration_from_dict(data)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def save_calibration(cal: TailCalibration, path: str | Path) -> None:
    """Write a tail calibration YAML file holding exactly the four keys."""
    text = yaml.safe_dump(calibration_to_dict(cal), sort_keys=False, default_flow_style=None)
    Path(path).write_text(text, encoding="utf-8")


# --- Camera intrinsics (the ROS camera_calibration YAML) and the camera's pose ------------------

#: Keys of a camera calibration file as ROS camera_calibration writes it (``ost.yaml``).
CAMERA_INFO_KEYS = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
)
_MATRIX_SHAPES = {
    "camera_matrix": (3, 3),
    "rectification_matrix": (3, 3),
    "projection_matrix": (3, 4),
}
#: Height of the virtual camera above the tail's plane [m] (its pinhole model; see
#: `virtual_intrinsics`).
VIRTUAL_CAMERA_HEIGHT_M = 0.5


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """A pinhole camera's calibration (the fields of sensor_msgs/CameraInfo).

    Attributes:
        width: Image width [px], > 0.
        height: Image height [px], > 0.
        k: Camera matrix K, 9 values row-major [px] (fx, 0, cx, 0, fy, cy, 0, 0, 1).
        distortion_model: "plumb_bob", "rational_polynomial", "equidistant" or "" (none).
        d: Distortion coefficients [1].
        r: Rectification matrix, 9 values row-major [1].
        p: Projection matrix, 12 values row-major [px].
        camera_name: The camera's name in the file.
    """

    width: int
    height: int
    k: tuple[float, ...]
    distortion_model: str = "plumb_bob"
    d: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    p: tuple[float, ...] = ()
    camera_name: str = "camera"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer [px], got {value!r}")
        for name, size in (("k", 9), ("r", 9), ("p", 12)):
            values = tuple(float(x) for x in getattr(self, name))
            if name == "p" and not values:
                fx, _, cx, _, fy, cy, _, _, _ = (float(x) for x in self.k)
                values = (fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0)
            if len(values) != size or not all(math.isfinite(x) for x in values):
                raise ValueError(f"{name} must hold {size} finite numbers, got {values!r}")
            object.__setattr__(self, name, values)
        d = tuple(float(x) for x in self.d)
        if not all(math.isfinite(x) for x in d):
            raise ValueError(f"distortion coefficients must be finite, got {d!r}")
        object.__setattr__(self, "d", d)
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"the focal lengths fx, fy must be > 0 px, got {self.fx}, {self.fy}")

    @property
    def fx(self) -> float:
        """Focal length along u [px]."""
        return self.k[0]

    @property
    def fy(self) -> float:
        """Focal length along v [px]."""
        return self.k[4]

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) [px]."""
        return self.k[2], self.k[5]


def _matrix(path: Path, key: str, value: object, shape: tuple[int, int] | None) -> tuple:
    if not isinstance(value, dict) or not {"rows", "cols", "data"} <= set(value):
        raise CalibrationError(f"{path}: {key} must be a mapping of rows, cols and data")
    rows, cols, data = value["rows"], value["cols"], value["data"]
    if not isinstance(data, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in data
    ):
        raise CalibrationError(f"{path}: {key}.data must be a list of numbers")
    if shape is not None and (rows, cols) != shape:
        raise CalibrationError(f"{path}: {key} must be {shape[0]}x{shape[1]}, got {rows}x{cols}")
    if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != len(data):
        raise CalibrationError(f"{path}: {key} holds {len(data)} values, not rows x cols")
    return tuple(float(x) for x in data)


def load_camera_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Read a camera calibration YAML as ROS camera_calibration writes it.

    The file holds image_width, image_height, camera_name, camera_matrix, distortion_model,
    distortion_coefficients, rectification_matrix and projection_matrix (each matrix a mapping
    of rows, cols and data, row-major).

    Raises:
        CalibrationError: Missing file, invalid YAML, a missing or unknown key, a wrong shape.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationError(f"cannot read camera calibration {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise CalibrationError(f"camera calibration {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: a camera calibration must be a mapping")
    missing = [k for k in CAMERA_INFO_KEYS if k not in data and k != "camera_name"]
    unknown = sorted(str(k) for k in data if k not in CAMERA_INFO_KEYS)
    if missing or unknown:
        raise CalibrationError(
            f"{path}: a camera calibration holds {', '.join(CAMERA_INFO_KEYS)}; "
            f"missing: {missing or 'none'}, unknown: {unknown or 'none'}"
        )
    try:
        return CameraIntrinsics(
            width=data["image_width"],
            height=data["image_height"],
            k=_matrix(path, "camera_matrix", data["camera_matrix"], (3, 3)),
            distortion_model=str(data["distortion_model"] or ""),
            d=_matrix(path, "distortion_coefficients", data["distortion_coefficients"], None),
            r=_matrix(path, "rectification_matrix", data["rectification_matrix"], (3, 3)),
            p=_matrix(path, "projection_matrix", data["projection_matrix"], (3, 4)),
            camera_name=str(data.get("camera_name", "camera")),
        )
    except ValueError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def save_camera_intrinsics(intrinsics: CameraIntrinsics, path: str | Path) -> None:
    """Write a camera calibration YAML in the ROS camera_calibration format."""

    def matrix(values: tuple[float, ...], rows: int, cols: int) -> dict[str, object]:
        return {"rows": rows, "cols": cols, "data": list(values)}

    data = {
        "image_width": intrinsics.width,
        "image_height": intrinsics.height,
        "camera_name": intrinsics.camera_name,
        "camera_matrix": matrix(intrinsics.k, 3, 3),
        "distortion_model": intrinsics.distortion_model,
        "distortion_coefficients": matrix(intrinsics.d, 1, len(intrinsics.d)),
        "rectification_matrix": matrix(intrinsics.r, 3, 3),
        "projection_matrix": matrix(intrinsics.p, 3, 4),
    }
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")


def virtual_intrinsics(
    cal: TailCalibration, width: int, height: int, height_m: float = VIRTUAL_CAMERA_HEIGHT_M
) -> CameraIntrinsics:
    """The true intrinsics of the virtual camera: a distortion-free pinhole looking straight down.

    The virtual rig renders the plane of the tail at ``meters_per_pixel``; a pinhole at
    ``height_m`` above that plane with f = height_m / meters_per_pixel and the principal point at
    the image centre forms exactly that image of the plane.

    Args:
        cal: The virtual rig's tail calibration.
        width: Image width [px].
        height: Image height [px].
        height_m: Camera height above the plane [m], > 0.
    """
    require_above_zero("height_m", height_m, "m")
    f = height_m / cal.meters_per_pixel
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    return CameraIntrinsics(
        width=width,
        height=height,
        k=(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0),
        d=(0.0, 0.0, 0.0, 0.0, 0.0),
        camera_name="virtual_camera",
    )


@dataclass(frozen=True, slots=True)
class Pose:
    """A rigid transform: the child frame's origin and orientation in the parent frame.

    Attributes:
        translation: (x, y, z) [m] in the parent frame.
        rotation: Unit quaternion (x, y, z, w).
    """

    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def quaternion_from_matrix(m: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method)."""
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    x, y, z, w = (float(c) / norm for c in q)
    return (x, y, z, w) if w >= 0 else (-x, -y, -z, -w)


#: swimmer_body -> tail_base: the same origin, tail_base x = -swimmer_body x, z up in both
#: (a half turn about z).
TAIL_BASE_IN_SWIMMER_BODY = Pose((0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))


def camera_pose_in_tail_base(cal: TailCalibration, intrinsics: CameraIntrinsics) -> Pose:
    """The camera's optical frame in tail_base, for a camera looking straight down at the tail.

    The optical frame (REP 103 camera convention) has x along +u, y along +v and z along the
    viewing direction. With the tail calibration's axes, +u and +v are the tail_base vectors
    (cos d, -sin d, 0) and (-sin d, -cos d, 0), and z points down (-z of tail_base). The camera
    stands above the pixel of its principal point, at the height f_x * meters_per_pixel (the
    pinhole scale of the plane of the tail).

    Returns:
        The camera pose in tail_base (translation [m], quaternion).
    """
    d = math.radians(cal.rest_direction_deg)
    x_axis = np.array([math.cos(d), -math.sin(d), 0.0])
    y_axis = np.array([-math.sin(d), -math.cos(d), 0.0])
    z_axis = np.cross(x_axis, y_axis)
    rotation = np.column_stack([x_axis, y_axis, z_axis])
    cx, cy = intrinsics.principal_point
    x, y = pixels_to_tail_base(cal, cx, cy)
    height = intrinsics.fx * cal.meters_per_pixel
    return Pose((float(x), float(y), float(height)), quaternion_from_matrix(rotation))
