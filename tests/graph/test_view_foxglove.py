"""The Foxglove bridge beside the running virtual graph, seen by a protocol client of our own."""

import math
import time

import cv2
import numpy as np
import pytest
from foxglove_client import FoxgloveClient
from mcap_ros2._dynamic import generate_dynamic
from view_harness import view_graph

from robochlam_nodes.bags.messages import deserialize, make, serialize, stamp_seconds
from robochlam_nodes.ehd import methods
from robochlam_nodes.view.derive import LINE_STRIP
from robochlam_nodes.view.layout import build_layout, layout_topics
from robochlam_nodes.view.schemas import (
    message_definition,
    service_definition,
    service_typestore,
)

NS = "/robochlam"
THRUST = f"{NS}/thrust/measured"
COMPRESSED = f"{NS}/camera/image_raw/compressed"
PREDICTION = f"{NS}/model/prediction"
MARKERS = f"{NS}/tail/markers"
ACTUATION = f"{NS}/actuator/actuation"


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    with view_graph(tmp_path_factory.mktemp("view_graph")) as running:
        yield running


@pytest.mark.graph
@pytest.mark.timeout(180)
def test_thrust_and_compressed_frames_decode_from_the_bridge(graph):
    _, url = graph
    with FoxgloveClient(url) as client:
        client.wait_for_channels([THRUST, COMPRESSED], 90)
        # every topic of the committed Foxglove layout is there
        client.wait_for_channels(sorted(layout_topics(build_layout())), 30)
        assert client.server_info["capabilities"] == ["services"]
        thrust = client.channels[THRUST]
        assert thrust["schemaName"] == "geometry_msgs/msg/WrenchStamped"
        assert thrust["schema"] == message_definition("geometry_msgs/msg/WrenchStamped")
        assert client.channels[COMPRESSED]["schemaName"] == "sensor_msgs/msg/CompressedImage"
        client.subscribe([THRUST, COMPRESSED])
        got = client.collect({THRUST: 50, COMPRESSED: 3}, 90)
    wrenches = [deserialize(m.payload, "geometry_msgs/msg/WrenchStamped") for m in got[THRUST]]
    assert {w.header.frame_id for w in wrenches} == {"swimmer_body"}
    forces = [w.wrench.force.x for w in wrenches]
    assert all(math.isfinite(f) for f in forces) and len(set(forces)) > 1
    stamps = [stamp_seconds(w.header.stamp) for w in wrenches]
    assert stamps == sorted(stamps)
    for message in got[COMPRESSED]:
        image = deserialize(message.payload, "sensor_msgs/msg/CompressedImage")
        assert image.format == "jpeg"
        pixels = cv2.imdecode(np.asarray(image.data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert pixels.shape[:2] == (480, 720)


@pytest.mark.graph
@pytest.mark.timeout(180)
def test_robochlam_messages_decode_from_the_advertised_schema_and_markers_are_line_strips(graph):
    _, url = graph
    with FoxgloveClient(url) as client:
        client.wait_for_channels([PREDICTION, MARKERS], 90)
        channel = client.channels[PREDICTION]
        decode = generate_dynamic(channel["schemaName"], channel["schema"])[channel["schemaName"]]
        client.subscribe([PREDICTION, MARKERS])
        got = client.collect({PREDICTION: 3, MARKERS: 6}, 90)
    for message in got[PREDICTION]:
        prediction = decode(message.payload)  # no robochlam_msgs: the schema text only
        assert prediction.method in methods.METHODS
        assert prediction.dimensionless_length == pytest.approx(2.20, abs=0.01)
    markers = [deserialize(m.payload, "visualization_msgs/msg/Marker") for m in got[MARKERS]]
    assert {m.type for m in markers} == {LINE_STRIP}
    assert {m.header.frame_id for m in markers} == {"tail_base"}
    assert {m.ns for m in markers} == {"measured", "predicted"}
    for marker in markers:
        xs = [p.x for p in marker.points]
        assert len(xs) >= 2 and max(xs) == pytest.approx(0.2, rel=0.15)  # a 20 cm tail


@pytest.mark.graph
@pytest.mark.timeout(180)
def test_set_actuation_is_callable_through_the_bridge(graph):
    _, url = graph
    store = service_typestore()
    definition = service_definition("robochlam_msgs/srv/SetActuation")
    name = f"{NS}/actuator/set_actuation"
    with FoxgloveClient(url) as client:
        client.wait_for_services([name, f"{NS}/actuator/start", f"{NS}/actuator/stop",
                                  f"{NS}/strain_gauge/tare"], 90)
        assert client.services[name]["request"]["schema"] == definition.request
        client.wait_for_channels([ACTUATION], 30)
        request = serialize(make("robochlam_msgs/msg/SetActuation_Request", store=store,
                                 amplitude=0.3, angular_frequency=2.5, ramp_time=0.5,
                                 start=True), store)
        answer = deserialize(client.call(name, request, 30),
                             "robochlam_msgs/msg/SetActuation_Response", store)
        assert answer.success, answer.message
        client.subscribe([ACTUATION])
        seen = []
        deadline = time.monotonic() + 30
        while not seen or seen[-1].angular_frequency != 2.5:  # it ramps to the new value
            assert time.monotonic() < deadline, f"omega still {seen[-1].angular_frequency}"
            got = client.collect({ACTUATION: 1}, 30)
            seen += [deserialize(m.payload, "robochlam_msgs/msg/Actuation")
                     for m in got[ACTUATION]]
    assert seen[-1].amplitude == 0.3
