"""Monitor node: a silent stream and a second publisher show on /diagnostics and the status line."""

import io
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from robochlam_msgs.msg import Residuals, StrainGauge, ThrustBatch
from robochlam_nodes.nodes.monitor_node import MonitorNode
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.cdr import pack_thrust_batch
from robochlam_nodes.ros.convert import seconds_to_stamp
from robochlam_nodes.ros.qos import SENSOR, STATE

GAUGE = "/robochlam/strain_gauge/reading"
BATCH = "/robochlam/thrust/measured_batch"


def _monitor(ros, out, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(MonitorNode(out=out, context=ros.context, parameter_overrides=overrides))


def test_a_stream_that_goes_silent_is_reported_and_its_value_shown_stale(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out, period_s=30.0, stall_s=0.3, watch_period_s=0.05)
    pub = _gauge_publishers(ros)
    ros.spin_until(lambda: (pub.publish(_batch(time.time(), 1e-3)),
                            monitor.thrust_measured is not None)[1], what="a live thrust")
    assert monitor.diagnostics.level("streams") == diag.OK
    # Silence: the next status line comes from the watchdog, not the 30 s period.
    ros.spin_until(lambda: "thrust/measured silent" in out.getvalue(), timeout_s=10,
                   what="the stall on the status line")
    assert monitor.diagnostics.level("streams") >= diag.WARN
    line = [x for x in out.getvalue().splitlines() if "silent" in x][-1]
    assert "thrust measured   stale" in line and "+1.0000 mN" not in line
    ros.spin_until(lambda: monitor.diagnostics.level("streams") == diag.ERROR, timeout_s=10,
                   what="ERROR after three stall periods")
    ros.spin_until(lambda: (pub.publish(_batch(time.time(), 1e-3)),
                            monitor.diagnostics.level("streams") == diag.OK)[1],
                   what="OK again once the stream is back")


def test_a_second_publisher_on_a_watched_topic_is_an_error_naming_both(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out, period_s=30.0, watch_period_s=0.05)
    topic = "/robochlam/thrust/measured"
    ros.node("strain_gauge").create_publisher(WrenchStamped, topic, SENSOR)
    ros.spin_for(0.3)
    assert monitor.diagnostics.level("publishers") == diag.OK
    ros.node("impostor").create_publisher(WrenchStamped, topic, SENSOR)
    ros.spin_until(lambda: monitor.diagnostics.level("publishers") == diag.ERROR, timeout_s=10,
                   what="impostor flagged")
    text = monitor.problems["publishers:thrust/measured"][1]
    assert "2 publishers on thrust/measured" in text and "impostor" in text
    assert "strain_gauge" in text
    assert "2 publishers on thrust/measured" in out.getvalue()


def _gauge_publishers(ros):
    """The gauge's batch publisher, matched with the monitor."""
    pub = ros.node("strain_gauge").create_publisher(ThrustBatch, BATCH, STATE)
    ros.wait_for_subscribers(pub)
    return pub


def _published(diagnostics: list, task: str):
    """The monitor's newest status of ``task`` on /diagnostics, or None."""
    found = [s for array in diagnostics for s in array.status
             if s.name == f"robochlam/monitor: {task}"]
    return found[-1] if found else None


def _batch(t_s, force_n, provisional: bool = True) -> bytes:
    return pack_thrust_batch(np.atleast_1d(t_s), np.atleast_1d(force_n), provisional, 1)


def _serialized_batch(t_s: float, force: float) -> bytes:
    """A ThrustBatch of one sample as rclpy serializes it (any value, no check)."""
    return serialize_message(ThrustBatch(t=[t_s], force=[force], provisional=True))


def test_every_sample_of_the_batches_is_counted_and_the_newest_shown(ros):
    monitor = _monitor(ros, io.StringIO(), period_s=30.0)
    batches = _gauge_publishers(ros)
    now, n, per_batch = time.time(), 300, 20
    for k in range(n // per_batch):
        i = np.arange(k * per_batch, (k + 1) * per_batch)
        batches.publish(_batch(now + 1e-3 * i, 1e-6 * (i + 1), provisional=k < n // per_batch - 1))
        if k % 5 == 0:
            ros.spin_for(0.01)  # drains run between the batches too
    ros.spin_until(lambda: monitor.counts["thrust/measured"] >= n, what="every sample counted")
    ros.spin_for(0.2)
    assert monitor.counts == {"thrust/measured": n}
    assert monitor.measured.messages == {"batch": n // per_batch, "per_sample": 0}
    assert monitor.thrust_measured == 1e-6 * n
    assert monitor.provisional is False
    line = monitor.status_line(1.0)
    assert "thrust/measured  300.0 Hz" in line
    assert "+0.3000 mN (drift-corrected, " in line and " s behind)" in line
    assert not any(k.startswith("rejected/") for k in monitor.diagnostics.counters)


def test_the_monitor_does_not_read_the_gauge_readings(ros):
    _monitor(ros, io.StringIO(), period_s=30.0)
    reading = ros.node("strain_gauge").create_publisher(StrainGauge, GAUGE, SENSOR)
    batches = _gauge_publishers(ros)  # the monitor's subscriptions are made by now
    assert batches.get_subscription_count() == 1
    assert reading.get_subscription_count() == 0  # so the gauge does not publish them


def test_each_malformed_batch_or_sample_is_counted_and_never_seen(ros):
    monitor = _monitor(ros, io.StringIO(), period_s=30.0)
    published = ros.collect(DiagnosticArray, "/diagnostics", 10)
    batches = _gauge_publishers(ros)
    now = time.time()
    good = _batch(now, 2e-3)
    bad = [
        b"\x00\x01\x00\x00\x01",  # short
        b"\x00\x00" + good[2:],  # big endian
        bytes(range(7, 7 + len(good))),  # garbage
        serialize_message(ThrustBatch(t=[now, now], force=[1e-3])),  # ragged
        _serialized_batch(-1.0, 1e-3),  # stamp before 0
        _serialized_batch(now + 1e6, 1e-3),  # far ahead of the clock
        _serialized_batch(now, math.nan),
        _serialized_batch(now, math.inf),
        _serialized_batch(now, 1e300),  # beyond max_force_n
    ]
    for raw in bad:
        batches.publish(raw)
    d = monitor.diagnostics
    topic = "thrust/measured_batch"
    ros.spin_until(lambda: d.rejected_on(topic) >= len(bad),
                   what="every malformed message counted")
    assert d.rejected_on(topic) == len(bad)
    ros.spin_until(lambda: _published(published, "input") is not None, what="input published")
    status = _published(published, "input")
    assert status.level == bytes([diag.WARN])
    assert f"{topic} message rejected: thrust is beyond the physical bound" in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert sum(int(v) for k, v in values.items() if k.startswith(f"rejected/{topic}/")) == len(bad)
    assert values[f"rejected/{topic}/thrust_not_finite"] == "2"
    assert values[f"rejected/{topic}/thrust_beyond_bound"] == "1"
    assert values[f"rejected/{topic}/stamp_before_zero"] == "1"
    assert values[f"rejected/{topic}/stamp_ahead_of_clock"] == "1"
    assert values[f"rejected/{topic}/undecodable"] == "4"  # short, big endian, garbage, ragged
    assert monitor.last_seen == {} and not monitor.counts  # a rejected message is not seen
    assert monitor.thrust_measured is None and monitor.provisional is None
    batches.publish(good)
    ros.spin_until(lambda: monitor.provisional is True and monitor.thrust_measured == 2e-3,
                   what="good messages still shown")
    assert monitor.counts == {"thrust/measured": 1}


def test_the_status_line_says_how_far_the_newest_measured_stamp_is_behind_the_clock(ros):
    monitor = _monitor(ros, io.StringIO(), period_s=30.0)
    batches = _gauge_publishers(ros)
    stamp = time.time() - 7.0
    batches.publish(_batch(stamp - 0.5 * np.arange(2, -1, -1), np.full(3, 1e-3)))
    ros.spin_until(lambda: monitor.counts["thrust/measured"] >= 3, what="three thrusts")
    assert "+1.0000 mN (provisional, 7.25 s behind)" in monitor.status_line(
        1.0, now_s=stamp + 7.25)
    # A stream on time says so.
    assert "+1.0000 mN (provisional, 0.00 s behind)" in monitor.status_line(1.0, now_s=stamp)


def test_an_actuator_awaiting_its_start_is_shown_beside_the_base_angle_whatever_is_worst(ros):
    from diagnostic_msgs.msg import DiagnosticStatus

    monitor = _monitor(ros, io.StringIO(), period_s=30.0)
    pub = ros.node("diagnostics_source").create_publisher(DiagnosticArray, "/diagnostics", 10)
    ros.wait_for_subscribers(pub)

    def publish(level: int, message: str) -> None:
        pub.publish(DiagnosticArray(status=[
            DiagnosticStatus(level=bytes([level]), name="robochlam/actuator: actuation",
                             message=message),
            DiagnosticStatus(level=bytes([diag.ERROR]), name="robochlam/camera: source",
                             message="no frames")]))

    publish(diag.WARN, "stopped after a restart: call actuator/start (idle)")
    ros.spin_until(lambda: monitor.actuation_note is not None, what="the actuation WARN")
    line = monitor.status_line(1.0)
    assert "base angle    --    (stopped after a restart: call actuator/start (idle)) |" in line
    assert line.endswith("ERROR robochlam/camera: source: no frames")
    publish(diag.OK, "running")
    ros.spin_until(lambda: monitor.actuation_note is None, what="the actuation OK")
    assert "stopped after a restart" not in monitor.status_line(1.0)


def test_a_stream_that_resumes_after_a_stall_is_reported_with_the_length_of_its_gap(ros):
    out = io.StringIO()
    monitor = _monitor(ros, out, period_s=30.0, stall_s=0.3, watch_period_s=0.05,
                       diagnostics_hold_s=2.0)
    pub = ros.node("comparator").create_publisher(Residuals, "/robochlam/comparator/residuals",
                                                  STATE)
    ros.wait_for_subscribers(pub)

    def residuals() -> Residuals:
        msg = Residuals()
        msg.header.stamp = seconds_to_stamp(time.time())
        return msg

    ros.spin_until(lambda: (pub.publish(residuals()),
                            "comparator/residuals" in monitor.last_seen)[1],
                   what="live residuals")
    t_last = time.monotonic()
    ros.spin_until(lambda: "comparator/residuals silent" in out.getvalue(), timeout_s=10,
                   what="the stall")
    ros.spin_for(1.0)  # a gap of more than 1.3 s
    pub.publish(residuals())
    ros.spin_until(lambda: "comparator/residuals" in monitor.gaps, timeout_s=10,
                   what="the gap measured")
    gap = time.monotonic() - t_last
    length = monitor.gaps["comparator/residuals"][0]
    assert 1.3 <= length <= gap + 0.05
    assert monitor.diagnostics.level("gaps") == diag.WARN
    assert f"comparator/residuals: a gap of {length:.2f} s" in monitor.diagnostics.message("gaps")
    ros.spin_until(lambda: f"comparator/residuals had a gap of {length:.1f} s" in out.getvalue(),
                   timeout_s=10, what="the gap on the status line")
    # Reported for the hold time, then OK, saying when the last one was.
    ros.spin_until(lambda: (pub.publish(residuals()),
                            monitor.diagnostics.level("gaps") == diag.OK)[1],
                   timeout_s=10, what="the gap report back to OK after the hold")
    assert "no gap in the streams for" in monitor.diagnostics.message("gaps")
    ros.spin_until(lambda: "comparator/residuals" not in monitor.gaps, timeout_s=5,
                   what="the gap dropped from the status line")
