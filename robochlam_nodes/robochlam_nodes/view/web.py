"""The dashboard's HTTP and WebSocket server (the ``websockets`` library, one asyncio thread).

One port serves the page (``/``, its script and style from ``static/``, no CDN, no library),
``/api/state`` (one update as JSON), ``/api/theory?amplitude=A0`` (calF-calL theory curves),
``/api/clients`` (per-client counters) and the WebSocket ``/ws`` the page keeps open. Every
``update_period_s`` each client gets one JSON update (thrust since its cursor, the latest state)
and, at most ``frame_rate_hz`` times a second, the latest camera frame as a binary message
(4-byte little-endian header length, a JSON header with the shapes of the frame's own time,
the JPEG bytes).

Bounded per client: a client's sender waits on the socket (``websockets`` applies back-pressure
above ``write_limit`` buffered bytes), and what it missed meanwhile is summed up in its next
update or skipped (frames, counted); nothing queues per client (see ``live``).

Controls (start, stop, emergency stop, set actuation, tare) are commands on the WebSocket
(``{"op": "call", "id": n, "service": name, "args": {...}}``). They are accepted only when the
server was started with a token and the page's ``/ws?token=...`` matches it, or, without a
token, when the server is bound to a loopback address.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import math
import mimetypes
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from robochlam_nodes.view.errors import ViewError
from robochlam_nodes.view.live import Cursor, LiveState

#: Control commands the page may send, by short name.
CONTROLS = ("start", "stop", "emergency_stop", "set_actuation", "tare")
ServiceCall = Callable[[str, dict[str, Any]], dict[str, Any]]
TheorySource = Callable[[float], dict[str, Any]]


def static_dir() -> Path:
    """Folder of the page's files (``index.html``, ``app.js``, ``style.css``)."""
    return Path(str(resources.files("robochlam_nodes.view"))) / "static"


def is_loopback(host: str) -> bool:
    """True for a loopback address or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True, slots=True)
class WebConfig:
    """Where the dashboard listens and how often it updates.

    Attributes:
        host: Interface address (loopback by default).
        port: TCP port (0: any free one).
        token: Secret the page must give for the controls (None: controls on loopback only).
        update_period_s: Time between two JSON updates to a client [s].
        frame_rate_hz: Most camera frames per second sent to a client [Hz].
        write_limit_bytes: Buffered bytes per client above which its sender waits.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None
    update_period_s: float = 0.1
    frame_rate_hz: float = 10.0
    write_limit_bytes: int = 256 * 1024

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in [0, 65535], got {self.port}")
        if not (math.isfinite(self.update_period_s) and 0.01 <= self.update_period_s <= 10.0):
            raise ValueError(f"update_period_s must be in [0.01, 10] s, got {self.update_period_s}")
        if not (math.isfinite(self.frame_rate_hz) and 0.1 <= self.frame_rate_hz <= 60.0):
            raise ValueError(f"frame_rate_hz must be in [0.1, 60] Hz, got {self.frame_rate_hz}")
        if self.write_limit_bytes < 1024:
            raise ValueError(f"write_limit_bytes must be >= 1024, got {self.write_limit_bytes}")
        if self.token is not None and len(self.token) < 8:
            raise ValueError("a dashboard token must have at least 8 characters")

    @property
    def controls_enabled(self) -> bool:
        """True if some client may use the controls (a token, or a loopback binding)."""
        return self.token is not None or is_loopback(self.host)


@dataclass(eq=False)  # hashed by identity: one per connection
class _Client:
    cursor: Cursor
    controls: bool
    connection: ServerConnection
    calls: int = 0
    refused: int = 0

    def stats(self) -> dict[str, Any]:
        transport = self.connection.transport
        return {
            "controls": self.controls,
            "updates_sent": self.cursor.updates_sent,
            "frames_sent": self.cursor.frames_sent,
            "frames_skipped": self.cursor.frames_skipped,
            "buffered_bytes": transport.get_write_buffer_size() if transport else 0,
            "calls": self.calls,
            "refused": self.refused,
        }


@dataclass
class DashboardServer:
    """Serves the page and its WebSocket from a thread of its own (start/stop)."""

    state: LiveState
    config: WebConfig
    call: ServiceCall
    theory: TheorySource
    _thread: threading.Thread | None = field(default=None, repr=False)
    _loop: asyncio.AbstractEventLoop | None = field(default=None, repr=False)
    _stop: asyncio.Event | None = field(default=None, repr=False)
    _server: Server | None = field(default=None, repr=False)
    _clients: set[Any] = field(default_factory=set, repr=False)
    _error: BaseException | None = field(default=None, repr=False)
    port: int = 0

    # -- life cycle -----------------------------------------------------------------------------

    def start(self, timeout_s: float = 10.0) -> DashboardServer:
        """Bind and serve; returns once listening.

        Raises:
            ViewError: If the port cannot be bound.
        """
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), name="dashboard",
                                        daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise ViewError(f"the dashboard did not start within {timeout_s} s")
        if self._error is not None:
            raise ViewError(
                f"cannot serve the dashboard on {self.config.host}:{self.config.port}: "
                f"{self._error}"
            )
        return self

    @property
    def url(self) -> str:
        """``http://host:port/`` of the page."""
        return f"http://{self.config.host}:{self.port}/"

    @property
    def client_count(self) -> int:
        """Pages connected now."""
        return len(self._clients)

    def clients(self) -> list[dict[str, Any]]:
        """Counters of every connected page (frames sent and skipped, buffered bytes, ...)."""
        return [c.stats() for c in list(self._clients)]

    def stop(self, timeout_s: float = 10.0) -> None:
        """Close every connection and the listening socket, then end the thread."""
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _run(self, ready: threading.Event) -> None:
        try:
            asyncio.run(self._main(ready))
        except BaseException as error:  # reported to start() through ready
            self._error = error
            ready.set()

    async def _main(self, ready: threading.Event) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            self._server = await serve(
                self._handle,
                self.config.host,
                self.config.port,
                process_request=self._process_request,
                compression=None,  # JPEG and short JSON gain nothing from deflate
                write_limit=self.config.write_limit_bytes,
                max_size=64 * 1024,  # commands from the page are small
                server_header="robochlam",
            )
        except OSError as error:
            self._error = error
            ready.set()
            return
        self.port = int(next(iter(self._server.sockets)).getsockname()[1])
        ready.set()
        try:
            await self._stop.wait()
        finally:
            self._server.close()
            await self._server.wait_closed()

    # -- HTTP -----------------------------------------------------------------------------------

    async def _process_request(self, connection: ServerConnection, request: Request
                               ) -> Response | None:
        url = urlsplit(request.path)
        if url.path == "/ws":
            return None  # the WebSocket handshake goes on
        if url.path in ("/", "/index.html"):
            return self._file("index.html")
        if url.path.startswith("/static/"):
            return self._file(url.path.removeprefix("/static/"))
        if url.path == "/api/state":
            return _json(200, self.state.snapshot())
        if url.path == "/api/clients":
            return _json(200, {"clients": self.clients()})
        if url.path == "/api/theory":
            query = parse_qs(url.query)
            try:
                amplitude = float(query.get("amplitude", ["nan"])[0])
                if not (math.isfinite(amplitude) and 0.0 < amplitude < math.pi / 2):
                    raise ValueError(f"amplitude must be in (0, pi/2) rad, got {amplitude}")
                curves = await asyncio.to_thread(self.theory, amplitude)
            except ValueError as error:
                return _json(400, {"error": str(error)})
            return _json(200, curves)
        return _text(404, "not found\n")

    def _file(self, name: str) -> Response:
        root = static_dir().resolve()
        path = (root / name).resolve()
        if root not in path.parents or not path.is_file():
            return _text(404, "not found\n")
        ctype = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        if ctype.startswith("text/") or ctype.endswith("javascript"):
            ctype += "; charset=utf-8"
        return _response(200, ctype, path.read_bytes())

    # -- WebSocket ------------------------------------------------------------------------------

    def _allowed(self, request: Request | None) -> bool:
        if not self.config.controls_enabled:
            return False
        if self.config.token is None:
            return True
        given = ""
        if request is not None:
            given = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        return hmac.compare_digest(given.encode(), self.config.token.encode())

    def _controls_note(self, allowed: bool) -> str:
        if allowed:
            return ""
        if not self.config.controls_enabled:
            return "controls are off: the server is not on loopback and has no token"
        return "controls need the token given at start (open the page with ?token=...)"

    async def _handle(self, connection: ServerConnection) -> None:
        allowed = self._allowed(connection.request)
        client = _Client(Cursor(), allowed, connection)
        self._clients.add(client)
        sender = asyncio.create_task(self._send_loop(client))
        try:
            await connection.send(json.dumps({
                "type": "hello", "controls": allowed, "note": self._controls_note(allowed),
                "controls_list": list(CONTROLS),
            }))
            async for message in connection:
                if isinstance(message, str):
                    await self._command(client, message)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self._clients.discard(client)

    async def _send_loop(self, client: _Client) -> None:
        period = self.config.update_period_s
        frame_period = 1.0 / self.config.frame_rate_hz
        loop = asyncio.get_running_loop()
        next_frame = 0.0
        try:
            while True:
                await client.connection.send(json.dumps(self.state.update_for(client.cursor)))
                now = loop.time()
                if now >= next_frame:
                    frame = self.state.frame_for(client.cursor)
                    if frame is not None:
                        head = json.dumps({"seq": frame.seq, "stamp": frame.stamp_s,
                                           "shapes": self.state.shapes_near(frame.stamp_s)}
                                          ).encode()
                        await client.connection.send(
                            struct.pack("<I", len(head)) + head + frame.jpeg
                        )
                        next_frame = now + frame_period
                await asyncio.sleep(period)
        except ConnectionClosed:
            return

    async def _command(self, client: _Client, text: str) -> None:
        try:
            request = json.loads(text)
            call_id = request.get("id")
            name = request["service"]
            args = request.get("args") or {}
            if request.get("op") != "call" or name not in CONTROLS or not isinstance(args, dict):
                raise ValueError(f"unknown command {request.get('op')!r} {name!r}")
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            await client.connection.send(json.dumps(
                {"type": "reply", "id": None, "ok": False, "message": f"bad command: {error}"}
            ))
            return
        if not client.controls:
            client.refused += 1
            reply = {"ok": False, "message": self._controls_note(False)}
        else:
            client.calls += 1
            try:
                reply = await asyncio.to_thread(self.call, name, args)
            except (ValueError, ViewError) as error:
                reply = {"ok": False, "message": str(error)}
        await client.connection.send(json.dumps({"type": "reply", "id": call_id,
                                                 "service": name, **reply}))


def _response(status: int, ctype: str, body: bytes) -> Response:
    reason = {200: "OK", 400: "Bad Request", 404: "Not Found"}.get(status, "")
    headers = Headers([
        ("Content-Type", ctype), ("Content-Length", str(len(body))),
        ("Cache-Control", "no-store"), ("X-Content-Type-Options", "nosniff"),
    ])
    return Response(status, reason, headers, body)


def _json(status: int, data: Any) -> Response:
    return _response(status, "application/json", json.dumps(data).encode())


def _text(status: int, text: str) -> Response:
    return _response(status, "text/plain; charset=utf-8", text.encode())
