"""Tail calibration: the mapping between camera pixels and the ``tail_base`` frame.

The calibration file (YAML, DESIGN.md) holds exactly four keys::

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

import numpy as np
import yaml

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


def load_calibration(path: str | Path) -> TailCalibration:
    """Read a tail calibration YAML file (the DESIGN.md format).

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
