"""Streams a node takes from with a timer instead of waking for every message.

A 1 kHz stream costs a node one executor wake-up and one deserialization per message. Where a
node only needs the messages when its timer runs (a monitor counting rates, a comparator
publishing residuals at 10 Hz), :class:`TakenStreams` subscribes raw on a second node that no
executor spins; the owner's timer calls :meth:`TakenStreams.take`, which returns the serialized
messages queued since the last call (oldest first).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

#: Best effort like the streams, deep enough to hold 2 kHz for 0.5 s between two takes.
DEEP_STREAM = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def _never(_data: bytes) -> None:
    """The callback of a subscription no executor spins (its messages are taken)."""


class TakenStreams:
    """Raw subscriptions of an unspun node ``<owner>_streams``, taken from on demand.

    Args:
        owner: The node whose timers take the messages (its context and namespace are used).
    """

    def __init__(self, owner: Node) -> None:
        self.node = Node(
            f"{owner.get_name()}_streams",
            namespace=owner.get_namespace(),
            context=owner.context,
            start_parameter_services=False,
        )
        self._subscriptions: dict[str, Subscription] = {}

    def add(self, msg_type: Any, topic: str, qos: QoSProfile = DEEP_STREAM) -> None:
        """Subscribe to ``topic`` (relative names resolve in the owner's namespace)."""
        self._subscriptions[topic] = self.node.create_subscription(
            msg_type, topic, _never, qos, raw=True
        )

    def take(self, topic: str) -> list[bytes]:
        """Every serialized message of ``topic`` queued since the last take, oldest first."""
        subscription = self._subscriptions[topic]
        out: list[bytes] = []
        with subscription.handle:
            take = subscription.handle.take_message
            while (taken := take(subscription.msg_type, True)) is not None:
                out.append(taken[0])
        return out

    def destroy(self) -> None:
        """Destroy the unspun node (call from the owner's ``destroy_node``)."""
        self.node.destroy_node()
