import math

from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import Actuation
from robochlam_nodes.nodes.actuator_node import ActuatorNode


def test_actuator_publishes_base_angle_as_joint_state(ros):
    node = ros.add(ActuatorNode(context=ros.context))
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states")
    ros.spin_until(lambda: len(joints) >= 5, what="5 joint states")
    msg = joints[-1]
    assert msg.name == ["tail_base"]
    a0 = node.params.value.amplitude_rad
    assert abs(msg.position[0]) <= a0 + 1e-12
    assert abs(msg.velocity[0]) <= a0 * node.params.value.angular_frequency_rad_s + 1e-12


def test_actuation_message_is_consistent_with_its_phase(ros):
    ros.add(ActuatorNode(context=ros.context))
    actuations = ros.collect(Actuation, "/robochlam/actuator/actuation")
    ros.spin_until(lambda: len(actuations) >= 3, what="3 actuation messages")
    msg = actuations[-1]
    assert 0.0 <= msg.phase < 2 * math.pi
    assert math.isclose(msg.base_angle, msg.effective_amplitude * math.sin(msg.phase), abs_tol=1e-9)


def test_out_of_range_amplitude_is_rejected_and_old_value_kept(ros):
    node = ros.add(ActuatorNode(context=ros.context))
    before = node.params.value.amplitude_rad
    result = node.set_parameters([Parameter("amplitude_rad", value=5.0)])[0]
    assert not result.successful
    assert result.reason
    assert node.params.value.amplitude_rad == before
    assert node.get_parameter("amplitude_rad").value == before


def test_nan_frequency_is_rejected_with_the_reason(ros):
    node = ros.add(ActuatorNode(context=ros.context))
    result = node.set_parameters([Parameter("angular_frequency_rad_s", value=float("nan"))])[0]
    assert not result.successful
    assert "angular_frequency_rad_s" in result.reason or "range" in result.reason


def test_valid_change_is_applied(ros):
    node = ros.add(ActuatorNode(context=ros.context))
    result = node.set_parameters([Parameter("amplitude_rad", value=0.814)])[0]
    assert result.successful
    assert node.params.value.amplitude_rad == 0.814
