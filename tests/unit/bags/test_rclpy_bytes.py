"""Bytes no one here wrote: rclpy's own ``serialize_message`` read by the project's one decoder.

rclpy (rmw_fastrtps ``rmw_serialize``) hands out a buffer as long as Fast CDR's size estimate,
which may go on past the last field with alignment bytes it never writes (their content is
whatever the allocator left); Fast DDS rounds a payload up to 4 bytes. These tests serialize
every type the project reads with rclpy, overwrite what lies after the last field with
non-zero garbage, and read it back through ``bags.messages.deserialize``, through bags (mcap and
sqlite3) read by the project's reader, rosbags and the mcap reader, and check that real
trailing data is refused with a reason.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Vector3, WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import Bool, Header, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker

import robochlam_msgs.msg as robochlam_msgs
from robochlam_nodes.bags.errors import BagFormatError
from robochlam_nodes.bags.messages import deserialize, fastcdr_estimate, serialize
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.bags.typestore import get_typestore, robochlam_types
from robochlam_nodes.bags.writer import BagRecorder
from robochlam_nodes.ros.cdr import CdrLengthError, JointStatePacker

GARBAGE = 0xA5


def _type_name(msg) -> str:
    module = type(msg).__module__.split(".")[0]
    return f"{module}/msg/{type(msg).__name__}"


def _joint(frame: str = "", names=(), position=(), velocity=(), effort=()) -> JointState:
    return JointState(header=Header(frame_id=frame), name=list(names), position=list(position),
                      velocity=list(velocity), effort=list(effort))


def _robochlam_cases():
    """Every robochlam_msgs type as built (empty sequences), and some with content."""
    cases = [getattr(robochlam_msgs, name.rsplit("/", 1)[1])() for name in robochlam_types()]
    s = list(np.linspace(0.0, 0.2, 5))
    cases += [
        robochlam_msgs.TailShape(source="camera", length=0.2, valid=True, confidence=0.9,
                                 s=s, x=s, y=s),
        robochlam_msgs.TailShape(source="camera", reason="tail out of frame", valid=False),
        robochlam_msgs.Actuation(amplitude=0.435, state=2, cycle=7,
                                 harmonic_amplitudes=[0.435, 1e-3, 2e-4]),
    ]
    return cases


CASES = [
    # The actuator's joint state: one joint, position and velocity, no effort.
    _joint("", ["tail_base"], [0.1], [0.2]),
    *(_joint("f" * n) for n in range(8)),  # empty sequences after every header alignment
    _joint("swimmer_body", ["a", "bc"], [1.0, 2.0]),
    _joint("", ["tail_base"], [0.1], [0.2], [0.3]),
    WrenchStamped(header=Header(frame_id="swimmer_body")),
    Image(header=Header(frame_id="camera"), height=1, width=3, encoding="mono8", step=3,
          data=b"\x01\x02\x03"),
    Image(),
    CameraInfo(distortion_model="plumb_bob", d=[0.1, -0.2, 0.0, 0.0, 0.01]),
    CameraInfo(),
    DiagnosticArray(),
    DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name="robochlam/comparator",
                                             message="settling",
                                             values=[KeyValue(key="cycles", value="3")])]),
    CompressedImage(format="jpeg", data=b"\xff\xd8\xff"),
    Marker(ns="tail", points=[Point(x=1.0)]),
    Marker(),
    TFMessage(),
    Bool(),  # a fixed-size type: Fast DDS rounds it to 8 bytes
    *_robochlam_cases(),
]
IDS = [f"{_type_name(m).rsplit('/', 1)[1]}-{k}" for k, m in enumerate(CASES)]


def _typestore_msg(msg):
    """The typestore's message of rclpy's bytes (rosbags' generated decoder, no length check)."""
    store = get_typestore()
    msgdef = store.get_msgdef(_type_name(msg))
    decoded, _ = msgdef.deserialize_cdr_le(serialize_message(msg)[4:], 0, msgdef.cls, store)
    return decoded


def _exact_length(msg) -> int:
    """The message's CDR length without any padding after the last field (rosbags writes it)."""
    return len(serialize(_typestore_msg(msg)))


def _with_garbage(raw: bytes, exact: int) -> bytes:
    """rclpy's bytes with every byte after the last field set to non-zero garbage."""
    return raw[:exact] + bytes([GARBAGE]) * (len(raw) - exact)


def test_rclpy_serializes_the_actuators_joint_state_with_four_bytes_after_its_last_field():
    msg = _joint("", ["tail_base"], [0.1], [0.2])
    raw = serialize_message(msg)
    assert len(raw) == 76 and _exact_length(msg) == 72  # the bytes of the recorded bag
    assert len(JointStatePacker("tail_base").pack(0.0, 0.1, 0.2)) == 76  # the packer copies it
    # Three empty float64 sequences after a 7-character frame: 12 bytes, more than 7.
    assert len(serialize_message(_joint("f" * 7))) - _exact_length(_joint("f" * 7)) == 12


@pytest.mark.parametrize("msg", CASES, ids=IDS)
def test_project_decoder_reads_rclpys_bytes_of_every_type_with_garbage_padding(msg):
    raw = serialize_message(msg)
    padded = _with_garbage(raw, _exact_length(msg))
    decoded = deserialize(padded, _type_name(msg))
    assert deserialize_message(serialize(decoded), type(msg)) == msg


@pytest.mark.parametrize("msg", CASES, ids=IDS)
def test_fastcdr_estimate_is_the_length_rclpy_serializes(msg):
    raw = serialize_message(msg)
    exact = _exact_length(msg)
    estimate = 4 + fastcdr_estimate(_typestore_msg(msg), _type_name(msg))
    if isinstance(msg, Bool):
        assert (estimate, len(raw)) == (exact, (exact + 3) & ~3)  # plain: rounded to 4
    else:
        assert estimate == len(raw)


def _write_rclpy_bag(path, storage: str) -> dict[str, list[bytes]]:
    raws: dict[str, list[bytes]] = {}
    with BagRecorder(path, storage=storage) as bag:
        for k, msg in enumerate(CASES):
            topic = f"/case_{k}"
            bag.add_topic(topic, _type_name(msg))
            raw = _with_garbage(serialize_message(msg), _exact_length(msg))
            raws[topic] = [raw]
            bag.write(topic, 1_000_000_000 + k, raw)
    return raws


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bags_of_rclpy_bytes_read_back_by_the_project_reader_and_rosbags(tmp_path, storage):
    raws = _write_rclpy_bag(tmp_path / "bag", storage)
    with BagReader(tmp_path / "bag") as reader:
        decoded = {m.topic: m.msg for m in reader.messages()}
        assert {item.topic: [item.raw] for item in reader.iter_raw()} == raws
    assert len(decoded) == len(CASES)
    for k, msg in enumerate(CASES):
        assert deserialize_message(serialize(decoded[f"/case_{k}"]), type(msg)) == msg
    with Reader(tmp_path / "bag") as reader:  # rosbags sees the same bytes
        assert {c.topic: [bytes(raw)] for c, _, raw in reader.messages()} == raws


def test_mcap_reader_decodes_the_bag_of_rclpy_bytes(tmp_path):
    _write_rclpy_bag(tmp_path / "bag", "mcap")
    (storage,) = (tmp_path / "bag").glob("*.mcap")
    with storage.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = {channel.topic: msg for _, channel, _, msg in reader.iter_decoded_messages()}
    assert len(decoded) == len(CASES)
    actuator = decoded["/case_0"]
    assert (actuator.name, actuator.position, actuator.velocity, actuator.effort) == (
        ["tail_base"], [0.1], [0.2], [])


def test_trailing_data_beyond_the_padding_is_refused_with_a_reason():
    joint = serialize_message(_joint("", ["tail_base"], [0.1], [0.2]))  # 72 + 4 padding
    with pytest.raises(CdrLengthError, match=r"ends at byte 72 .* 80 bytes: 8 bytes of "
                                             r"trailing data.*to 72 or 76 bytes"):
        deserialize(joint + b"\x00" * 4, "sensor_msgs/msg/JointState")
    # A PointStamped read with a definition that lacks its point: a schema mismatch.
    point = serialize_message(PointStamped(header=Header(frame_id="ab"), point=Point(x=1.0)))
    with pytest.raises(CdrLengthError, match=r"25 bytes of trailing data.*std_msgs/msg/Header "
                                             r"differs"):
        deserialize(point, "std_msgs/msg/Header")
    text = serialize_message(String(data="a"))  # 10 bytes: Fast DDS would send 12
    assert deserialize(text + b"\xff\xff", "std_msgs/msg/String").data == "a"
    with pytest.raises(CdrLengthError, match="3 bytes of trailing data"):
        deserialize(text + b"\xff" * 3, "std_msgs/msg/String")
    vector = serialize_message(Vector3(x=1.0))  # fixed-size, ends 8-aligned: nothing may follow
    with pytest.raises(CdrLengthError, match="4 bytes of trailing data"):
        deserialize(vector + b"\x00" * 4, "geometry_msgs/msg/Vector3")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_reader_names_the_topic_and_the_trailing_data_of_a_mismatched_schema(tmp_path,
                                                                                 storage):
    point = serialize_message(PointStamped(header=Header(frame_id="ab"), point=Point(x=1.0)))
    with BagRecorder(tmp_path / "bag", storage=storage) as bag:
        bag.add_topic("/stamp", "std_msgs/msg/Header")
        bag.write("/stamp", 5, point)
    with BagReader(tmp_path / "bag") as reader, pytest.raises(
        BagFormatError, match=r"'/stamp' at t = 5 ns does not decode as std_msgs/msg/Header: "
                              r"CdrLengthError: .*25 bytes of trailing data"
    ):
        list(reader.messages())
