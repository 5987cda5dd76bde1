"""`robochlam rig-sim` and `robochlam run --rig <its file> --start --record`: the real-rig path on
the project's firmware in simavr, closed through the tail's physics, then `robochlam analyze`.

One run of the graph (bounded, about two and a half minutes): 60 s of actuation at the actuator's
default (a0 = 0.435 rad by the yoke, omega = 1.31 rad/s: twelve periods, eight whole ones after
the ramp and analyze's two settling periods), then a SIGKILL of the actuator, its restart by the
supervisor and an operator's start. The checks read the devices' own records: the motor
harness's shaft log (the duty from the firmware's PWM registers) and the gauge samples in the bag.

The simulated tail is the model's own (``--stiffness-factor 1``) and has no drift (``--drift-n-
per-s 0``; the drift correction is the tare's, tested on the virtual rig): what separates
measured and predicted mean thrust is the path through the firmware. The Scotch yoke's lever
angle atan(tan a0 sin theta) is not a pure sine (3.1 % more mean thrust than the sinusoid of
its peak); the serial drive reports its harmonics and the model predicts for them.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from std_srvs.srv import Trigger

from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.devices.rig_sim import MOTOR_LOG, RIG_FILE, shaft_records
from ros_harness import ROOT, cmdline, descendants, wait_for_output

pytestmark = [pytest.mark.firmware, pytest.mark.graph, pytest.mark.slow,
              pytest.mark.timeout(300)]

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
OMEGA = 1.31
ACTUATION_S = 60.0
GAUGE_RATE_HZ = 1000.0
TOPICS = ["thrust/measured", "strain_gauge/reading", "actuator/actuation", "actuator/joint_states",
          "tail/shape/measured", "camera/tail_calibration", "/diagnostics"]


def _shaft(rig: Path) -> np.ndarray:
    """The motor harness's records so far: t_s, angle_rad, speed_rad_s, duty, counts."""
    return shaft_records(rig / MOTOR_LOG)


def _wait_shaft(rig: Path, condition, timeout_s: float, what: str) -> np.ndarray:
    deadline = time.monotonic() + timeout_s
    while not condition(shaft := _shaft(rig)):
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not happen within {timeout_s} s")
        time.sleep(0.1)
    return shaft


def test_rig_sim_runs_the_real_rig_path_through_both_firmwares(ros, procs, firmware_build,
                                                               tmp_path):
    rig = tmp_path / "rig"
    sim = procs.start("rig_sim", [*ROBOCHLAM, "rig-sim", "--dir", str(rig),
                                  "--stiffness-factor", "1", "--drift-n-per-s", "0"])
    wait_for_output(sim, "next: robochlam run", timeout_s=120)
    # The topics analyze reads, without the camera's 10 MB/s of images (under a heavy load a
    # whole-graph recording did not drain within the recorder's 10 s at SIGINT); the gauge
    # publishes reliably as under `run --record`.
    bag = tmp_path / "bag"
    params = tmp_path / "reliable_gauge.yaml"
    params.write_text("/robochlam/strain_gauge:\n  ros__parameters:\n    reliable: true\n")
    recorder = procs.start("record", [*ROBOCHLAM, "record", str(bag), "--topics", *TOPICS])
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--rig", str(rig / RIG_FILE),
                              "--start", "--params", str(params)])

    # --start: the motor firmware turns the crank at omega after the actuator's ramp
    turning = _wait_shaft(rig, lambda s: s.size and s[-1, 2] > 0.9 * OMEGA, 150,
                          f"the crank turning\n{run.output()[-3000:]}")
    t_start = turning[np.nonzero(turning[:, 2] > 0.01)[0][0], 0]
    shaft = _wait_shaft(rig, lambda s: s[-1, 0] > t_start + ACTUATION_S, 3 * ACTUATION_S,
                        f"{ACTUATION_S} s of actuation")
    # The bag holds the actuation only: a killed actuator publishes no last state, and analyze
    # would stretch the condition over the silence until the restarted one speaks.
    assert recorder.stop(timeout_s=60) == 0, recorder.output()[-3000:]

    # SIGKILL of the actuator: the firmware's watchdog switches the bridge off
    actuator = [p for p in descendants(run.popen.pid) if "actuator_node" in cmdline(p)]
    assert len(actuator) == 1
    os.kill(actuator[0], signal.SIGKILL)
    t_kill = _shaft(rig)[-1, 0]
    wait_for_output(run, "[robochlam] actuator restarted", timeout_s=90)
    t_restarted = _shaft(rig)[-1, 0]
    _wait_shaft(rig, lambda s: s[-1, 0] > t_restarted + 8.0, 60,
                "eight seconds of the restarted actuator")
    client = ros.node("starter").create_client(Trigger, "/robochlam/actuator/start")
    ros.spin_until(client.service_is_ready, timeout_s=60, what="the restarted actuator/start")
    after_kill = _shaft(rig)
    t_new_start = after_kill[-1, 0]
    assert ros.call(client, Trigger.Request()).success
    _wait_shaft(rig, lambda s: s[-1, 2] > 0.5 * OMEGA, 60, "the crank turning after the start")
    # the run reports the node that died (exit code 1)
    assert run.stop(timeout_s=60) == 1, run.output()[-3000:]
    assert "actuator failed: killed by SIGKILL" in run.output()
    assert sim.stop(timeout_s=30) == 0, sim.output()
    assert "Traceback" not in run.output() + sim.output() + recorder.output()

    # The motor firmware's own record of the commanded speed profile: ramp, then omega.
    moving = shaft[(shaft[:, 0] >= t_start) & (shaft[:, 0] <= t_start + ACTUATION_S)]
    assert np.all(np.diff(moving[moving[:, 0] < t_start + 1.0][:, 1]) >= 0)  # one direction
    steady = moving[moving[:, 0] > t_start + 20.0]  # the ramp takes two periods, 9.6 s
    assert np.median(steady[:, 2]) == pytest.approx(OMEGA, rel=0.01)
    assert np.all(np.abs(steady[:, 2] - OMEGA) < 0.1 * OMEGA)
    # After the kill: duty 0 from the watchdog's trip on, through the restart, until the
    # operator's start. (The log trails the simulator by the coupling's backlog, so the times
    # read at the kill and the start are early: the trip shows within a few seconds of the
    # first, and the second bounds the span from below.)
    trip = after_kill[(after_kill[:, 0] > t_kill) & (after_kill[:, 3] == 0.0)][0, 0]
    assert trip < t_kill + 5.0
    stopped = after_kill[(after_kill[:, 0] >= trip) & (after_kill[:, 0] <= t_new_start)]
    assert t_new_start > trip + 5.0
    assert np.all(stopped[:, 3] == 0.0), sorted(set(stopped[:, 3]))
    assert np.all(np.abs(stopped[stopped[:, 0] > trip + 3.0][:, 2]) < 0.02)  # at rest
    final = _shaft(rig)
    assert np.any(final[final[:, 0] > t_new_start][:, 3] != 0.0)  # the start drives it again

    with BagReader(bag) as reader:
        thrust = [m.msg for m in reader.messages(["/robochlam/thrust/measured"])]
        shapes = [m.msg for m in reader.messages(["/robochlam/tail/shape/measured"])]
        adc = [{kv.key: kv.value for kv in s.values}
               for m in reader.messages(["/diagnostics"]) for s in m.msg.status
               if s.name == "robochlam/strain_gauge: adc" and s.values]
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in thrust])
    force = np.array([m.wrench.force.x for m in thrust])
    assert np.all(np.isfinite(force))
    # The node maps the firmware's clock by the smallest (receive - device) offset so far: a
    # batch that arrives faster than any before moves the stamps back by the difference
    # (seen: 1.1 and 0.7 ms in the first 0.1 s), never by a stall (a harness that caught up
    # after one ran its clock fast and moved them back 1.28 s).
    steps = np.diff(stamps)
    assert np.all(steps > -0.05) and np.sum(steps <= 0) <= 10, steps[steps <= 0]
    # Every firmware sample reached thrust/measured (the node's count: no gap in the
    # firmware's seq), 1 ms apart on the firmware's clock. (Under a heavy load the recorder
    # may still lose some of the reliable stream: its writer keeps the last 10 s.)
    last = adc[-1]
    assert int(last["samples"]) > 0.5 * GAUGE_RATE_HZ * ACTUATION_S
    assert (last["gaps"], last["missing_samples"], last["restarts"]) == ("0", "0", "0"), last
    assert int(last["published"]) >= int(last["samples"]) - 50
    assert np.median(np.diff(stamps)) == pytest.approx(1.0 / GAUGE_RATE_HZ, abs=1e-6)
    # The tracked shapes of the rendered video: each valid one is the 0.2 m tail; the tracker
    # sheds frames only for its time budget (on a loaded machine: 59 % valid at a load
    # average of 30 on 2 cores), never for a shape it could not find.
    valid = [s for s in shapes if s.valid]
    assert len(valid) >= 0.25 * len(shapes), {s.reason for s in shapes if not s.valid}
    assert {s.reason for s in shapes if not s.valid} <= {"time budget exceeded"}
    for shape in valid:
        x, y = np.asarray(shape.x), np.asarray(shape.y)
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(y))
        assert np.sum(np.hypot(np.diff(x), np.diff(y))) == pytest.approx(0.2, rel=0.05)

    done = subprocess.run([*ROBOCHLAM, "analyze", str(bag), "--json", "--out",
                           str(tmp_path / "report")], capture_output=True, text=True, cwd=ROOT,
                          timeout=240, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout + done.stderr
    conditions = json.loads(done.stdout)["conditions"]
    first = conditions[0]  # the run's --start
    assert first["cycles"] >= 7, first
    measured, predicted = first["measured_mean_force_n"], first["predicted_mean_force_n"]
    # The 5 % band, while both simulators kept real time. A harness short of CPU gives
    # its lag up (its clock then runs slow and partial cycles bias the mean: +6.2 % over 3
    # cycles at 0.955 x real time, before the model had the yoke's harmonics); it then says so
    # in its log and the virtual rig's 10 % band applies. The slips are shown with a failure.
    slipped = {name: _slip_fraction(rig / f"{name}.log") for name in ("motor", "gauge")}
    band = 0.05 if max(slipped.values()) < 0.02 else 0.10
    assert measured == pytest.approx(predicted, rel=band), (first, slipped)
    assert "harmonics" in first["prediction_message"], first["prediction_message"]


def _slip_fraction(log: Path) -> float:
    """The share of its wall time a harness gave up (its ``stopped ... slipped_s=`` line)."""
    found = re.search(r"^stopped .*wall_s=(\S+) .*slipped_s=(\S+) ", log.read_text(), re.M)
    assert found, f"{log} has no stopped line"
    return float(found.group(2)) / float(found.group(1))
