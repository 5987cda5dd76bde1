"""`robochlam record` as a process, recording a live publisher, stopped by SIGINT/SIGTERM
mid-stream: exit code 0, a complete bag that rosbags' Reader and the `mcap` reader (with the
ROS 2 decoder: every schema present, robochlam_msgs decoded) open, holding every message the
publisher saw acknowledged before the stop, and exactly what the recorder reported as written.
"""

import re
import signal
import sys

import pytest
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosbags.rosbag2 import Reader

from robochlam_msgs.msg import Actuation as ActuationMsg

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
THRUST = "/robochlam/thrust/measured"
ACTUATION = "/robochlam/actuator/actuation"
ACKED_BEFORE_STOP = 250
AFTER_ACK = 25  # published between the acknowledgement and the signal
AFTER_SIGNAL = 50  # published while the recorder shuts down
SUMMARY = re.compile(r"^recorded (\d+) messages on (\d+) topics to .*$", re.MULTILINE)


def _wrench(k):
    msg = WrenchStamped()
    msg.header.stamp.sec = 1000 + k // 1000
    msg.header.stamp.nanosec = (k % 1000) * 1_000_000
    msg.header.frame_id = "swimmer_body"
    msg.wrench.force.x = float(k)
    return msg


def _topic_counts(line):
    return {topic: int(n) for topic, n in re.findall(r"(/[\w/]+): (\d+)", line.split("):", 1)[1])}


@pytest.mark.graph
@pytest.mark.parametrize(
    "sig, storage, extra",
    [
        (signal.SIGINT, "mcap", []),
        (signal.SIGTERM, "mcap", ["--split-size", "6000"]),
        (signal.SIGTERM, "sqlite3", []),
    ],
    ids=["SIGINT-mcap", "SIGTERM-mcap-split", "SIGTERM-sqlite3"],
)
def test_record_stopped_mid_stream_leaves_a_complete_bag_with_every_acknowledged_message(
    ros, procs, tmp_path, sig, storage, extra
):
    bag = tmp_path / "bag"
    recorder = procs.start("record", [*ROBOCHLAM, "record", str(bag), "--topics",
                                      "thrust/measured", "actuator/actuation",
                                      "--storage", storage, *extra])
    src = ros.node("live_source")
    qos = QoSProfile(depth=1000)  # reliable, deeper than what is in flight
    thrust = src.create_publisher(WrenchStamped, THRUST, qos)
    actuation = src.create_publisher(ActuationMsg, ACTUATION, qos)
    ros.wait_for_subscribers(thrust, timeout_s=60)
    ros.wait_for_subscribers(actuation, timeout_s=60)

    def publish(k):
        thrust.publish(_wrench(k))
        if k % 10 == 0:
            actuation.publish(ActuationMsg(cycle=k, amplitude=0.435, angular_frequency=1.31))
        ros.executor.spin_once(timeout_sec=0.001)

    k = 0
    while k < ACKED_BEFORE_STOP:
        publish(k)
        k += 1
    assert thrust.wait_for_all_acked(Duration(seconds=20))
    assert actuation.wait_for_all_acked(Duration(seconds=20))
    while k < ACKED_BEFORE_STOP + AFTER_ACK:
        publish(k)
        k += 1
    recorder.popen.send_signal(sig)
    while k < ACKED_BEFORE_STOP + AFTER_ACK + AFTER_SIGNAL and recorder.running():
        publish(k)
        k += 1
    code = recorder.popen.wait(timeout=30)
    output = recorder.output()
    recorder.stop()
    assert code == 0, output
    assert "Traceback" not in output
    summary = SUMMARY.search(output)
    assert summary is not None, output
    reported = _topic_counts(summary.group(0))

    with Reader(bag) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            THRUST: "geometry_msgs/msg/WrenchStamped",
            ACTUATION: "robochlam_msgs/msg/Actuation",
        }
        counts = {t: info.msgcount for t, info in reader.topics.items()}
        assert counts == reported
        assert reader.message_count == int(summary.group(1))
        for conn in reader.connections:
            assert conn.msgdef.data.strip(), f"no definition embedded for {conn.topic}"
            assert conn.ext.offered_qos_profiles, f"no QoS recorded for {conn.topic}"
    # Every acknowledged message is there, in order, without gaps.
    from robochlam_nodes.bags.reader import BagReader

    with BagReader(bag) as reader:
        forces = [m.msg.wrench.force.x for m in reader.messages([THRUST])]
        cycles = [m.msg.cycle for m in reader.messages([ACTUATION])]
    assert len(forces) >= ACKED_BEFORE_STOP
    assert forces == [float(i) for i in range(len(forces))]
    assert cycles == list(range(0, 10 * len(cycles), 10))
    assert len(cycles) >= ACKED_BEFORE_STOP // 10

    if storage == "mcap":
        files = sorted(bag.glob("*.mcap"))
        assert len(files) > 1 if extra else len(files) == 1
        decoded = {THRUST: 0, ACTUATION: 0}
        for path in files:
            with open(path, "rb") as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                summary_record = reader.get_summary()
                assert summary_record is not None
                for channel in summary_record.channels.values():
                    schema = summary_record.schemas[channel.schema_id]
                    assert schema.encoding == "ros2msg" and schema.data
                for _schema, channel, _message, ros_msg in reader.iter_decoded_messages():
                    decoded[channel.topic] += 1
                    if channel.topic == ACTUATION:
                        assert ros_msg.cycle % 10 == 0 and ros_msg.angular_frequency == 1.31
        assert decoded == reported
