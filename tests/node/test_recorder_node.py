"""Recorder node in-process: topic discovery, QoS matching, raw writes, counts, close."""

import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosReliability

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import ThrustBatch
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.nodes.recorder_node import (
    RecorderNode,
    RecorderParams,
    parse_topics,
    recorder_overrides,
)
from robochlam_nodes.ros.qos import SENSOR, STATE

NS = "/robochlam"


def _recorder(ros, bag, **options):
    overrides = recorder_overrides(bag, **options)
    overrides.append(Parameter("rescan_period_s", value=0.1))
    return ros.add(RecorderNode(context=ros.context, parameter_overrides=overrides))


def _wrench(k):
    msg = WrenchStamped()
    msg.header.stamp.sec = 100 + k
    msg.header.frame_id = "swimmer_body"
    msg.wrench.force.x = float(k)
    return msg


def test_records_every_namespace_topic_raw_with_its_type_qos_and_receive_time(ros, tmp_path):
    bag = tmp_path / "bag"
    node = _recorder(ros, bag)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    src = ros.node("sources")
    thrust = src.create_publisher(WrenchStamped, f"{NS}/thrust/measured", SENSOR)
    actuation = src.create_publisher(ActuationMsg, f"{NS}/actuator/actuation", STATE)
    src.create_publisher(WrenchStamped, "/elsewhere/thrust", STATE)  # not ours: not recorded
    ros.wait_for_subscribers(thrust)
    ros.wait_for_subscribers(actuation)
    assert f"{NS}/thrust/measured" in node.recorded_topics
    assert "/elsewhere/thrust" not in node.recorded_topics
    before_ns = time.time_ns()
    for k in range(20):
        thrust.publish(_wrench(k))
        actuation.publish(ActuationMsg(cycle=k, amplitude=0.4))
        ros.spin_until(lambda k=k: node.counts.get(f"{NS}/actuator/actuation", 0) > k
                       and node.counts.get(f"{NS}/thrust/measured", 0) > k,
                       what=f"message {k} written")
    after_ns = time.time_ns()

    def reported(status):
        values = {kv.key: kv.value for kv in status.values}
        ok = status.level == DiagnosticStatus.OK
        return ok and values.get(f"written {NS}/thrust/measured") == "20"

    ros.spin_until(lambda: any(reported(s) for a in diagnostics for s in a.status
                               if s.name.endswith("recorder: recording")),
                   what="counts on /diagnostics")
    summary = node.close()
    assert f"{NS}/thrust/measured: 20" in summary and f"{NS}/actuator/actuation: 20" in summary
    with BagReader(bag) as reader:
        topics = reader.topics()
        assert topics[f"{NS}/thrust/measured"].count == 20
        assert topics[f"{NS}/thrust/measured"].msgtype == "geometry_msgs/msg/WrenchStamped"
        assert topics[f"{NS}/actuator/actuation"].has_definition
        # The offered QoS of the publishers is in the bag: the sensor stream is best effort.
        assert [q.reliability for q in topics[f"{NS}/thrust/measured"].qos] == [
            QosReliability.BEST_EFFORT]
        assert [q.reliability for q in topics[f"{NS}/actuator/actuation"].qos] == [
            QosReliability.RELIABLE]
        messages = list(reader.messages([f"{NS}/thrust/measured", f"{NS}/actuator/actuation"]))
    forces = [m.msg.wrench.force.x for m in messages if m.topic.endswith("measured")]
    assert forces == [float(k) for k in range(20)]
    assert [m.msg.cycle for m in messages if m.topic.endswith("actuation")] == list(range(20))
    # Bag time is the receive time (system clock), not the header stamp (100 + k s).
    assert all(before_ns <= m.t_ns <= after_ns for m in messages)


def test_subscription_qos_matches_the_publishers(ros, tmp_path):
    node = _recorder(ros, tmp_path / "bag")
    src = ros.node("sources")
    best_effort = src.create_publisher(WrenchStamped, f"{NS}/a", SENSOR)
    reliable = src.create_publisher(WrenchStamped, f"{NS}/b", STATE)
    ros.wait_for_subscribers(best_effort)
    ros.wait_for_subscribers(reliable)
    subs = {info.node_name: info for info in node.get_subscriptions_info_by_topic(f"{NS}/a")}
    assert subs["recorder"].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    subs = {info.node_name: info for info in node.get_subscriptions_info_by_topic(f"{NS}/b")}
    assert subs["recorder"].qos_profile.reliability == ReliabilityPolicy.RELIABLE


def test_explicit_topics_only_and_late_topics_are_picked_up(ros, tmp_path):
    bag = tmp_path / "bag"
    node = _recorder(ros, bag, topics=["thrust/measured", "/late"])
    src = ros.node("sources")
    thrust = src.create_publisher(WrenchStamped, f"{NS}/thrust/measured", STATE)
    other = src.create_publisher(WrenchStamped, f"{NS}/thrust/predicted", STATE)
    ros.wait_for_subscribers(thrust)
    late = src.create_publisher(WrenchStamped, "/late", STATE)  # appears after the start
    ros.wait_for_subscribers(late)
    late.publish(_wrench(7))
    thrust.publish(_wrench(1))
    ros.spin_until(lambda: node.counts.get("/late") == 1 and node.counts.get(
        f"{NS}/thrust/measured") == 1, what="both topics written")
    assert other.get_subscription_count() == 0
    node.close()
    with BagReader(bag) as reader:
        assert set(reader.topics()) == {"/late", f"{NS}/thrust/measured"}


def test_the_thrust_batches_are_left_out_unless_named(ros, tmp_path):
    node = _recorder(ros, tmp_path / "bag")
    named = _recorder(ros, tmp_path / "named", topics=["thrust/measured_batch"])
    src = ros.node("sources")
    thrust = src.create_publisher(WrenchStamped, f"{NS}/thrust/measured", STATE)
    batches = src.create_publisher(ThrustBatch, f"{NS}/thrust/measured_batch", STATE)
    ros.wait_for_subscribers(thrust)
    ros.wait_for_subscribers(batches)  # the named recorder's
    ros.spin_for(0.5)  # several scans of the default recorder
    assert batches.get_subscription_count() == 1
    assert f"{NS}/thrust/measured" in node.recorded_topics  # with /diagnostics
    assert f"{NS}/thrust/measured_batch" not in node.recorded_topics
    assert named.recorded_topics == [f"{NS}/thrust/measured_batch"]


def test_messages_received_before_the_stop_are_drained_into_the_bag(ros, tmp_path):
    bag = tmp_path / "bag"
    node = _recorder(ros, bag, topics=["thrust/measured"])
    pub = ros.node("sources").create_publisher(
        WrenchStamped, f"{NS}/thrust/measured", QoSProfile(depth=100))
    ros.wait_for_subscribers(pub)
    for k in range(50):
        pub.publish(_wrench(k))
    assert pub.wait_for_all_acked()  # delivered to the recorder's reader, not yet taken
    summary = node.close()  # no spin in between: the drain writes them
    assert "50 drained at stop" in summary
    with BagReader(bag) as reader:
        assert [m.msg.wrench.force.x for m in reader.messages()] == [float(k) for k in range(50)]


def test_bad_options_fail_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="storage must be one of mcap, sqlite3"):
        recorder_overrides(tmp_path / "bag", storage="rosbag1")
    with pytest.raises(ValueError, match="split_duration_s must be >= 0 s"):
        RecorderParams(split_duration_s=-1.0)
    with pytest.raises(ValueError, match="split_duration_s"):
        RecorderParams(split_duration_s=math.inf)
    assert parse_topics("a, /b c") == ("/robochlam/a", "/b", "/robochlam/c")
