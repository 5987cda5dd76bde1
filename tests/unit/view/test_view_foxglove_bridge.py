"""The Foxglove server wrapper: schemas advertised, bytes forwarded, services, bounded queues."""

import os
import struct
import time

import pytest
from foxglove_client import FoxgloveClient
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from robochlam_nodes.bags.messages import deserialize, header, make, serialize
from robochlam_nodes.view.foxglove_bridge import FoxgloveBridge, FoxgloveConfig
from robochlam_nodes.view.schemas import message_definition, service_definition

THRUST = "/robochlam/thrust/measured"
WRENCH = "geometry_msgs/msg/WrenchStamped"


@pytest.fixture
def bridge():
    bridges = []

    def start(**config):
        b = FoxgloveBridge(FoxgloveConfig(port=0, **config))
        bridges.append(b)
        return b

    yield start
    for b in bridges:
        b.stop()


def _wait(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def test_topics_are_advertised_with_their_ros2msg_schema_and_bytes_pass_unchanged(bridge):
    b = bridge()
    b.add_topic(THRUST, WRENCH, message_definition(WRENCH))
    raw = serialize(make(WRENCH, header=header(4.5, "swimmer_body")))
    with FoxgloveClient(b.url) as client:
        client.wait_for_channels([THRUST], 10)
        channel = client.channels[THRUST]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
        assert channel["schemaName"] == WRENCH
        assert channel["schema"] == message_definition(WRENCH)
        assert b.subscribed() == set()
        client.subscribe([THRUST])
        _wait(lambda: b.subscribed() == {THRUST})
        b.log(THRUST, raw, 123_456_789)
        (message,) = client.collect({THRUST: 1}, 10)[THRUST]
    assert message.payload == raw and message.log_time_ns == 123_456_789
    assert deserialize(message.payload, WRENCH).header.frame_id == "swimmer_body"
    _wait(lambda: b.subscribed() == set())  # the client left


@pytest.mark.parametrize(("offered", "chosen"), [
    (["foxglove.websocket.v1"], "foxglove.websocket.v1"),  # ws-protocol, older Lichtblick
    (["foxglove.sdk.v1"], "foxglove.sdk.v1"),
    (["foxglove.websocket.v1", "foxglove.sdk.v1"], "foxglove.sdk.v1"),
])
def test_both_names_of_the_protocol_connect_and_get_the_same_messages(bridge, offered, chosen):
    b = bridge()
    b.add_topic(THRUST, WRENCH, message_definition(WRENCH))
    raw = serialize(make(WRENCH, header=header(4.5, "swimmer_body")))
    with FoxgloveClient(b.url, subprotocols=offered) as client:
        assert client.subprotocol == chosen
        client.wait_for_channels([THRUST], 10)
        assert client.server_info["capabilities"] == ["services"]
        assert client.channels[THRUST]["schema"] == message_definition(WRENCH)
        client.subscribe([THRUST])
        _wait(lambda: b.subscribed() == {THRUST})
        b.log(THRUST, raw, 42)
        (message,) = client.collect({THRUST: 1}, 10)[THRUST]
    assert (message.payload, message.log_time_ns) == (raw, 42)
    _wait(lambda: b.subscribed() == set())


def test_the_sdks_newer_subprotocol_still_reaches_the_sdk(bridge):
    b = bridge()
    with connect(b.url, subprotocols=["foxglove.sdk.v1.1"], open_timeout=10) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1.1"
        assert '"op":"serverInfo"' in ws.recv(timeout=10)


@pytest.mark.parametrize("offered", [["x.other"], None])
def test_a_client_offering_no_foxglove_subprotocol_is_refused_with_400(bridge, offered):
    b = bridge()
    with pytest.raises(InvalidStatus, match="400"):
        with connect(b.url, subprotocols=offered, open_timeout=10):
            pass


def test_services_take_and_give_cdr_and_failures_reach_the_client(bridge):
    b = bridge()
    calls = []

    def ok(payload):
        calls.append(payload)
        return serialize(make("std_msgs/msg/String", data="done"))

    def broken(_payload):
        raise RuntimeError("no motor")

    trigger = service_definition("std_srvs/srv/Trigger")
    b.add_service("/robochlam/actuator/start", trigger, ok)
    b.add_service("/robochlam/actuator/stop", trigger, broken)
    with FoxgloveClient(b.url) as client:
        client.wait_for_services(["/robochlam/actuator/start", "/robochlam/actuator/stop"], 10)
        service = client.services["/robochlam/actuator/start"]
        assert service["type"] == "std_srvs/srv/Trigger"
        assert service["response"]["schemaName"] == "std_srvs/srv/Trigger_Response"
        answer = client.call("/robochlam/actuator/start", b"\x00\x01\x00\x00", 10)
        assert deserialize(answer, "std_msgs/msg/String").data == "done"
        with pytest.raises(RuntimeError, match="failed"):
            client.call("/robochlam/actuator/stop", b"\x00\x01\x00\x00", 10)
        b.remove_service("/robochlam/actuator/stop")
        deadline = time.monotonic() + 10
        while "/robochlam/actuator/stop" in client.services and time.monotonic() < deadline:
            client.pump(0.2)
        assert "/robochlam/actuator/stop" not in client.services
    assert calls == [b"\x00\x01\x00\x00"]


def test_no_services_are_offered_when_they_are_switched_off(bridge):
    b = bridge(services=False)
    b.add_service("/robochlam/actuator/start", service_definition("std_srvs/srv/Trigger"),
                  lambda _p: b"")
    assert b.services == []


def _rss_bytes():
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
def test_a_client_that_does_not_read_costs_a_bounded_backlog_not_memory(bridge):
    b = bridge(backlog=8)
    topic = "/robochlam/camera/image_raw"
    b.add_topic(topic, "sensor_msgs/msg/Image", message_definition("sensor_msgs/msg/Image"))
    payload = bytes(1_000_000)
    # max_queue=1: the client library stops reading the socket once one message waits.
    with connect(b.url, subprotocols=["foxglove.sdk.v1"], max_queue=1, max_size=2**21,
                 open_timeout=10, compression=None) as ws:
        import json
        ws.recv(timeout=10)  # serverInfo
        channel = None
        while channel is None:
            msg = json.loads(ws.recv(timeout=10))
            if msg.get("op") == "advertise":
                channel = msg["channels"][0]["id"]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]}))
        _wait(lambda: b.subscribed() == {topic})
        before = _rss_bytes()
        for k in range(400):  # 400 MB offered to a client that reads nothing
            b.log(topic, payload, k)
        time.sleep(0.5)
        grown = _rss_bytes() - before
        assert grown < 120_000_000, f"resident memory grew by {grown / 1e6:.0f} MB"
        # once it reads again it gets recent messages, the old ones were dropped
        times = []
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=1.0)
            except TimeoutError:
                break
            if isinstance(frame, bytes) and frame[0] == 1:
                times.append(struct.unpack_from("<Q", frame, 5)[0])
    assert times and times[-1] == 399
    assert len(times) < 200
