"""No message can kill a node: non-physical values are rejected, counted and never propagate."""

import io
import math
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_nodes.nodes.comparator_node import ComparatorNode
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.nodes.monitor_node import MonitorNode
from robochlam_nodes.nodes.tracker_node import TrackerNode
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.guard import (
    RejectedMessage,
    checked_force,
    checked_stamp,
    checked_stamp_fields,
    guarded,
)
from robochlam_nodes.ros.qos import SENSOR, STATE
from robochlam_nodes.vision.calibration import TailCalibration


def _actuation(sec: int, phase: float = 1.0) -> ActuationMsg:
    msg = ActuationMsg(amplitude=0.435, effective_amplitude=0.435, angular_frequency=1.31,
                       phase=phase, state=ActuationMsg.STATE_RUNNING)
    msg.header.stamp = Time(sec=sec)
    return msg


def _wrench(sec: int, force: float) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = Time(sec=sec)
    msg.header.frame_id = "swimmer_body"
    msg.wrench.force.x = force
    return msg


def test_checks_reject_stamps_before_zero_far_future_stamps_and_unphysical_forces():
    now = 1000.0
    assert checked_stamp(Time(sec=999, nanosec=5), now) == 999 + 5e-9
    for stamp, text in ((Time(sec=-1), "before 0"), (Time(sec=now + 3600), "ahead of the clock")):
        try:
            checked_stamp(stamp, now)
        except RejectedMessage as error:
            assert text in str(error)
        else:
            raise AssertionError(f"{stamp} accepted")
    assert checked_stamp(Time(sec=5000), 0.0) == 5000.0  # a simulated clock not started yet
    # The same check on the two fields as read from serialized bytes (no Time message).
    assert checked_stamp_fields(999, 5, now) == 999 + 5e-9
    for sec, nanosec, text in ((-1, 0, "before 0"), (1, 10**9, "nanosec out of range"),
                               (int(now) + 3600, 0, "ahead of the clock")):
        try:
            checked_stamp_fields(sec, nanosec, now)
        except RejectedMessage as error:
            assert text in str(error)
        else:
            raise AssertionError(f"sec {sec} nanosec {nanosec} accepted")
    assert checked_force(-2e-3) == -2e-3
    for value in (1e300, -1e300, math.nan, math.inf):
        try:
            checked_force(value, 10.0)
        except RejectedMessage:
            continue
        raise AssertionError(f"{value} N accepted")


def test_guarded_callback_counts_any_failure_with_its_reason_and_returns(ros):
    node = ros.node("guarded")
    d = diag.Diagnostics(node)

    def boom(_msg):
        raise ZeroDivisionError("division by zero")

    guarded(d, "actuator/actuation", boom)(object())
    assert d.counters["rejected/actuator/actuation/ZeroDivisionError"] == 1
    assert d.level("input") == diag.WARN


def test_clock_seconds_reuses_one_reading_for_a_batch_and_reads_again_after(ros, monkeypatch):
    from robochlam_nodes.ros import guard

    node = ros.node("clocked")
    mono = [100.0]
    monkeypatch.setattr(guard.time, "monotonic", lambda: mono[0])
    first = guard.clock_seconds(node)
    time.sleep(0.02)  # the ROS clock moves on; the reading is reused within CLOCK_REUSE_S
    mono[0] += 0.5 * guard.CLOCK_REUSE_S
    assert guard.clock_seconds(node) == first
    mono[0] += guard.CLOCK_REUSE_S
    second = guard.clock_seconds(node)
    assert second >= first + 0.015
    assert abs(second - time.time()) < 5.0
    other = ros.node("clocked_other")
    assert guard.clock_seconds(other) >= second  # one reading per node, not shared


def _spin_publish(ros, pub, msgs, condition, what):
    ros.wait_for_subscribers(pub)
    spins = [0]

    def step():
        # A batch every fifth spin: the node's timers get their turn between the messages.
        if spins[0] % 5 == 0:
            for m in msgs:
                pub.publish(m)
        spins[0] += 1
        return condition()

    ros.spin_until(step, timeout_s=15, what=what)


def test_model_node_survives_a_negative_stamp_and_counts_it(ros):
    node = ros.add(ModelNode(context=ros.context,
                             parameter_overrides=[Parameter("method", value="linear")]))
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    pub = ros.node("pub").create_publisher(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    far = int(time.time()) + 10**8
    _spin_publish(ros, pub, [_actuation(-1), _actuation(far)],
                  lambda: node.diagnostics.rejected_on("actuator/actuation") >= 2,
                  "negative and future stamps counted")
    assert thrust == []
    good = _actuation(int(time.time()))
    _spin_publish(ros, pub, [good], lambda: len(thrust) > 0, "a good actuation still works")
    assert all(math.isfinite(m.wrench.force.x) for m in thrust)


def test_far_future_image_stamps_are_rejected_not_counted_as_skipped_frames(ros):
    tracker = ros.add(TrackerNode(context=ros.context))
    tracker._use(TailCalibration(**_calibration()))
    pub = ros.node("cam").create_publisher(Image, "/robochlam/camera/image_raw", SENSOR)
    now = int(time.time())
    frames = []
    for sec in (now, now + 10**8, now + 1):
        msg = Image(height=48, width=64, encoding="mono8", step=64, data=bytes(64 * 48))
        msg.header.stamp = Time(sec=sec)
        frames.append(msg)
    _spin_publish(ros, pub, frames,
                  lambda: tracker.diagnostics.rejected_on("camera/image_raw") >= 3,
                  "future frames rejected")
    assert tracker._last_stamp < now + 10  # the far-future stamp never became the reference
    assert tracker.diagnostics.counters["skipped_frames"] < 1000


def _calibration() -> dict:
    return {"meters_per_pixel": 0.005, "base_pixel": (10.0, 24.0), "rest_direction_deg": 0.0,
            "tail_length_m": 0.2}


def test_comparator_rejects_huge_and_non_finite_thrust_within_its_bound(ros):
    node = ros.add(ComparatorNode(context=ros.context))
    pub = ros.node("pub").create_publisher(WrenchStamped, "/robochlam/thrust/measured", SENSOR)
    now = int(time.time())
    _spin_publish(ros, pub, [_wrench(now, 1e300), _wrench(now, -1e300), _wrench(-1, 1e-3)],
                  lambda: node.diagnostics.rejected_on("thrust/measured") >= 3,
                  "huge forces counted")
    assert node.comparator.stats.force_overflow == 0


def test_monitor_never_displays_non_finite_or_unphysical_forces(ros):
    out = io.StringIO()
    node = ros.add(MonitorNode(out=out, context=ros.context,
                               parameter_overrides=[Parameter("period_s", value=0.2)]))
    pub = ros.node("pub").create_publisher(WrenchStamped, "/robochlam/thrust/measured", SENSOR)
    now = int(time.time())
    bad = [_wrench(now, v) for v in (1e300, -1e300, math.inf, math.nan)]
    _spin_publish(ros, pub, bad,
                  lambda: node.diagnostics.rejected_on("thrust/measured") >= 4
                  and out.getvalue().count("\n") >= 2, "rejections counted, lines printed")
    text = out.getvalue()
    assert "nan" not in text and "inf" not in text and "e+" not in text
    assert node.thrust_measured is None


def test_serialized_thrust_is_read_and_checked_in_place():
    from rclpy.serialization import serialize_message

    from robochlam_nodes.ros.convert import seconds_to_stamp
    from robochlam_nodes.ros.guard import RejectedMessage, checked_serialized_thrust

    def raw(force: float, frame: str = "swimmer_body", t: float = 12.5) -> bytes:
        msg = WrenchStamped()
        msg.header.stamp = seconds_to_stamp(t)
        msg.header.frame_id = frame
        msg.wrench.force.x = force
        return serialize_message(msg)

    body = ("swimmer_body", "")
    assert checked_serialized_thrust(raw(2e-3), 13.0, 10.0, body) == (12.5, 2e-3)
    assert checked_serialized_thrust(raw(2e-3, "camera"), 13.0)[1] == 2e-3  # any frame
    for bad, reason in ((raw(2e-3, "camera"), "frame"), (raw(math.inf), "not finite"),
                        (raw(50.0), "bound"), (raw(1e-3)[:20], "undecodable"),
                        (raw(1e-3, t=1e6), "ahead of the clock")):
        try:
            checked_serialized_thrust(bad, 13.0, 10.0, body)
        except RejectedMessage as error:
            assert reason in str(error)
        else:
            raise AssertionError(f"accepted a message with a bad {reason}")
