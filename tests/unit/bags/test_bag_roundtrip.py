"""Writer -> reader round trips for every message type the project records, mcap and sqlite3."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.bags.typestore import get_typestore, robochlam_msg_dir, robochlam_types
from robochlam_nodes.bags.writer import BagRecorder, qos_profile

# Every type of the interface package (the ones below get distinctive content; any type added
# later is round-tripped with its header stamped and zero values elsewhere).
ROBOCHLAM_TYPES = robochlam_types()
assert {"robochlam_msgs/msg/Actuation", "robochlam_msgs/msg/TailShape"} <= set(ROBOCHLAM_TYPES)
STANDARD_TYPES = [
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/WrenchStamped",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "diagnostic_msgs/msg/DiagnosticArray",
]


def sample(msgtype: str, k: int):
    """A message of each type with distinctive, k-dependent content."""
    t = 10.0 + 0.01 * k
    h = header(t, "swimmer_body")
    if msgtype == "robochlam_msgs/msg/Actuation":
        return make(msgtype, header=h, amplitude=0.435, angular_frequency=1.31, phase=0.1 * k,
                    state=2, cycle=k, harmonic_amplitudes=np.array([0.435, 0.01 * k]))
    if msgtype == "robochlam_msgs/msg/Residuals":
        return make(msgtype, header=h, measured_force=1e-3 * k, cycles=k, settled=True)
    if msgtype == "robochlam_msgs/msg/StrainGauge":
        return make(msgtype, header=h, voltage=0.5 + k, force=2e-3 * k, trial=k, provisional=True)
    if msgtype == "robochlam_msgs/msg/TailShape":
        s = np.linspace(0.0, 0.2, 11)
        return make(msgtype, header=h, source="camera", length=0.2, valid=True, confidence=0.9,
                    s=s, x=s, y=1e-3 * k * s)
    if msgtype == "robochlam_msgs/msg/ThrustPrediction":
        return make(msgtype, header=h, method="linear", mean_force=1.6e-3, phase=0.2 * k,
                    converged=True, message=f"ok {k}")
    if msgtype == "sensor_msgs/msg/JointState":
        return make(msgtype, header=h, name=["tail_base"], position=np.array([0.01 * k]),
                    velocity=np.array([0.5]), effort=np.zeros(0))
    if msgtype == "geometry_msgs/msg/WrenchStamped":
        force = make("geometry_msgs/msg/Vector3", x=1e-3 * k)
        return make(msgtype, header=h, wrench=make("geometry_msgs/msg/Wrench", force=force))
    if msgtype == "sensor_msgs/msg/Image":
        data = np.full(4 * 6, k % 256, dtype=np.uint8)
        return make(msgtype, header=h, height=4, width=6, encoding="mono8", step=6, data=data)
    if msgtype == "sensor_msgs/msg/CameraInfo":
        return make(msgtype, header=h, height=480, width=720, distortion_model="plumb_bob")
    if msgtype == "diagnostic_msgs/msg/DiagnosticArray":
        kv = make("diagnostic_msgs/msg/KeyValue", key="cycles", value=str(k))
        st = make("diagnostic_msgs/msg/DiagnosticStatus", level=1, name="comparator",
                  message="settling", hardware_id="", values=[kv])
        return make(msgtype, header=h, status=[st])
    return make(msgtype, header=h)


def topic_of(msgtype: str) -> str:
    return "/robochlam/" + msgtype.split("/")[-1].lower()


def write_all(path, storage: str, n: int = 3, **kwargs) -> dict[str, list[bytes]]:
    raws: dict[str, list[bytes]] = {}
    with BagRecorder(path, storage=storage, **kwargs) as bag:
        for msgtype in ROBOCHLAM_TYPES + STANDARD_TYPES:
            best_effort = msgtype.endswith(("/Residuals", "/Image"))
            bag.add_topic(topic_of(msgtype), msgtype,
                          [qos_profile(reliability="best_effort" if best_effort else "reliable")])
        for k in range(n):
            for j, msgtype in enumerate(ROBOCHLAM_TYPES + STANDARD_TYPES):
                raw = serialize(sample(msgtype, k))
                raws.setdefault(topic_of(msgtype), []).append(raw)
                bag.write(topic_of(msgtype), 10**9 * (k + 1) + j, raw)
    return raws


def test_typestore_registers_every_robochlam_msgs_file():
    names = {p.stem for p in robochlam_msg_dir().glob("*.msg")}
    assert robochlam_types() == [f"robochlam_msgs/msg/{n}" for n in sorted(names)]
    assert set(ROBOCHLAM_TYPES) <= set(get_typestore().types)


def test_typestore_is_found_through_the_ament_index(tmp_path):
    share = tmp_path / "share" / "robochlam_msgs" / "msg"
    share.mkdir(parents=True)
    (share / "Actuation.msg").write_text("float64 amplitude\n")
    assert robochlam_msg_dir(f"/nonexistent:{tmp_path}") == share
    assert robochlam_msg_dir("/nonexistent").name == "msg"  # falls back to the repository


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_preserves_every_message_of_every_type(tmp_path, storage):
    raws = write_all(tmp_path / "bag", storage)
    with BagReader(tmp_path / "bag") as bag:
        topics = bag.topics()
        assert {t.msgtype for t in topics.values()} == set(ROBOCHLAM_TYPES + STANDARD_TYPES)
        assert all(t.count == 3 and t.has_definition for t in topics.values())
        got: dict[str, list[bytes]] = {}
        for item in bag.iter_raw():
            got.setdefault(item.topic, []).append(item.raw)
        assert got == raws
        decoded = {m.topic: m.msg for m in bag.messages() if m.t_ns // 10**9 == 3}
    shape = decoded[topic_of("robochlam_msgs/msg/TailShape")]
    np.testing.assert_allclose(shape.y, 2e-3 * np.linspace(0.0, 0.2, 11), rtol=0, atol=1e-15)
    assert decoded[topic_of("robochlam_msgs/msg/ThrustPrediction")].message == "ok 2"
    assert decoded[topic_of("sensor_msgs/msg/Image")].data.tolist() == [2] * 24
    assert decoded[topic_of("diagnostic_msgs/msg/DiagnosticArray")].status[0].values[0].value == "2"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_offered_qos_is_recorded_per_topic(tmp_path, storage):
    write_all(tmp_path / "bag", storage, n=1)
    with Reader(tmp_path / "bag") as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    actuation = qos[topic_of("robochlam_msgs/msg/Actuation")]
    residuals = qos[topic_of("robochlam_msgs/msg/Residuals")]
    assert [q.reliability for q in actuation] == [QosReliability.RELIABLE]
    assert [q.reliability for q in residuals] == [QosReliability.BEST_EFFORT]
    assert actuation[0].durability == QosDurability.VOLATILE and actuation[0].depth == 10


def test_qos_given_as_rosbag2_yaml_string_is_accepted(tmp_path):
    text = (
        "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n"
        "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: automatic\n"
        "  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false"
    )
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/a", "geometry_msgs/msg/WrenchStamped", text)
        bag.write("/a", 1, serialize(sample("geometry_msgs/msg/WrenchStamped", 0)))
    with BagReader(tmp_path / "bag") as reader:
        (q,) = reader.topics()["/a"].qos
    assert q.depth == 5 and q.reliability == QosReliability.BEST_EFFORT


def test_mcap_reader_decodes_robochlam_msgs_from_the_embedded_schemas(tmp_path):
    write_all(tmp_path / "bag", "mcap", n=2)
    (storage,) = sorted((tmp_path / "bag").glob("*.mcap"))
    with storage.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        schemas = {s.name for s in reader.get_summary().schemas.values()}
        assert schemas == set(ROBOCHLAM_TYPES + STANDARD_TYPES)
        decoded = {}
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            decoded[channel.topic] = msg
    assert len(decoded) == len(ROBOCHLAM_TYPES + STANDARD_TYPES)
    assert decoded[topic_of("robochlam_msgs/msg/Actuation")].cycle == 1
    assert decoded[topic_of("robochlam_msgs/msg/TailShape")].source == "camera"
    assert decoded[topic_of("robochlam_msgs/msg/StrainGauge")].provisional is True


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_split_by_size_gives_several_files_read_back_in_order(tmp_path, storage):
    raw = serialize(sample("sensor_msgs/msg/Image", 1))
    with BagRecorder(tmp_path / "bag", storage=storage, split_size_bytes=2000) as bag:
        bag.add_topic("/img", "sensor_msgs/msg/Image")
        for k in range(60):
            bag.write("/img", 1000 + k, raw)
    # 60 x ~130 B of records in files of >= 2000 B: about four files.
    assert 3 <= len(bag.files) <= 6
    assert all(f.stat().st_size >= 2000 for f in bag.files[:-1])
    with BagReader(tmp_path / "bag") as reader:
        stamps = [m.t_ns for m in reader.iter_raw()]
        assert reader.topics()["/img"].count == 60
    assert stamps == [1000 + k for k in range(60)]


def test_split_by_duration_starts_a_file_per_interval(tmp_path):
    raw = serialize(sample("geometry_msgs/msg/WrenchStamped", 1))
    with BagRecorder(tmp_path / "bag", split_duration_s=1.0) as bag:
        bag.add_topic("/f", "geometry_msgs/msg/WrenchStamped")
        for k in range(50):  # 0 .. 4.9 s at 10 Hz
            bag.write("/f", k * 100_000_000, raw)
    assert len(bag.files) == 5
    mcap_files = sorted((tmp_path / "bag").glob("*.mcap"))
    assert [p.name for p in mcap_files] == [f"bag_{i}.mcap" for i in range(5)]
    with Reader(tmp_path / "bag") as reader:
        assert [c.msgcount for c in reader.connections] == [50]
        assert sum(1 for _ in reader.messages()) == 50
    for part in mcap_files:  # every file is self-describing for mcap tools
        with part.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert [s.name for s in reader.get_summary().schemas.values()] == [
                "geometry_msgs/msg/WrenchStamped"
            ]
            assert sum(1 for _ in reader.iter_decoded_messages()) == 10


def test_finished_split_files_stay_readable_before_close(tmp_path):
    raw = serialize(sample("geometry_msgs/msg/WrenchStamped", 1))
    bag = BagRecorder(tmp_path / "bag", split_duration_s=1.0).open()
    bag.add_topic("/f", "geometry_msgs/msg/WrenchStamped")
    for k in range(25):
        bag.write("/f", k * 100_000_000, raw)
    with BagReader(tmp_path / "bag") as reader:
        assert reader.message_count == 20  # two finished files of 10; the open one is not listed
    bag.close()
    with BagReader(tmp_path / "bag") as reader:
        assert reader.message_count == 25


def test_counts_per_topic_are_reported(tmp_path):
    raw = serialize(sample("geometry_msgs/msg/WrenchStamped", 1))
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/a", "geometry_msgs/msg/WrenchStamped")
        bag.add_topic("/b", "geometry_msgs/msg/WrenchStamped")
        for k in range(7):
            bag.write("/a" if k % 3 else "/b", k, raw)
        assert bag.counts == {"/a": 4, "/b": 3}
        assert bag.message_count == 7


def test_single_mcap_file_opens_without_the_directory(tmp_path):
    write_all(tmp_path / "bag", "mcap", n=2)
    (storage,) = (tmp_path / "bag").glob("*.mcap")
    with BagReader(storage) as reader:
        assert reader.message_count == 2 * len(ROBOCHLAM_TYPES + STANDARD_TYPES)
        assert sum(1 for _ in reader.messages()) == reader.message_count


def test_find_topic_matches_by_suffix_and_type(tmp_path):
    raw = serialize(sample("geometry_msgs/msg/WrenchStamped", 1))
    with BagRecorder(tmp_path / "bag") as bag:
        for topic in ("/rig2/thrust/measured", "/robochlam/thrust/measured", "/x/thrust/measuredx"):
            bag.add_topic(topic, "geometry_msgs/msg/WrenchStamped")
            bag.write(topic, 1, raw)
    with BagReader(tmp_path / "bag") as reader:
        assert reader.find_topic("thrust/measured", "geometry_msgs/msg/WrenchStamped") == (
            "/robochlam/thrust/measured"
        )
        assert reader.find_topic("thrust/measured", "sensor_msgs/msg/Image") is None
