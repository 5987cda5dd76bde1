"""The Foxglove WebSocket server of the bridge (foxglove-sdk), without ROS.

Every topic is one channel: message encoding ``cdr``, schema encoding ``ros2msg`` with the
concatenated definition (:mod:`robochlam_nodes.view.schemas`), so Foxglove's panels decode the
payloads, robochlam_msgs included, from the bytes as they are on the wire. The server tells the
bridge which topics clients subscribe to (:meth:`FoxgloveBridge.subscribed`), so that the bridge
takes from DDS only what someone watches.

Bounded memory: each client's outgoing queue holds at most ``backlog`` messages; when it is full
the oldest data message is dropped (the SDK's ``message_backlog_size``), so a slow client loses
old messages, never the server's memory.

Both names of the protocol: foxglove-sdk negotiates only ``foxglove.sdk.v1`` (and ``.v1.1``) and
refuses clients that offer only ``foxglove.websocket.v1`` (the reference ws-protocol client,
Lichtblick up to late 2025, roslibjs-foxglove, older Foxglove apps), and it cannot be told
otherwise. So the SDK listens on an ephemeral loopback port and a
:class:`~robochlam_nodes.view.subprotocol_gate.SubprotocolGate` owns the configured address: it
maps the one handshake header and then copies bytes unchanged (see that module for the cost).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove import Channel, Context, MessageSchema, Schema, Service, ServiceSchema
from foxglove.websocket import Capability, ServerListener

from robochlam_nodes.view.errors import ViewError
from robochlam_nodes.view.schemas import CDR, ROS2MSG, ServiceDefinition
from robochlam_nodes.view.subprotocol_gate import (
    LEGACY_SUBPROTOCOL,
    SDK_SUBPROTOCOLS,
    SubprotocolGate,
)

#: The subprotocols a client may offer (the gate maps the legacy name to the SDK's).
SUBPROTOCOLS = (*SDK_SUBPROTOCOLS, LEGACY_SUBPROTOCOL)


@dataclass(frozen=True, slots=True)
class FoxgloveConfig:
    """Where and how the Foxglove WebSocket server listens.

    Attributes:
        host: Interface address to bind (loopback by default).
        port: TCP port (0: any free one).
        backlog: Outgoing messages buffered per client before the oldest is dropped.
        services: True to offer service calls (only on a loopback binding: the protocol has no
            authentication).
        name: Server name shown by Foxglove.
    """

    host: str = "127.0.0.1"
    port: int = 8765
    backlog: int = 256
    services: bool = True
    name: str = "robochlam"

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in [0, 65535], got {self.port}")
        if self.backlog < 1:
            raise ValueError(f"backlog must be >= 1 message, got {self.backlog}")


class _Subscriptions(ServerListener):
    """Counts the clients subscribed to each topic (called from the server's threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.counts: Counter[str] = Counter()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        """A client subscribed to a channel."""
        with self.lock:
            self.counts[channel.topic] += 1

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """A client unsubscribed from a channel (or left)."""
        with self.lock:
            self.counts[channel.topic] = max(0, self.counts[channel.topic] - 1)


class FoxgloveBridge:
    """One Foxglove WebSocket server with a channel per topic and optional services."""

    def __init__(self, config: FoxgloveConfig) -> None:
        self.config = config
        self._context = Context()
        self._lock = threading.Lock()
        self._channels: dict[str, Channel] = {}
        self._subscriptions = _Subscriptions()
        self._services: set[str] = set()
        try:
            self._server = foxglove.start_server(
                name=config.name,
                host="127.0.0.1",
                port=0,  # the gate owns the configured address
                capabilities=[Capability.Services] if config.services else [],
                supported_encodings=[CDR],
                server_listener=self._subscriptions,
                context=self._context,
                message_backlog_size=config.backlog,
            )
        except Exception as error:  # the SDK raises its own error types for bind failures
            raise ViewError(
                f"cannot start the Foxglove WebSocket server on 127.0.0.1: {error}"
            ) from None
        try:
            self._gate = SubprotocolGate(config.host, config.port, int(self._server.port)).start()
        except OSError as error:
            self._server.stop()
            raise ViewError(
                f"cannot start the Foxglove WebSocket server on {config.host}:{config.port}: "
                f"{error}"
            ) from None

    @property
    def port(self) -> int:
        """The TCP port clients connect to."""
        return self._gate.port

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        return f"ws://{self.config.host}:{self.port}"

    # -- channels -------------------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, definition: str) -> None:
        """Advertise ``topic`` (type "pkg/msg/Type", its ros2msg definition) to clients."""
        with self._lock:
            if topic in self._channels:
                return
            self._channels[topic] = Channel(
                topic,
                schema=Schema(name=msgtype, encoding=ROS2MSG, data=definition.encode()),
                message_encoding=CDR,
                context=self._context,
            )

    def remove_topic(self, topic: str) -> None:
        """Stop advertising ``topic``."""
        with self._lock:
            channel = self._channels.pop(topic, None)
        if channel is not None:
            channel.close()

    @property
    def topics(self) -> list[str]:
        """Topics advertised now."""
        with self._lock:
            return sorted(self._channels)

    def log(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        """Send one CDR message of ``topic`` to the clients subscribed to it."""
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(payload, log_time=int(log_time_ns))

    def subscribed(self) -> set[str]:
        """Topics at least one client subscribes to now."""
        with self._subscriptions.lock:
            return {topic for topic, n in self._subscriptions.counts.items() if n > 0}

    # -- services -------------------------------------------------------------------------------

    def add_service(self, name: str, definition: ServiceDefinition,
                    call: Callable[[bytes], bytes]) -> None:
        """Offer service ``name``: ``call`` takes the CDR request, returns the CDR response.

        An exception raised by ``call`` is reported to the client as a failed call.
        """
        if not self.config.services:
            return
        with self._lock:
            if name in self._services:
                return
            self._services.add(name)

        def _schema(type_name: str, text: str) -> MessageSchema:
            return MessageSchema(encoding=CDR, schema=Schema(name=type_name, encoding=ROS2MSG,
                                                             data=text.encode()))

        schema = ServiceSchema(
            definition.srvtype,
            request=_schema(definition.request_type, definition.request),
            response=_schema(definition.response_type, definition.response),
        )
        self._server.add_services(
            [Service(name, schema=schema, handler=lambda request: call(bytes(request.payload)))]
        )

    def remove_service(self, name: str) -> None:
        """Withdraw a service that is no longer in the graph."""
        with self._lock:
            if name not in self._services:
                return
            self._services.discard(name)
        self._server.remove_services([name])

    @property
    def services(self) -> list[str]:
        """Services offered now."""
        with self._lock:
            return sorted(self._services)

    def stop(self) -> None:
        """Stop the server (clients are disconnected)."""
        self._gate.stop()
        for topic in self.topics:
            self.remove_topic(topic)
        self._server.stop()
