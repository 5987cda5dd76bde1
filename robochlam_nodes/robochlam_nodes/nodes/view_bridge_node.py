"""View bridge node: the graph live in Foxglove (WebSocket) and in the built-in dashboard page.

One process, three parts:

* the Foxglove WebSocket server (``view_host:view_port``, loopback by default): every topic of
  the graph, found with ``get_topic_names_and_types()`` and re-scanned every ``scan_period_s``
  so that new topics appear, is advertised with its ros2msg schema; a topic is subscribed from
  DDS raw (``raw=True``) only while a Foxglove client or the dashboard wants it, its messages
  taken in batches every ``intake_period_s`` (no executor callback per sample), and its CDR
  bytes forwarded as they are. The control services (``services``: start, stop, emergency
  stop, set actuation, tare, each only while it exists in the graph) are callable from
  Foxglove's Service Call panel, on a loopback binding only (the protocol has no
  authentication);
* what the standard panels need, made here so the other nodes stay as they are:
  ``tail/markers`` (visualization_msgs/Marker line strips of the measured and predicted shape in
  tail_base) and ``camera/image_raw/compressed`` (JPEG sensor_msgs/CompressedImage, at most
  ``compressed_rate_hz``), each produced only while someone subscribes to it;
* the dashboard page on ``view_host:web_port`` (``robochlam_nodes.view.web``), whose controls
  call the same services; with a token (environment ``ROBOCHLAM_VIEW_TOKEN``, never a
  parameter) they need it, without one they work on a loopback binding only.

Nothing of the graph is changed by watching; a malformed message is counted on /diagnostics and
dropped. It works the same beside a replayed bag (the dashboard's time axis is the messages'
header stamps).
"""

from __future__ import annotations

import functools
import math
import os
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.serde import SerdeError
from sensor_msgs.msg import CompressedImage
from visualization_msgs.msg import Marker

from robochlam_nodes.analysis.analyze import wrench_stamp_and_force_x
from robochlam_nodes.analysis.tail import load_tail_description, paper_tail
from robochlam_nodes.bags.errors import BagError, UnknownMessageTypeError
from robochlam_nodes.bags.messages import deserialize, stamp_seconds
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.nodes.recorder_node import message_class, subscription_qos
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.guard import count_rejected
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import SENSOR, STATE, create_publisher
from robochlam_nodes.view.derive import (
    MEASURED_STYLE,
    PREDICTED_STYLE,
    compressed_image_cdr,
    marker_cdr,
    shape_pixels,
)
from robochlam_nodes.view.errors import DecodeError, SchemaError, ViewError
from robochlam_nodes.view.foxglove_bridge import FoxgloveBridge, FoxgloveConfig
from robochlam_nodes.view.live import LiveState
from robochlam_nodes.view.schemas import message_definition, service_definition
from robochlam_nodes.view.theory import TheoryCache
from robochlam_nodes.view.web import DashboardServer, WebConfig, is_loopback
from robochlam_nodes.vision.calibration import (
    TailCalibration,
    calibration_from_message,
    calibration_to_dict,
)
from robochlam_nodes.vision.errors import CalibrationError

#: Environment variable holding the dashboard token (kept out of parameters and argv).
TOKEN_ENV = "ROBOCHLAM_VIEW_TOKEN"
#: Dashboard control name -> service, relative to the namespace.
CONTROL_SERVICES = {
    "start": topics.START.name,
    "stop": topics.STOP.name,
    "emergency_stop": topics.EMERGENCY_STOP.name,
    "set_actuation": topics.SET_ACTUATION.name,
    "tare": topics.TARE.name,
}
#: Topics the dashboard follows always (small, and Fig. 2 builds up over the whole trial).
ALWAYS = (
    topics.PREDICTION.name, topics.RESIDUALS.name, topics.TAIL_CALIBRATION.name,
    topics.DIAGNOSTICS.name,
)
#: Topics the dashboard follows while a page is open.
WITH_PAGE = (topics.THRUST_MEASURED.name, topics.THRUST_PREDICTED.name, topics.ACTUATION.name,
             topics.SHAPE_MEASURED.name, topics.SHAPE_PREDICTED.name)
IMAGE = topics.IMAGE_RAW.name
COMPRESSED = topics.IMAGE_COMPRESSED.name
MARKERS = topics.TAIL_MARKERS.name
SHAPES = (topics.SHAPE_MEASURED.name, topics.SHAPE_PREDICTED.name)
# Raised by rosbags' generated CDR readers and our field access on a malformed message.
_MALFORMED = (ValueError, IndexError, KeyError, TypeError, AttributeError, struct.error,
              UnicodeDecodeError, SerdeError, DecodeError, CalibrationError, BagError)
_SERVICE_TIMEOUT_S = 15.0
#: History depth of the intake subscriptions by relative topic (others: 20), for one drain.
_DEPTHS = {topics.THRUST_MEASURED.name: 500, topics.GAUGE_READING.name: 500, IMAGE: 2}
# Most messages taken from one subscription per drain (a live publisher cannot hold it).
_DRAIN_LIMIT = 2000


@dataclass(frozen=True, slots=True)
class ViewParams:
    """Parameters of the view bridge node (addresses fixed at start-up)."""

    view_host: str = field(
        default="127.0.0.1",
        metadata=param("address of the Foxglove and dashboard servers (loopback by default)",
                       read_only=True),
    )
    view_port: int = field(
        default=8765, metadata=param("Foxglove WebSocket port (0: any free)", 0, 65535,
                                     read_only=True)
    )
    web_port: int = field(
        default=8080, metadata=param("dashboard port (0: any free)", 0, 65535, read_only=True)
    )
    scan_period_s: float = field(
        default=1.0, metadata=param("period of the search for new topics and services [s]",
                                    0.05, 60.0)
    )
    foxglove_backlog: int = field(
        default=256,
        metadata=param("messages buffered per Foxglove client before the oldest is dropped",
                       1, 100_000, read_only=True),
    )
    compressed_rate_hz: float = field(
        default=15.0, metadata=param("most JPEG frames per second made [Hz]", 0.1, 60.0)
    )
    jpeg_quality: int = field(default=80, metadata=param("JPEG quality", 1, 100))
    intake_period_s: float = field(
        default=0.02, metadata=param("period of the batch take of subscribed messages [s]",
                                     0.005, 1.0, read_only=True)
    )
    page_frame_rate_hz: float = field(
        default=10.0, metadata=param("most frames per second sent to a page [Hz]", 0.1, 60.0,
                                     read_only=True)
    )
    tail_file: str = field(
        default="",
        metadata=param("tail description YAML of the theory curves (empty: the paper's tail)",
                       read_only=True),
    )

    def __post_init__(self) -> None:
        if not self.view_host.strip():
            raise ValueError("view_host must be an address, got an empty string")
        for name in ("scan_period_s", "compressed_rate_hz", "page_frame_rate_hz",
                     "intake_period_s"):
            require_above_zero(name, getattr(self, name))
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {self.jpeg_quality}")


class ViewBridgeNode(Node):
    """Foxglove bridge, derived panel topics and the dashboard (see the module docstring)."""

    def __init__(self, token: str | None = None, **kwargs: Any) -> None:
        super().__init__("view_bridge", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, ViewParams)
        p = self.params.value
        token = token if token is not None else (os.environ.get(TOKEN_ENV) or None)
        self.diagnostics = diag.Diagnostics(self, hardware_id="view")
        self._store = get_typestore()
        self._ns = self.get_namespace().rstrip("/")
        self.state = LiveState(clock=lambda: self.get_clock().now().nanoseconds * 1e-9)
        tail = load_tail_description(p.tail_file) if p.tail_file else paper_tail()
        self._theory = TheoryCache(tail)
        self._theory_warmed: set[float] = set()
        self._topic_types: dict[str, str] = {}
        self._skipped: dict[str, str] = {}
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._service_clients: dict[str, Any] = {}  # service name -> rclpy client
        self._service_types: dict[str, str] = {}
        self._calibration: TailCalibration | None = None
        self._last_frame_s = -math.inf
        self.counts: dict[str, int] = {}
        # Raw subscriptions live on a node no executor spins: a timer takes their messages in
        # batches (``_drain``), far cheaper than one executor callback per 1 kHz sample.
        self._intake = Node("view_bridge_intake", namespace=NAMESPACE, context=self.context,
                            start_parameter_services=False)
        self.foxglove = FoxgloveBridge(FoxgloveConfig(
            host=p.view_host, port=p.view_port, backlog=p.foxglove_backlog,
            services=is_loopback(p.view_host),
        ))
        try:
            self.web = DashboardServer(
                self.state,
                WebConfig(host=p.view_host, port=p.web_port, token=token,
                          frame_rate_hz=p.page_frame_rate_hz),
                call=self.call_control,
                theory=self._theory.curves,
            ).start()
        except ViewError:
            self.foxglove.stop()
            raise
        self._compressed_pub = create_publisher(self, CompressedImage, COMPRESSED, SENSOR)
        self._markers_pub = create_publisher(self, Marker, MARKERS, STATE)
        self._handlers: dict[str, Callable[[bytes], None]] = {
            self._full(topics.THRUST_MEASURED.name):
                functools.partial(self._on_thrust, "measured"),
            self._full(topics.THRUST_PREDICTED.name):
                functools.partial(self._on_thrust, "predicted"),
            self._full(topics.ACTUATION.name): self._decoded(
                "robochlam_msgs/msg/Actuation", self.state.set_actuation),
            self._full(topics.PREDICTION.name): self._decoded(
                "robochlam_msgs/msg/ThrustPrediction", self._on_prediction),
            self._full(topics.RESIDUALS.name): self._decoded(
                "robochlam_msgs/msg/Residuals", self.state.set_residuals),
            topics.DIAGNOSTICS.name: self._decoded(
                "diagnostic_msgs/msg/DiagnosticArray",
                lambda msg: self.state.set_diagnostics(msg.status)),
            self._full(topics.TAIL_CALIBRATION.name): self._on_tail_calibration,
            self._full(topics.SHAPE_MEASURED.name): functools.partial(self._on_shape, "measured"),
            self._full(topics.SHAPE_PREDICTED.name): functools.partial(self._on_shape, "predicted"),
            self._full(IMAGE): self._on_image,
        }
        self._report_addresses(token)
        self._scan()
        self._scan_timer = self.create_timer(p.scan_period_s, self._scan)
        self.create_timer(0.1, self._sync_subscriptions)
        self.create_timer(p.intake_period_s, self._drain)

    # -- names ----------------------------------------------------------------------------------

    def _full(self, name: str) -> str:
        return name if name.startswith("/") else f"{self._ns}/{name}"

    def _report_addresses(self, token: str | None) -> None:
        p = self.params.value
        log = self.get_logger()
        log.info(f"Foxglove WebSocket {self.foxglove.url} | dashboard {self.web.url}")
        if not is_loopback(p.view_host):
            controls = ("need the token" if token else
                        "are off (no token given)")
            log.warning(
                f"the view listens on {p.view_host}, beyond this machine: anyone who reaches it "
                f"can watch the rig; Foxglove service calls are off (that protocol has no "
                f"authentication) and the dashboard controls {controls}"
            )
        self.diagnostics.set("view", diag.OK, "serving", foxglove=self.foxglove.url,
                             dashboard=self.web.url)

    # -- graph discovery ------------------------------------------------------------------------

    def _scan(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._topic_types or topic in self._skipped:
                continue
            if len(types) != 1:
                self._skip(topic, f"several types on one topic: {', '.join(types)}")
                continue
            try:
                definition = message_definition(types[0], self._store)
                message_class(types[0])
            except (SchemaError, UnknownMessageTypeError) as error:
                self._skip(topic, str(error))
                continue
            self._topic_types[topic] = types[0]
            self.foxglove.add_topic(topic, types[0], definition)
        self._scan_services()
        self._report()

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped[topic] = reason
        self.get_logger().warning(f"not bridging {topic}: {reason}")

    def _scan_services(self) -> None:
        present = dict(self.get_service_names_and_types())
        available = []
        for short, relative in CONTROL_SERVICES.items():
            name = self._full(relative)
            types = present.get(name)
            if not types:
                if name in self._service_types:
                    self.foxglove.remove_service(name)
                    del self._service_types[name]
                continue
            srvtype = types[0]
            if name not in self._service_clients or self._service_types.get(name) != srvtype:
                try:
                    cls = message_class(srvtype)
                    definition = service_definition(srvtype, self._store)
                except (SchemaError, UnknownMessageTypeError) as error:
                    self.get_logger().warning(f"not bridging service {name}: {error}")
                    continue
                self._service_clients[name] = self.create_client(cls, name)
                self._service_types[name] = srvtype
                self.foxglove.add_service(
                    name, definition, functools.partial(self._call_cdr, name, cls)
                )
            available.append(short)
        self.state.set_services(available)

    # -- subscriptions on demand ----------------------------------------------------------------

    def wanted_topics(self) -> set[str]:
        """Topics to take from DDS now: Foxglove's, the dashboard's, the derived topics' inputs."""
        wanted = set(self.foxglove.subscribed())
        wanted.update(self._full(t) for t in ALWAYS)
        page = self.web.client_count > 0
        if page:
            wanted.update(self._full(t) for t in WITH_PAGE)
        if page or self._compressed_pub.get_subscription_count() > 0:
            wanted.add(self._full(IMAGE))
        if self._markers_pub.get_subscription_count() > 0:
            wanted.update(self._full(t) for t in SHAPES)
        return wanted

    def _sync_subscriptions(self) -> None:
        wanted = {t for t in self.wanted_topics() if t in self._topic_types}
        for topic in list(self._subscriptions_by_topic):
            if topic not in wanted:
                self._intake.destroy_subscription(self._subscriptions_by_topic.pop(topic))
        for topic in wanted - set(self._subscriptions_by_topic):
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # no publisher yet: the QoS to match is not known
            qos: QoSProfile = subscription_qos(offered, _DEPTHS.get(topic.rsplit(
                self._ns + "/", 1)[-1], 20))
            self._subscriptions_by_topic[topic] = self._intake.create_subscription(
                message_class(self._topic_types[topic]), topic, _never_called, qos, raw=True,
            )

    def _drain(self) -> None:
        """Take every waiting message of every subscription (the intake node is not spun)."""
        image = self._full(IMAGE)
        for topic, sub in list(self._subscriptions_by_topic.items()):
            newest: tuple[bytes, dict[str, int]] | None = None
            for _ in range(_DRAIN_LIMIT):
                with sub.handle:
                    item = sub.handle.take_message(sub.msg_type, sub.raw)
                if item is None:
                    break
                raw, info = item
                if topic == image:
                    # Frames: all go to Foxglove, only the newest is compressed and shown.
                    self.foxglove.log(topic, raw, _received_ns(info))
                    newest = item
                else:
                    self._on_raw(topic, raw, info)
            if newest is not None:
                self._handle(topic, newest[0])

    @property
    def subscribed_topics(self) -> list[str]:
        """Topics taken from DDS now."""
        return sorted(self._subscriptions_by_topic)

    # -- messages -------------------------------------------------------------------------------

    def _on_raw(self, topic: str, raw: bytes, info: dict[str, int] | None = None) -> None:
        self.foxglove.log(topic, raw, _received_ns(info))
        self._handle(topic, raw)

    def _handle(self, topic: str, raw: bytes) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        handler = self._handlers.get(topic)
        if handler is None:
            return
        try:
            handler(raw)
        except _MALFORMED as error:
            count_rejected(self.diagnostics, topic, error)

    def _decoded(self, msgtype: str, use: Callable[[Any], None]) -> Callable[[bytes], None]:
        def handle(raw: bytes) -> None:
            use(deserialize(raw, msgtype, self._store))
        return handle

    def _on_prediction(self, msg: Any) -> None:
        self.state.set_prediction(msg)
        amplitude = round(float(msg.amplitude), 3)
        if amplitude not in self._theory_warmed and 0.0 < amplitude < math.pi / 2:
            # The nonlinear curve takes about a second: have it ready before a page asks.
            self._theory_warmed.add(amplitude)
            threading.Thread(target=self._theory.curves, args=(amplitude,), name="theory",
                             daemon=True).start()

    def _on_thrust(self, which: str, raw: bytes) -> None:
        fast = wrench_stamp_and_force_x(raw)
        if fast is None:
            msg = deserialize(raw, "geometry_msgs/msg/WrenchStamped", self._store)
            fast = stamp_seconds(msg.header.stamp), float(msg.wrench.force.x)
        self.state.add_thrust(which, *fast)

    def _on_tail_calibration(self, raw: bytes) -> None:
        msgtype = self._topic_types.get(self._full(topics.TAIL_CALIBRATION.name), "")
        self._calibration = calibration_from_message(deserialize(raw, msgtype, self._store))
        self.state.set_calibration(calibration_to_dict(self._calibration))

    def _on_shape(self, which: str, raw: bytes) -> None:
        shape = deserialize(raw, "robochlam_msgs/msg/TailShape", self._store)
        if self._markers_pub.get_subscription_count() > 0:
            marker = marker_cdr(shape, MEASURED_STYLE if which == "measured" else PREDICTED_STYLE,
                                self._store)
            if marker is not None:
                self._markers_pub.publish(marker)
        if self.web.client_count > 0 and self._calibration is not None:
            pixels = shape_pixels(self._calibration, shape.x, shape.y) if shape.valid else None
            self.state.set_shape(which, stamp_seconds(shape.header.stamp), pixels,
                                 bool(shape.valid))

    def _on_image(self, raw: bytes) -> None:
        p = self.params.value
        now = time.monotonic()
        if now - self._last_frame_s < 1.0 / p.compressed_rate_hz:
            return
        self._last_frame_s = now
        image = deserialize(raw, "sensor_msgs/msg/Image", self._store)
        cdr, jpeg = compressed_image_cdr(image, p.jpeg_quality, self._store)
        if self._compressed_pub.get_subscription_count() > 0:
            self._compressed_pub.publish(cdr)
        self.state.set_frame(stamp_seconds(image.header.stamp), jpeg)

    # -- services -------------------------------------------------------------------------------

    def _call(self, name: str, request: Any) -> Any:
        """Call a graph service from any thread but the executor's; returns the response."""
        client = self._service_clients.get(name)
        if client is None or not client.service_is_ready():
            raise ViewError(f"service {name} is not available")
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(_SERVICE_TIMEOUT_S):
            future.cancel()
            raise ViewError(f"service {name} did not answer within {_SERVICE_TIMEOUT_S:g} s")
        if future.exception() is not None:
            raise ViewError(f"service {name} failed: {future.exception()}")
        return future.result()

    def _call_cdr(self, name: str, cls: Any, payload: bytes) -> bytes:
        """A Foxglove service call: CDR request in, CDR response out."""
        try:
            request = deserialize_message(payload, cls.Request)
        except Exception:  # rclpy raises a bare RuntimeError-like type for short buffers
            if len(payload) > 4:
                raise
            # An empty request (std_srvs/Trigger) may come as the encapsulation header alone.
            request = cls.Request()
        self.get_logger().info(f"Foxglove client calls {name}")
        return serialize_message(self._call(name, request))

    def call_control(self, control: str, args: dict[str, Any]) -> dict[str, Any]:
        """A dashboard control: call its service with ``args`` (request fields by name).

        Returns:
            ``{"ok": bool, "message": str}`` from the response (``success``, ``message``).

        Raises:
            ViewError: If the service is not in the graph or does not answer.
            ValueError: For an unknown control or a field the request does not have.
        """
        if control not in CONTROL_SERVICES:
            raise ValueError(f"unknown control {control!r}")
        name = self._full(CONTROL_SERVICES[control])
        srvtype = self._service_types.get(name)
        if srvtype is None:
            raise ViewError(f"{control}: service {name} is not in the graph")
        cls: Any = message_class(srvtype)
        request = cls.Request()
        fields = request.get_fields_and_field_types()
        for key, value in args.items():
            if key not in fields:
                raise ValueError(f"{control}: the request has no field {key!r}")
            kind = fields[key]
            if kind == "boolean":
                setattr(request, key, bool(value))
            elif kind in ("double", "float"):
                number = float(value)
                if not math.isfinite(number):
                    raise ValueError(f"{control}: {key} must be finite, got {value!r}")
                setattr(request, key, number)
            else:
                raise ValueError(f"{control}: field {key!r} of type {kind} is not settable here")
        self.get_logger().info(f"dashboard calls {name} {args or ''}")
        response = self._call(name, request)
        return {"ok": bool(getattr(response, "success", True)),
                "message": str(getattr(response, "message", ""))}

    # -- diagnostics and shutdown ---------------------------------------------------------------

    def _report(self) -> None:
        if self.diagnostics.level("view") == diag.WARN:
            return
        self.diagnostics.set(
            "view", diag.OK,
            f"{len(self._topic_types)} topics advertised, {len(self._subscriptions_by_topic)} "
            f"taken from DDS, {self.web.client_count} page(s) open",
            foxglove=self.foxglove.url, dashboard=self.web.url,
            services=", ".join(self.foxglove.services) or "none",
            skipped=len(self._skipped),
        )

    def destroy_node(self) -> None:
        """Stop both servers, then destroy the nodes."""
        self.web.stop()
        self.foxglove.stop()
        self._intake.destroy_node()
        super().destroy_node()


def _never_called(_msg: bytes) -> None:
    """Callback of the intake subscriptions (their node is never spun)."""


def _received_ns(info: dict[str, int] | None) -> int:
    """The middleware's reception stamp [ns] of a sample, else the system clock now."""
    stamp = int(info.get("received_timestamp", 0)) if info else 0
    return stamp if stamp > 0 else time.time_ns()


#: The node class of this module (``robochlam run --view`` starts it).
NODE = ViewBridgeNode


def main(args: list[str] | None = None) -> int:
    """Run the view bridge alone (``--ros-args -p view_port:=...``)."""
    return node_main(ViewBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
