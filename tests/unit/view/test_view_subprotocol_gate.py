"""The handshake gate: the legacy subprotocol name mapped both ways, everything else unchanged."""

import socket
import threading
import time

import pytest

from robochlam_nodes.view import subprotocol_gate
from robochlam_nodes.view.subprotocol_gate import (
    SubprotocolGate,
    offered_subprotocols,
    rewrite_request,
    rewrite_response,
)


def _request(*protocol_lines: str) -> bytes:
    lines = ["GET / HTTP/1.1", "Host: 127.0.0.1:8765", "Upgrade: websocket",
             "Connection: Upgrade", "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
             *protocol_lines, "Sec-WebSocket-Version: 13"]
    return "\r\n".join(lines).encode()


def test_a_request_offering_only_the_legacy_name_asks_the_sdk_for_its_own():
    head, mapped = rewrite_request(_request("Sec-WebSocket-Protocol: foxglove.websocket.v1"))
    assert mapped
    assert offered_subprotocols(head) == ["foxglove.sdk.v1"]
    assert head == _request("Sec-WebSocket-Protocol: foxglove.sdk.v1")  # nothing else changed


def test_legacy_name_in_any_case_of_header_and_several_header_lines_becomes_one_line():
    head, mapped = rewrite_request(_request("sec-websocket-protocol: x.other",
                                            "SEC-WEBSOCKET-PROTOCOL:foxglove.websocket.v1 , y"))
    assert mapped
    assert head == _request("Sec-WebSocket-Protocol: foxglove.sdk.v1")


@pytest.mark.parametrize("offer", [
    "foxglove.sdk.v1",
    "foxglove.sdk.v1.1",
    "foxglove.websocket.v1, foxglove.sdk.v1",  # the SDK chooses, as it did without the gate
    "x.other",
])
def test_requests_the_sdk_can_answer_itself_pass_unchanged(offer):
    request = _request(f"Sec-WebSocket-Protocol: {offer}")
    assert rewrite_request(request) == (request, False)


def test_a_request_without_the_header_passes_unchanged():
    assert rewrite_request(_request()) == (_request(), False)


def test_the_answer_names_the_legacy_subprotocol_and_a_refusal_passes_unchanged():
    answer = (b"HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\nupgrade: websocket\r\n"
              b"sec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n"
              b"sec-websocket-protocol: foxglove.sdk.v1")
    assert rewrite_response(answer) == answer.replace(
        b"sec-websocket-protocol: foxglove.sdk.v1",
        b"Sec-WebSocket-Protocol: foxglove.websocket.v1")
    refusal = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 45"
    assert rewrite_response(refusal) == refusal


@pytest.fixture
def echo_upstream():
    """A TCP server that answers each request head with a fixed 101 head, then echoes bytes."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    stop = threading.Event()
    seen: list[bytes] = []

    def serve(sock):
        with sock:
            data = b""
            while b"\r\n\r\n" not in data:
                chunk = sock.recv(4096)
                if not chunk:
                    return
                data += chunk
            head, _, rest = data.partition(b"\r\n\r\n")
            seen.append(head)
            sock.sendall(b"HTTP/1.1 101 Switching Protocols\r\n"
                         b"sec-websocket-protocol: foxglove.sdk.v1\r\n\r\nHELLO" + rest)
            while chunk := sock.recv(65536):
                sock.sendall(chunk)

    def accept():
        while not stop.is_set():
            try:
                sock, _ = listener.accept()
            except TimeoutError:
                continue
            threading.Thread(target=serve, args=(sock,), daemon=True).start()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield listener.getsockname()[1], seen
    stop.set()
    thread.join(5)
    listener.close()


@pytest.fixture
def gate(echo_upstream):
    port, seen = echo_upstream
    g = SubprotocolGate("127.0.0.1", 0, port).start()
    yield g, seen
    g.stop()


def _read_until(sock, marker, timeout_s=10.0):
    sock.settimeout(timeout_s)
    data = b""
    while marker not in data:
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    return data


def test_bytes_after_the_handshake_pass_both_ways_unchanged(gate):
    g, seen = gate
    with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
        sock.sendall(_request("Sec-WebSocket-Protocol: foxglove.websocket.v1") + b"\r\n\r\n")
        answer = _read_until(sock, b"HELLO")
        assert b"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\nHELLO" in answer
        payload = bytes(range(256)) * 4096  # 1 MiB, more than one read of the gate
        sock.sendall(payload)
        echoed = b""
        while len(echoed) < len(payload):
            echoed += sock.recv(65536)
        assert echoed == payload
    assert seen == [_request("Sec-WebSocket-Protocol: foxglove.sdk.v1")]


def _wait(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def test_an_oversized_head_is_refused_and_the_next_client_is_served(gate):
    g, _ = gate
    with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
        sock.sendall(b"GET / HTTP/1.1\r\nX-Pad: " + b"a" * (subprotocol_gate.MAX_HEAD_BYTES + 10))
        assert _read_until(sock, b"\r\n\r\n").startswith(b"HTTP/1.1 431 ")
    with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
        sock.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
        assert b"HELLO" in _read_until(sock, b"HELLO")
    _wait(lambda: g.connections == 0)


def test_a_silent_client_is_dropped_after_the_handshake_timeout_and_blocks_nobody(
        gate, monkeypatch):
    g, _ = gate
    monkeypatch.setattr(subprotocol_gate, "HANDSHAKE_TIMEOUT_S", 0.5)
    with socket.create_connection(("127.0.0.1", g.port), timeout=10) as silent:
        with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
            sock.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
            assert b"HELLO" in _read_until(sock, b"HELLO")
        assert _read_until(silent, b"\r\n\r\n").startswith(b"HTTP/1.1 408 ")
    _wait(lambda: g.connections == 0)


def test_an_unreachable_sdk_is_answered_502():
    with socket.create_server(("127.0.0.1", 0)) as probe:
        dead_port = probe.getsockname()[1]  # closed below: nothing listens there
    g = SubprotocolGate("127.0.0.1", 0, dead_port).start()
    try:
        with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
            sock.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
            assert _read_until(sock, b"\r\n\r\n").startswith(b"HTTP/1.1 502 ")
    finally:
        g.stop()


def test_stop_ends_open_connections_and_frees_the_port(echo_upstream):
    port, _ = echo_upstream
    g = SubprotocolGate("127.0.0.1", 0, port).start()
    sock = socket.create_connection(("127.0.0.1", g.port), timeout=10)
    try:
        sock.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
        assert b"HELLO" in _read_until(sock, b"HELLO")
        g.stop()
        assert g.connections == 0
        assert _read_until(sock, b"never") == b""  # the client sees the end of the stream
    finally:
        sock.close()
    socket.create_server(("127.0.0.1", g.port)).close()  # bindable again


def test_connections_beyond_the_limit_are_answered_503_and_a_freed_place_is_reused(
        echo_upstream):
    port, _ = echo_upstream
    g = SubprotocolGate("127.0.0.1", 0, port, max_connections=1).start()
    try:
        with socket.create_connection(("127.0.0.1", g.port), timeout=10) as first:
            first.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
            assert b"HELLO" in _read_until(first, b"HELLO")
            with socket.create_connection(("127.0.0.1", g.port), timeout=10) as second:
                assert _read_until(second, b"\r\n\r\n").startswith(b"HTTP/1.1 503 ")
        _wait(lambda: g.connections == 0)
        with socket.create_connection(("127.0.0.1", g.port), timeout=10) as third:
            third.sendall(_request("Sec-WebSocket-Protocol: foxglove.sdk.v1") + b"\r\n\r\n")
            assert b"HELLO" in _read_until(third, b"HELLO")
    finally:
        g.stop()


def test_a_client_that_leaves_before_its_request_ends_is_dropped_quietly(gate):
    g, seen = gate
    with socket.create_connection(("127.0.0.1", g.port), timeout=10) as sock:
        sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")
        sock.shutdown(socket.SHUT_WR)
        assert _read_until(sock, b"\r\n\r\n") == b""  # no answer, the connection just ends
    _wait(lambda: g.connections == 0)
    assert seen == []  # nothing reached the SDK
