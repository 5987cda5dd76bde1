"""The dashboard server: page without CDN, JSON endpoints, controls policy, slow clients."""

import json
import re
import struct
import time
import urllib.error
import urllib.request

import pytest
from websockets.sync.client import connect

from robochlam_nodes.view.live import LiveState
from robochlam_nodes.view.web import DashboardServer, WebConfig, is_loopback, static_dir

TOKEN = "s3cret-token"


class Recorder:
    def __init__(self):
        self.calls = []
        self.theory_calls = []

    def call(self, name, args):
        self.calls.append((name, args))
        return {"ok": True, "message": f"{name} done"}

    def theory(self, amplitude):
        self.theory_calls.append(amplitude)
        return {"amplitude": amplitude, "curves": {}}


@pytest.fixture
def served():
    servers = []

    def start(**config):
        rec = Recorder()
        state = LiveState()
        server = DashboardServer(state, WebConfig(port=0, **config), rec.call, rec.theory).start()
        servers.append(server)
        return server, state, rec

    yield start
    for server in servers:
        server.stop()


def _get(server, path):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{server.port}{path}", timeout=10) as r:
            return r.status, r.headers.get("Content-Type"), r.read()
    except urllib.error.HTTPError as error:
        return error.code, error.headers.get("Content-Type"), error.read()


def _ws(server, query=""):
    return connect(f"ws://127.0.0.1:{server.port}/ws{query}", open_timeout=10)


def _recv_json(ws, kind, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = ws.recv(timeout=deadline - time.monotonic())
        if isinstance(msg, str) and json.loads(msg)["type"] == kind:
            return json.loads(msg)
    raise TimeoutError(kind)


def test_the_page_and_its_files_are_served_without_any_outside_address(served):
    server, _, _ = served()
    status, ctype, body = _get(server, "/")
    assert status == 200 and ctype.startswith("text/html") and b'id="thrust"' in body
    for name in ("app.js", "style.css"):
        status, ctype, _ = _get(server, f"/static/{name}")
        assert status == 200, name
    for path in static_dir().iterdir():
        text = path.read_text()
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text), path
        assert not re.search(r"""(import|url)\s*\(?\s*["']https?://""", text), path
    assert _get(server, "/static/../web.py")[0] == 404
    assert _get(server, "/nothing")[0] == 404


def test_state_and_theory_endpoints_answer_json(served):
    server, state, rec = served()
    state.add_thrust("measured", 1.0, 2e-3)
    state.add_thrust("measured", 1.02, 2e-3)
    status, ctype, body = _get(server, "/api/state")
    assert status == 200 and ctype == "application/json"
    assert json.loads(body)["measured"]["f"] == [2e-3]
    status, _, body = _get(server, "/api/theory?amplitude=0.435")
    assert status == 200 and json.loads(body)["amplitude"] == 0.435
    status, _, body = _get(server, "/api/theory?amplitude=7")
    assert status == 400 and "amplitude" in json.loads(body)["error"]
    assert rec.theory_calls == [0.435]


def test_controls_work_on_loopback_without_a_token(served):
    server, _, rec = served()
    with _ws(server) as ws:
        assert _recv_json(ws, "hello")["controls"] is True
        ws.send(json.dumps({"op": "call", "id": 3, "service": "set_actuation",
                            "args": {"amplitude": 0.4, "angular_frequency": 2.0}}))
        reply = _recv_json(ws, "reply")
    assert reply == {"type": "reply", "id": 3, "service": "set_actuation", "ok": True,
                     "message": "set_actuation done"}
    assert rec.calls == [("set_actuation", {"amplitude": 0.4, "angular_frequency": 2.0})]


def test_with_a_token_the_controls_need_it(served):
    server, _, rec = served(token=TOKEN)
    with _ws(server) as ws:
        hello = _recv_json(ws, "hello")
        assert hello["controls"] is False and "token" in hello["note"]
        ws.send(json.dumps({"op": "call", "id": 1, "service": "start"}))
        assert _recv_json(ws, "reply")["ok"] is False
    with _ws(server, "?token=wrong-token") as ws:
        assert _recv_json(ws, "hello")["controls"] is False
    assert rec.calls == []
    with _ws(server, f"?token={TOKEN}") as ws:
        assert _recv_json(ws, "hello")["controls"] is True
        ws.send(json.dumps({"op": "call", "id": 2, "service": "start"}))
        assert _recv_json(ws, "reply")["ok"] is True
    assert rec.calls == [("start", {})]


def test_unknown_commands_are_refused_and_the_connection_stays(served):
    server, _, rec = served()
    with _ws(server) as ws:
        _recv_json(ws, "hello")
        ws.send("not json")
        assert "bad command" in _recv_json(ws, "reply")["message"]
        ws.send(json.dumps({"op": "call", "id": 1, "service": "format_disk"}))
        assert _recv_json(ws, "reply")["ok"] is False
        ws.send(json.dumps({"op": "call", "id": 2, "service": "stop"}))
        assert _recv_json(ws, "reply")["ok"] is True
    assert rec.calls == [("stop", {})]


def test_beyond_loopback_the_controls_need_a_token():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7")
    assert WebConfig(host="192.0.2.7").controls_enabled is False
    assert WebConfig(host="192.0.2.7", token=TOKEN).controls_enabled is True
    with pytest.raises(ValueError, match="8 characters"):
        WebConfig(token="short")


@pytest.mark.slow
def test_a_slow_client_loses_old_frames_not_memory(served):
    """A client that stops reading holds at most the socket buffers and one write limit."""
    limit = 64 * 1024
    server, state, _ = served(frame_rate_hz=60.0, update_period_s=0.02, write_limit_bytes=limit)
    frame = b"\xff\xd8" + bytes(200_000)
    produced = 400
    # max_queue=1: the client library stops reading the socket once one message waits.
    with connect(f"ws://127.0.0.1:{server.port}/ws", max_queue=1, open_timeout=10,
                 max_size=2**20) as ws:
        deadline = time.monotonic() + 10
        while server.client_count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        for k in range(produced):
            state.set_frame(float(k), frame)
            time.sleep(0.005)
        (stats,) = server.clients()
        assert stats["frames_sent"] < produced // 2, stats
        assert stats["buffered_bytes"] <= limit + len(frame) + 4096, stats
        seqs = []
        deadline = time.monotonic() + 30
        while (not seqs or seqs[-1] < produced) and time.monotonic() < deadline:
            msg = ws.recv(timeout=deadline - time.monotonic())
            if isinstance(msg, bytes):
                n = struct.unpack_from("<I", msg)[0]
                seqs.append(json.loads(msg[4:4 + n])["seq"])
    assert seqs and seqs[-1] == produced  # the newest frame arrives once the client reads
    assert len(seqs) < produced // 2  # the ones it could not take were dropped, not queued
    assert seqs == sorted(seqs)
