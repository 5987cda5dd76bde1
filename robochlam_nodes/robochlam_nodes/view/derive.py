"""Messages derived for the standard panels, and the tail in image pixels (no ROS).

* :func:`marker_cdr`: a tail shape as a visualization_msgs/Marker LINE_STRIP in ``tail_base``
  (z = 0), CDR bytes ready to publish raw;
* :func:`compressed_image_cdr`: a sensor_msgs/Image as a JPEG sensor_msgs/CompressedImage
  (OpenCV), same header;
* :func:`calibration_from_message`: the tail calibration from either form of
  ``camera/tail_calibration``: std_msgs/String holding the YAML file, or a message with the
  fields meters_per_pixel, base_pixel, rest_direction_deg, tail_length_m;
* :func:`shape_pixels`: a tail shape (tail_base, m) mapped to image pixels with that calibration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import yaml
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.messages import make, serialize
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.view.errors import DecodeError
from robochlam_nodes.vision.calibration import (
    CALIBRATION_KEYS,
    TailCalibration,
    calibration_from_dict,
    tail_base_to_pixels,
)
from robochlam_nodes.vision.errors import CalibrationError

MARKER = "visualization_msgs/msg/Marker"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
LINE_STRIP = 4
ADD = 0
#: Marker colours (r, g, b) of the measured and the predicted shape.
MEASURED_RGB = (0.10, 0.75, 0.30)
PREDICTED_RGB = (1.00, 0.55, 0.05)


@dataclass(frozen=True, slots=True)
class MarkerStyle:
    """How one shape is drawn: namespace and id of the marker, colour, line width [m]."""

    ns: str
    marker_id: int
    rgb: tuple[float, float, float]
    width_m: float = 0.002


MEASURED_STYLE = MarkerStyle("measured", 0, MEASURED_RGB)
PREDICTED_STYLE = MarkerStyle("predicted", 1, PREDICTED_RGB)


def marker_cdr(shape: Any, style: MarkerStyle, store: Typestore | None = None) -> bytes | None:
    """A LINE_STRIP marker of a decoded robochlam_msgs/TailShape, as CDR bytes.

    Args:
        shape: The decoded shape (attributes header, valid, x, y; x and y in tail_base [m]).
        style: Namespace, id, colour and width of the marker.
        store: Typestore (default: the project's).

    Returns:
        CDR bytes of the marker (frame of the shape's header, ``tail_base``), or None for an
        invalid shape or one with non-finite or fewer than two points (nothing to draw).
    """
    store = store or get_typestore()
    x = np.asarray(shape.x, dtype=float)
    y = np.asarray(shape.y, dtype=float)
    if not shape.valid or x.size < 2 or x.size != y.size:
        return None
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return None
    point = store.types["geometry_msgs/msg/Point"]
    r, g, b = style.rgb
    msg = make(
        MARKER,
        store=store,
        header=shape.header,
        ns=style.ns,
        id=style.marker_id,
        type=LINE_STRIP,
        action=ADD,
        pose=make("geometry_msgs/msg/Pose", store=store,
                  orientation=store.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                          w=1.0)),
        scale=store.types["geometry_msgs/msg/Vector3"](x=style.width_m, y=0.0, z=0.0),
        color=store.types["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=1.0),
        points=[point(x=float(a), y=float(c), z=0.0) for a, c in zip(x, y, strict=True)],
    )
    return serialize(msg, store)


def image_array(image: Any) -> np.ndarray:
    """The pixels of a decoded sensor_msgs/Image as an (h, w) or (h, w, 3) uint8 array (BGR).

    Raises:
        DecodeError: For an encoding other than mono8, bgr8, rgb8 or a size that does not match.
    """
    h, w, step = int(image.height), int(image.width), int(image.step)
    channels = {"mono8": 1, "bgr8": 3, "rgb8": 3}.get(image.encoding)
    if channels is None:
        raise DecodeError(f"image encoding {image.encoding!r} is not mono8, bgr8 or rgb8")
    data = np.asarray(image.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * channels or data.size < h * step:
        raise DecodeError(
            f"image of {w}x{h} px, step {step} B, holds {data.size} B: size does not match"
        )
    rows = data[: h * step].reshape(h, step)[:, : w * channels]
    pixels = rows.reshape(h, w) if channels == 1 else rows.reshape(h, w, 3)
    if image.encoding == "rgb8":
        pixels = pixels[:, :, ::-1]
    return pixels


def encode_jpeg(pixels: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of a uint8 image (mono or BGR) at ``quality`` in [1, 100].

    Raises:
        ValueError: For a quality out of range.
        DecodeError: If OpenCV cannot encode it.
    """
    if not 1 <= int(quality) <= 100:
        raise ValueError(f"JPEG quality must be in [1, 100], got {quality}")
    ok, buffer = cv2.imencode(".jpg", np.ascontiguousarray(pixels),
                              [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise DecodeError("OpenCV could not encode the image as JPEG")
    return buffer.tobytes()


def compressed_image_cdr(
    image: Any, quality: int = 80, store: Typestore | None = None
) -> tuple[bytes, bytes]:
    """A decoded sensor_msgs/Image as a JPEG sensor_msgs/CompressedImage (same header).

    Returns:
        ``(cdr, jpeg)``: the CDR bytes of the CompressedImage and the JPEG inside it.

    Raises:
        DecodeError: For an image that cannot be read or encoded.
    """
    store = store or get_typestore()
    jpeg = encode_jpeg(image_array(image), quality)
    msg = make(COMPRESSED_IMAGE, store=store, header=image.header, format="jpeg",
               data=np.frombuffer(jpeg, dtype=np.uint8))
    return serialize(msg, store), jpeg


def _pair(value: Any) -> tuple[float, float]:
    if hasattr(value, "x") and hasattr(value, "y"):
        return float(value.x), float(value.y)
    items = [float(v) for v in value]
    if len(items) != 2:
        raise CalibrationError(f"base_pixel must hold two values (u, v), got {len(items)}")
    return items[0], items[1]


def calibration_from_message(msg: Any) -> TailCalibration:
    """The tail calibration carried by a decoded ``camera/tail_calibration`` message.

    Accepts std_msgs/String (``data`` holds the calibration YAML file) or a message with the
    fields meters_per_pixel, base_pixel (two values, or a point with x, y), rest_direction_deg
    and tail_length_m; fields are matched by name.

    Raises:
        CalibrationError: For a message of neither form or values out of range.
    """
    if all(hasattr(msg, key) for key in CALIBRATION_KEYS):
        try:
            return TailCalibration(
                meters_per_pixel=float(msg.meters_per_pixel),
                base_pixel=_pair(msg.base_pixel),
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
    raise CalibrationError(
        "a tail calibration message holds either 'data' (the YAML file) or the fields "
        + ", ".join(CALIBRATION_KEYS)
    )


def shape_pixels(cal: TailCalibration, x: Sequence[float], y: Sequence[float]
                 ) -> list[list[float]]:
    """Pixel polyline ``[[u, v], ...]`` [px] of a shape given in tail_base [m].

    Non-finite points are left out (nothing drawn there), coordinates rounded to 0.1 px.
    """
    u, v = tail_base_to_pixels(cal, np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    return [
        [round(float(a), 1), round(float(b), 1)]
        for a, b in zip(np.atleast_1d(u), np.atleast_1d(v), strict=True)
        if math.isfinite(a) and math.isfinite(b)
    ]
