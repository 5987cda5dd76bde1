"""The checks every input topic shares (robochlam_nodes.ros.guard, ros.diagnostics): counted per
topic and reason, back to OK after the hold time, a second publisher named and its messages not
used, stamps far behind the clock rejected on a live topic, thrust bounded by the tail."""

import math
import time

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.guard import (
    MAX_FORCE_N,
    MAX_STAMP_AGE_S,
    InputWatch,
    RejectedMessage,
    checked_force,
    live_publishers,
    thrust_bound_n,
)
from robochlam_nodes.ros.qos import STATE

NS = "/robochlam"
ACTUATION = f"{NS}/actuator/actuation"


def _actuation(t: float, phase: float = 1.0, amplitude: float = 0.435) -> ActuationMsg:
    msg = ActuationMsg(amplitude=amplitude, effective_amplitude=amplitude,
                       angular_frequency=1.31, phase=phase, state=ActuationMsg.STATE_RUNNING)
    msg.header.stamp = Time(sec=int(t), nanosec=int((t % 1.0) * 1e9))
    return msg


def _statuses(arrays: list, name: str) -> list:
    return [s for a in arrays for s in a.status if s.name == name]


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_ten_bad_messages_count_ten_under_their_reason_and_the_input_reverts_after_the_hold(ros):
    hold_s = 1.0
    ros.add(ModelNode(context=ros.context, parameter_overrides=[
        Parameter("method", value="linear"), Parameter("diagnostics_hold_s", value=hold_s)]))
    arrays = ros.collect(DiagnosticArray, "/diagnostics")
    pub = ros.node("actuator", namespace=NS).create_publisher(ActuationMsg, ACTUATION, STATE)
    ros.wait_for_subscribers(pub)
    now = time.time()
    for k in range(10):
        pub.publish(_actuation(now + 0.01 * k, phase=math.nan))
    key = "rejected/actuator/actuation/phase_not_finite"

    def warned() -> bool:
        return any(s.level == bytes([diag.WARN]) and _values(s).get(key) == "10"
                   for s in _statuses(arrays, "robochlam/model: input"))

    ros.spin_until(warned, timeout_s=15, what="10 rejections counted under their reason")
    t_bad = time.time()
    # Good messages only, for longer than the hold time: the input task reverts to OK.
    reverted = []

    def good_then_ok() -> bool:
        pub.publish(_actuation(time.time()))
        ok = [s for s in _statuses(arrays, "robochlam/model: input")
              if s.level == bytes([diag.OK])]
        reverted[:] = ok
        return bool(ok)

    ros.spin_until(good_then_ok, timeout_s=15, what="the input task back to OK")
    assert time.time() - t_bad >= hold_s - 0.05  # not before the hold time
    status = reverted[-1]
    values = _values(status)
    assert values[key] == "10"  # still counted
    assert values["rejected"] == "10"
    assert values["last_rejected"].endswith("UTC")
    assert "no message rejected for" in status.message
    assert "phase is not finite" in status.message  # what the last one was


def test_a_second_publisher_is_named_and_its_messages_are_not_used(ros):
    model = ros.add(ModelNode(context=ros.context,
                              parameter_overrides=[Parameter("method", value="linear")]))
    thrust = ros.collect(WrenchStamped, f"{NS}/thrust/predicted", STATE)
    owner = ros.node("actuator", namespace=NS).create_publisher(ActuationMsg, ACTUATION, STATE)
    ros.wait_for_subscribers(owner)
    t0 = time.time()
    for k in range(60):  # the owner's sequence numbers reach 60 before the impostor starts
        owner.publish(_actuation(t0 + 0.001 * k))
        ros.spin_for(0.005)
    ros.spin_until(lambda: len(thrust) >= 50, timeout_s=15, what="predictions of the owner")
    impostor = ros.node("impostor", namespace=NS).create_publisher(ActuationMsg, ACTUATION,
                                                                  STATE)
    ros.spin_until(lambda: model.diagnostics.level("sources") == diag.WARN, timeout_s=15,
                   what="the second publisher reported")
    message = model.diagnostics.message("sources")
    assert "2 publishers on actuator/actuation" in message
    assert "/robochlam/impostor" in message and "are not used" in message
    t1 = time.time()
    foreign = set()
    for k in range(20):
        msg = _actuation(t1 + 0.002 * k + 0.0005, phase=2.0)
        foreign.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        impostor.publish(msg)
        owner.publish(_actuation(t1 + 0.002 * k))
        ros.spin_for(0.005)
    ros.spin_until(
        lambda: model.diagnostics.counters["rejected/actuator/actuation/second_publisher"] == 20,
        timeout_s=15, what="the impostor's 20 messages rejected")
    ros.spin_for(0.3)
    used = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in thrust}
    assert not used & foreign
    assert len([m for m in thrust if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                >= t1 - 1e-6]) == 20  # the owner's messages still used


def test_publishers_are_counted_by_node_so_a_restarted_nodes_old_endpoint_is_not_a_second(ros):
    topic = "/input_checks/thrust"
    # Two endpoints of one node name: what discovery shows for the ~20 s after a SIGKILL, the
    # killed process's endpoint beside its restarted successor's.
    for _ in range(2):
        ros.node("gauge", namespace="/input_checks").create_publisher(WrenchStamped, topic, 10)
    probe = ros.node("probe_publishers")
    ros.spin_until(lambda: probe.count_publishers(topic) == 2, timeout_s=10,
                   what="both endpoints discovered")
    assert live_publishers(probe, topic) == ["/input_checks/gauge"]
    ros.node("other", namespace="/input_checks").create_publisher(WrenchStamped, topic, 10)
    ros.spin_until(lambda: len(live_publishers(probe, topic)) == 2, timeout_s=10,
                   what="a second node counted")
    assert live_publishers(probe, topic) == ["/input_checks/gauge", "/input_checks/other"]


def test_a_stamp_far_behind_the_clock_is_rejected_on_a_live_topic_and_used_on_a_replay(ros):
    node = ros.node("stamp_ages", namespace=NS)
    d = diag.Diagnostics(node)
    watch = InputWatch(node, d)
    watch.watch("live")
    watch.watch("replay")
    now = time.time()
    watch.admit("live", now - 0.5, None)  # a current stamp (0.5 s behind: a loaded rig)
    with pytest.raises(RejectedMessage, match="behind the clock") as error:
        watch.admit("live", now - 3600.0, None)
    assert error.value.key == "stamp_too_old"
    watch.admit("live", now - 0.9 * MAX_STAMP_AGE_S, None)  # within the bound
    # A topic whose stamps are all old is a replayed bag: used.
    for k in range(5):
        watch.admit("replay", 100.0 + k, None)


def test_sequence_numbers_tell_the_first_publisher_from_a_newcomer(ros):
    node = ros.node("sequences", namespace=NS)
    d = diag.Diagnostics(node)
    watch = InputWatch(node, d)
    watch.watch("actuator/actuation")
    for seq in range(1, 101):
        watch.admit("actuator/actuation", None, {"publication_sequence_number": seq})
    source = watch.sources["actuator/actuation"]
    source.owner, source.intruders = "/robochlam/actuator", ("/robochlam/impostor",)
    with pytest.raises(RejectedMessage, match="second publisher"):
        watch.admit("actuator/actuation", None, {"publication_sequence_number": 1})
    watch.admit("actuator/actuation", None, {"publication_sequence_number": 101})
    with pytest.raises(RejectedMessage):
        watch.admit("actuator/actuation", None, {"publication_sequence_number": 2})
    # Alone again: a restarted owner numbers from 1, and is used.
    source.intruders = ()
    watch.admit("actuator/actuation", None, {"publication_sequence_number": 1})


def test_the_thrust_bound_comes_from_the_tail_and_refuses_5_n():
    # xi_perp Omega L^2 (twice the rigid tail's drag at the largest base rate).
    assert thrust_bound_n(0.2, 6.82, 5.0) == pytest.approx(1.364)
    assert MAX_FORCE_N == pytest.approx(1.364)
    assert checked_force(4e-3) == 4e-3  # the predicted peak of the paper's tail is ~4 mN
    with pytest.raises(RejectedMessage, match="beyond the physical bound") as error:
        checked_force(5.0)
    assert error.value.key == "force_beyond_bound"
    assert thrust_bound_n(0.05, 6.82, 5.0) < thrust_bound_n(0.2, 6.82, 5.0)
