"""Player node: publishes a bag's serialized messages with their original relative timing.

The schedule (rate factor, loop, start offset, topic selection, optional /clock) is the core's
:func:`robochlam_nodes.bags.replay.replay_schedule`; this node only waits and publishes the bytes
(``publisher.publish(raw)``: nothing is deserialized). Each topic's publisher QoS comes from the
QoS recorded in the bag: reliable unless a recorded publisher was best effort, transient local
if every recorded publisher was. With ``clock`` it also publishes rosgraph_msgs/Clock on /clock
so that nodes with ``use_sim_time`` follow the bag's time (and /clock jumps back on each loop).

Publishing runs in a thread of its own that sleeps until each message is due (a timer at the
message rate would cost a callback per message and drift); the executor only serves the
diagnostics. At the end of the bag (unless ``loop``) the thread waits, bounded, for the
reliable subscribers to acknowledge what was sent and sets :attr:`PlayerNode.finished`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosReliability
from rosgraph_msgs.msg import Clock

from robochlam_nodes.bags.errors import UnknownMessageTypeError
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.bags.replay import CLOCK_TOPIC, ReplayConfig, replay_schedule
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.nodes.recorder_node import message_class, parse_topics
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import create_publisher

# Sleep no shorter than this; messages due within it are published at once.
_MIN_SLEEP_S = 2e-4
_ACK_TIMEOUT_S = 2.0


@dataclass(frozen=True, slots=True)
class PlayerParams:
    """Parameters of the player node (all fixed at start-up)."""

    bag_path: str = field(default="", metadata=param("bag to replay", read_only=True))
    rate: float = field(
        default=1.0, metadata=param("playback rate factor [1]", 1e-3, 1e3, read_only=True)
    )
    loop: bool = field(default=False, metadata=param("start over at the end", read_only=True))
    clock: bool = field(
        default=False, metadata=param("publish /clock from the bag time", read_only=True)
    )
    clock_frequency_hz: float = field(
        default=100.0, metadata=param("/clock rate in bag time [Hz]", 0.1, 1e4, read_only=True)
    )
    start_offset_s: float = field(
        default=0.0, metadata=param("skip this much bag time [s]", 0.0, 1e9, read_only=True)
    )
    topics: str = field(
        default="",
        metadata=param("topics to replay, comma/space separated (empty: all)", read_only=True),
    )
    wait_for_subscribers_s: float = field(
        default=0.0,
        metadata=param(
            "wait up to this long for a subscriber on every topic before starting [s]",
            0.0, 3600.0, read_only=True,
        ),
    )

    def __post_init__(self) -> None:
        for name in ("rate", "clock_frequency_hz", "start_offset_s", "wait_for_subscribers_s"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        self.replay_config()

    def replay_config(self) -> ReplayConfig:
        """The core replay configuration."""
        topics = parse_topics(self.topics)
        return ReplayConfig(
            rate=self.rate,
            loop=self.loop,
            start_offset_s=self.start_offset_s,
            topics=topics or None,
            clock=self.clock,
            clock_frequency_hz=self.clock_frequency_hz,
        )


def publisher_qos(recorded: tuple[Qos, ...]) -> QoSProfile:
    """Publisher QoS from the offered profiles recorded in the bag (none: reliable, volatile)."""
    best_effort = any(q.reliability == QosReliability.BEST_EFFORT for q in recorded)
    latched = bool(recorded) and all(
        q.durability == QosDurability.TRANSIENT_LOCAL for q in recorded
    )
    depth = max([int(q.depth) for q in recorded] + [10])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=min(depth, 1000),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class PlayerNode(Node):
    """Publishes a bag into the graph (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("player", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, PlayerParams)
        p = self.params.value
        if not p.bag_path:
            raise ValueError("bag_path must be set: the bag to replay")
        self.config = p.replay_config()
        self.diagnostics = diag.Diagnostics(self, hardware_id="player")
        self._reader = BagReader(Path(p.bag_path)).open()
        try:
            self._publishers_by_topic = self._create_publishers()
        except BaseException:
            self._reader.close()
            raise
        self._clock_pub = (
            create_publisher(self, Clock, CLOCK_TOPIC, QoSProfile(depth=10)) if p.clock else None
        )
        self.published = 0
        self.loops = 0
        self.finished = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self.diagnostics.set("replay", diag.OK, f"replaying {p.bag_path}")
        self._thread = threading.Thread(target=self._play, name="player", daemon=True)
        self._thread.start()

    def _create_publishers(self) -> dict[str, Any]:
        summaries = self._reader.topics()
        selected = self.config.topics
        if selected is not None:
            for topic in selected:
                self._reader.require(topic)
        names = selected if selected is not None else tuple(summaries)
        publishers = {}
        for topic in names:
            if self.config.clock and topic == CLOCK_TOPIC:
                continue  # the bag's own /clock would fight the generated one
            summary = summaries[topic]
            try:
                cls = message_class(summary.msgtype)
            except UnknownMessageTypeError as error:
                if selected is not None:
                    raise
                self.get_logger().warning(f"not replaying {topic}: {error}")
                continue
            publishers[topic] = create_publisher(self, cls, topic, publisher_qos(summary.qos))
        if not publishers:
            raise UnknownMessageTypeError(
                f"nothing to replay from {self._reader.path}: no topic has an installed type"
            )
        return publishers

    @property
    def topics(self) -> list[str]:
        """Topics this player publishes (besides /clock)."""
        return list(self._publishers_by_topic)

    def _wait_for_subscribers(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self._stop.is_set() and time.monotonic() < deadline:
            if all(pub.get_subscription_count() > 0 for pub in self._publishers_by_topic.values()):
                return
            self._stop.wait(0.02)
        missing = [
            t for t, pub in self._publishers_by_topic.items() if pub.get_subscription_count() == 0
        ]
        if missing and not self._stop.is_set():
            self.get_logger().warning(f"starting without subscribers on {', '.join(missing)}")

    def _play(self) -> None:
        try:
            if self.params.value.wait_for_subscribers_s > 0.0:
                self._wait_for_subscribers(self.params.value.wait_for_subscribers_s)
            topics = list(self._publishers_by_topic)
            source = lambda: self._reader.iter_raw(topics)  # noqa: E731 - a fresh pass per loop
            start = time.monotonic()
            for item in replay_schedule(source, self.config):
                if self._stop.is_set():
                    return
                delay = start + item.wall_time_s - time.monotonic()
                if delay > _MIN_SLEEP_S and self._stop.wait(delay):
                    return
                if item.topic == CLOCK_TOPIC:
                    if self._clock_pub is not None:
                        self._clock_pub.publish(item.raw)
                    continue
                self._publishers_by_topic[item.topic].publish(item.raw)
                self.published += 1
                self.loops = item.loop
            self._wait_for_acks()
            self.diagnostics.set("replay", diag.OK, f"done: {self.published} messages")
        except Exception as error:  # reported to the caller through self.error, not swallowed
            self.error = error
            self.diagnostics.set("replay", diag.ERROR, f"replay failed: {error}")
        finally:
            self.finished.set()

    def _wait_for_acks(self) -> None:
        deadline = time.monotonic() + _ACK_TIMEOUT_S
        publishers = list(self._publishers_by_topic.values())
        if self._clock_pub is not None:
            publishers.append(self._clock_pub)
        for pub in publishers:
            if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            left = deadline - time.monotonic()
            if left <= 0 or self._stop.is_set():
                return
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def destroy_node(self) -> None:
        """Stop the publishing thread, close the bag and destroy the node."""
        self._stop.set()
        self._thread.join(timeout=10.0)
        self._reader.close()
        super().destroy_node()


def player_overrides(
    bag_path: str | Path,
    rate: float = 1.0,
    loop: bool = False,
    clock: bool = False,
    start_offset_s: float = 0.0,
    topics: tuple[str, ...] | list[str] = (),
    wait_for_subscribers_s: float = 0.0,
) -> list[Parameter]:
    """Parameter overrides for a PlayerNode, validated through :class:`PlayerParams`."""
    values = PlayerParams(
        bag_path=str(bag_path),
        rate=float(rate),
        loop=bool(loop),
        clock=bool(clock),
        start_offset_s=float(start_offset_s),
        topics=",".join(topics),
        wait_for_subscribers_s=float(wait_for_subscribers_s),
    )
    names = ("bag_path", "rate", "loop", "clock", "start_offset_s", "topics",
             "wait_for_subscribers_s")
    return [Parameter(name, value=getattr(values, name)) for name in names]


#: The node class of this module.
NODE = PlayerNode


def main(args: list[str] | None = None) -> int:
    """Run the player alone (parameters from ``--ros-args -p bag_path:=BAG ...``)."""
    return node_main(PlayerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
