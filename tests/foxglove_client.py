"""A Foxglove WebSocket protocol client of the tests' own (``websockets`` only, synchronous).

Implements the parts the tests use: the subprotocol handshake, the JSON ``serverInfo``,
``advertise`` and ``advertiseServices`` messages, ``subscribe``, binary message-data frames
(opcode 1: u32 subscription id, u64 log time, payload) and service calls (opcode 2 out: u32
service id, u32 call id, u32 encoding length, encoding, payload; opcode 3 back, same layout;
``serviceCallFailure`` as JSON).
"""

from __future__ import annotations

import itertools
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
SERVICE_CALL_REQUEST = 0x02
SERVICE_CALL_RESPONSE = 0x03


@dataclass
class Message:
    """One message-data frame."""

    topic: str
    log_time_ns: int
    payload: bytes


@dataclass
class FoxgloveClient:
    """Connects, collects advertisements, subscribes by topic and reads messages."""

    url: str
    subprotocols: list[str] = field(default_factory=lambda: [SUBPROTOCOL])  # offered, in order
    ws: ClientConnection | None = None
    server_info: dict[str, Any] | None = None
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> channel
    services: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> service
    _subscriptions: dict[int, str] = field(default_factory=dict)
    _ids: Any = field(default_factory=lambda: itertools.count(1))
    pending: list[Message] = field(default_factory=list)
    responses: dict[int, tuple[str, bytes] | str] = field(default_factory=dict)

    def __enter__(self) -> FoxgloveClient:
        self._connection = connect(self.url, subprotocols=self.subprotocols,
                                   max_size=64 * 2**20, open_timeout=20, compression=None)
        self.ws = self._connection.__enter__()
        return self

    @property
    def subprotocol(self) -> str | None:
        """The subprotocol the server chose."""
        assert self.ws is not None
        return self.ws.subprotocol

    def __exit__(self, *exc: object) -> None:
        if self.ws is not None:
            self._connection.__exit__(None, None, None)
            self.ws = None

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["topic"]] = channel
            elif op == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            elif op == "advertiseServices":
                for service in msg["services"]:
                    self.services[service["name"]] = service
            elif op == "unadvertiseServices":
                gone = set(msg["serviceIds"])
                self.services = {n: s for n, s in self.services.items() if s["id"] not in gone}
            elif op == "serviceCallFailure":
                self.responses[msg["callId"]] = str(msg.get("message", "failed"))
            return
        opcode = frame[0]
        if opcode == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = self._subscriptions.get(sub_id)
            if topic is not None:
                self.pending.append(Message(topic, log_time, bytes(frame[13:])))
        elif opcode == SERVICE_CALL_RESPONSE:
            _service_id, call_id, n = struct.unpack_from("<III", frame, 1)
            encoding = bytes(frame[13:13 + n]).decode()
            self.responses[call_id] = (encoding, bytes(frame[13 + n:]))

    def read_frame(self, timeout_s: float) -> bool:
        """Read and handle one frame; False if none came within ``timeout_s``."""
        assert self.ws is not None
        try:
            self._handle(self.ws.recv(timeout=timeout_s))
        except TimeoutError:
            return False
        return True

    def pump(self, timeout_s: float) -> None:
        """Read frames for up to ``timeout_s`` (returns early when nothing more is waiting)."""
        assert self.ws is not None
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._handle(self.ws.recv(timeout=min(left, 0.2)))
            except TimeoutError:
                if self.pending or self.responses:
                    return

    def wait_for_channels(self, topics: list[str], timeout_s: float) -> None:
        """Read until every topic is advertised (bounded)."""
        deadline = time.monotonic() + timeout_s
        while not all(t in self.channels for t in topics):
            if time.monotonic() > deadline:
                missing = [t for t in topics if t not in self.channels]
                raise TimeoutError(f"not advertised within {timeout_s} s: {missing}; "
                                   f"advertised: {sorted(self.channels)}")
            self.pump(0.2)

    def wait_for_services(self, names: list[str], timeout_s: float) -> None:
        """Read until every service is advertised (bounded)."""
        deadline = time.monotonic() + timeout_s
        while not all(n in self.services for n in names):
            if time.monotonic() > deadline:
                raise TimeoutError(f"services not advertised within {timeout_s} s: "
                                   f"{sorted(self.services)}")
            self.pump(0.2)

    def subscribe(self, topics: list[str]) -> None:
        """Subscribe to advertised topics."""
        assert self.ws is not None
        subscriptions = []
        for topic in topics:
            sub_id = next(self._ids)
            self._subscriptions[sub_id] = topic
            subscriptions.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def unsubscribe_all(self) -> None:
        """Unsubscribe from everything subscribed so far."""
        assert self.ws is not None
        self.ws.send(json.dumps({"op": "unsubscribe",
                                 "subscriptionIds": list(self._subscriptions)}))
        self._subscriptions.clear()

    def collect(self, counts: dict[str, int], timeout_s: float) -> dict[str, list[Message]]:
        """Read until each topic has at least its count of messages (bounded)."""
        out: dict[str, list[Message]] = {t: [] for t in counts}
        deadline = time.monotonic() + timeout_s
        while any(len(out[t]) < n for t, n in counts.items()):
            if time.monotonic() > deadline:
                got = {t: len(v) for t, v in out.items()}
                raise TimeoutError(f"messages within {timeout_s} s: got {got}, wanted {counts}")
            self.pump(0.2)
            for message in self.pending:
                if message.topic in out:
                    out[message.topic].append(message)
            self.pending.clear()
        return out

    def call(self, name: str, payload: bytes, timeout_s: float) -> bytes:
        """Call an advertised service with a CDR request; returns the CDR response.

        Raises:
            RuntimeError: If the server reports the call as failed.
        """
        assert self.ws is not None
        service = self.services[name]
        call_id = next(self._ids)
        encoding = b"cdr"
        self.ws.send(bytes([SERVICE_CALL_REQUEST])
                     + struct.pack("<III", service["id"], call_id, len(encoding))
                     + encoding + payload)
        deadline = time.monotonic() + timeout_s
        while call_id not in self.responses:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no answer from {name} within {timeout_s} s")
            self.pump(0.2)
            self.pending.clear()
        answer = self.responses.pop(call_id)
        if isinstance(answer, str):
            raise RuntimeError(f"{name} failed: {answer}")
        return answer[1]
