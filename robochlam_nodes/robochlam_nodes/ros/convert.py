"""Conversions between ROS messages and robochlam records: the only place that does them."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped, WrenchStamped
from sensor_msgs.msg import CameraInfo, Image
from tf2_msgs.msg import TFMessage

from robochlam_msgs.msg import Residuals as ResidualsMsg
from robochlam_msgs.msg import TailCalibration as TailCalibrationMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_msgs.msg import ThrustPrediction as ThrustPredictionMsg
from robochlam_nodes.compare.comparator import ResidualRecord
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Actuation as ActuationRecord
from robochlam_nodes.records import TailShape
from robochlam_nodes.ros.cdr import pack_tail_shape
from robochlam_nodes.vision.calibration import (
    TAIL_BASE_IN_SWIMMER_BODY,
    CameraIntrinsics,
    Pose,
    TailCalibration,
    camera_pose_in_tail_base,
)
from robochlam_nodes.vision.errors import FrameError
from robochlam_nodes.vision.images import frame_from_image

SWIMMER_BODY = "swimmer_body"
TAIL_BASE = "tail_base"


def stamp_to_seconds(stamp: Time) -> float:
    """A header stamp as seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t_s: float) -> Time:
    """Seconds as a header stamp (rounded to the nanosecond; t_s must be finite and >= 0)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"stamp time must be finite and >= 0 s, got {t_s}")
    ns = round(t_s * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def finite(value: float, name: str) -> float:
    """``value`` if finite; ValueError naming it otherwise (nothing publishes NaN)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} is not finite ({value}); not published")
    return value


def thrust_to_wrench(t_s: float, thrust_n: float) -> WrenchStamped:
    """Thrust [N] along swimmer_body +x as a WrenchStamped in swimmer_body."""
    msg = WrenchStamped()
    msg.header.stamp = seconds_to_stamp(t_s)
    msg.header.frame_id = SWIMMER_BODY
    msg.wrench.force.x = finite(thrust_n, "thrust")
    return msg


def wrench_to_thrust(msg: WrenchStamped) -> tuple[float, float]:
    """(t_s, thrust_n) of a WrenchStamped; ValueError for a frame other than swimmer_body."""
    if msg.header.frame_id not in (SWIMMER_BODY, ""):
        raise ValueError(f"thrust must be in frame {SWIMMER_BODY!r}, got {msg.header.frame_id!r}")
    return stamp_to_seconds(msg.header.stamp), finite(msg.wrench.force.x, "thrust")


def shape_to_msg(shape: TailShape) -> TailShapeMsg:
    """A TailShape record as a robochlam_msgs/TailShape in tail_base."""
    msg = TailShapeMsg()
    msg.header.stamp = seconds_to_stamp(shape.t_s)
    msg.header.frame_id = TAIL_BASE
    msg.source = shape.source
    msg.length = finite(shape.length_m, "tail length")
    msg.valid = bool(shape.valid)
    msg.confidence = float(shape.confidence)
    msg.reason = shape.reason
    msg.s = shape.s_m.tolist()
    msg.x = shape.x_m.tolist()
    msg.y = shape.y_m.tolist()
    return msg


def shape_to_bytes(shape: TailShape) -> bytes:
    """A TailShape record serialized as the robochlam_msgs/TailShape ``shape_to_msg`` builds.

    A publisher takes the bytes as they are, without the Python message (``ros.cdr``).
    """
    return pack_tail_shape(shape.t_s, shape.source, shape.length_m, shape.valid,
                           float(shape.confidence), shape.reason, shape.s_m, shape.x_m,
                           shape.y_m, frame_id=TAIL_BASE)


def msg_to_shape(msg: TailShapeMsg) -> TailShape:
    """A robochlam_msgs/TailShape as a record; ValueError for a malformed message."""
    if msg.header.frame_id not in (TAIL_BASE, ""):
        raise ValueError(f"tail shape must be in frame {TAIL_BASE!r}, got {msg.header.frame_id!r}")
    return TailShape(
        t_s=stamp_to_seconds(msg.header.stamp),
        s_m=np.asarray(msg.s, dtype=float),
        x_m=np.asarray(msg.x, dtype=float),
        y_m=np.asarray(msg.y, dtype=float),
        valid=bool(msg.valid),
        confidence=float(msg.confidence),
        reason=msg.reason,
        source=msg.source,
        length_m=float(msg.length),
    )


def prediction_to_msg(
    prediction: Prediction,
    t_s: float,
    actuation: ActuationRecord,
    phase_rad: float,
    instantaneous_force_n: float,
) -> ThrustPredictionMsg:
    """A model Prediction, evaluated at one actuation phase, as robochlam_msgs/ThrustPrediction."""
    msg = ThrustPredictionMsg()
    msg.header.stamp = seconds_to_stamp(t_s)
    msg.header.frame_id = SWIMMER_BODY
    msg.method = prediction.method
    msg.instantaneous_force = finite(instantaneous_force_n, "instantaneous force")
    msg.mean_force = finite(prediction.mean_force_n, "mean force")
    msg.dimensionless_length = finite(prediction.dimensionless_length, "calL")
    msg.dimensionless_force = finite(prediction.dimensionless_force, "calF")
    msg.amplitude = finite(actuation.amplitude_rad, "amplitude")
    msg.angular_frequency = finite(actuation.angular_frequency_rad_s, "angular frequency")
    msg.phase = finite(phase_rad, "phase")
    msg.compute_time = finite(prediction.compute_time_s, "compute time")
    msg.error_estimate = finite(prediction.error_estimate, "error estimate")
    msg.converged = bool(prediction.converged)
    msg.message = prediction.message
    return msg


def msg_to_image(msg: Image) -> np.ndarray:
    """A mono8 or bgr8 (or rgb8) sensor_msgs/Image as a uint8 array; ValueError if malformed."""
    try:
        return frame_from_image(msg)
    except FrameError as error:
        raise ValueError(str(error)) from None


def residuals_to_msg(record: ResidualRecord) -> ResidualsMsg:
    """A comparator ResidualRecord as robochlam_msgs/Residuals in swimmer_body.

    Quantities not known yet (``None`` in the record: no stamp-aligned pair, no settled cycle,
    no shape pair, a zero predicted mean) are published as 0.0: ``settled``, ``cycles`` and
    ``shapes_valid`` say whether they hold, and nothing non-finite is ever published
    (ValueError instead).
    """

    def value(x: float | None, name: str) -> float:
        return 0.0 if x is None else finite(x, name)

    msg = ResidualsMsg()
    msg.header.stamp = seconds_to_stamp(record.t_s)
    msg.header.frame_id = SWIMMER_BODY
    msg.measured_force = value(record.measured_force_n, "measured force")
    msg.predicted_force = value(record.predicted_force_n, "predicted force")
    msg.residual_force = value(record.residual_force_n, "residual force")
    msg.measured_mean_force = value(record.measured_mean_force_n, "measured mean force")
    msg.measured_mean_force_uncertainty = value(
        record.measured_mean_force_uncertainty_n, "measured mean force uncertainty"
    )
    msg.predicted_mean_force = value(record.predicted_mean_force_n, "predicted mean force")
    msg.residual_mean_force = value(record.residual_mean_force_n, "residual mean force")
    msg.relative_mean_residual = value(record.relative_mean_residual, "relative mean residual")
    msg.shapes_valid = record.shape_difference is not None
    msg.shape_difference = value(record.shape_difference, "shape difference")
    msg.mean_shape_difference = value(record.mean_shape_difference, "mean shape difference")
    msg.cycles = int(record.cycles)
    msg.settled = bool(record.settled)
    return msg


def calibration_to_msg(cal: TailCalibration, stamp: Time, frame_id: str) -> TailCalibrationMsg:
    """A tail calibration as robochlam_msgs/TailCalibration (header in the camera frame)."""
    msg = TailCalibrationMsg(
        meters_per_pixel=cal.meters_per_pixel,
        base_pixel_u=cal.base_pixel[0],
        base_pixel_v=cal.base_pixel[1],
        rest_direction_deg=cal.rest_direction_deg,
        tail_length_m=cal.tail_length_m,
    )
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def msg_to_calibration(msg: TailCalibrationMsg) -> TailCalibration:
    """A robochlam_msgs/TailCalibration as a record; ValueError when out of range."""
    return TailCalibration(
        meters_per_pixel=msg.meters_per_pixel,
        base_pixel=(msg.base_pixel_u, msg.base_pixel_v),
        rest_direction_deg=msg.rest_direction_deg,
        tail_length_m=msg.tail_length_m,
    )


def intrinsics_to_camera_info(cam: CameraIntrinsics, stamp: Time, frame_id: str) -> CameraInfo:
    """Camera intrinsics as sensor_msgs/CameraInfo (K, D, R, P, size, distortion model)."""
    msg = CameraInfo(
        width=cam.width,
        height=cam.height,
        distortion_model=cam.distortion_model,
        d=list(cam.d),
        k=list(cam.k),
        r=list(cam.r),
        p=list(cam.p),
    )
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def _transform(parent: str, child: str, pose: Pose, stamp: Time) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent
    msg.child_frame_id = child
    t = msg.transform.translation
    t.x, t.y, t.z = (finite(v, "translation") for v in pose.translation)
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (finite(v, "rotation") for v in pose.rotation)
    return msg


def rig_frames(
    cal: TailCalibration | None,
    cam: CameraIntrinsics | None,
    stamp: Time,
    camera_frame: str = "camera",
) -> TFMessage:
    """The static frames of the rig (for /tf_static).

    swimmer_body -> tail_base always; tail_base -> camera when both calibrations are known.
    """
    transforms = [_transform(SWIMMER_BODY, TAIL_BASE, TAIL_BASE_IN_SWIMMER_BODY, stamp)]
    if cal is not None and cam is not None:
        pose = camera_pose_in_tail_base(cal, cam)
        transforms.append(_transform(TAIL_BASE, camera_frame, pose, stamp))
    return TFMessage(transforms=transforms)
