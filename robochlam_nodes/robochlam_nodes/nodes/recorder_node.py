"""Recorder node: writes topics, as the serialized bytes DDS delivers, to a rosbag2 bag.

Subscribes raw (``raw=True``: nothing is deserialized) to the topics asked for (default: every
topic under /robochlam plus /diagnostics and /clock), finds their types with
``get_topic_names_and_types()`` and re-scans the graph every ``rescan_period_s`` so topics that
appear later are recorded too. The subscription QoS follows the publishers
(``get_publishers_info_by_topic``): best effort if any publisher is best effort, else reliable;
transient local if every publisher is; a deep history (``queue_depth``) so that a burst is not
overwritten before it is written. The publishers' offered QoS is recorded per topic in the bag.

Message timestamp (the bag time): the **receive time**, as rosbag2 records it. It is the
middleware's reception stamp of the sample (system clock, nanoseconds), or the node's clock when
the middleware gives none or ``use_sim_time`` is on. Header stamps stay inside the messages;
offline tools read them from there.

Stopping: SIGINT/SIGTERM end the spin (``ros.compose.spin_nodes``); :meth:`destroy_node` then
takes the messages already received but not yet handed to a callback, writes them, and closes
the bag, so the bag is complete and every message the middleware acknowledged before the stop is
in it. Killed without a chance to close (SIGKILL, power cut), the bag loses at most the last
half second: the recorder flushes its open file at least that often (a timer covers quiet
spells), and ``robochlam repair`` rebuilds what the kill left. Counts per topic go to
/diagnostics and to :attr:`RecorderNode.summary`.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from robochlam_nodes.bags.errors import BagWriteError, UnknownMessageTypeError
from robochlam_nodes.bags.writer import BagRecorder, RecorderClosedError, qos_profile
from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param

#: Absolute topics recorded by default besides everything under the namespace.
DEFAULT_EXTRA_TOPICS = ("/diagnostics", "/clock")
STORAGES = ("mcap", "sqlite3")
# Upper bound of messages taken per subscription when draining at shutdown (a live publisher
# must not keep the recorder from exiting).
_DRAIN_LIMIT = 100_000


def parse_topics(text: str, namespace: str = NAMESPACE) -> tuple[str, ...]:
    """Topic names from a comma- or space-separated list; relative names join ``namespace``.

    >>> parse_topics("thrust/measured, /diagnostics")
    ('/robochlam/thrust/measured', '/diagnostics')
    """
    names = [t for t in text.replace(",", " ").split() if t]
    out = []
    for name in names:
        full = name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"
        if full not in out:
            out.append(full)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class RecorderParams:
    """Parameters of the recorder node (fixed at start-up except the re-scan period)."""

    bag_path: str = field(
        default="", metadata=param("bag directory to create (must not exist)", read_only=True)
    )
    topics: str = field(
        default="",
        metadata=param(
            "topics to record, comma/space separated, relative ones under /robochlam "
            "(empty: every /robochlam topic plus /diagnostics and /clock)",
            read_only=True,
        ),
    )
    storage: str = field(default="mcap", metadata=param("mcap or sqlite3", read_only=True))
    split_size_bytes: int = field(
        default=0,
        metadata=param("split the bag at about this size [B] (0: no split)", 0, 2**62,
                       read_only=True),
    )
    split_duration_s: float = field(
        default=0.0,
        metadata=param("split the bag after this span [s] (0: no split)", 0.0, 1e9,
                       read_only=True),
    )
    rescan_period_s: float = field(
        default=1.0, metadata=param("period of the search for new topics [s]", 0.05, 60.0)
    )
    queue_depth: int = field(
        default=1000,
        metadata=param("subscription history depth [messages]", 1, 100_000, read_only=True),
    )

    def __post_init__(self) -> None:
        if self.storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {self.storage!r}")
        if self.split_size_bytes < 0:
            raise ValueError(f"split_size_bytes must be >= 0 B, got {self.split_size_bytes}")
        if not (math.isfinite(self.split_duration_s) and self.split_duration_s >= 0.0):
            raise ValueError(f"split_duration_s must be >= 0 s, got {self.split_duration_s}")
        require_above_zero("rescan_period_s", self.rescan_period_s, "s")
        if self.queue_depth < 1:
            raise ValueError(f"queue_depth must be >= 1, got {self.queue_depth}")
        parse_topics(self.topics)


def message_class(msgtype: str) -> type:
    """The Python message class of "pkg/msg/Type" (imports ``pkg.msg``).

    Raises:
        UnknownMessageTypeError: If the package or the type is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise UnknownMessageTypeError(f"message type {msgtype!r} is not of the form pkg/msg/Type")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise UnknownMessageTypeError(
            f"message type {msgtype!r} is not installed (no Python module {package}.{kind} "
            f"with {name})"
        ) from None


def _policy_name(policy: Any) -> str:
    name = getattr(policy, "name", str(policy)).lower()
    return "system_default" if name in ("unknown", "best_available") else name


def offered_qos_record(profile: QoSProfile) -> Any:
    """An rclpy QoSProfile as the rosbags ``Qos`` record the bag metadata stores."""
    return qos_profile(
        reliability=_policy_name(profile.reliability),
        durability=_policy_name(profile.durability),
        history=_policy_name(profile.history),
        depth=int(profile.depth),
    )


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """A subscription QoS compatible with every offered profile, history ``depth`` deep.

    Best effort if any publisher is best effort (a reliable reader would not match it), else
    reliable; transient local only if every publisher is (so late joiners get the latched
    samples), else volatile.
    """
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Records raw messages of the selected topics to a bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, RecorderParams, on_change=self._on_params)
        p = self.params.value
        if not p.bag_path:
            raise ValueError("bag_path must be set: the bag directory to create")
        self._explicit = parse_topics(p.topics, self.get_namespace())
        self.diagnostics = diag.Diagnostics(self, hardware_id="recorder")
        self.bag = BagRecorder(
            Path(p.bag_path),
            storage=p.storage,  # type: ignore[arg-type]
            split_size_bytes=p.split_size_bytes or None,
            split_duration_s=p.split_duration_s or None,
        ).open()
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        self.write_errors = 0
        self._last_stamp = 0
        self.summary: str | None = None
        self.diagnostics.set("recording", diag.WARN, "waiting for topics", bag=p.bag_path)
        self._scan()
        self._scan_timer = self.create_timer(p.rescan_period_s, self._scan)
        # Makes the last messages before a quiet spell durable too (a kill loses < 1 s).
        self._flush_timer = self.create_timer(0.1, self._flush)

    # -- topics ------------------------------------------------------------------------------

    def _on_params(self, params: RecorderParams) -> None:
        self._scan_timer.timer_period_ns = int(params.rescan_period_s * 1e9)

    def wanted(self, topic: str) -> bool:
        """True if ``topic`` is to be recorded (named, or of the graph and not ``NOT_RECORDED``)."""
        if self._explicit:
            return topic in self._explicit
        ns = self.get_namespace() + "/"
        if topic.startswith(ns):
            return topic[len(ns):] not in topics.NOT_RECORDED
        return topic in DEFAULT_EXTRA_TOPICS

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return list(self._subscriptions_by_topic)

    def _scan(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscriptions_by_topic or not self.wanted(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"several types on one topic: {', '.join(types)}")
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: the QoS to match is not known yet
            self._subscribe(topic, types[0], offered)
        self._report()

    def _skip(self, topic: str, reason: str) -> None:
        if self._skipped.get(topic) != reason:
            self._skipped[topic] = reason
            self.get_logger().warning(f"not recording {topic}: {reason}")

    def _subscribe(self, topic: str, msgtype: str, offered: list[QoSProfile]) -> None:
        try:
            cls = message_class(msgtype)
            self.bag.add_topic(topic, msgtype, [offered_qos_record(q) for q in offered])
        except (UnknownMessageTypeError, BagWriteError, ValueError) as error:
            self._skip(topic, str(error))
            return
        self._skipped.pop(topic, None)
        qos = subscription_qos(offered, self.params.value.queue_depth)
        self._subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, functools.partial(self._on_message, topic), qos, raw=True
        )
        self.get_logger().info(
            f"recording {topic} ({msgtype}, {qos.reliability.name.lower()})"
        )

    # -- messages ----------------------------------------------------------------------------

    def _on_message(self, topic: str, raw: bytes, info: dict[str, int] | None = None) -> None:
        stamp = int(info.get("received_timestamp", 0)) if info else 0
        if self._sim_time():
            stamp = self.get_clock().now().nanoseconds
        else:
            if stamp <= 0:
                stamp = self.get_clock().now().nanoseconds
            # On the system clock bag time never goes back, so that readers (which order by
            # bag time) keep the order of arrival.
            stamp = max(stamp, self._last_stamp)
            self._last_stamp = stamp
        try:
            self.bag.write(topic, stamp, raw)
        except RecorderClosedError:
            return
        except BagWriteError as error:
            self.write_errors += 1
            self.diagnostics.count("write_errors")
            self.diagnostics.set("recording", diag.ERROR, f"write failed: {error}")

    def _flush(self) -> None:
        try:
            self.bag.flush_if_due()
        except BagWriteError as error:
            self.write_errors += 1
            self.diagnostics.count("write_errors")
            self.diagnostics.set("recording", diag.ERROR, f"flush failed: {error}")

    def _sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return self.bag.counts

    def _report(self) -> None:
        if self.diagnostics.level("recording") == diag.ERROR:
            return
        counts = self.bag.counts
        n = sum(counts.values())
        level = diag.OK if self._subscriptions_by_topic else diag.WARN
        text = (
            f"{n} messages on {len(self._subscriptions_by_topic)} topics"
            if self._subscriptions_by_topic
            else "waiting for topics"
        )
        if self._skipped:
            level = diag.WARN
            text += f"; {len(self._skipped)} topic(s) not recorded"
        values: dict[str, object] = {f"written {t}": c for t, c in counts.items()}
        values.update({f"skipped {t}": why for t, why in self._skipped.items()})
        self.diagnostics.set("recording", level, text, messages=n, **values)

    # -- shutdown ----------------------------------------------------------------------------

    def drain(self) -> int:
        """Write the messages received but not yet taken; returns how many."""
        taken = 0
        for topic, sub in self._subscriptions_by_topic.items():
            for _ in range(_DRAIN_LIMIT):
                with sub.handle:
                    item = sub.handle.take_message(sub.msg_type, sub.raw)
                if item is None:
                    break
                raw, info = item
                self._on_message(topic, raw, info)
                taken += 1
        return taken

    def close(self) -> str:
        """Drain, close the bag and return the summary line (idempotent)."""
        if self.summary is None:
            drained = self.drain() if self.context.ok() else 0
            self.bag.close()
            counts = self.bag.counts
            per_topic = ", ".join(f"{t}: {c}" for t, c in sorted(counts.items()))
            self.summary = (
                f"recorded {sum(counts.values())} messages on {len(counts)} topics to "
                f"{self.bag.path} ({len(self.bag.files)} file(s), {drained} drained at stop"
                f"{f', {self.write_errors} write errors' if self.write_errors else ''})"
                + (f": {per_topic}" if per_topic else "")
            )
            self.get_logger().info(self.summary)
        return self.summary

    def destroy_node(self) -> None:
        """Close the bag (draining what was received), then destroy the node."""
        self.close()
        super().destroy_node()


def recorder_overrides(
    bag_path: str | Path,
    topics: Sequence[str] = (),
    storage: str = "mcap",
    split_size_bytes: int | None = None,
    split_duration_s: float | None = None,
) -> list[Parameter]:
    """Parameter overrides for a RecorderNode (``RecorderNode(parameter_overrides=...)``).

    Validated through :class:`RecorderParams` here, so a bad value fails before ROS starts.
    """
    values = RecorderParams(
        bag_path=str(bag_path),
        topics=",".join(topics),
        storage=storage,
        split_size_bytes=int(split_size_bytes or 0),
        split_duration_s=float(split_duration_s or 0.0),
    )
    return [
        Parameter(name, value=getattr(values, name))
        for name in ("bag_path", "topics", "storage", "split_size_bytes", "split_duration_s")
    ]


def recorder_factory(**options: Any) -> Callable[[], RecorderNode]:
    """A factory for ``spin_nodes`` creating a RecorderNode with :func:`recorder_overrides`."""
    overrides = recorder_overrides(**options)
    return lambda: RecorderNode(parameter_overrides=overrides)


#: The node class of this module (``robochlam run`` composes it).
NODE = RecorderNode


def main(args: list[str] | None = None) -> int:
    """Run the recorder alone (parameters from ``--ros-args -p bag_path:=DIR ...``)."""
    return node_main(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
