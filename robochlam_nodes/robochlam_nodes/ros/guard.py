"""No message can kill a node, and none is used unchecked: guarded inputs and physical checks.

:func:`guarded` wraps a subscription callback (an executor's, or a handler of
:class:`robochlam_nodes.ros.queued.QueuedInputs`). Every message first passes the node's
:class:`InputWatch`, the checks every input topic shares:

- **one publisher per topic**: a second live publisher is reported (task ``sources``, WARN,
  naming it) and its messages are not used. ROS 2 Jazzy gives a callback no publisher GID, so
  the messages are told apart by each DDS writer's publication sequence number (1, 2, 3... per
  writer): once a second publisher appears, a message numbered at or below the last one of the
  publisher that was there first comes from the other. This holds until the newcomer has sent
  as many messages as the first one had (a flood of about as many messages as the topic has
  carried since the first publisher started).
  Publishers are counted by node (:func:`live_publishers`): the endpoint a killed process leaves
  in DDS discovery until its lease ends (~20 s) has the name of the restarted node, and is not
  a second publisher;
- **stamp age**: a header stamp more than ``MAX_STAMP_AGE_S`` behind the node's clock is
  rejected while the topic also carries current stamps (a message within the hold time); a
  topic whose stamps are all old is a replayed bag and is used.

Then the callback runs; any exception it raises is counted on the node's /diagnostics under
``rejected/<topic>/<reason>`` (:meth:`Diagnostics.reject`, task ``input``, WARN until no message
has been rejected for the hold time) and never reaches the executor. :func:`count_rejected`
counts a message a node checks itself in the same way. The checks below reject values that no
rig can produce, raising :class:`RejectedMessage` (a ValueError) with the reason:

- :func:`checked_stamp` (a Time message) and :func:`checked_stamp_fields` (its two integers, as
  read from serialized bytes): stamps before 0 (``builtin_interfaces/Time.sec`` is signed), a
  ``nanosec`` of a second or more, or stamps far ahead of the node's clock;
- :func:`checked_force`: non-finite forces or forces beyond a physical bound [N]
  (:func:`thrust_bound_n`: scaled to the tail, not a generic +-10 N).
"""

from __future__ import annotations

import math
import struct
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node

from robochlam_nodes.ehd.scene import PAPER_LENGTH_M, PAPER_XI_PERP_PA_S
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.cdr import (
    WRENCH_STAMPED_READER,
    StampedReader,
    header_frame_id,
    read_thrust_batch,
)

M = TypeVar("M")

#: Default largest lead of a stamp over the receiving node's clock [s].
MAX_STAMP_LEAD_S = 60.0
#: Largest lag of a stamp behind the receiving node's clock on a topic with current stamps [s]
#: (a loaded virtual rig runs a few seconds behind; an hour-old stamp is no live sample).
MAX_STAMP_AGE_S = 60.0
#: The actuator's default limit on the base rate a0 omega [rad/s] (its max_base_rate_rad_s).
MAX_BASE_RATE_RAD_S = 5.0
#: How often an InputWatch counts the publishers of its topics [s].
SOURCES_CHECK_S = 0.5
#: The task of a second publisher on an input topic.
SOURCES_TASK = "sources"
#: The node name DDS discovery gives an endpoint before its node is known.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def thrust_bound_n(length_m: float = PAPER_LENGTH_M, xi_perp_pa_s: float = PAPER_XI_PERP_PA_S,
                   max_base_rate_rad_s: float = MAX_BASE_RATE_RAD_S) -> float:
    """The physical bound of any force the tail exerts on the body [N].

    The drag of the whole tail held straight and turned about its base at the actuator's
    largest base rate, xi_perp Omega L^2 / 2, is the largest force resistive-force theory
    gives a passive tail; the bound is twice that (a flexible tail recoiling, the gauge's
    noise). For the paper's tail (L = 0.2 m, xi_perp = 6.82 Pa s, Omega <= 5 rad/s) it is
    1.36 N, about 300 times the predicted peak thrust of ~4 mN.

    Args:
        length_m: Tail length L [m].
        xi_perp_pa_s: Normal drag coefficient xi_perp [Pa s].
        max_base_rate_rad_s: Largest base angular rate a0 omega [rad/s].
    """
    return xi_perp_pa_s * max_base_rate_rad_s * length_m**2


#: Default physical bound of a thrust or gauge force [N]: :func:`thrust_bound_n` of the
#: paper's tail (1.36 N: the rig measures milli-newtons; 5 N is refused).
MAX_FORCE_N = thrust_bound_n()


class RejectedMessage(ValueError):
    """A message holding a non-physical value (the text says which and why).

    Args:
        reason: Why, in words.
        key: The reason's counter name (default: derived from ``reason``).
    """

    def __init__(self, reason: str, key: str | None = None) -> None:
        super().__init__(reason)
        self.key = key


def live_publishers(node: Node, topic: str) -> list[str]:
    """The nodes publishing ``topic`` (absolute name), each once, sorted.

    An endpoint is counted by its node's fully qualified name: the stale endpoint of a killed
    process (kept by DDS discovery until its lease ends) has the name of its restarted node and
    is the same publisher. Endpoints whose node is not known yet (the first milliseconds of a
    discovery) are left out.
    """
    names = set()
    for info in node.get_publishers_info_by_topic(topic):
        if info.node_name == _UNKNOWN_NODE:
            continue
        names.add(f"{info.node_namespace.rstrip('/')}/{info.node_name}")
    return sorted(names)


@dataclass
class _Source:
    """What an InputWatch knows of one input topic."""

    full_name: str
    #: The node that was the topic's only publisher (None: never alone).
    owner: str | None = None
    #: The other live publishers now.
    intruders: tuple[str, ...] = ()
    #: Publication sequence number of the owner's last used message.
    sequence: int | None = None
    #: Monotonic time [s] of the last message with a current stamp.
    current_at: float = -math.inf


class InputWatch:
    """The checks every input topic of a node shares (see the module docstring).

    One per node (:func:`input_watch`); topics are added by :func:`guarded`.

    Args:
        node: The subscribing node.
        diagnostics: Its diagnostics (tasks ``sources`` and ``input``).
        monotonic: The clock of the hold times [s].
    """

    def __init__(self, node: Node, diagnostics: diag.Diagnostics,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self._node = node
        self._diagnostics = diagnostics
        self._monotonic = monotonic
        self.sources: dict[str, _Source] = {}
        self._timer = node.create_timer(SOURCES_CHECK_S, self.check_sources)

    def watch(self, topic: str) -> None:
        """Check ``topic`` (relative to the node's namespace, or absolute) from now on."""
        key = topic.strip("/")
        if key not in self.sources:
            self.sources[key] = _Source(self._node.resolve_topic_name(topic))

    def check_sources(self) -> None:
        """Count the publishers of every watched topic; report and mark the second ones."""
        for topic, source in self.sources.items():
            if topic == "diagnostics" or topic.startswith("tf"):
                continue  # every node publishes /diagnostics
            names = live_publishers(self._node, source.full_name)
            if len(names) <= 1:
                source.intruders = ()
                if names:
                    source.owner = names[0]
                continue
            if source.owner not in names:
                source.owner = None  # the first one left: none can be told from the others
            source.intruders = tuple(n for n in names if n != source.owner)
            used = ("messages from " + ", ".join(source.intruders) + " are not used"
                    if source.owner is not None else "none can be told apart")
            self._diagnostics.report(
                SOURCES_TASK, diag.WARN,
                f"{len(names)} publishers on {topic} (expected 1): {', '.join(names)}; {used}",
                fine="one publisher per input topic",
            )

    def admit(self, topic: str, stamp_s: float | None, info: dict[str, Any] | None) -> None:
        """Raise RejectedMessage unless a message of ``topic`` may be used.

        Args:
            topic: A watched topic.
            stamp_s: The message's header stamp [s] (None: no header).
            info: The message info of the take (``publication_sequence_number``), or None.
        """
        source = self.sources[topic.strip("/")]
        sequence = None if info is None else info.get("publication_sequence_number")
        if isinstance(sequence, int):
            if source.intruders and source.sequence is not None and sequence <= source.sequence:
                raise RejectedMessage(
                    f"from a second publisher ({', '.join(source.intruders)})",
                    "second_publisher")
            source.sequence = sequence  # a restarted owner numbers from 1 again
        now = clock_seconds(self._node)
        if stamp_s is None or stamp_s < 0.0 or now <= 0.0:
            return  # (a stamp before 0 is the callback's to reject, with that reason)
        age = now - stamp_s
        mono = self._monotonic()
        if age > MAX_STAMP_AGE_S:
            if mono - source.current_at < self._diagnostics.hold_s:
                raise RejectedMessage(
                    f"stamp {age:.3g} s behind the clock (limit {MAX_STAMP_AGE_S:g} s) on a "
                    "topic with current stamps", "stamp_too_old")
        elif age >= -MAX_STAMP_LEAD_S:
            source.current_at = mono


_watches: weakref.WeakKeyDictionary[diag.Diagnostics, InputWatch] = weakref.WeakKeyDictionary()


def input_watch(diagnostics: diag.Diagnostics) -> InputWatch:
    """The InputWatch of the node that owns ``diagnostics`` (made on first use)."""
    watch = _watches.get(diagnostics)
    if watch is None:
        watch = _watches[diagnostics] = InputWatch(diagnostics.node, diagnostics)
    return watch


def header_stamp(msg: object) -> float | None:
    """The header stamp [s] of a message or of its serialized bytes (None: none readable).

    Serialized bytes are read as a message that starts with std_msgs/Header (every stamped
    message of the graph does); bytes too short for one give None (the handler rejects them).
    """
    if isinstance(msg, (bytes, bytearray, memoryview)):
        if len(msg) < 12:
            return None
        sec, nanosec = struct.unpack_from("<iI", msg, 4)
        return sec + nanosec * 1e-9
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    return stamp.sec + stamp.nanosec * 1e-9


def _is_stamped(msg_type: Any) -> bool:
    """Whether ``msg_type`` starts with a std_msgs/Header named ``header``."""
    if msg_type is None:
        return False
    fields = msg_type.get_fields_and_field_types()
    return next(iter(fields.items()), None) == ("header", "std_msgs/Header")


class Guarded:
    """A subscription callback made safe and checked (what :func:`guarded` returns).

    Called with the message alone (rclpy's EventsExecutor in Jazzy cannot pass the message
    info: a callback of two parameters fails there), or through :meth:`with_info` with the
    message info of the take (QueuedInputs does), which also drops a second publisher's
    messages.
    """

    def __init__(self, diagnostics: diag.Diagnostics, topic: str,
                 callback: Callable[[Any], Any], msg_type: Any = None) -> None:
        self._diagnostics = diagnostics
        self._topic = topic
        self._callback = callback
        self._watch = input_watch(diagnostics)
        self._watch.watch(topic)
        self._stamped = _is_stamped(msg_type)

    def __call__(self, msg: Any) -> None:
        """Check and hand on ``msg`` (an executor's callback: no message info)."""
        self.with_info(msg, None)

    def with_info(self, msg: Any, info: dict[str, Any] | None) -> None:
        """Check and hand on ``msg``; ``info``: its message info (None: not known)."""
        try:
            self._watch.admit(self._topic, header_stamp(msg) if self._stamped else None, info)
            self._callback(msg)
        except Exception as error:
            count_rejected(self._diagnostics, self._topic, error)


def guarded(
    diagnostics: diag.Diagnostics, topic: str, callback: Callable[[Any], Any],
    msg_type: Any = None,
) -> Guarded:
    """``callback`` made safe and checked: see the module docstring.

    Args:
        diagnostics: The node's diagnostics (counters ``rejected/<topic>/<reason>``).
        topic: The topic, relative to the node's namespace (``thrust/measured``) or absolute.
        callback: The subscription callback (of the message, or of its bytes).
        msg_type: The message type; a stamped one has its stamp's age checked.
    """
    return Guarded(diagnostics, topic, callback, msg_type)


def count_rejected(diagnostics: diag.Diagnostics, topic: str, error: Exception,
                   n: int = 1) -> None:
    """Count ``n`` messages (or samples) of ``topic`` rejected by ``error`` and report why.

    Args:
        diagnostics: The node's diagnostics (counter ``rejected/<topic>/<reason>``, task
            ``input``).
        topic: The topic (``thrust/measured``).
        error: Why the message was rejected (its type is named unless it is a ValueError).
        n: How many were rejected for this reason (the samples of a batch).
    """
    reason = " ".join(str(error).split()) or type(error).__name__
    key = getattr(error, "key", None)
    if not isinstance(error, ValueError):
        reason = f"{type(error).__name__}: {reason}"
        key = key or type(error).__name__
    diagnostics.reject(topic, reason, key, n)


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
        raise RejectedMessage(f"stamp before 0 (sec = {sec})", "stamp_before_zero")
    if not 0 <= nanosec < 1_000_000_000:
        raise RejectedMessage(f"stamp nanosec out of range ({nanosec})",
                              "stamp_nanosec_out_of_range")
    t = sec + nanosec * 1e-9
    if now_s > 0.0 and t - now_s > max_lead_s:
        raise RejectedMessage(
            f"stamp {t:.3f} s is {t - now_s:.3g} s ahead of the clock (limit {max_lead_s:g} s)",
            "stamp_ahead_of_clock",
        )
    return t


def checked_serialized(
    raw: bytes, reader: StampedReader, type_name: str, now_s: float
) -> tuple[float, tuple[Any, ...]]:
    """(stamp [s], body fields) of a serialized stamped message read in place, if physical.

    Raises:
        RejectedMessage: For bytes that are no ``type_name`` (saying why: cut short, another
            encapsulation, trailing data) or a stamp ``checked_stamp_fields`` rejects.
    """
    try:
        sec, nanosec, body = reader.read(raw, type_name)
    except ValueError as exc:
        raise RejectedMessage(f"undecodable {type_name}: {exc}", "undecodable") from None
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
            raise RejectedMessage(f"thrust must be in frame {frames[0]!r}, got {frame!r}",
                                  "wrong_frame")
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
        reasons: Every reason samples were left out for: (counter key, words, samples),
            keyed as one WrenchStamped's rejection would be.
    """

    t_s: np.ndarray
    force_n: np.ndarray
    rejected: int
    reason: str | None
    provisional: bool
    trial: int
    reasons: tuple[tuple[str, str, int], ...] = ()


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
        raise RejectedMessage(f"undecodable ThrustBatch: {exc}", "undecodable") from None
    if frames is not None and frame not in frames:
        raise RejectedMessage(f"thrust must be in frame {frames[0]!r}, got {frame!r}",
                              "wrong_frame")
    with np.errstate(invalid="ignore"):
        good_force = np.abs(force) <= bound_n  # False for NaN
        good_t = np.isfinite(t) & (t >= 0.0)
        if now_s > 0.0:
            good_t &= t - now_s <= max_lead_s
    good = good_force & good_t
    rejected = int(good.size - np.count_nonzero(good))
    reason = None
    reasons: list[tuple[str, str, int]] = []
    if rejected:
        first = int(np.argmin(good))
        if not good_t[first]:
            reason = f"sample stamp {t[first]!r} s is before 0 or far ahead of the clock"
        elif not math.isfinite(force[first]):
            reason = "thrust is not finite"
        else:
            reason = f"thrust is beyond the physical bound +-{bound_n:.3g} N"
        with np.errstate(invalid="ignore"):
            before = ~(np.isfinite(t) & (t >= 0.0))
            finite = np.isfinite(force)
        for mask, key, words in (
            (before, "stamp_before_zero", "sample stamp before 0"),
            (~good_t & ~before, "stamp_ahead_of_clock",
             f"sample stamp more than {max_lead_s:g} s ahead of the clock"),
            (good_t & ~finite, "thrust_not_finite", "thrust is not finite"),
            (good_t & finite & ~good_force, "thrust_beyond_bound",
             f"thrust is beyond the physical bound +-{bound_n:.3g} N"),
        ):
            n = int(np.count_nonzero(mask))
            if n:
                reasons.append((key, words, n))
        t, force = t[good], force[good]
    return ThrustSamples(t, force, rejected, reason, provisional, trial, tuple(reasons))


def checked_force(value: float, bound_n: float = MAX_FORCE_N, name: str = "force") -> float:
    """``value`` [N] if finite and within +-``bound_n``.

    Raises:
        RejectedMessage: Otherwise.
    """
    value = float(value)
    if not math.isfinite(value):
        # The reason reaches the status line: it names the fault, not the value.
        raise RejectedMessage(f"{name} is not finite", f"{_key(name)}_not_finite")
    if abs(value) > bound_n:
        raise RejectedMessage(f"{name} is beyond the physical bound +-{bound_n:.3g} N",
                              f"{_key(name)}_beyond_bound")
    return value


def checked_finite(values: dict[str, float]) -> None:
    """Raise RejectedMessage naming the first non-finite entry of ``values``."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise RejectedMessage(f"{name} is not finite ({value})", f"{_key(name)}_not_finite")


def _key(name: str) -> str:
    """A field name as part of a counter name (``mean force`` -> ``mean_force``)."""
    return diag.reason_key(name)
