"""Player node in-process: publishes a bag's bytes in order, QoS from the bag, /clock, options."""

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_nodes.bags.errors import UnknownTopicError
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, qos_profile
from robochlam_nodes.nodes.player_node import PlayerNode, player_overrides
from robochlam_nodes.ros.qos import SENSOR

NS = "/robochlam"
THRUST = f"{NS}/thrust/measured"
ACTUATION = f"{NS}/actuator/actuation"
N_THRUST = 40
T0_S = 100.0
DT_S = 0.005


def _write_bag(path):
    with BagRecorder(path) as bag:
        bag.add_topic(THRUST, "geometry_msgs/msg/WrenchStamped", [qos_profile("best_effort")])
        bag.add_topic(ACTUATION, "robochlam_msgs/msg/Actuation", [qos_profile("reliable")])
        for k in range(N_THRUST):
            t = T0_S + k * DT_S
            force = make("geometry_msgs/msg/Vector3", x=float(k))
            bag.write(THRUST, round(t * 1e9), serialize(make(
                "geometry_msgs/msg/WrenchStamped", header=header(t, "swimmer_body"),
                wrench=make("geometry_msgs/msg/Wrench", force=force))))
            if k % 4 == 0:
                bag.write(ACTUATION, round(t * 1e9), serialize(make(
                    "robochlam_msgs/msg/Actuation", header=header(t, "tail_base"), cycle=k)))
    return path


@pytest.fixture
def bag(tmp_path):
    return _write_bag(tmp_path / "bag")


def _player(ros, bag, **options):
    overrides = player_overrides(bag, wait_for_subscribers_s=10.0, **options)
    return ros.add(PlayerNode(context=ros.context, parameter_overrides=overrides))


def _reliable_collect(ros, msg_type, topic):
    return ros.collect(msg_type, topic, QoSProfile(depth=1000))


def test_every_message_is_published_in_order_and_the_player_finishes(ros, bag):
    thrust = ros.collect(WrenchStamped, THRUST, SENSOR)
    actuation = _reliable_collect(ros, ActuationMsg, ACTUATION)
    player = _player(ros, bag, rate=4.0)
    ros.spin_until(player.finished.is_set, what="the end of the bag")
    ros.spin_until(lambda: len(actuation) == N_THRUST // 4, what="every actuation message")
    assert player.error is None and player.published == N_THRUST + N_THRUST // 4
    assert [m.cycle for m in actuation] == list(range(0, N_THRUST, 4))
    # Best effort on loopback may drop: what arrives is in order and unchanged.
    forces = [m.wrench.force.x for m in thrust]
    assert forces == sorted(forces) and set(forces) <= {float(k) for k in range(N_THRUST)}
    assert thrust[0].header.stamp.sec == int(T0_S)


def test_publisher_qos_follows_the_qos_recorded_in_the_bag(ros, bag):
    player = _player(ros, bag, rate=4.0)
    ros.collect(WrenchStamped, THRUST, SENSOR)
    ros.collect(ActuationMsg, ACTUATION, QoSProfile(depth=10))
    ros.spin_until(player.finished.is_set, what="the end of the bag")
    offered = {
        topic: next(i.qos_profile.reliability for i in player.get_publishers_info_by_topic(topic)
                    if i.node_name == "player")
        for topic in (THRUST, ACTUATION)
    }
    assert offered == {THRUST: ReliabilityPolicy.BEST_EFFORT,
                       ACTUATION: ReliabilityPolicy.RELIABLE}


def test_clock_follows_bag_time_and_topics_and_offset_select_messages(ros, bag):
    clock = _reliable_collect(ros, Clock, "/clock")
    actuation = _reliable_collect(ros, ActuationMsg, ACTUATION)
    player = _player(ros, bag, rate=4.0, clock=True, topics=[ACTUATION], start_offset_s=0.05)
    ros.spin_until(player.finished.is_set, what="the end of the bag")
    ros.spin_until(lambda: len(actuation) == 7, what="actuation from 0.05 s on")
    assert player.topics == [ACTUATION]
    assert [m.cycle for m in actuation] == list(range(12, N_THRUST, 4))
    last = T0_S + 36 * DT_S  # the last actuation message's bag time

    def times():
        return [c.clock.sec + c.clock.nanosec * 1e-9 for c in clock]

    ros.spin_until(lambda: clock and abs(times()[-1] - last) < 1e-9, what="the last /clock")
    assert times() == sorted(times())
    assert abs(times()[0] - (T0_S + 12 * DT_S)) < 1e-9
    # Between messages /clock ticks at 100 Hz of bag time: 0.18 - 0.06 s -> 12 steps + 1.
    assert len(clock) == 13


def test_loop_starts_over_until_stopped(ros, bag):
    actuation = _reliable_collect(ros, ActuationMsg, ACTUATION)
    player = _player(ros, bag, rate=4.0, loop=True, topics=[ACTUATION])
    ros.spin_until(lambda: len(actuation) >= 3 * (N_THRUST // 4), what="three passes")
    assert not player.finished.is_set()
    cycles = [m.cycle for m in actuation[: 3 * (N_THRUST // 4)]]
    assert cycles == 3 * list(range(0, N_THRUST, 4))


def test_a_topic_not_in_the_bag_is_a_clear_error(ros, bag):
    with pytest.raises(UnknownTopicError, match="has no topic '/robochlam/nope'"):
        PlayerNode(context=ros.context,
                   parameter_overrides=player_overrides(bag, topics=["nope"]))
