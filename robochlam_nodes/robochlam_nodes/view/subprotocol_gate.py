"""A TCP gate in front of foxglove-sdk's server that accepts both names of the protocol.

The Foxglove WebSocket protocol is called ``foxglove.websocket.v1`` by the reference
``@foxglove/ws-protocol`` client, Lichtblick releases up to late 2025, roslibjs-foxglove and older
Foxglove apps, and ``foxglove.sdk.v1`` by foxglove-sdk, which negotiates only its own names
(``foxglove.sdk.v1``, ``foxglove.sdk.v1.1``) and answers HTTP 400 to a client that offers the
old one. The SDK has no setting for this (its handshake callback is compiled in), so the gate
owns the public port and fixes the one header that differs:

* it reads a connection's HTTP upgrade request (at most :data:`MAX_HEAD_BYTES`, within
  :data:`HANDSHAKE_TIMEOUT_S`; at most ``max_connections`` at once, more are answered 503);
* when the client offers ``foxglove.websocket.v1`` and no name the SDK knows, the request goes to
  the SDK with ``foxglove.sdk.v1`` in its place, and the SDK's ``101`` answer comes back with
  ``foxglove.websocket.v1`` as the chosen subprotocol (``Sec-WebSocket-Accept`` depends on the
  key alone, so the answer stays valid); any other request passes unchanged and the SDK decides,
  as it did without the gate;
* after the handshake the bytes are copied unchanged both ways, one thread per direction that
  blocks in ``recv``/``sendall``: nothing is parsed or buffered beyond one read
  (:data:`CHUNK_BYTES`), so a 1 kHz stream costs two system calls per read and a client that
  stops reading stops the gate reading from the SDK, whose per-client backlog then drops the
  oldest messages as before.

The SDK itself listens on an ephemeral loopback port that only the gate uses.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from dataclasses import dataclass, field

#: The protocol's name in the ws-protocol specification and the clients that follow it.
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
#: The names foxglove-sdk negotiates itself (0.30: it picks the newest one offered).
SDK_SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.sdk.v1.1")
#: What the gate asks the SDK for in place of :data:`LEGACY_SUBPROTOCOL` (same protocol).
SDK_EQUIVALENT = "foxglove.sdk.v1"

MAX_HEAD_BYTES = 16 * 1024
HANDSHAKE_TIMEOUT_S = 10.0
CHUNK_BYTES = 256 * 1024
_HEADER = b"sec-websocket-protocol"
_END = b"\r\n\r\n"


def _protocol_lines(head: bytes) -> tuple[list[bytes], list[int]]:
    """The head's lines and the indices of its ``Sec-WebSocket-Protocol`` header lines."""
    lines = head.split(b"\r\n")
    found = [i for i, line in enumerate(lines[1:], 1)
             if line.split(b":", 1)[0].strip().lower() == _HEADER]
    return lines, found


def offered_subprotocols(head: bytes) -> list[str]:
    """The subprotocols an HTTP upgrade request head offers, in its order.

    Args:
        head: The request's bytes up to and excluding the blank line.

    Returns:
        The names, from every ``Sec-WebSocket-Protocol`` header (comma-separated values).
    """
    lines, found = _protocol_lines(head)
    names: list[str] = []
    for i in found:
        value = lines[i].split(b":", 1)[1] if b":" in lines[i] else b""
        names += [n.strip() for n in value.decode("latin-1").split(",") if n.strip()]
    return names


def rewrite_request(head: bytes) -> tuple[bytes, bool]:
    """Ask the SDK for its name of the protocol when the client offers only the legacy name.

    Args:
        head: The request's bytes up to and excluding the blank line.

    Returns:
        The head to forward, and True when it was rewritten (the answer must then be mapped back
        with :func:`rewrite_response`).
    """
    offered = offered_subprotocols(head)
    if LEGACY_SUBPROTOCOL not in offered or any(n in SDK_SUBPROTOCOLS for n in offered):
        return head, False
    lines, found = _protocol_lines(head)
    lines[found[0]] = b"Sec-WebSocket-Protocol: " + SDK_EQUIVALENT.encode()
    for i in reversed(found[1:]):
        del lines[i]
    return b"\r\n".join(lines), True


def rewrite_response(head: bytes) -> bytes:
    """Name the legacy subprotocol in the SDK's answer to a rewritten request.

    Args:
        head: The answer's bytes up to and excluding the blank line.

    Returns:
        The head with its ``Sec-WebSocket-Protocol`` value replaced (an answer without one, a
        refusal, passes unchanged).
    """
    lines, found = _protocol_lines(head)
    for i in found:
        lines[i] = b"Sec-WebSocket-Protocol: " + LEGACY_SUBPROTOCOL.encode()
    return b"\r\n".join(lines)


class _HeadTooLarge(Exception):
    """No blank line within :data:`MAX_HEAD_BYTES`."""


def _read_head(sock: socket.socket) -> tuple[bytes, bytes] | None:
    """Read up to the blank line: (head without it, bytes after it); None at end of stream.

    Raises:
        _HeadTooLarge: If the head is longer than :data:`MAX_HEAD_BYTES`.
        TimeoutError: If the socket's timeout passes first.
    """
    data = b""
    while _END not in data:
        if len(data) > MAX_HEAD_BYTES:
            raise _HeadTooLarge
        chunk = sock.recv(4096)
        if not chunk:
            return None
        data += chunk
    head, _, rest = data.partition(_END)
    return head, rest


def _refuse(sock: socket.socket, status: str) -> None:
    with contextlib.suppress(OSError):
        sock.sendall(f"HTTP/1.1 {status}\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"
                     .encode())


@dataclass(eq=False)
class _Connection:
    """One client's socket, the SDK-side socket once connected, the client-to-SDK thread."""

    client: socket.socket
    upstream: socket.socket | None = None
    up: threading.Thread | None = None

    def shutdown(self) -> None:
        """Wake both directions (a blocked ``recv`` or ``sendall`` returns)."""
        for sock in (self.client, self.upstream):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        """Release both sockets."""
        for sock in (self.client, self.upstream):
            if sock is not None:
                sock.close()


@dataclass
class SubprotocolGate:
    """Listens on ``host:port`` and passes each connection to the SDK at ``upstream_port``.

    Attributes:
        host: Interface address to bind.
        port: TCP port (0: any free one; the bound one once :meth:`start` returned).
        upstream_port: The SDK server's port on 127.0.0.1.
        max_connections: Connections served at once (two threads each); more are answered 503.
    """

    host: str
    port: int
    upstream_port: int
    max_connections: int = 64
    _listener: socket.socket | None = field(default=None, repr=False)
    _acceptor: threading.Thread | None = field(default=None, repr=False)
    _connections: dict[_Connection, threading.Thread] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _stopping: threading.Event = field(default_factory=threading.Event, repr=False)

    def start(self) -> SubprotocolGate:
        """Bind and start accepting.

        Raises:
            OSError: If the address cannot be bound.
        """
        listener = socket.create_server((self.host, self.port), backlog=64)
        listener.settimeout(0.25)  # accept() wakes up to see a stop
        self._listener = listener
        self.port = int(listener.getsockname()[1])
        self._acceptor = threading.Thread(target=self._accept, name="foxglove-gate",
                                          daemon=True)
        self._acceptor.start()
        return self

    @property
    def connections(self) -> int:
        """Connections open now (handshaking or copying)."""
        with self._lock:
            return len(self._connections)

    def _accept(self) -> None:
        assert self._listener is not None
        while not self._stopping.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stopping.is_set():
                    return  # the listener was closed by stop()
                time.sleep(0.1)  # out of file descriptors, say: the next accept may work
                continue
            connection = _Connection(client)
            thread = threading.Thread(target=self._serve, args=(connection,),
                                      name="foxglove-gate-down", daemon=True)
            with self._lock:
                if self._stopping.is_set():
                    client.close()
                    return
                full = len(self._connections) >= self.max_connections
                if not full:
                    self._connections[connection] = thread
            if full:
                _refuse(client, "503 Service Unavailable")
                client.close()
                continue
            thread.start()

    def _serve(self, connection: _Connection) -> None:
        """Handshake, then copy the SDK's bytes to the client until either side ends."""
        try:
            if self._handshake(connection):
                assert connection.upstream is not None
                connection.up = threading.Thread(
                    target=self._pump, args=(connection, connection.client, connection.upstream),
                    name="foxglove-gate-up", daemon=True)
                connection.up.start()
                self._pump(connection, connection.upstream, connection.client)
                connection.up.join(HANDSHAKE_TIMEOUT_S)  # the client answers the end in time
        except OSError:
            pass  # a client or SDK socket failed during the handshake: drop the connection
        finally:
            connection.shutdown()
            if connection.up is not None:
                connection.up.join(HANDSHAKE_TIMEOUT_S)
            connection.close()
            with self._lock:
                self._connections.pop(connection, None)

    def _handshake(self, connection: _Connection) -> bool:
        """Forward the upgrade request and the SDK's answer, mapped; False if refused here."""
        client = connection.client
        client.settimeout(HANDSHAKE_TIMEOUT_S)
        try:
            request = _read_head(client)
        except TimeoutError:
            _refuse(client, "408 Request Timeout")
            return False
        except _HeadTooLarge:
            _refuse(client, "431 Request Header Fields Too Large")
            return False
        if request is None:
            return False  # the client left before asking anything
        head, rest = request
        head, mapped = rewrite_request(head)
        try:
            upstream = socket.create_connection(("127.0.0.1", self.upstream_port),
                                                timeout=HANDSHAKE_TIMEOUT_S)
        except OSError:
            _refuse(client, "502 Bad Gateway")
            return False
        connection.upstream = upstream
        upstream.sendall(head + _END + rest)
        if mapped:
            try:
                answer = _read_head(upstream)
            except (TimeoutError, _HeadTooLarge):
                answer = None
            if answer is None:
                _refuse(client, "502 Bad Gateway")
                return False
            client.sendall(rewrite_response(answer[0]) + _END + answer[1])
        for sock in (client, upstream):
            sock.settimeout(None)
            # small frames (1 kHz thrust) go out at once, not held back for the peer's ACK
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return True

    @staticmethod
    def _pump(connection: _Connection, source: socket.socket, sink: socket.socket) -> None:
        """Copy ``source`` to ``sink`` until end of stream, then pass the end on."""
        buffer = bytearray(CHUNK_BYTES)
        view = memoryview(buffer)
        try:
            while n := source.recv_into(buffer):
                sink.sendall(view[:n])
            sink.shutdown(socket.SHUT_WR)  # the other direction may still be finishing
        except OSError:
            connection.shutdown()  # a reset either way ends both directions

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop accepting, end every connection and join the threads (bounded)."""
        self._stopping.set()
        if self._acceptor is not None:
            self._acceptor.join(timeout_s)
        if self._listener is not None:
            self._listener.close()
        with self._lock:
            connections = dict(self._connections)
        for connection in connections:
            connection.shutdown()
        for thread in connections.values():
            thread.join(timeout_s)
