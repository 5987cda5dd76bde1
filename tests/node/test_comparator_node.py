"""Comparator node in-process: residuals, thresholds on /diagnostics, resets, malformed input.

Streams are published with synthetic header stamps (the comparator works in stamp time), one
time step at a time, waiting until the node has taken each step's messages (no loss, no sleep).
"""

import math
import struct

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import Residuals, ThrustBatch
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.compare.comparator import Comparator
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.nodes.comparator_node import ComparatorNode, ComparatorParams
from robochlam_nodes.records import TailShape as TailShapeRecord
from robochlam_nodes.ros.cdr import pack_thrust_batch
from robochlam_nodes.ros.convert import seconds_to_stamp, shape_to_msg
from robochlam_nodes.ros.qos import SENSOR_RELIABLE, STATE

NS = "/robochlam"
OMEGA = 2 * math.pi  # 1 s period
RATE_HZ = 50.0
PREDICTED_MEAN = 1.0e-3  # N
AMPLITUDE_N = 0.5e-3


def _batch(t, force, frame="swimmer_body"):
    """A serialized ThrustBatch of one sample (the gauge's batches, as the node takes them)."""
    return pack_thrust_batch(np.array([t]), np.array([force]), True, 0, frame)


def _wrench(t, force, frame="swimmer_body"):
    msg = WrenchStamped()
    msg.header.stamp = seconds_to_stamp(t)
    msg.header.frame_id = frame
    msg.wrench.force.x = force
    return msg


def _actuation(t, t0):
    phase = (OMEGA * (t - t0)) % (2 * math.pi)
    msg = ActuationMsg(amplitude=0.435, effective_amplitude=0.435, angular_frequency=OMEGA,
                       phase=phase, base_angle=0.435 * math.sin(phase),
                       state=ActuationMsg.STATE_RUNNING)
    msg.header.stamp = seconds_to_stamp(t)
    msg.header.frame_id = "tail_base"
    return msg


class Rig:
    """Publishers of the comparator's inputs plus a mirror Comparator fed the same values."""

    def __init__(self, ros, node):
        self.ros, self.node = ros, node
        src = ros.node("sources")
        self.measured = src.create_publisher(
            ThrustBatch, f"{NS}/thrust/measured_batch", STATE)
        self.predicted = src.create_publisher(WrenchStamped, f"{NS}/thrust/predicted", STATE)
        self.actuation = src.create_publisher(ActuationMsg, f"{NS}/actuator/actuation", STATE)
        self.shape_measured = src.create_publisher(TailShapeMsg, f"{NS}/tail/shape/measured", STATE)
        self.shape_predicted = src.create_publisher(TailShapeMsg, f"{NS}/tail/shape/predicted",
                                                    STATE)
        for pub in (self.measured, self.predicted, self.actuation, self.shape_measured,
                    self.shape_predicted):
            ros.wait_for_subscribers(pub)
        self.mirror = Comparator(node.params.value.config())

    def _wait(self, expected):
        self.ros.spin_until(lambda: all(self.node.received[k] >= n for k, n in expected.items()),
                            what=f"the comparator to take {expected}")

    def run(self, t0, duration_s, offset_n, t_first=None):
        """Publish a steady run: measured = predicted + offset_n, stamps from t_first (t0)."""
        t_first = t0 if t_first is None else t_first
        for t in t_first + np.arange(0.0, duration_s, 1.0 / RATE_HZ):
            t = float(t)
            predicted = PREDICTED_MEAN + AMPLITUDE_N * math.sin(OMEGA * (t - t0))
            act = _actuation(t, t0)
            expected = {k: self.node.received[k] + 1
                        for k in ("actuation", "thrust_predicted", "thrust_measured")}
            self.actuation.publish(act)
            self.predicted.publish(_wrench(t, predicted))
            self.measured.publish(_batch(t, predicted + offset_n))
            self.mirror.on_actuation(t, act.phase, OMEGA, 0.435, True)
            self.mirror.on_predicted(t, predicted)
            self.mirror.on_measured(t, predicted + offset_n)
            self._wait(expected)


def _comparator(ros, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return ros.add(ComparatorNode(context=ros.context, parameter_overrides=params))


def _latest_status(diagnostics):
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.endswith("comparator: residuals"):
                return status
    return None


def _status_after(ros, node, diagnostics, condition, what):
    def check():
        node.diagnostics.publish()
        status = _latest_status(diagnostics)
        return status is not None and condition(status)

    ros.spin_until(check, what=what)
    return _latest_status(diagnostics)


@pytest.mark.parametrize(
    "offset_n, level",
    [(0.0, DiagnosticStatus.OK), (0.5e-3, DiagnosticStatus.WARN), (1.0e-3, DiagnosticStatus.ERROR)],
    ids=["equal-OK", "50%-WARN", "100%-ERROR"],
)
def test_residual_means_match_the_core_and_the_status_follows_the_thresholds(ros, offset_n, level):
    node = _comparator(ros, settle_periods=1.0, publish_rate_hz=50.0)
    residuals = ros.collect(Residuals, f"{NS}/comparator/residuals", STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    rig = Rig(ros, node)
    rig.run(t0=50.0, duration_s=4.0, offset_n=offset_n)
    expected = rig.mirror.residuals(0.0)
    assert expected.cycles >= 2
    ros.spin_until(lambda: residuals and residuals[-1].cycles == expected.cycles,
                   what="residuals over every settled cycle")
    msg = residuals[-1]
    assert msg.settled and msg.header.frame_id == "swimmer_body"
    # Same science as the core fed the same samples (exact up to float rounding) ...
    assert math.isclose(msg.measured_mean_force, expected.measured_mean_force_n, rel_tol=1e-12)
    assert math.isclose(msg.predicted_mean_force, expected.predicted_mean_force_n, rel_tol=1e-12)
    # ... and the physics: a sinusoid's mean over whole cycles (50 samples a cycle: 1e-3 rel).
    assert math.isclose(msg.predicted_mean_force, PREDICTED_MEAN, rel_tol=1e-3)
    assert math.isclose(msg.residual_mean_force, offset_n, abs_tol=1e-6)
    assert math.isclose(msg.relative_mean_residual, offset_n / PREDICTED_MEAN, abs_tol=1e-3)
    assert math.isclose(msg.residual_force, offset_n, abs_tol=1e-12)
    status = _status_after(ros, node, diagnostics, lambda s: "cycles" in s.message,
                           "a judged status")
    assert status.level == level, status.message


def test_time_going_backwards_resets_the_windows_instead_of_mixing_runs(ros):
    node = _comparator(ros, settle_periods=1.0, publish_rate_hz=50.0)
    residuals = ros.collect(Residuals, f"{NS}/comparator/residuals", STATE)
    rig = Rig(ros, node)
    rig.run(t0=50.0, duration_s=3.5, offset_n=0.5e-3)
    ros.spin_until(lambda: residuals and residuals[-1].cycles >= 2, what="a settled first run")
    # The bag loops: stamps restart at 50 s, now with another offset.
    rig.run(t0=50.0, duration_s=0.5, offset_n=0.0)
    assert node.comparator.stats.resets >= 1
    ros.spin_until(lambda: residuals[-1].header.stamp.sec == 50, what="residuals of the new run")
    assert not residuals[-1].settled and residuals[-1].cycles == 0
    rig.run(t0=50.0, duration_s=3.5, offset_n=0.0, t_first=50.5)
    ros.spin_until(lambda: residuals[-1].cycles >= 2, what="a settled second run")
    # Only the second run is in the means.
    assert math.isclose(residuals[-1].residual_mean_force, 0.0, abs_tol=1e-9)


def test_malformed_messages_are_counted_and_ignored(ros):
    node = _comparator(ros, publish_rate_hz=50.0)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    residuals = ros.collect(Residuals, f"{NS}/comparator/residuals", STATE)
    rig = Rig(ros, node)
    nan = pack_thrust_batch(np.array([10.0]), np.array([0.0]), True, 0)
    nan = nan[:-16] + struct.pack("<d", math.nan) + nan[-8:]  # the force of the one sample
    rig.measured.publish(nan)
    rig.measured.publish(_batch(10.1, 1e-3, frame="camera"))
    bad_shape = TailShapeMsg(valid=True, s=[0.0, 0.1], x=[0.0], y=[0.0, 0.0])
    bad_shape.header.frame_id = "tail_base"
    rig.shape_measured.publish(bad_shape)
    rig.measured.publish(_batch(10.2, 1e-3))

    def counted(status):
        values = {kv.key: kv.value for kv in status.values}
        return (values.get("rejected/thrust/measured_batch/thrust_not_finite") == "1"
                and values.get("rejected/thrust/measured_batch/wrong_frame") == "1"
                and sum(int(v) for k, v in values.items()
                        if k.startswith("rejected/tail/shape/measured/")) == 1)

    ros.spin_until(lambda: node.received["thrust_measured"] >= 1, what="the good sample")
    _status_after(ros, node, diagnostics, counted, "malformed counts on /diagnostics")
    ros.spin_until(lambda: bool(residuals), what="residuals after malformed input")
    assert residuals[-1].measured_force == 0.0 and not residuals[-1].settled
    assert all(math.isfinite(m.measured_mean_force) for m in residuals)


def test_shape_difference_is_the_fig5_difference_of_the_paired_shapes(ros):
    node = _comparator(ros, publish_rate_hz=50.0)
    residuals = ros.collect(Residuals, f"{NS}/comparator/residuals", STATE)
    rig = Rig(ros, node)
    s = np.linspace(0.0, 0.2, 41)
    expected = []
    for k in range(5):
        t = 20.0 + 0.1 * k
        predicted = TailShapeRecord(t, s, s, 0.01 * np.sin(10 * s), source="linear", length_m=0.2)
        measured = TailShapeRecord(t + 0.001, s, s, 0.01 * np.sin(10 * s) + 1e-3 * (k + 1),
                                   source="camera", length_m=0.2)
        rig.shape_predicted.publish(shape_to_msg(predicted))
        rig.shape_measured.publish(shape_to_msg(measured))
        expected.append(shape_difference(measured, predicted))
    ros.spin_until(lambda: node.received["tail_shape_measured"] >= 5
                   and node.received["tail_shape_predicted"] >= 5, what="shapes taken")
    rig.measured.publish(_batch(21.0, 1e-3))  # residuals are published once thrust is known
    n_pairs = len(expected) - 1  # the newest measured shape waits for a later predicted one
    ros.spin_until(lambda: residuals and math.isclose(
        residuals[-1].mean_shape_difference, float(np.mean(expected[:n_pairs])), rel_tol=1e-9),
        what="the mean Fig. 5 difference of the paired shapes")
    assert math.isclose(residuals[-1].shape_difference, expected[n_pairs - 1], rel_tol=1e-9)


def test_thresholds_are_validated_and_a_threshold_change_keeps_the_windows(ros):
    node = _comparator(ros)
    result = node.set_parameters([Parameter("error_relative_residual", value=0.1)])[0]
    assert not result.successful and "error_relative_residual must be >=" in result.reason
    assert node.params.value.error_relative_residual == 0.6
    before = node.comparator
    assert node.set_parameters([Parameter("warn_relative_residual", value=0.1)])[0].successful
    assert node.comparator is before and node.comparator.config.warn_relative_residual == 0.1
    assert node.set_parameters([Parameter("tolerance_s", value=0.05)])[0].successful
    assert node.comparator is not before and node.comparator.config.tolerance_s == 0.05
    with pytest.raises(ValueError, match="publish_rate_hz"):
        ComparatorParams(publish_rate_hz=0.0)


def test_without_a_batch_publisher_the_per_sample_stream_is_taken_and_no_sample_twice(ros):
    node = _comparator(ros)
    src = ros.node("gauge")
    per_sample = src.create_publisher(WrenchStamped, f"{NS}/thrust/measured", SENSOR_RELIABLE)
    ros.wait_for_subscribers(per_sample, timeout_s=15.0)  # subscribed once no batch comes
    assert node.measured.per_sample
    for k in range(5):
        per_sample.publish(_wrench(30.0 + 0.001 * k, 1e-3))
    ros.spin_until(lambda: node.received["thrust_measured"] >= 5, what="5 per-sample messages")
    # The gauge's batches appear, holding samples already taken: only the newer ones count.
    batches = src.create_publisher(ThrustBatch, f"{NS}/thrust/measured_batch", STATE)
    ros.wait_for_subscribers(batches)
    ros.spin_until(lambda: not node.measured.per_sample, timeout_s=15.0,
                   what="the switch back to the batches")
    t = 30.0 + 0.001 * np.arange(8)
    batches.publish(pack_thrust_batch(t, np.full(8, 1e-3), True, 0))
    ros.spin_until(lambda: node.received["thrust_measured"] >= 8, what="the three new samples")
    batches.publish(_batch(30.01, 1e-3))
    ros.spin_until(lambda: node.received["thrust_measured"] >= 9, what="the next batch")
    assert node.received["thrust_measured"] == 9
    assert node.measured.messages["per_sample"] == 5


def test_inputs_are_taken_at_each_publication_and_by_a_timer_only_while_publishing_is_slower(ros):
    node = ros.add(ComparatorNode(context=ros.context))
    p = node.params.value
    assert p.publish_rate_hz >= p.take_rate_hz
    assert node._take_timer is None  # the publication's take is enough
    node.set_parameters([Parameter("publish_rate_hz", value=2.0)])
    assert node._take_timer is not None
    assert node._take_timer.timer_period_ns == round(1e9 / p.take_rate_hz)
    node.set_parameters([Parameter("publish_rate_hz", value=p.take_rate_hz)])
    assert node._take_timer is None
