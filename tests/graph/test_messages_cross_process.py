import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import CorrectedTrial as CorrectedTrialMsg
from robochlam_msgs.msg import (
    Residuals,
    StrainGauge,
    ThrustPrediction,
)
from robochlam_msgs.msg import TailShape as TailShapeMsg
from ros_harness import ROOT

QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)


def _samples():
    a = ActuationMsg(
        amplitude=0.435,
        effective_amplitude=0.2,
        angular_frequency=1.31,
        phase=1.0,
        base_angle=0.1683,
        base_angular_rate=0.0942,
        state=ActuationMsg.STATE_RAMPING,
        cycle=7,
        harmonic_amplitudes=[0.435, 0.002],
    )
    g = StrainGauge(
        voltage=1.25,
        zero_voltage=1.2,
        drift=0.001,
        force=2.5e-4,
        uncertainty=1e-5,
        provisional=True,
        trial=3,
    )
    s = TailShapeMsg(
        source="camera",
        length=0.2,
        valid=True,
        confidence=0.9,
        reason="",
        s=[0.0, 0.1, 0.2],
        x=[0.0, 0.099, 0.197],
        y=[0.0, 0.01, 0.03],
    )
    p = ThrustPrediction(
        method="nonlinear",
        instantaneous_force=1e-4,
        mean_force=2e-4,
        dimensionless_length=2.2,
        dimensionless_force=0.09,
        amplitude=0.435,
        angular_frequency=1.31,
        phase=2.0,
        compute_time=0.05,
        error_estimate=0.004,
        converged=True,
        message="ok",
    )
    r = Residuals(
        measured_force=1e-4,
        predicted_force=1.1e-4,
        residual_force=-1e-5,
        measured_mean_force=2e-4,
        measured_mean_force_uncertainty=1e-5,
        predicted_mean_force=2.1e-4,
        residual_mean_force=-1e-5,
        relative_mean_residual=-0.047,
        shape_difference=0.002,
        mean_shape_difference=0.0021,
        cycles=4,
        settled=True,
    )
    c = CorrectedTrialMsg(
        trial=2,
        start_time=1.0,
        start_zero_voltage=0.05,
        end_time=9.0,
        end_zero_voltage=0.051,
        noise_voltage=1e-4,
        gain_n_per_v=0.5,
        t=[2.0, 2.001],
        force=[1e-3, 1.1e-3],
        uncertainty=[5e-5, 5e-5],
    )
    for m in (a, g, s, p, r, c):
        m.header.frame_id = "tail_base"
        m.header.stamp.sec = 12
        m.header.stamp.nanosec = 345
    return [a, g, s, p, r, c]


@pytest.mark.graph
def test_every_robochlam_message_crosses_two_processes_both_ways(ros, procs):
    child = procs.python("echo_child", str(ROOT / "tests" / "graph" / "echo_child.py"))
    node = ros.node("echo_parent")
    for sample in _samples():
        name = type(sample).__name__
        received = []
        sub = node.create_subscription(type(sample), f"/probe/{name}/out", received.append, QOS)
        pub = node.create_publisher(type(sample), f"/probe/{name}/in", QOS)
        ros.wait_for_subscribers(pub, timeout_s=30)
        ros.wait_for_publishers(sub, timeout_s=30)
        # Matched on this side need not mean the child's reader has matched this writer yet:
        # the sample is sent again every half second until it comes back (bounded).
        last = [0.0]

        def echoed(r=received, p=pub, m=sample, last=last) -> bool:
            if not r and time.monotonic() - last[0] >= 0.5:
                p.publish(m)
                last[0] = time.monotonic()
            return bool(r)

        ros.spin_until(echoed, timeout_s=30, what=f"{name} echoed back")
        assert received[0] == sample, name
    assert child.stop() == 0, child.output()
