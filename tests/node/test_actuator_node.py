import itertools
import math
import time

from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.srv import SetActuation
from robochlam_nodes.nodes.actuator_node import ActuatorNode, sample_to_msgs
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.convert import seconds_to_stamp
from robochlam_nodes.ros.qos import STATE


def _actuator(ros, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return ros.add(ActuatorNode(context=ros.context, parameter_overrides=params))


def _call(ros, srv_type, name, request):
    client = ros.node(f"client_{len(ros.nodes)}").create_client(srv_type, name)
    ros.spin_until(client.service_is_ready, what=f"service {name}")
    future = client.call_async(request)
    ros.spin_until(future.done, what=f"reply of {name}")
    return future.result()


def test_actuator_publishes_base_angle_as_joint_state(ros):
    node = _actuator(ros)
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(joints) >= 5, what="5 joint states")
    msg = joints[-1]
    assert msg.name == ["tail_base"]
    a0 = node.params.value.amplitude_rad
    assert abs(msg.position[0]) <= a0 + 1e-12


def test_actuation_starts_from_rest_with_a_ramp_and_consistent_phase(ros):
    _actuator(ros, ramp_time_s=5.0)
    actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    ros.spin_until(lambda: len(actuations) >= 3, what="3 actuation messages")
    msg = actuations[-1]
    assert msg.state == ActuationMsg.STATE_RAMPING
    assert 0.0 <= msg.effective_amplitude < msg.amplitude
    assert 0.0 <= msg.phase < 2 * math.pi
    assert math.isclose(msg.base_angle, msg.effective_amplitude * math.sin(msg.phase), abs_tol=1e-9)


def test_published_messages_are_those_of_the_generator_samples_at_their_stamps(ros):
    node = _actuator(ros, ramp_time_s=0.3)
    sampled = {}
    sample = node.generator.sample

    def recorded(t_s):
        s = sample(t_s)
        sampled[round(t_s * 1e9)] = (t_s, s)
        return s

    node.generator.sample = recorded
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    ros.spin_until(lambda: len(joints) >= 40 and len(actuations) >= 40, what="40 of each")
    for msg_joint, msg_actuation in zip(joints, actuations, strict=False):
        ns = msg_joint.header.stamp.sec * 1_000_000_000 + msg_joint.header.stamp.nanosec
        t_s, s = sampled[ns]
        want_joint, want_actuation = sample_to_msgs(s, seconds_to_stamp(t_s))
        assert msg_joint == want_joint
        assert msg_actuation == want_actuation
    assert {a.state for a in actuations} >= {ActuationMsg.STATE_RAMPING,
                                             ActuationMsg.STATE_RUNNING}


def test_diagnostics_show_the_last_sample_and_inactive_once_deactivated(ros):
    from diagnostic_msgs.msg import DiagnosticArray

    node = _actuator(ros, ramp_time_s=0.0)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")

    def actuation_status():
        return [s for d in diagnostics for s in d.status
                if s.name == "robochlam/actuator: actuation"]

    ros.spin_until(lambda: any(s.message == "running" for s in actuation_status()),
                   timeout_s=10, what="a running actuation on /diagnostics")
    values = {kv.key: kv.value for kv in actuation_status()[-1].values}
    assert float(values["amplitude_rad"]) == round(node.params.value.amplitude_rad, 4)
    assert float(values["angular_frequency_rad_s"]) == round(node.params.value.omega(), 4)
    assert int(values["cycle"]) >= 0
    node.trigger_deactivate()
    n = len(actuation_status())
    ros.spin_until(lambda: len(actuation_status()) >= n + 2, timeout_s=10,
                   what="two more statuses")
    assert [s.message for s in actuation_status()[n:]] == ["inactive"] * (
        len(actuation_status()) - n)


def test_target_dimensionless_length_sets_the_frequency(ros):
    node = _actuator(ros, target_dimensionless_length=2.2)
    # Paper tail: calL = 2.20 at omega = 1.31 rad/s.
    assert math.isclose(node.params.value.omega(), 1.31, rel_tol=0.02)


def test_out_of_range_amplitude_is_rejected_and_old_value_kept(ros):
    node = _actuator(ros)
    before = node.params.value.amplitude_rad
    result = node.set_parameters([Parameter("amplitude_rad", value=5.0)])[0]
    assert not result.successful and result.reason
    assert node.params.value.amplitude_rad == before
    assert node.get_parameter("amplitude_rad").value == before


def test_amplitude_beyond_the_actuator_limit_is_rejected_with_the_limit_name(ros):
    node = _actuator(ros)
    result = node.set_parameters([Parameter("amplitude_rad", value=1.2)])[0]
    assert not result.successful
    assert "max_amplitude_rad" in result.reason


def test_frequency_change_keeps_the_phase_continuous(ros):
    node = _actuator(ros, ramp_time_s=0.5)
    actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    ros.spin_until(lambda: len(actuations) >= 5, what="actuation")
    assert node.set_parameters([Parameter("angular_frequency_rad_s", value=3.0)])[0].successful
    n = len(actuations)
    ros.spin_until(lambda: len(actuations) >= n + 20, what="actuation after the change")
    # Continuity whatever the timer's jitter: between two messages the phase advances by the
    # integral of omega, so by between min(omega) and max(omega) times the stamp difference.
    for a, b in itertools.pairwise(actuations[n - 2 :]):
        dt = (b.header.stamp.sec - a.header.stamp.sec) + 1e-9 * (
            b.header.stamp.nanosec - a.header.stamp.nanosec
        )
        step = (b.phase - a.phase) % (2 * math.pi)
        low, high = sorted((a.angular_frequency, b.angular_frequency))
        assert low * dt - 1e-6 <= step <= high * dt + 1e-6
    assert actuations[-1].angular_frequency > actuations[n - 2].angular_frequency


def test_set_actuation_service_applies_or_refuses_with_reason(ros):
    node = _actuator(ros)
    ok = _call(
        ros,
        SetActuation,
        "/robochlam/actuator/set_actuation",
        SetActuation.Request(amplitude=0.814, angular_frequency=1.0, ramp_time=1.0),
    )
    assert ok.success, ok.message
    assert node.generator.config.amplitude_rad == 0.814
    refused = _call(
        ros,
        SetActuation,
        "/robochlam/actuator/set_actuation",
        SetActuation.Request(amplitude=0.9, angular_frequency=20.0),
    )
    assert not refused.success and "max_angular_frequency_rad_s" in refused.message
    assert node.generator.config.angular_frequency_rad_s == 1.0


def test_stop_service_ramps_down_to_idle(ros):
    node = _actuator(ros, ramp_time_s=0.2)
    actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    ros.spin_until(lambda: node.lifecycle_state == "active", what="active")
    reply = _call(ros, Trigger, "/robochlam/actuator/stop", Trigger.Request())
    assert reply.success
    ros.spin_until(
        lambda: actuations and actuations[-1].state == ActuationMsg.STATE_IDLE,
        what="idle after stop",
    )
    assert actuations[-1].effective_amplitude == 0.0


def _motor_params(motor_port, yoke, **extra):
    return dict(
        motor_port=motor_port,
        crank_radius_m=yoke.crank_radius_m,
        lever_length_m=yoke.lever_length_m,
        ramp_time_s=0.0,
        angular_frequency_rad_s=2.0,
        **extra,
    )


def _remove(ros, node):
    ros.nodes.remove(node)
    ros.executor.remove_node(node)
    node.destroy_node()


def test_serial_motor_waits_for_start_then_drives_the_fake_and_reads_the_lever_angle(ros):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController() as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke, watchdog_s=0.3))
        joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
        ros.spin_until(lambda: len(joints) >= 30, timeout_s=30, what="joint states")
        assert motor.watchdog_timeout_ms == 300
        assert not any(c.startswith("SPEED ") for c in motor.commands)  # never by itself
        assert _call(ros, Trigger, "/robochlam/actuator/start", Trigger.Request()).success
        n = len(joints)
        ros.spin_until(lambda: len(joints) >= n + 60, timeout_s=30, what="joint states")
        assert "SPEED 2.000000" in motor.commands
        angles = [m.position[0] for m in joints[n:]]
        # The encoder-driven lever angle moves and stays within the mechanism's amplitude.
        assert max(abs(a) for a in angles) <= yoke.amplitude_rad + 1e-6
        assert max(angles) - min(angles) > 0.05
        _remove(ros, node)
        assert motor.commands[-1].startswith("STOP")
        assert motor.speed_rad_s == 0.0


def test_emergency_stop_sets_the_motor_speed_to_zero_at_once(ros):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController() as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke, start_motor=True))
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=30, what="the motor turning")
        actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
        n = len(motor.commands)
        reply = _call(ros, Trigger, "/robochlam/actuator/emergency_stop", Trigger.Request())
        assert reply.success, reply.message
        assert motor.speed_rad_s == 0.0 and "STOP" in motor.commands[n:]
        ros.spin_until(lambda: len(actuations) >= 3, what="actuation after the stop")
        assert actuations[-1].state == ActuationMsg.STATE_IDLE
        _remove(ros, node)


def test_deactivate_stops_the_motor_and_activate_does_not_restart_it(ros):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController() as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke))
        ros.spin_until(lambda: node.lifecycle_state == "active", what="active")
        assert _call(ros, Trigger, "/robochlam/actuator/start", Trigger.Request()).success
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=30, what="the motor turning")
        node.trigger_deactivate()
        assert motor.speed_rad_s == 0.0
        node.trigger_cleanup()
        assert node.drive is None
        node.trigger_configure()
        node.trigger_activate()
        ros.spin_for(0.3)
        assert motor.speed_rad_s == 0.0
        reply = _call(ros, Trigger, "/robochlam/actuator/start", Trigger.Request())
        assert reply.success
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=30, what="turning again")
        _remove(ros, node)


def test_missing_motor_port_is_an_error_that_retries_until_the_motor_is_plugged_in(
    ros, tmp_path
):
    from diagnostic_msgs.msg import DiagnosticArray

    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    link = tmp_path / "motor"
    node = _actuator(ros, **_motor_params(str(link), yoke, retry_s=0.1))
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")

    def motor_status():
        return [s for d in diagnostics for s in d.status if s.name == "robochlam/actuator: motor"]

    ros.spin_until(lambda: motor_status(), timeout_s=10, what="motor diagnostics")
    assert motor_status()[-1].level == b"\x02"
    assert "cannot open motor controller" in motor_status()[-1].message
    assert node.lifecycle_state == "unconfigured"
    with FakeMotorController(link_path=link) as motor:
        ros.spin_until(lambda: node.lifecycle_state == "active", timeout_s=10, what="active")
        assert motor.commands[:2] == ["ID?", "WATCHDOG 500"]
        _remove(ros, node)


def test_unplugged_motor_reconnects_and_resumes(ros, tmp_path):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController(link_path=tmp_path / "motor") as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke, start_motor=True))
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=30, what="the motor turning")
        motor.disconnect()
        ros.spin_until(lambda: node.drive is not None and not node.drive.connected,
                       timeout_s=10, what="the link loss")
        ros.spin_until(lambda: motor.speed_rad_s == 0.0, timeout_s=10, what="the watchdog")
        assert motor.tripped
        motor.connect()
        ros.spin_until(lambda: node.drive.connected, timeout_s=10, what="the reconnect")
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=10, what="turning again")
        assert node.drive.reconnects == 1
        _remove(ros, node)


def test_a_watchdog_trip_keeps_the_motor_stopped_until_a_start(ros):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.nodes.actuator_node import WATCHDOG_STOPPED
    from robochlam_nodes.rig.actuation import ActuationState, ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController() as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke, start_motor=True,
                                              watchdog_s=0.3))
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=30, what="the motor turning")
        # The actuator's process stalls for a second: nothing runs its timers.
        ros.executor.remove_node(node)
        deadline = time.monotonic() + 10.0
        while not motor.tripped:
            assert time.monotonic() < deadline, "the watchdog did not trip"
            time.sleep(0.01)
        stalled = time.monotonic()
        while time.monotonic() < stalled + 0.7:
            time.sleep(0.05)
        ros.executor.add_node(node)
        tripped_at = motor.trips[-1]
        ros.spin_until(lambda: node.diagnostics.message("motor") == WATCHDOG_STOPPED,
                       timeout_s=10, what="the trip noticed")
        assert node.diagnostics.level("motor") == diag.ERROR
        assert node.generator.state_at(node._now()) == ActuationState.IDLE
        ros.spin_for(1.0)  # heartbeats and encoder reads go on; the motor stays stopped
        assert motor.speed_rad_s == 0.0
        assert node.diagnostics.message("motor") == WATCHDOG_STOPPED
        assert not [c for t, c in motor.log if t > tripped_at and c.startswith("SPEED ")
                    and float(c.split()[1]) != 0.0]
        assert node._on_start(Trigger.Request(), Trigger.Response()).success
        ros.spin_until(lambda: motor.speed_rad_s == 2.0, timeout_s=10, what="turning again")
        ros.spin_until(lambda: node.diagnostics.level("motor") == diag.OK, timeout_s=10,
                       what="the motor OK after the start")
        _remove(ros, node)


def test_a_jammed_motor_is_reported_with_the_length_of_its_stall(ros):
    from robochlam_nodes.devices.motor import FakeMotorController
    from robochlam_nodes.rig.actuation import ScotchYokeLever

    yoke = ScotchYokeLever.for_amplitude(0.435, 0.02)
    with FakeMotorController() as motor:
        node = _actuator(ros, **_motor_params(motor.port, yoke, start_motor=True,
                                              diagnostics_hold_s=30.0))
        joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
        ros.spin_until(lambda: motor.speed_rad_s == 2.0 and len(joints) > 150, timeout_s=30,
                       what="the motor turning for a while")
        assert node.diagnostics.level("following") == diag.STALE  # never reported
        motor.jammed = True
        t_jam = time.monotonic()
        ros.spin_until(lambda: node.diagnostics.level("following") == diag.ERROR, timeout_s=15,
                       what="the stall reported")
        assert "the motor does not follow: stalled for" in node.diagnostics.message("following")
        ros.spin_for(1.5)
        motor.jammed = False
        t_free = time.monotonic()
        ros.spin_until(lambda: node.diagnostics.level("following") == diag.WARN, timeout_s=15,
                       what="the end of the stall, with its length")
        text = node.diagnostics.message("following")
        length = float(text.split("stalled for ")[1].split(" s")[0])
        # From the first sample of the window that showed it (<= 1 s before the jam is seen)
        # to the first window that follows again (<= 1 s after the motor is free).
        assert t_free - t_jam - 1.0 - 0.2 <= length <= time.monotonic() - t_jam + 1.0
        _remove(ros, node)
