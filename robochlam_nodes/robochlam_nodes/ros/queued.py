"""A node's inputs taken from their queues in arrival order, instead of one wake per message.

Every message an executor dispatches costs a wake of the node's thread, far more than the work
of most callbacks on a 1 kHz stream (bench/results/executors.md). ``QueuedInputs`` subscribes
from a second node of the same context that no executor spins, so the messages wait in their
DDS queues; ``take`` (from the owner's timer, or before the owner looks at its state) takes all
of them and hands each to its handler in the order the messages were received (the DDS
reception time of each), the order one callback per message would have seen them in.

The subscriptions are raw: a handler gets the serialized bytes (taking bytes never fails on a
malformed message; :func:`decoded` deserializes for a handler that wants the message). A
handler's exception is the caller's to catch: pass handlers wrapped by
``robochlam_nodes.ros.guard.guarded``; those get each message's info too (the publication
sequence number that tells a second publisher's messages apart).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

from robochlam_nodes.ros.cdr import ActuationFields, ActuationReader
from robochlam_nodes.ros.guard import Guarded

#: Messages taken per input and call at most (a 2 kHz stream holds 1000 between 20 Hz takes).
TAKE_LIMIT = 5000


def _never_called(_msg: Any) -> None:
    """The callback of a subscription that no executor spins."""


class UndecodableMessage(ValueError):
    """Serialized bytes that are not a message of the expected type."""


def decoded(msg_type: type, handler: Callable[[Any], None]) -> Callable[[bytes], None]:
    """A handler of serialized bytes that deserializes them for ``handler``.

    Bytes that are no ``msg_type`` raise UndecodableMessage (``guarded`` counts it as
    malformed).
    """

    def handle(raw: bytes) -> None:
        try:
            msg = deserialize_message(raw, msg_type)
        except Exception as error:  # the bytes came from the network
            raise UndecodableMessage(
                f"undecodable {msg_type.__name__} ({len(raw)} bytes): {error}"
            ) from None
        handler(msg)

    return handle


def read_in_place(reader: ActuationReader, handler: Callable[[ActuationFields], None]
                  ) -> Callable[[bytes], None]:
    """A handler of serialized bytes that reads them with ``reader`` (no rclpy message built).

    For the graph's frequent small messages (an actuation 100 times a second): reading the
    fields in place costs a fraction of ``deserialize_message`` and of building the message.
    Bytes ``reader`` refuses raise UndecodableMessage (``guarded`` counts it as malformed).
    """

    def handle(raw: bytes) -> None:
        try:
            fields = reader.read(raw)
        except ValueError as error:  # the bytes came from the network
            raise UndecodableMessage(f"undecodable {error}") from None
        handler(fields)

    return handle


class QueuedInputs:
    """Subscriptions whose messages wait in their queues until ``take``.

    Args:
        owner: The node the inputs belong to (its context and namespace).
        suffix: Name of the hidden node: ``<owner name>_<suffix>``.
    """

    def __init__(self, owner: Node, suffix: str = "inputs") -> None:
        self.node = Node(
            f"{owner.get_name()}_{suffix}",
            namespace=owner.get_namespace(),
            context=owner.context,
            start_parameter_services=False,
        )
        self._inputs: list[tuple[Subscription, Callable[[bytes], None], Guarded | None]] = []

    def subscribe(
        self, msg_type: type, topic: str, handler: Callable[[bytes], None], qos: QoSProfile
    ) -> Subscription:
        """Queue ``topic``; ``take`` passes each serialized message to ``handler``.

        A :class:`~robochlam_nodes.ros.guard.Guarded` handler also gets the message info of
        the take. The queue must hold what arrives between two takes (``qos.depth``).
        """
        sub = self.node.create_subscription(msg_type, topic, _never_called, qos, raw=True)
        self._inputs.append((sub, handler, handler if isinstance(handler, Guarded) else None))
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Stop queuing the input of ``sub`` (a subscription `subscribe` returned)."""
        self._inputs = [entry for entry in self._inputs if entry[0] is not sub]
        self.node.destroy_subscription(sub)

    def take(self) -> int:
        """Hand every queued message to its handler, in reception order; the number taken."""
        queues: list[list[tuple[int, int, Any]]] = []
        for index, (sub, _, _) in enumerate(self._inputs):
            queue = []
            with sub.handle:
                for _ in range(TAKE_LIMIT):
                    item = sub.handle.take_message(sub.msg_type, True)
                    if item is None:
                        break
                    queue.append((int(item[1]["received_timestamp"]), index, item))
            queues.append(queue)
        # Each queue keeps its own order; the queues interleave by reception time.
        n = 0
        for _, index, (msg, info) in heapq.merge(*queues, key=lambda item: (item[0], item[1])):
            _, handler, checked = self._inputs[index]
            if checked is not None:
                checked.with_info(msg, info)
            else:
                handler(msg)
            n += 1
        return n

    def destroy(self) -> None:
        """Destroy the hidden node and its subscriptions."""
        self.node.destroy_node()
