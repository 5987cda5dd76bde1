"""The graph on three real backends at the device boundary: motor and ADC fakes on ptys, a video
file with tail and camera calibration files, no virtual rig (docs/rig_example is the rig)."""

from __future__ import annotations

import math
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import pytest
import yaml
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from robochlam_msgs.msg import Residuals
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.devices.motor import FakeMotorController
from robochlam_nodes.ros.qos import LATCHED, STATE
from ros_harness import cmdline, descendants

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "rig_example"
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def _tail_video(path: Path, calibration: Path, frames: int = 60) -> None:
    """A swinging tail filmed at 30 fps, rendered with the example calibration."""
    import cv2

    from robochlam_nodes.ehd.scene import (
        PAPER_LENGTH_M,
        PAPER_STIFFNESS_N_M2,
        PAPER_XI_PAR_PA_S,
        PAPER_XI_PERP_PA_S,
        Actuation,
        Drag,
        Filament,
        Scene,
    )
    from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig
    from robochlam_nodes.vision.calibration import load_calibration

    scene = Scene(Filament(PAPER_LENGTH_M, PAPER_STIFFNESS_N_M2),
                  Drag(PAPER_XI_PERP_PA_S, PAPER_XI_PAR_PA_S), Actuation(0.435, 1.31))
    config = VirtualRigConfig.from_scene(scene, calibration=load_calibration(calibration))
    rig = VirtualRig(config)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (720, 480))
    for k in range(frames):
        t = (k + 1) / 30.0
        rig.advance(t, 0.435 * math.sin(1.31 * t))
        writer.write(cv2.cvtColor(rig.render_frame(k), cv2.COLOR_GRAY2BGR))
    writer.release()


def _client(ros, name, timeout_s=30.0):
    client = ros.node(f"client_{len(ros.nodes)}").create_client(Trigger, name)
    ros.spin_until(client.service_is_ready, timeout_s=timeout_s, what=f"service {name}")
    return client


def _call(ros, name_or_client, timeout_s=30.0):
    client = (_client(ros, name_or_client, timeout_s) if isinstance(name_or_client, str)
              else name_or_client)
    return ros.call(client, Trigger.Request(), timeout_s=timeout_s)


def _example_rig(folder: Path, example: str, motor_port: str) -> tuple[Path, dict]:
    """docs/rig_example/``example`` in ``folder`` with a rendered video, its actuator port at
    ``folder/motor_port`` and its gauge port at ``folder/adc`` (where the fakes open theirs)."""
    for name in ("tail_calibration.yaml", "camera_info.yaml", "gauge_calibration.yaml"):
        shutil.copy(EXAMPLE / name, folder / name)
    _tail_video(folder / "tail.avi", folder / "tail_calibration.yaml")
    rig = yaml.safe_load((EXAMPLE / example).read_text())
    rig["actuator"]["port"] = str(folder / motor_port)
    rig["strain_gauge"]["port"] = str(folder / "adc")
    path = folder / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path, rig


@pytest.fixture
def rig_file(tmp_path):
    """The example rig with its ports pointing at the fakes and a rendered video."""
    return _example_rig(tmp_path, "rig.yaml", "motor")[0]


@pytest.mark.graph
@pytest.mark.timeout(240)
def test_real_backends_track_measure_predict_and_stop_safely(ros, procs, rig_file, tmp_path):
    motor = FakeMotorController(link_path=tmp_path / "motor")
    adc = PtyAdcDevice(tmp_path / "adc",
                        microvolts=lambda seq: 50_000 + round(2000 * math.sin(seq * 1.31e-3)))
    motor.start()
    adc.connect()
    adc.start_streaming(1000.0)
    try:
        run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--rig", str(rig_file)])
        joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
        shapes = ros.collect(TailShapeMsg, "/robochlam/tail/shape/measured", STATE)
        measured = ros.collect(WrenchStamped, "/robochlam/thrust/measured", BEST_EFFORT)
        predicted = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
        residuals = ros.collect(Residuals, "/robochlam/comparator/residuals", STATE)
        infos = ros.collect(CameraInfo, "/robochlam/camera/camera_info", BEST_EFFORT)
        frames = ros.collect(TFMessage, "/tf_static", LATCHED)
        ros.spin_until(lambda: len(joints) >= 20, timeout_s=90, what="the actuator active")
        assert motor.commands[:2] == ["ID?", "WATCHDOG 500"]
        assert not any(c.startswith("SPEED ") for c in motor.commands), "moved before start"
        assert _call(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: motor.speed_rad_s > 0, timeout_s=30, what="the motor turning")
        ros.spin_until(
            lambda: sum(s.valid for s in shapes) >= 5 and len(measured) >= 100
            and len(predicted) >= 10 and len(residuals) >= 5 and infos and frames,
            timeout_s=90, what="shapes, thrust, predictions, residuals, camera info, frames",
        )
        assert all(math.isfinite(m.wrench.force.x) for m in measured + predicted)
        valid = [s for s in shapes if s.valid]
        assert max(abs(y) for s in valid for y in s.y) > 0.005  # the tail swings
        assert list(infos[-1].k) == [1200.0, 0.0, 359.5, 0.0, 1200.0, 239.5, 0.0, 0.0, 1.0]
        pairs = {(t.header.frame_id, t.child_frame_id) for f in frames for t in f.transforms}
        assert pairs == {("swimmer_body", "tail_base"), ("tail_base", "camera")}

        # Emergency stop: speed 0 at the controller within 200 ms of the call. The 1 kHz
        # collectors go first: the fake controller's thread shares this process. Three stops:
        # their median must be within 200 ms (one can meet a scheduling stall of a loaded
        # machine), every one well within the ramped stop's two periods (9.6 s).
        _drop_collectors(ros)
        emergency_stop = _client(ros, "/robochlam/actuator/emergency_stop")
        start = _client(ros, "/robochlam/actuator/start")
        latencies = []
        for trial in range(3):
            if trial:
                assert _call(ros, start).success
                ros.spin_until(lambda: motor.speed_rad_s > 0, timeout_s=30, what="turning")
            called = time.monotonic()
            assert _call(ros, emergency_stop).success
            stops = [t for t, c in motor.log if c == "STOP" and t >= called]
            assert stops and motor.speed_rad_s == 0.0
            latencies.append(stops[0] - called)
        assert sorted(latencies)[1] < 0.2, latencies
        assert max(latencies) < 1.0, latencies

        # The host dies: the controller's watchdog stops the motor.
        assert _call(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: motor.speed_rad_s > 0, timeout_s=30, what="turning again")
        _kill_the_actuator(ros, run, motor)
        last_frame = max(t for t, _ in motor.log if t <= motor.trips[-1])
        assert motor.trips[-1] - last_frame <= 0.5 + 0.05  # timeout + the fake's 10 ms poll
        assert motor.speed_rad_s == 0.0
        run.stop()
    finally:
        adc.stop_streaming()
        adc.disconnect()
        motor.stop()


def _kill_the_actuator(ros, run, motor) -> float:
    """SIGKILL the actuator's process; returns when the controller's watchdog stopped the motor.

    Returns:
        The monotonic time of the kill [s].
    """
    actuator = [p for p in descendants(run.popen.pid) if "actuator_node" in cmdline(p)]
    assert len(actuator) == 1
    os.kill(actuator[0], signal.SIGKILL)
    killed = time.monotonic()
    ros.spin_until(lambda: motor.trips and motor.trips[-1] > killed, timeout_s=10,
                   what="the watchdog stopping the motor")
    return killed


def _drop_collectors(ros) -> None:
    for node in [n for n in ros.nodes if n.get_name().startswith("collector_")]:
        ros.executor.remove_node(node)
        ros.nodes.remove(node)
        node.destroy_node()


@pytest.mark.graph
@pytest.mark.timeout(180)
def test_two_graphs_in_their_namespaces_receive_only_their_own_thrust(ros, procs):
    a = procs.start("rigA", [*ROBOCHLAM, "run", "--quiet", "--namespace", "rigA"])
    b = procs.start("rigB", [*ROBOCHLAM, "run", "--quiet", "--namespace", "/rigB"])
    thrust_a = ros.collect(WrenchStamped, "/rigA/thrust/measured", BEST_EFFORT)
    thrust_b = ros.collect(WrenchStamped, "/rigB/thrust/measured", BEST_EFFORT)
    default = ros.collect(WrenchStamped, "/robochlam/thrust/measured", BEST_EFFORT)
    ros.spin_until(lambda: len(thrust_a) >= 50 and len(thrust_b) >= 50, timeout_s=120,
                   what="thrust of both rigs")
    probe = ros.node("ns_probe")
    publishers_a = probe.get_publishers_info_by_topic("/rigA/thrust/measured")
    assert {p.node_namespace for p in publishers_a} == {"/rigA"}
    publishers_b = probe.get_publishers_info_by_topic("/rigB/thrust/measured")
    assert {p.node_namespace for p in publishers_b} == {"/rigB"}
    assert not default
    assert a.stop() == 0, a.output()
    assert b.stop() == 0, b.output()


def _moving_commands(motor, since: float) -> list[str]:
    """The SPEED commands with a non-zero speed the controller received after ``since``."""
    return [c for t, c in motor.log if t > since and c.startswith("SPEED ")
            and float(c.split()[1]) != 0.0]


@pytest.mark.graph
@pytest.mark.timeout(240)
def test_a_restarted_actuator_never_moves_the_motor_after_run_start(ros, procs, rig_file,
                                                                    tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    from robochlam_nodes.nodes.actuator_node import AWAITING_START

    motor = FakeMotorController(link_path=tmp_path / "motor")
    adc = PtyAdcDevice(tmp_path / "adc", microvolts=lambda seq: 50_000)
    motor.start()
    adc.connect()
    adc.start_streaming(1000.0)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    try:
        # --start: the run's first start moves the motor by itself.
        run = procs.start("run", [*ROBOCHLAM, "run", "--rig", str(rig_file), "--start"])
        ros.spin_until(lambda: motor.speed_rad_s > 0, timeout_s=90, what="the motor turning")
        killed = _kill_the_actuator(ros, run, motor)

        # The restarted actuator connects (ID?) and talks to the controller for two seconds
        # (heartbeats, idle speed) without moving the motor.
        ros.spin_until(lambda: any(t > killed and c == "ID?" for t, c in motor.log),
                       timeout_s=90, what="the restarted actuator connecting")
        connected = next(t for t, c in motor.log if t > killed and c == "ID?")
        ros.spin_until(lambda: motor.log[-1][0] > connected + 2.0, timeout_s=30,
                       what="two seconds of the restarted actuator")
        assert motor.speed_rad_s == 0.0 and _moving_commands(motor, killed) == []
        assert "[robochlam] actuator restarted (1 so far)" in run.output(), run.output()[-2000:]

        def awaiting():
            return any(s.name == "robochlam/actuator: actuation" and s.level == b"\x01"
                       and s.message.startswith(AWAITING_START)
                       for a in diagnostics for s in a.status)

        ros.spin_until(awaiting, timeout_s=30, what="the restarted actuator's WARN")
        # Beside the base angle, whatever else is the worst entry of the period.
        ros.spin_until(lambda: any(line.startswith("[robochlam] base angle")
                                   and f" rad ({AWAITING_START}" in line
                                   for line in run.output().splitlines()),
                       timeout_s=30, what="the status line saying why")
        assert motor.speed_rad_s == 0.0 and _moving_commands(motor, killed) == []
        # Only the operator's start moves it again, and the WARN is gone.
        assert _call(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: motor.speed_rad_s > 0, timeout_s=30, what="turning after start")
        diagnostics.clear()
        ros.spin_until(lambda: any(s.name == "robochlam/actuator: actuation"
                                   and s.level == b"\x00" for a in diagnostics
                                   for s in a.status), timeout_s=30, what="actuation OK")
        run.stop()
    finally:
        adc.stop_streaming()
        adc.disconnect()
        motor.stop()
