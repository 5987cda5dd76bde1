"""The real-rig graph with the servo backend: the X-series emulator on a pty, in its own process
(``python -m robochlam_nodes.devices.dynamixel_emulator``; the actuator's real dynamixel_sdk talks
to it), the ADC fake on a pty and the video file with both calibration files, no virtual rig
(docs/rig_example/rig_servo.yaml is the rig)."""

from __future__ import annotations

import json
import math
import os
import signal
import statistics
import sys
import time

import pytest
from geometry_msgs.msg import WrenchStamped
from graph.test_real_rig import _call, _client, _drop_collectors, _example_rig
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from robochlam_msgs.msg import Actuation, Residuals, TailShape
from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.ros.qos import LATCHED, STATE
from ros_harness import alive, cmdline, descendants, wait_for_output

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
COUNT_RAD = 2.0 * math.pi / 4096


@pytest.fixture
def servo_rig(tmp_path):
    """The servo example rig with its ports pointing at the fakes, and its actuator section."""
    path, rig = _example_rig(tmp_path, "rig_servo.yaml", "servo")
    return path, rig["actuator"]


class ServoProcess:
    """The emulator process seen through its output: its writes, and its table on demand."""

    def __init__(self, proc) -> None:
        self.proc = proc

    def writes(self) -> list[tuple[float, str, int]]:
        """(monotonic time [s], item name, value) of every write so far."""
        out = []
        for line in self.proc.output().splitlines():
            if line.startswith("write "):
                _, t, value, name = line.split(" ", 3)
                out.append((float(t), name, int(value)))
        return out

    def table(self, timeout_s: float = 10.0) -> dict[str, int]:
        """The control table now (SIGUSR1, then its ``state`` line)."""
        count = self.proc.output().count("\nstate ")
        self.proc.popen.send_signal(signal.SIGUSR1)
        deadline = time.monotonic() + timeout_s
        while self.proc.output().count("\nstate ") == count:
            assert self.proc.running() and time.monotonic() < deadline, "no state from the servo"
            time.sleep(0.01)
        last = self.proc.output().rsplit("\nstate ", 1)[1].splitlines()[0]
        return json.loads(last.split(" ", 1)[1])

    def item(self, name: str) -> int:
        return self.table()[name]

    def torque_writes(self, value: int, after: float = -math.inf) -> list[float]:
        return [t for t, name, v in self.writes()
                if name == "Torque Enable" and v == value and t >= after]


def _quiet_log(ros, servo, quiet_s: float, timeout_s: float = 10.0) -> float:
    """The monotonic time [s] once the servo's log has had no new write for ``quiet_s``."""
    deadline = time.monotonic() + timeout_s
    count, since = len(servo.writes()), time.monotonic()
    while time.monotonic() - since < quiet_s:
        assert time.monotonic() < deadline, "the servo's log never went quiet"
        ros.spin_for(0.05)
        if len(servo.writes()) != count:
            count, since = len(servo.writes()), time.monotonic()
    return time.monotonic()


@pytest.mark.graph
@pytest.mark.timeout(240)
@pytest.mark.parametrize("respawn", [False, True], ids=["no-respawn", "respawn"])
def test_servo_backend_tracks_measure_predict_stop_safely_and_holds_when_killed(
        ros, procs, servo_rig, tmp_path, respawn):
    rig_file, section = servo_rig
    zero, direction = section["zero_position"], section["direction"]
    servo = ServoProcess(procs.start("servo", [
        sys.executable, "-m", "robochlam_nodes.devices.dynamixel_emulator",
        "--link", str(tmp_path / "servo"), "--position", str(zero)]))
    wait_for_output(servo.proc, "ready ")
    adc = PtyAdcDevice(tmp_path / "adc",
                        microvolts=lambda seq: 50_000 + round(2000 * math.sin(seq * 1.31e-3)))
    adc.connect()
    adc.start_streaming(1000.0)
    try:
        run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--rig", str(rig_file),
                                  *([] if respawn else ["--no-respawn"])])
        joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
        actuations = ros.collect(Actuation, "/robochlam/actuator/actuation", STATE)
        shapes = ros.collect(TailShape, "/robochlam/tail/shape/measured", STATE)
        measured = ros.collect(WrenchStamped, "/robochlam/thrust/measured", BEST_EFFORT)
        predicted = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
        residuals = ros.collect(Residuals, "/robochlam/comparator/residuals", STATE)
        frames = ros.collect(TFMessage, "/tf_static", LATCHED)
        ros.spin_until(lambda: len(joints) >= 20, timeout_s=90, what="the actuator active")

        # Configured (position mode, limits, profile) with the torque off; no goal, no torque.
        table = servo.table()
        assert table["Operating Mode"] == 3
        assert table["Max Position Limit"] == zero + round(1.0 / COUNT_RAD)
        assert table["Profile Velocity"] == round(4.0 * 60 / (2 * math.pi) / 0.229)
        assert table["Torque Enable"] == 0
        assert not servo.torque_writes(1), "torque on before start"
        assert not [w for w in servo.writes() if w[1] == "Goal Position"], "goal before start"
        assert all(j.position[0] == 0.0 for j in joints)

        assert _call(ros, "/robochlam/actuator/start").success
        ros.spin_until(lambda: servo.torque_writes(1), timeout_s=30, what="the torque on")
        started = len(joints)
        ros.spin_until(
            lambda: sum(s.valid for s in shapes) >= 5 and len(measured) >= 100
            and len(predicted) >= 10 and len(residuals) >= 5 and frames
            and max((abs(j.position[0]) for j in joints[started:]), default=0.0) > 0.2,
            timeout_s=120, what="shapes, thrust, predictions, residuals, frames, a0 > 0.2 rad",
        )
        assert all(math.isfinite(m.wrench.force.x) for m in measured + predicted)
        valid = [s for s in shapes if s.valid]
        assert max(abs(y) for s in valid for y in s.y) > 0.005  # the tail swings

        # joint_states are the servo's Present Position (whole counts about zero_position) and
        # follow the commanded a(t) sin(phase) (exactly a0 sin: no yoke) within the servo's
        # lag of a publish period or two: a0 omega x 20 ms = 0.011 rad.
        by_stamp = {(a.header.stamp.sec, a.header.stamp.nanosec): a for a in actuations}
        errors = []
        for joint in joints[started:]:
            counts = zero + direction * joint.position[0] / COUNT_RAD
            assert abs(counts - round(counts)) < 1e-6
            command = by_stamp.get((joint.header.stamp.sec, joint.header.stamp.nanosec))
            if command is not None:
                errors.append(joint.position[0]
                              - command.effective_amplitude * math.sin(command.phase))
        assert len(errors) >= 100
        assert statistics.median(abs(e) for e in errors) < 0.03, statistics.median(errors)
        goals = [v for _, name, v in servo.writes() if name == "Goal Position"]
        assert len(set(goals)) > 50  # a streamed sine, not a few set points

        # Emergency stop: torque off at the servo within 200 ms of the call (median of three:
        # one can meet a scheduling stall of a loaded machine; the 1 kHz collectors go first).
        _drop_collectors(ros)
        emergency_stop = _client(ros, "/robochlam/actuator/emergency_stop")
        start = _client(ros, "/robochlam/actuator/start")
        latencies = []
        for trial in range(3):
            if trial:
                assert _call(ros, start).success
                ros.spin_until(lambda n=trial: len(servo.torque_writes(1)) > n, timeout_s=30,
                               what="torque on again")
            called = time.monotonic()
            assert _call(ros, emergency_stop).success
            # The emulator prints its writes every 5 ms, stamped when they happened.
            ros.spin_until(lambda c=called: servo.torque_writes(0, after=c), timeout_s=10,
                           what="the torque-off write in the servo's log")
            offs = servo.torque_writes(0, after=called)
            assert servo.item("Torque Enable") == 0
            latencies.append(offs[0] - called)
        assert sorted(latencies)[1] < 0.2, latencies
        assert max(latencies) < 1.0, latencies

        # The actuator dies (SIGKILL): the servo has no watchdog. It holds the last goal it
        # received, with its torque on: for good with --no-respawn (as when the host dies),
        # until the supervisor's restarted actuator connects and turns the torque off.
        assert _call(ros, start).success
        ros.spin_until(lambda: len(servo.torque_writes(1)) > 3, timeout_s=30,
                       what="torque on for the kill")
        actuator = [p for p in descendants(run.popen.pid) if "actuator_node" in cmdline(p)]
        assert len(actuator) == 1
        os.kill(actuator[0], signal.SIGKILL)
        ros.spin_until(lambda: not alive(actuator[0]), timeout_s=10, what="the actuator gone")
        # What the dead actuator wrote before the kill may still be in the pty, and a loaded
        # emulator logs it late, stamped when it handled it: the restarted actuator's writes
        # are those after the log has been quiet a while (a restart takes seconds).
        killed = _quiet_log(ros, servo, quiet_s=0.3)
        last_goal = [v for _, name, v in servo.writes() if name == "Goal Position"][-1]
        if not respawn:
            last = len(servo.writes())
            ros.spin_until(lambda: servo.item("Moving") == 0, timeout_s=10,
                           what="the servo at rest")
            table = servo.table()
            assert len(servo.writes()) == last  # nobody speaks to the servo any more
            assert table["Torque Enable"] == 1  # holding, with the torque on
            assert abs(table["Present Position"] - table["Goal Position"]) <= table[
                "Moving Threshold"]
            assert table["Goal Position"] == last_goal
        else:
            ros.spin_until(lambda: servo.torque_writes(0, after=killed), timeout_s=60,
                           what="the restarted actuator turning the torque off")
            after = [(name, v) for t, name, v in servo.writes() if t >= killed]
            assert after[0] == ("Torque Enable", 0)  # its connect: nothing moved in between
            assert "Goal Position" not in {name for name, _ in after}
            table = servo.table()
            assert table["Torque Enable"] == 0 and table["Goal Position"] == last_goal
            restarted = [p for p in descendants(run.popen.pid) if "actuator_node" in cmdline(p)]
            assert restarted and actuator[0] not in restarted
        run.stop()
        assert servo.proc.stop() == 0
    finally:
        adc.stop_streaming()
        adc.disconnect()

