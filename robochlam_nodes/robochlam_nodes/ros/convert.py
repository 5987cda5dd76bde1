"""Conversions between ROS messages and robochlam records: the only place that does them."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped

from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.records import TailShape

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
