import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_msgs.msg import ThrustPrediction
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Actuation, paper_scene
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.rig.actuation import yoke_harmonics
from robochlam_nodes.ros.qos import STATE


def _actuation(t, phase, amplitude=0.435, omega=1.31, effective=None, harmonics=()):
    msg = ActuationMsg(
        amplitude=amplitude,
        effective_amplitude=effective or amplitude,
        angular_frequency=omega,
        phase=phase,
        base_angle=amplitude * math.sin(phase),
        state=ActuationMsg.STATE_RUNNING,
        harmonic_amplitudes=list(harmonics),
    )
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int((t % 1) * 1e9)
    return msg


def _model(ros, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return ros.add(ModelNode(context=ros.context, parameter_overrides=params))


def _publisher(ros):
    node = ros.node("actuation_source")
    pub = node.create_publisher(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    ros.wait_for_subscribers(pub)
    return pub


def test_predicted_thrust_is_the_linear_force_at_the_actuation_phase(ros):
    _model(ros, method="linear")
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    pub = _publisher(ros)
    phases = np.linspace(0.0, 2 * math.pi, 9)[:-1]
    for i, phase in enumerate(phases):
        pub.publish(_actuation(10.0 + 0.1 * i, phase))
    ros.spin_until(lambda: len(thrust) >= len(phases), what="predicted thrust")
    reference = predict(paper_scene(1.31, 0.435), method="linear")
    for msg, phase in zip(thrust, phases, strict=True):
        assert msg.header.frame_id == "swimmer_body"
        assert math.isclose(
            msg.wrench.force.x, reference.force_at(phase), rel_tol=1e-9, abs_tol=1e-15
        )
    # Stamped to match the actuation used.
    assert thrust[3].header.stamp.sec == 10 and abs(thrust[3].header.stamp.nanosec - 3e8) < 10


def test_a_yoke_drive_is_predicted_with_the_harmonics_its_actuation_reports(ros):
    # A serial (Scotch-yoke) drive reports |psi_k| of atan(tan(a) sin theta): the prediction is
    # the yoke's (+3.3 % of linear thrust at a = 0.435 rad), not the sinusoid's.
    _model(ros, method="linear", prediction_rate_hz=100.0)
    records = ros.collect(ThrustPrediction, "/robochlam/model/prediction", STATE)
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    pub = _publisher(ros)
    harmonics = yoke_harmonics(0.435, 5)  # what the actuator reports: k = 1..5
    ros.spin_until(
        lambda: (pub.publish(_actuation(40.0 + 0.02 * len(records), 1.0, harmonics=harmonics)),
                 bool(records))[1],
        what="prediction record",
    )
    yoke = paper_scene(1.31, 0.435)
    yoke = type(yoke)(yoke.filament, yoke.drag, Actuation.scotch_yoke(0.435, 1.31))
    reference = predict(yoke, method="linear")
    sine = predict(paper_scene(1.31, 0.435), method="linear").mean_force_n
    # Against the exact series (harmonics to k = 13): the 7th (1.6e-5 of the fundamental) is
    # not reported; it moves the mean by ~1e-10 and the instantaneous thrust by 1.1e-4 at
    # this phase (its cross term with the fundamental oscillates at 6 and 8 omega).
    assert math.isclose(records[-1].mean_force, reference.mean_force_n, rel_tol=1e-7)
    assert records[-1].mean_force / sine > 1.03
    assert math.isclose(records[-1].amplitude, 2 * math.tan(0.435 / 2), rel_tol=1e-7)
    assert "harmonics" in records[-1].message
    assert math.isclose(thrust[-1].wrench.force.x, reference.force_at(1.0), rel_tol=3e-4)


def test_prediction_record_and_shape_are_published_with_the_scene(ros):
    _model(ros, method="linear", prediction_rate_hz=100.0)
    records = ros.collect(ThrustPrediction, "/robochlam/model/prediction", STATE)
    shapes = ros.collect(TailShapeMsg, "/robochlam/tail/shape/predicted", STATE)
    pub = _publisher(ros)
    ros.spin_until(
        lambda: (pub.publish(_actuation(20.0 + len(records), 1.0)), bool(records and shapes))[1],
        what="prediction record and shape",
    )
    rec = records[0]
    assert rec.method == "linear"
    assert math.isclose(rec.dimensionless_length, 2.20, abs_tol=0.01)
    assert rec.mean_force > 0 and rec.converged
    shape = shapes[0]
    assert shape.header.frame_id == "tail_base" and shape.valid
    assert len(shape.s) == len(shape.x) == len(shape.y) > 10


def test_auto_replaces_the_linear_prediction_by_the_chosen_method_without_blocking(ros):
    node = _model(ros, method="auto")
    pub = _publisher(ros)
    records = ros.collect(ThrustPrediction, "/robochlam/model/prediction", STATE)
    expected = predict(paper_scene(1.31, 0.814), method="auto").method
    t = [30.0]

    def step():
        t[0] += 0.2
        pub.publish(_actuation(t[0], 0.5, amplitude=0.814))
        return bool(records) and records[-1].method == expected

    ros.spin_until(step, timeout_s=60, what=f"a {expected} prediction")
    assert node.prediction.method == expected


def test_bad_scene_parameters_are_rejected_with_the_reason(ros):
    node = _model(ros)
    result = node.set_parameters([Parameter("method", value="spectral")])[0]
    assert not result.successful and "method must be one of" in result.reason
    result = node.set_parameters([Parameter("length_m", value=-0.2)])[0]
    assert not result.successful
    assert node.params.value.length_m == 0.2


def test_malformed_actuation_is_counted_on_diagnostics_and_nothing_non_finite_is_published(ros):
    _model(ros, method="linear")
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    pub = _publisher(ros)
    pub.publish(_actuation(40.0, float("nan")))
    pub.publish(_actuation(40.1, 1.0))

    def counted():
        for array in diagnostics:
            for status in array.status:
                if any(kv.key == "rejected/actuator/actuation/phase_not_finite"
                       and kv.value == "1" for kv in status.values):
                    return True
        return False

    ros.spin_until(lambda: counted() and len(thrust) >= 1, timeout_s=15, what="malformed count")
    assert all(math.isfinite(m.wrench.force.x) for m in thrust)
    assert len(thrust) == 1


def test_tail_and_fluid_parameters_outside_their_physical_range_are_rejected(ros):
    node = _model(ros)
    for name, value in [("stiffness_n_m2", 999.0), ("stiffness_n_m2", 1e-9),
                        ("length_m", 5.0), ("xi_perp_pa_s", 1e5), ("xi_par_pa_s", 1e-4)]:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
    assert node.params.value.stiffness_n_m2 == 6.1e-4 and node.params.value.length_m == 0.2
    # The paper's stiffest tail is inside.
    assert node.set_parameters([Parameter("stiffness_n_m2", value=1.3e-3)])[0].successful


def test_a_scene_the_model_cannot_solve_keeps_the_last_good_prediction_flowing_with_a_warn(ros):
    node = _model(ros, method="linear")
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    pub = _publisher(ros)
    t = [50.0]

    def publish(phase=1.0):
        t[0] += 0.05
        pub.publish(_actuation(t[0], phase))

    ros.spin_until(lambda: (publish(), bool(thrust))[1], what="a first prediction")
    good = predict(paper_scene(1.31, 0.435), method="linear").force_at(1.0)
    # In range, but a 1 cm tail this stiff has calL = 0.03 < 0.1: the model cannot solve it.
    assert node.set_parameters([Parameter("length_m", value=0.01),
                                Parameter("stiffness_n_m2", value=0.1)])[0].successful
    before = len(thrust)
    ros.spin_until(lambda: (publish(), len(thrust) >= before + 10)[1],
                   what="thrust still flowing")
    assert all(math.isclose(m.wrench.force.x, good, rel_tol=1e-9) for m in thrust[before:])

    def warned():
        return any(s.name.endswith("model: prediction") and s.level == b"\x01"
                   and "keeping the last good prediction" in s.message
                   for a in diagnostics for s in a.status)

    ros.spin_until(lambda: (publish(), warned())[1], timeout_s=15, what="the WARN")
def test_a_refused_result_publishes_the_fallback_and_warns_with_the_reason(ros):
    # omega = 3.5e5 rad/s (calL 50): periodic's orbit there is unresolved (forms 100 % apart,
    # calF -5.0, once returned as converged).
    node = _model(ros, method="periodic", prediction_rate_hz=100.0)
    records = ros.collect(ThrustPrediction, "/robochlam/model/prediction", STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    pub = _publisher(ros)
    t = [50.0]

    def warned():
        for array in diagnostics:
            for status in array.status:
                if status.level in (b"\x01", 1) and (  # WARN
                    "periodic failed (not resolved: its two force forms differ" in status.message
                ):
                    return True
        return False

    def step():
        t[0] += 0.2
        pub.publish(_actuation(t[0], 0.5, omega=3.5e5))
        return warned() and bool(records) and not records[-1].converged

    ros.spin_until(step, timeout_s=60, what="a WARN with the refusal")
    assert node.prediction.method == "linear" and not node.prediction.converged
    rec = records[-1]
    assert rec.method == "linear" and math.isfinite(rec.mean_force)
    fallback = predict(paper_scene(3.5e5, 0.435), method="linear")
    assert math.isclose(rec.mean_force, fallback.mean_force_n, rel_tol=1e-9)
