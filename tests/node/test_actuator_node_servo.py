"""The actuator node on the servo backend (``motor_backend: dynamixel``) and the emulator."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robochlam_msgs.msg import Actuation
from robochlam_nodes.devices.dynamixel_emulator import FakeDynamixel
from robochlam_nodes.nodes.actuator_node import ActuatorNode
from robochlam_nodes.ros.qos import STATE

pytestmark = pytest.mark.timeout(60)


def _actuator(ros, port, **overrides):
    params = dict(motor_port=port, motor_backend="dynamixel", motor_baudrate=57600,
                  motor_timeout_s=0.5, ramp_time_s=0.0, angular_frequency_rad_s=2.0,
                  servo_min_angle_rad=-1.0, servo_max_angle_rad=1.0, **overrides)
    parameters = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(ActuatorNode(context=ros.context, parameter_overrides=parameters))


def _trigger(ros, name):
    client = ros.node(f"client_{len(ros.nodes)}").create_client(Trigger, name)
    ros.spin_until(client.service_is_ready, what=f"service {name}")
    future = client.call_async(Trigger.Request())
    ros.spin_until(future.done, what=f"reply of {name}")
    return future.result()


def _remove(ros, node):
    ros.nodes.remove(node)
    ros.executor.remove_node(node)
    node.destroy_node()


def test_servo_torque_stays_off_until_start_and_every_stop_path_turns_it_off(ros):
    with FakeDynamixel() as servo:
        node = _actuator(ros, servo.port)
        joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
        ros.spin_until(lambda: len(joints) >= 20, timeout_s=30, what="joint states")
        assert servo.item("Torque Enable") == 0
        assert not [w for w in servo.writes if w[1] == "Goal Position"]

        assert _trigger(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: servo.item("Torque Enable") == 1, timeout_s=30, what="torque on")
        assert _trigger(ros, "/robochlam/actuator/emergency_stop").success
        assert servo.item("Torque Enable") == 0  # before the reply

        assert _trigger(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: servo.item("Torque Enable") == 1, timeout_s=30, what="torque on")
        node.trigger_deactivate()
        assert servo.item("Torque Enable") == 0
        node.trigger_activate()
        assert _trigger(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: servo.item("Torque Enable") == 1, timeout_s=30, what="torque on")
        _remove(ros, node)  # shutdown
        assert servo.item("Torque Enable") == 0


def test_a_sample_the_servo_refuses_stops_the_actuation_and_keeps_the_torque_off(ros):
    # The servo stands beyond its limits (moved by hand with the torque off): the drive refuses
    # to turn the torque on there, and the node stops the actuation at once.
    with FakeDynamixel(initial_position=2048 + 1000) as servo:  # 1.53 rad > 1.0
        node = _actuator(ros, servo.port)
        actuations = ros.collect(Actuation, "/robochlam/actuator/actuation", STATE)
        ros.spin_until(lambda: node.lifecycle_state == "active", what="active")
        assert _trigger(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: node.diagnostics.counters["motor_errors"] >= 1, timeout_s=30,
                       what="the refusal")
        n = len(actuations)
        ros.spin_until(lambda: len(actuations) >= n + 3, what="actuation after the refusal")
        assert actuations[-1].state == Actuation.STATE_IDLE
        assert servo.item("Torque Enable") == 0
        assert not [w for w in servo.writes if w[1] == "Goal Position"]
        _remove(ros, node)
