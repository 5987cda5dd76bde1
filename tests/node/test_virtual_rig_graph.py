"""The virtual rig in one process: actuator -> virtual rig -> (pty ADC) -> strain gauge."""

import math
import threading

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import CorrectedTrial as CorrectedTrialMsg
from robochlam_msgs.msg import StrainGauge
from robochlam_msgs.srv import Tare
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.nodes.actuator_node import ActuatorNode
from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeNode
from robochlam_nodes.nodes.virtual_rig_node import ADC_LINK, VirtualRigNode, lead_target
from robochlam_nodes.rig.adc_serial import AdcStreamReader
from robochlam_nodes.rig.gauge_records import LinkState
from robochlam_nodes.ros.qos import SENSOR, STATE


def _nodes(ros, actuator=(), rig=(), gauge=()):
    a = ros.add(
        ActuatorNode(
            context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in actuator]
        )
    )
    r = ros.add(
        VirtualRigNode(
            context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in rig]
        )
    )
    g = ros.add(
        StrainGaugeNode(
            context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in gauge]
        )
    )
    return a, r, g


def test_virtual_rig_streams_gauge_samples_and_frames(ros):
    _, rig, _ = _nodes(ros)
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", SENSOR)
    frames = ros.collect(Image, "/robochlam/camera/image_raw", SENSOR)
    ros.spin_until(
        lambda: len(readings) >= 500 and len(frames) >= 3,
        timeout_s=60,
        what="gauge readings and frames",
    )
    stamps = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in readings])
    # 1 kHz from the device clock: the stamps keep the sample spacing.
    assert np.median(np.diff(stamps)) == pytest.approx(1e-3, rel=1e-3)
    assert all(r.provisional for r in readings)
    assert frames[-1].encoding == "mono8" and (frames[-1].width, frames[-1].height) == (720, 480)
    assert (rig.device_dir / "tail_calibration.yaml").is_file()


def test_gauge_sample_rate_parameter_sets_the_spacing_of_the_samples(ros):
    _nodes(ros, rig=[("gauge_sample_rate_hz", 2000.0)])
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", SENSOR)
    ros.spin_until(lambda: len(readings) >= 1000, timeout_s=60, what="gauge readings")
    stamps = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in readings])
    assert np.median(np.diff(stamps)) == pytest.approx(0.5e-3, rel=1e-3)


def test_lead_target_extrapolates_the_command_to_second_order():
    a0, omega, dt, lead = 0.435, 5.24, 0.01, 0.025

    def command(t):
        return (t, a0 * math.sin(omega * t), a0 * omega * math.cos(omega * t))

    for t in np.linspace(0.3, 1.5, 13):
        t_end, angle, rate = lead_target(command(t - dt), command(t), lead)
        _, true_angle, true_rate = command(t + lead)
        assert t_end == t + lead
        # Third order in omega * lead (0.13 rad), the acceleration a backward difference:
        # < 1e-3 of a0 and 1.5 % of a0 omega (first order would be 9e-3 and 13 %).
        assert abs(angle - true_angle) < 1e-3 * a0
        assert abs(rate - true_rate) < 0.015 * a0 * omega
    assert lead_target(command(0.0), command(0.01), 0.0) == command(0.01)
    assert lead_target(command(0.01), command(0.01), 0.1)[1:] == pytest.approx(
        (command(0.01)[1] + 0.1 * command(0.01)[2], command(0.01)[2]))


@pytest.mark.parametrize("rate_hz", [1000.0, 20000.0])
def test_adc_samples_reach_the_pty_once_due_and_frames_are_not_ahead_of_the_clock(ros, rate_hz):
    """The simulation runs lead_s ahead of the commands; what it shows never does."""
    ros.add(ActuatorNode(context=ros.context))
    overrides = [Parameter("lead_s", value=0.05), Parameter("gauge_sample_rate_hz", value=rate_hz)]
    rig = ros.add(VirtualRigNode(context=ros.context, parameter_overrides=overrides))
    clock = rig.get_clock()
    arrivals = []  # (ROS time at arrival [s], sample)
    frames = []  # (stamp, ROS time at reception) [s]
    lock = threading.Lock()

    def on_samples():
        with lock:
            now = clock.now().nanoseconds * 1e-9
            arrivals.extend((now, sample) for sample in reader.drain())

    def on_frame(msg):
        frames.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                       clock.now().nanoseconds * 1e-9))

    ros.node("frames").create_subscription(Image, "/robochlam/camera/image_raw", on_frame,
                                           SENSOR)
    reader = AdcStreamReader(rig.device_dir / ADC_LINK, read_timeout_s=0.02)
    reader.set_listener(on_samples)
    with reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, 10.0)
        ros.spin_until(lambda: len(arrivals) >= 0.6 * rate_hz and len(frames) >= 5, timeout_s=60,
                       what="ADC samples and frames")
        assert rig.rig is not None
        # Ahead of its command, unless a starved CPU left it lag_drop_s behind the clock: then
        # the integration stopped short and the next command jumps (rig.realtime).
        behind = rig.lag.behind_s(rig.rig.time_s, rig._now_s()) > rig.lag.bounds.drop_s
        assert rig.rig.time_s > rig._command[0] or behind
    with lock:
        seqs = [sample.seq for _, sample in arrivals]
        early = [sample.t_s - now for now, sample in arrivals if sample.t_s > now + 1e-6]
    assert not early, f"{len(early)} samples arrived before their time (up to {max(early)} s)"
    assert np.all(np.diff(seqs) == 1)  # in order, none lost or duplicated
    assert all(stamp <= received for stamp, received in frames)


def _tare(ros, client, end, duration=0.3):
    future = client.call_async(Tare.Request(duration=duration, end_of_trial=end))
    ros.spin_until(future.done, timeout_s=30, what="tare reply")
    reply = future.result()
    assert reply.success, reply.message
    return reply


def _trigger(ros, name):
    client = ros.node(f"client_{len(ros.nodes)}").create_client(Trigger, name)
    assert ros.call(client, Trigger.Request()).success


@pytest.mark.slow
def test_measured_mean_thrust_of_the_virtual_rig_matches_the_model_within_noise(ros):
    """The paper's protocol: tare, run, stop, tare; the corrected trial comes in one message."""
    omega = 5.24  # calL = 3.11: a short period, so whole cycles come quickly
    _nodes(
        ros,
        actuator=[("angular_frequency_rad_s", omega), ("ramp_time_s", 0.0), ("autostart", False)],
        rig=[("stiffness_factor", 1.0)],
    )
    trials = ros.collect(CorrectedTrialMsg, "/robochlam/strain_gauge/corrected_trial", STATE)
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", SENSOR)
    ros.spin_until(lambda: len(readings) >= 10, timeout_s=60, what="gauge readings")
    tare = ros.node("tare_client").create_client(Tare, "/robochlam/strain_gauge/tare")
    ros.spin_until(tare.service_is_ready, what="tare service")
    period = 2 * math.pi / omega
    _tare(ros, tare, end=False)
    clock = ros.nodes[0].get_clock()
    t_start = clock.now().nanoseconds * 1e-9
    _trigger(ros, "/robochlam/actuator/start")
    ros.spin_until(
        lambda: clock.now().nanoseconds * 1e-9 > t_start + 5 * period,
        timeout_s=60,
        what="five periods",
    )
    actuations = ros.collect(ActuationMsg, "/robochlam/actuator/actuation", STATE)
    _trigger(ros, "/robochlam/actuator/stop")
    # The gauge refuses a no-load tare until the actuator is idle; then the tail relaxes (a
    # shorter wait leaves its load in the end zero: 2.7 % less mean thrust after one period).
    ros.spin_until(lambda: bool(actuations) and actuations[-1].state == ActuationMsg.STATE_IDLE,
                   timeout_s=60, what="the actuator idle")
    ros.spin_for(3 * period)
    _tare(ros, tare, end=True)
    ros.spin_until(lambda: bool(trials), what="corrected trial")
    t = np.asarray(trials[0].t)
    f = np.asarray(trials[0].force)
    window = (t >= t_start + 2 * period) & (t < t_start + 4 * period)
    # Every sample of the window arrived (1 kHz), so the mean is over two whole periods.
    assert window.sum() == pytest.approx(2 * period * 1000, abs=3)
    measured = f[window].mean()
    expected = predict(paper_scene(omega, 0.435), method="nonlinear").mean_force_n
    noise = 0.5 * 1e-4 / math.sqrt(window.sum())  # 0.5 N/V x 0.1 mV / sqrt(n)
    # 2 %: the virtual tail is stepped on the commanded path (100 Hz commands).
    assert measured == pytest.approx(expected, abs=5 * noise + 0.02 * abs(expected))


def test_tare_at_start_and_end_of_trial_publishes_the_drift_corrected_series(ros):
    # Actuator idle (no load): the gauge sees only the offset, the drift and noise.
    _nodes(ros, actuator=[("autostart", False)], rig=[("drift_rate_v_per_s", 1e-3)])
    trials = ros.collect(CorrectedTrialMsg, "/robochlam/strain_gauge/corrected_trial", STATE)
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", SENSOR)
    ros.spin_until(lambda: len(readings) >= 10, timeout_s=60, what="gauge readings")
    client = ros.node("tare_client").create_client(Tare, "/robochlam/strain_gauge/tare")
    ros.spin_until(client.service_is_ready, what="tare service")

    def call(end):
        future = client.call_async(Tare.Request(duration=0.3, end_of_trial=end))
        ros.spin_until(future.done, timeout_s=30, what="tare reply")
        return future.result()

    start = call(False)
    assert start.success, start.message
    assert start.zero_voltage == pytest.approx(0.05, abs=5e-3)
    ros.spin_for(1.0)
    end = call(True)
    assert end.success, end.message
    ros.spin_until(lambda: bool(trials), what="corrected trial")
    trial = trials[0]
    # 1 mV/s of drift at 0.5 N/V would read as +0.5 mN/s of thrust; corrected it is ~0.
    force = np.array(trial.force)
    assert abs(force.mean()) < 5 * 0.5 * 1e-4
    raw_slope = (end.zero_voltage - start.zero_voltage) / (trial.end_time - trial.start_time)
    assert raw_slope == pytest.approx(1e-3, rel=0.2)


def test_a_rig_behind_its_clock_drops_simulated_time_and_the_adc_shows_the_gap(ros):
    """A manual /clock: commands on time are simulated, a jump of the clock makes a counted gap."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    overrides = [Parameter("use_sim_time", value=True), Parameter("frame_rate_hz", value=0.0)]
    rig = ros.add(VirtualRigNode(context=ros.context, parameter_overrides=overrides))
    probe = ros.node("clock_and_commands")
    clock_pub = probe.create_publisher(Clock, "/clock", 10)
    joints = probe.create_publisher(JointState, "/robochlam/actuator/joint_states", STATE)
    ros.wait_for_subscribers(joints)

    def at(t):
        """Set the clock to t and command the angle of t [s]."""
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(t), round((t % 1) * 1e9)
        clock_pub.publish(msg)
        ros.spin_until(lambda: abs(rig._now_s() - t) < 1e-6, what=f"the rig's clock at {t} s")
        joint = JointState(name=["tail_base"], position=[0.3 * math.sin(t)],
                           velocity=[0.3 * math.cos(t)])
        joint.header.stamp = msg.clock
        joints.publish(joint)

    reader = AdcStreamReader(rig.device_dir / ADC_LINK, read_timeout_s=0.02)
    with reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, 10.0)
        for k in range(20):  # on time: 0.2 s simulated
            at(100.0 + 0.01 * k)
        ros.spin_until(lambda: rig.rig is not None and rig.rig.time_s > 100.19, what="0.2 s")
        assert rig.lag.jumps == 0
        at(110.0)  # the clock ran 9.8 s ahead: past lag_drop_s (2 s) behind, a jump
        ros.spin_until(lambda: rig.lag.jumps == 1, what="the jump")
        assert rig.lag.last_jump_s == pytest.approx(110.0 - 100.19 - 0.025, abs=0.011)
        assert rig.rig.time_s > 110.0  # caught up, lead_s ahead of the command again
        stale = JointState(name=["tail_base"], position=[0.0], velocity=[0.0])
        stale.header.stamp.sec = 105  # older than lag_drop_s: never simulated
        joints.publish(stale)
        ros.spin_until(lambda: rig.lag.stale_commands == 1, what="the stale command counted")
        for k in range(1, 20):
            at(110.0 + 0.01 * k)
        ros.spin_until(lambda: reader.wait_for(lambda st: st.stats.samples > 350, 0.0),
                       what="the samples on both sides of the gap")
        got = reader.drain()
    seqs = np.array([s.seq for s in got])
    steps = np.diff(seqs)
    # One gap in the sequence, the dropped span: the strain gauge counts it as missing samples.
    assert np.count_nonzero(steps != 1) == 1
    assert steps.max() == pytest.approx(rig.lag.last_jump_s * 1000.0, abs=2)
    assert all(math.isfinite(s.voltage_v) for s in got)
    rig._refresh_diagnostics()
    status = rig.lag.status(rig.rig.time_s, rig._now_s())
    assert status.jumps == 1 and status.level == 1  # WARN: a jump in the last report_s


def test_frames_keep_coming_while_the_integration_holds_the_frame_timer_up(ros):
    """Joint states handled back to back, no timer run: the late frames are rendered anyway."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from robochlam_nodes.ros.convert import seconds_to_stamp

    rig = ros.add(VirtualRigNode(context=ros.context))
    frames = ros.collect(Image, "/robochlam/camera/image_raw", SENSOR)
    ros.spin_for(0.5)  # the subscription matched
    before = rig._frame
    start = rig.get_clock().now().nanoseconds * 1e-9
    t = start
    while t - start < 1.0:  # one second of commands taken on this thread, no executor
        t = rig.get_clock().now().nanoseconds * 1e-9
        msg = JointState(name=["tail_base"], position=[0.3 * math.sin(1.31 * t)],
                         velocity=[0.3 * 1.31 * math.cos(1.31 * t)])
        msg.header.stamp = seconds_to_stamp(t)
        rig._on_joint_states(serialize_message(msg))
        threading.Event().wait(0.01)
    rendered = rig._frame - before
    # 30 frames a second, each rendered once it is half a period late: about 20 in a second.
    assert 10 <= rendered <= 31, rendered
    ros.spin_until(lambda: len(frames) >= rendered, timeout_s=10, what="the frames published")
