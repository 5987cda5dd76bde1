"""Missing, malformed and truncated bags, unknown types and empty topics give clear errors."""

from __future__ import annotations

import pytest
from rosbags.rosbag2 import Writer

from robochlam_nodes.bags.errors import (
    BagError,
    BagFormatError,
    BagNotFoundError,
    BagWriteError,
    EmptyTopicError,
    UnknownMessageTypeError,
    UnknownTopicError,
)
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.bags.writer import BagRecorder, RecorderClosedError
from robochlam_nodes.errors import RobochlamError

WRENCH = "geometry_msgs/msg/WrenchStamped"


def wrench(k: int) -> bytes:
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    return serialize(make(WRENCH, header=header(k, "swimmer_body"),
                          wrench=make("geometry_msgs/msg/Wrench", force=force)))


def small_bag(path, storage="mcap", n=200):
    with BagRecorder(path, storage=storage) as bag:
        bag.add_topic("/f", WRENCH)
        bag.add_topic("/empty", "robochlam_msgs/msg/Residuals")
        for k in range(n):
            bag.write("/f", k * 1000, wrench(k))
    return path


def read_everything(path):
    with BagReader(path) as reader:
        return list(reader.messages())


def test_bag_errors_are_robochlam_errors():
    assert issubclass(BagFormatError, BagError) and issubclass(BagError, RobochlamError)


def test_missing_path_says_it_does_not_exist(tmp_path):
    with pytest.raises(BagNotFoundError, match="does not exist"):
        read_everything(tmp_path / "nope")


def test_directory_without_metadata_is_not_a_bag(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(BagNotFoundError, match=r"no metadata\.yaml"):
        read_everything(tmp_path / "d")


def test_malformed_metadata_is_a_format_error(tmp_path):
    bag = small_bag(tmp_path / "bag")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(BagFormatError, match="malformed or truncated"):
        read_everything(bag)


def test_metadata_without_required_keys_is_a_format_error(tmp_path):
    bag = small_bag(tmp_path / "bag")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n")
    with pytest.raises(BagFormatError, match="key is missing"):
        read_everything(bag)


def test_missing_storage_file_is_a_format_error(tmp_path):
    bag = small_bag(tmp_path / "bag")
    next(bag.glob("*.mcap")).unlink()
    with pytest.raises(BagFormatError, match="missing"):
        read_everything(bag)


@pytest.mark.parametrize("storage, suffix", [("mcap", "*.mcap"), ("sqlite3", "*.db3")])
def test_truncated_storage_file_is_a_format_error(tmp_path, storage, suffix):
    bag = small_bag(tmp_path / "bag", storage=storage)
    (storage_file,) = bag.glob(suffix)
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagFormatError, match=str(bag)):
        read_everything(bag)


def test_garbage_mcap_file_is_a_format_error(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    with pytest.raises(BagFormatError):
        read_everything(path)


def test_writing_an_unknown_type_is_refused(tmp_path):
    with BagRecorder(tmp_path / "bag") as bag, pytest.raises(
        UnknownMessageTypeError, match="no_such_msgs/msg/Thing"
    ):
        bag.add_topic("/t", "no_such_msgs/msg/Thing")


def test_reading_a_type_without_definition_names_topic_and_type(tmp_path):
    with Writer(tmp_path / "bag", version=9) as writer:
        conn = writer.add_connection("/mystery", "other_msgs/msg/Mystery", msgdef="", rihs01="x")
        writer.write(conn, 1, b"\x00\x01\x00\x00")
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics()["/mystery"].msgtype == "other_msgs/msg/Mystery"
        with pytest.raises(UnknownMessageTypeError, match=r"'/mystery'.*other_msgs/msg/Mystery"):
            list(reader.messages())
        assert len(list(reader.iter_raw())) == 1  # raw access still works


def test_undecodable_message_is_a_format_error(tmp_path):
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/f", WRENCH)
        bag.write("/f", 1, b"\x00\x01\x00\x00\x05")
    with pytest.raises(BagFormatError, match="does not decode"):
        read_everything(tmp_path / "bag")


def test_empty_topic_is_reported_by_require(tmp_path):
    bag = small_bag(tmp_path / "bag")
    with BagReader(bag) as reader:
        assert reader.topics()["/empty"].count == 0
        with pytest.raises(EmptyTopicError, match=r"'/empty'.*no messages"):
            reader.require("/empty")
        assert reader.require("/f").count == 200
        assert list(reader.messages(["/empty"])) == []


def test_unknown_topic_lists_the_topics_there_are(tmp_path):
    bag = small_bag(tmp_path / "bag")
    with BagReader(bag) as reader:
        with pytest.raises(UnknownTopicError, match=r"/nope.*/empty, /f"):
            list(reader.messages(["/nope"]))
        with pytest.raises(UnknownTopicError, match="/nope"):
            reader.require("/nope")


def test_recorder_refuses_to_overwrite_and_unknown_topics(tmp_path):
    small_bag(tmp_path / "bag")
    with pytest.raises(BagWriteError, match="exists already"):
        BagRecorder(tmp_path / "bag").open()
    with BagRecorder(tmp_path / "bag2") as bag, pytest.raises(BagWriteError, match="add_topic"):
        bag.write("/never_added", 1, b"")


def test_topic_type_cannot_change(tmp_path):
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/f", WRENCH)
        bag.add_topic("/f", WRENCH)  # idempotent
        with pytest.raises(BagWriteError, match="was added as"):
            bag.add_topic("/f", "sensor_msgs/msg/Image")


def test_write_after_close_raises_and_close_is_idempotent(tmp_path):
    bag = BagRecorder(tmp_path / "bag").open()
    bag.add_topic("/f", WRENCH)
    bag.write("/f", 1, wrench(1))
    bag.close()
    bag.close()
    with pytest.raises(RecorderClosedError):
        bag.write("/f", 2, wrench(2))
    assert len(read_everything(tmp_path / "bag")) == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"storage": "rosbag1"}, "storage must be one of mcap, sqlite3"),
        ({"split_size_bytes": 0}, "split_size_bytes must be > 0"),
        ({"split_duration_s": -1.0}, "split_duration_s must be > 0"),
    ],
)
def test_recorder_options_are_validated(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        BagRecorder(tmp_path / "bag", **kwargs)


def test_bad_qos_yaml_is_a_value_error(tmp_path):
    with BagRecorder(tmp_path / "bag") as bag, pytest.raises(ValueError, match="QoS"):
        bag.add_topic("/f", WRENCH, "- [unclosed")


def test_close_called_inside_a_write_is_deferred_to_its_end(tmp_path, monkeypatch):
    # What a signal handler calling close() mid-write does: the record is finished first.
    bag = BagRecorder(tmp_path / "bag").open()
    bag.add_topic("/f", WRENCH)
    bag.write("/f", 1, wrench(1))
    storage_write = bag._part.writer.write
    states = []

    def interrupted_write(*args):
        bag.close()  # the "signal handler"
        states.append(bag.closed)
        storage_write(*args)

    monkeypatch.setattr(bag._part.writer, "write", interrupted_write)
    bag.write("/f", 2, wrench(2))
    assert states == [False] and bag.closed
    with pytest.raises(RecorderClosedError):
        bag.write("/f", 3, wrench(3))
    assert [m.msg.wrench.force.x for m in read_everything(tmp_path / "bag")] == [1.0, 2.0]


def test_rclpy_padding_after_an_empty_float64_sequence_still_decodes(tmp_path):
    # rclpy (Fast CDR) serializes a JointState without effort with 4 bytes of padding at the
    # end; rosbags counted them as a size mismatch and a live-recorded bag did not analyse.
    from robochlam_nodes.ros.cdr import JointStatePacker

    raw = JointStatePacker("tail_base").pack(5.0, 0.1, 0.2)
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/j", "sensor_msgs/msg/JointState")
        bag.write("/j", 1, raw)
        bag.add_topic("/f", WRENCH)
        bag.write("/f", 2, raw + b"\x00" * 9)  # beyond any padding: still an error
    with BagReader(tmp_path / "bag") as reader:
        (msg,) = [m.msg for m in reader.messages(["/j"])]
        assert list(msg.name) == ["tail_base"]
        assert (msg.position[0], msg.velocity[0], len(msg.effort)) == (0.1, 0.2, 0)
        with pytest.raises(BagFormatError, match="does not decode"):
            list(reader.messages(["/f"]))
