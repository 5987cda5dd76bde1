"""No message can kill a node: guarded subscription callbacks and checks of physical values.

:func:`guarded` wraps a subscription callback: any exception it raises on a message is counted
on the node's /diagnostics as ``malformed_<topic>`` with its reason (task ``input``, WARN) and
never propagates to the executor; :func:`count_rejected` counts and reports in the same way a
message that a node checks itself (one taken from a queue as bytes). The checks below reject
values that no rig can produce, raising :class:`RejectedMessage` (a ValueError) with the reason:

- :func:`checked_stamp` (a Time message) and :func:`checked_stamp_fields` (its two integers, as
  read from serialized bytes): stamps before 0 (``builtin_interfaces/Time.sec`` is signed), a
  ``nanosec`` of a second or more, or stamps far ahead of the node's clock;
- :func:`checked_force`: non-finite forces or forces beyond a physical bound [N].
"""

from __future__ import annotations

import functools
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node

from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.cdr import (
    WRENCH_STAMPED_READER,
    StampedUnpacker,
    header_frame_id,
    read_thrust_batch,
)

M = TypeVar("M")

#: Default largest lead of a stamp over the receiving node's clock [s].
MAX_STAMP_LEAD_S = 60.0
#: Default physical bound of a thrust or gauge force [N] (the rig measures milli-newtons).
MAX_FORCE_N = 10.0


class RejectedMessage(ValueError):
    """A message holding a non-physical value (the text says which and why)."""


def guarded(
    diagnostics: diag.Diagnostics, topic: str, callback: Callable[[M], Any]
) -> Callable[[M], None]:
    """``callback`` made safe: an exception on a message is counted, reported and swallowed.

    Args:
        diagnostics: The node's diagnostics (counter ``malformed_<topic>``, task ``input``).
        topic: Short topic name for the counter (``thrust_measured``).
        callback: The subscription callback.
    """

    @functools.wraps(callback)
    def wrapper(msg: M) -> None:
        try:
            callback(msg)
        except Exception as error:
            count_rejected(diagnostics, topic, error)

    return wrapper


def count_rejected(diagnostics: diag.Diagnostics, topic: str, error: Exception) -> None:
    """Count a message of ``topic`` rejected by ``error`` and report why (what guarded does).

    Args:
        diagnostics: The node's diagnostics (counter ``malformed_<topic>``, task ``input``).
        topic: Short topic name for the counter (``thrust_measured``).
        error: Why the message was rejected (its type is named unless it is a ValueError).
    """
    diagnostics.count("malformed_" + topic.strip("/").replace("/", "_"))
    reason = " ".join(str(error).split()) or type(error).__name__
    if not isinstance(error, ValueError):
        reason = f"{type(error).__name__}: {reason}"
    diagnostics.set("input", diag.WARN, f"{topic} message rejected: {reason}")


#: How long :func:`clock_seconds` reuses a reading of a node's clock [s]. Reading it costs
#: about as much as checking a message, and the stamp checks allow a lead of
#: ``MAX_STAMP_LEAD_S``: a reading this old makes them stricter by no more than this.
CLOCK_REUSE_S = 0.005
_readings: weakref.WeakKeyDictionary[Node, tuple[float, float]] = weakref.WeakKeyDictionary()


def clock_seconds(node: Node) -> float:
    """The node's clock now [s] (0 while a simulated clock has not started).

    Read at most every ``CLOCK_REUSE_S`` of monotonic time: a batch of messages is checked
    against one reading.
    """
    mono = time.monotonic()
    reading = _readings.get(node)
    if reading is not None and 0.0 <= mono - reading[0] < CLOCK_REUSE_S:
        return reading[1]
    now = node.get_clock().now().nanoseconds * 1e-9
    _readings[node] = (mono, now)
    return now


def checked_stamp(stamp: Time, now_s: float, max_lead_s: float = MAX_STAMP_LEAD_S) -> float:
    """A header stamp as seconds, if physical (:func:`checked_stamp_fields` of its fields)."""
    return checked_stamp_fields(stamp.sec, stamp.nanosec, now_s, max_lead_s)


def checked_stamp_fields(
    sec: int, nanosec: int, now_s: float, max_lead_s: float = MAX_STAMP_LEAD_S
) -> float:
    """A stamp given as its ``sec`` and ``nanosec`` fields, as seconds, if physical.

    Args:
        sec: ``builtin_interfaces/Time.sec`` (signed) [s].
        nanosec: ``builtin_interfaces/Time.nanosec`` [ns].
        now_s: The receiving node's clock [s]; 0 (a simulated clock not started) skips the
            check of the lead.
        max_lead_s: Largest accepted lead of the stamp over ``now_s`` [s].

    Raises:
        RejectedMessage: For a stamp before 0, a nanosec field >= 1e9, or a stamp more than
            ``max_lead_s`` ahead of the clock.
    """
    if sec < 0:
        raise RejectedMessage(f"stamp before 0 (sec = {sec})")
    if not 0 <= nanosec < 1_000_000_000:
        raise RejectedMessage(f"stamp nanosec out of range ({nanosec})")
    t = sec + nanosec * 1e-9
    if now_s > 0.0 and t - now_s > max_lead_s:
        raise RejectedMessage(
            f"stamp {t:.3f} s is {t - now_s:.3g} s ahead of the clock (limit {max_lead_s:g} s)"
        )
    return t


def checked_serialized(
    raw: bytes, reader: StampedUnpacker, type_name: str, now_s: float
) -> tuple[float, tuple[Any, ...]]:
    """(stamp [s], body fields) of a serialized stamped message read in place, if physical.

    Raises:
        RejectedMessage: For bytes that are no ``type_name`` (saying why: cut short, another
            encapsulation, trailing data) or a stamp ``checked_stamp_fields`` rejects.
    """
    try:
        sec, nanosec, body = reader.read(raw, type_name)
    except ValueError as exc:
        raise RejectedMessage(f"undecodable {type_name}: {exc}") from None
    return checked_stamp_fields(sec, nanosec, now_s), body


def checked_serialized_thrust(
    raw: bytes, now_s: float, bound_n: float = MAX_FORCE_N,
    frames: tuple[str, ...] | None = None,
) -> tuple[float, float]:
    """(stamp [s], force.x [N]) of a serialized thrust WrenchStamped, if physical.

    Args:
        raw: The serialized message.
        now_s: The receiving node's clock [s] (see ``checked_stamp_fields``).
        bound_n: Physical bound of the force [N].
        frames: Accepted header frames (None: any).

    Raises:
        RejectedMessage: Undecodable bytes, a stamp that is not physical, a frame not in
            ``frames``, a force that is not physical (checked in that order).
    """
    t, wrench = checked_serialized(raw, WRENCH_STAMPED_READER, "WrenchStamped", now_s)
    if frames is not None:
        frame = header_frame_id(raw)
        if frame not in frames:
            raise RejectedMessage(f"thrust must be in frame {frames[0]!r}, got {frame!r}")
    return t, checked_force(wrench[0], bound_n, "thrust")


@dataclass(frozen=True, slots=True)
class ThrustSamples:
    """The physical samples of one robochlam_msgs/ThrustBatch.

    Attributes:
        t_s: Stamps [s] of the accepted samples, in the batch's order.
        force_n: Their thrust [N].
        rejected: Samples left out (non-finite, beyond the bound, stamp before 0 or far
            ahead of the clock).
        reason: Why the first left-out sample was rejected (None when none was).
        provisional: The newest sample's flag.
        trial: The newest sample's trial.
    """

    t_s: np.ndarray
    force_n: np.ndarray
    rejected: int
    reason: str | None
    provisional: bool
    trial: int


def checked_thrust_batch(
    raw: bytes, now_s: float, bound_n: float = MAX_FORCE_N,
    frames: tuple[str, ...] | None = None, max_lead_s: float = MAX_STAMP_LEAD_S,
) -> ThrustSamples:
    """The physical samples of a serialized ThrustBatch, checked as thrust/measured's are.

    A sample that one WrenchStamped would have been rejected for (a non-finite or
    out-of-bound force, a stamp before 0 or more than ``max_lead_s`` ahead of ``now_s``) is
    left out and counted; the others are kept.

    Raises:
        RejectedMessage: Undecodable bytes (the whole batch), or a frame not in ``frames``.
    """
    try:
        _, _, frame, t, force, provisional, trial = read_thrust_batch(raw)
    except ValueError as exc:
        raise RejectedMessage(f"undecodable ThrustBatch: {exc}") from None
    if frames is not None and frame not in frames:
        raise RejectedMessage(f"thrust must be in frame {frames[0]!r}, got {frame!r}")
    with np.errstate(invalid="ignore"):
        good_force = np.abs(force) <= bound_n  # False for NaN
        good_t = np.isfinite(t) & (t >= 0.0)
        if now_s > 0.0:
            good_t &= t - now_s <= max_lead_s
    good = good_force & good_t
    rejected = int(good.size - np.count_nonzero(good))
    reason = None
    if rejected:
        first = int(np.argmin(good))
        if not good_t[first]:
            reason = f"sample stamp {t[first]!r} s is before 0 or far ahead of the clock"
        elif not math.isfinite(force[first]):
            reason = "thrust is not finite"
        else:
            reason = f"thrust is beyond the physical bound +-{bound_n:g} N"
        t, force = t[good], force[good]
    return ThrustSamples(t, force, rejected, reason, provisional, trial)


def checked_force(value: float, bound_n: float = MAX_FORCE_N, name: str = "force") -> float:
    """``value`` [N] if finite and within +-``bound_n``.

    Raises:
        RejectedMessage: Otherwise.
    """
    value = float(value)
    if not math.isfinite(value):
        # The reason reaches the status line: it names the fault, not the value.
        raise RejectedMessage(f"{name} is not finite")
    if abs(value) > bound_n:
        raise RejectedMessage(f"{name} is beyond the physical bound +-{bound_n:g} N")
    return value


def checked_finite(values: dict[str, float]) -> None:
    """Raise RejectedMessage naming the first non-finite entry of ``values``."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise RejectedMessage(f"{name} is not finite ({value})")
