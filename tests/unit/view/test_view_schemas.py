"""ros2msg definitions for Foxglove: concatenated like rosbag2/mcap, decodable by other tools."""

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.view.errors import SchemaError
from robochlam_nodes.view.schemas import (
    message_definition,
    parse_srv,
    service_definition,
    service_typestore,
)


def test_message_definition_concatenates_every_dependency():
    text = message_definition("geometry_msgs/msg/WrenchStamped")
    assert text.startswith("std_msgs/Header header\ngeometry_msgs/Wrench wrench\n")
    for dependency in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench",
                       "geometry_msgs/Vector3"):
        assert f"\nMSG: {dependency}\n" in text


def test_a_robochlam_message_decodes_from_its_definition_alone():
    """What Foxglove does: decode CDR with only the advertised schema (no robochlam_msgs)."""
    text = message_definition("robochlam_msgs/msg/TailShape")
    decode = generate_dynamic("robochlam_msgs/msg/TailShape", text)["robochlam_msgs/msg/TailShape"]
    raw = serialize(make("robochlam_msgs/msg/TailShape", header=header(12.5, "tail_base"),
                         source="camera", length=0.2, valid=True, s=np.array([0.0, 0.1]),
                         x=np.array([0.0, 0.1]), y=np.array([0.0, 0.004])))
    msg = decode(raw)
    assert msg.header.frame_id == "tail_base"
    assert msg.source == "camera" and msg.valid
    assert list(msg.y) == [0.0, 0.004]


def test_unknown_message_type_is_a_schema_error():
    with pytest.raises(SchemaError, match="no definition"):
        message_definition("nobody_msgs/msg/Nothing")


def test_trigger_service_has_an_empty_request_and_its_response_fields():
    d = service_definition("std_srvs/srv/Trigger")
    assert (d.request_type, d.response_type) == ("std_srvs/srv/Trigger_Request",
                                                "std_srvs/srv/Trigger_Response")
    assert d.request == ""
    assert d.response.split() == ["bool", "success", "string", "message"]


def test_robochlam_service_definitions_come_from_the_srv_files():
    d = service_definition("robochlam_msgs/srv/SetActuation")
    assert "float64 amplitude" in d.request and "bool start" in d.request
    assert "bool success" in d.response and "amplitude" not in d.response


def test_service_parts_stay_out_of_the_project_typestore():
    service_definition("robochlam_msgs/srv/Tare")
    assert "robochlam_msgs/msg/Tare_Request" not in get_typestore().types
    assert "robochlam_msgs/msg/Tare_Request" in service_typestore().types
    raw = serialize(make("robochlam_msgs/msg/Tare_Request", store=service_typestore(),
                         duration=2.0, end_of_trial=True), service_typestore())
    assert raw[:4] == b"\x00\x01\x00\x00"


def test_srv_text_needs_exactly_one_separator():
    assert parse_srv("int32 a\n---\nint32 b\n") == ("int32 a\n", "int32 b\n")
    with pytest.raises(SchemaError, match="exactly one"):
        parse_srv("int32 a\n")
    with pytest.raises(SchemaError, match="pkg/srv/Type"):
        service_definition("std_srvs/msg/Trigger")
    with pytest.raises(SchemaError, match=r"no \.srv file"):
        service_definition("nobody_srvs/srv/Nothing")
