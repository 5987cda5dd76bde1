"""Estimator node in-process: it follows a viscosity ramp and raises WARN outside the band.

The inputs are synthetic messages of a ramped scene (xi_perp and xi_par lowered step by step,
as warming oil does), published with stamp times one segment at a time; the test waits until
the node has taken each segment, then for the next model/estimate. The model node, told to
follow the estimate, predicts with the fitted scene.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import ModelEstimate, ThrustBatch
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Drag, Scene, paper_scene
from robochlam_nodes.nodes.estimator_node import EstimatorNode
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.records import TailShape as TailShapeRecord
from robochlam_nodes.ros.cdr import ACTUATION_READER, pack_thrust_batch
from robochlam_nodes.ros.convert import seconds_to_stamp, shape_to_msg
from robochlam_nodes.ros.qos import STATE

NS = "/robochlam"
OMEGA = 5.24
A0 = 0.435
WINDOW_S = 12.0
FACTORS = (1.0, 0.94, 0.88, 0.80)  # xi / nominal per segment: the oil thins as it warms
RATES = {"act": 25.0, "thrust": 50.0, "shape": 10.0}


def _scene(factor: float) -> Scene:
    base = paper_scene(OMEGA, A0)
    return Scene(base.filament, Drag(base.drag.xi_perp_pa_s * factor,
                                     base.drag.xi_par_pa_s * factor), base.actuation)


def _messages(t0: float, factor: float, rng: np.random.Generator) -> list[tuple[str, object]]:
    """One segment of WINDOW_S seconds of the scene scaled by ``factor``, in stamp order."""
    pred = predict(_scene(factor), method="linear")
    out: list[tuple[float, str, object]] = []
    for key, rate in RATES.items():
        for t in t0 + np.arange(0.0, WINDOW_S, 1.0 / rate):
            t = float(t)
            ph = (OMEGA * (t - t0)) % (2.0 * math.pi)
            if key == "act":
                msg = ActuationMsg(amplitude=A0, effective_amplitude=A0, angular_frequency=OMEGA,
                                   phase=ph, base_angle=A0 * math.sin(ph),
                                   state=ActuationMsg.STATE_RUNNING)
                msg.header.stamp = seconds_to_stamp(t)
                msg.header.frame_id = "tail_base"
            elif key == "thrust":  # one sample per batch: each is waited for
                msg = pack_thrust_batch(np.array([t]),
                                        np.array([pred.force_at(ph) + rng.normal(0.0, 2e-5)]),
                                        True, 0)
            else:
                s, x, y = pred.shape_at(ph)
                msg = shape_to_msg(TailShapeRecord(t, s, x, y + rng.normal(0.0, 3e-4, y.size),
                                                   source="camera", length_m=0.2))
            out.append((t, key, msg))
    out.sort(key=lambda e: e[0])
    return [(k, m) for _, k, m in out]


def test_estimator_follows_a_viscosity_ramp_and_warns_outside_the_band(ros):
    params = [Parameter("window_s", value=WINDOW_S), Parameter("refit_period_s", value=0.1),
              Parameter("method", value="linear"), Parameter("band", value=0.15)]
    node = ros.add(EstimatorNode(context=ros.context, parameter_overrides=params))
    model = ros.add(ModelNode(context=ros.context, parameter_overrides=[
        Parameter("follow_estimate", value=True), Parameter("method", value="linear")]))
    estimates = ros.collect(ModelEstimate, f"{NS}/model/estimate", STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    src = ros.node("sources")
    pubs = {
        "act": src.create_publisher(ActuationMsg, f"{NS}/actuator/actuation", STATE),
        "thrust": src.create_publisher(ThrustBatch, f"{NS}/thrust/measured_batch", STATE),
        "shape": src.create_publisher(TailShapeMsg, f"{NS}/tail/shape/measured", STATE),
    }
    for pub in pubs.values():
        ros.wait_for_subscribers(pub)
    names = {"act": "actuation", "thrust": "thrust_measured", "shape": "tail_shape_measured"}
    rng = np.random.default_rng(5)
    nominal = paper_scene().drag.xi_perp_pa_s
    seen = []
    for k, factor in enumerate(FACTORS):
        t0 = 10.0 + k * WINDOW_S
        batch = _messages(t0, factor, rng)
        for start in range(0, len(batch), 5):
            chunk = batch[start:start + 5]
            expected = dict(node.received)
            for key, msg in chunk:
                pubs[key].publish(msg)
                expected[names[key]] = expected.get(names[key], 0) + 1
            ros.spin_until(lambda e=expected: all(node.received[n] >= c for n, c in e.items()),
                           what="the estimator to take the segment")
        count = len(estimates)
        # The next estimate whose window lies inside this segment.
        ros.spin_until(lambda c=count, t=t0: len(estimates) > c and estimates[-1].window_start
                       >= t, timeout_s=30.0, what="an estimate of this segment")
        est = estimates[-1]
        seen.append(est)
        truth = nominal * factor
        assert abs(est.xi_perp - truth) < max(3.0 * est.xi_perp_uncertainty, 0.01 * truth), (
            factor, est.xi_perp, est.xi_perp_uncertainty)
        assert est.stiffness > 0 and est.stiffness_uncertainty > 0
        assert t0 <= est.window_start < est.window_end <= t0 + WINDOW_S
    # In the 15 % band at 1.0, 0.94, 0.88; out of it at 0.80 (20 % lower, a few sigma).
    assert [e.in_band for e in seen] == [True, True, True, False]
    assert seen[-1].xi_perp_deviation < -0.17

    def warned() -> bool:
        return any(s.name.endswith("estimator: estimate") and s.level == DiagnosticStatus.WARN
                   and "xi_perp left the nominal band" in s.message
                   for d in diagnostics for s in d.status)

    ros.spin_until(warned, timeout_s=5.0, what="the WARN on /diagnostics")
    # The model node follows the estimate once an actuation arrives.
    model._on_estimate(seen[-1])
    act = ActuationMsg(amplitude=A0, effective_amplitude=A0, angular_frequency=OMEGA, phase=0.3,
                       state=ActuationMsg.STATE_RUNNING)
    act.header.stamp = seconds_to_stamp(100.0)
    model._on_actuation(ACTUATION_READER.read(serialize_message(act)))
    assert model.prediction is not None
    expected = _scene(seen[-1].xi_perp / nominal).dimensionless_length
    assert model.prediction.dimensionless_length == pytest_approx(expected)


def pytest_approx(value: float):
    import pytest

    return pytest.approx(value, rel=1e-3)
