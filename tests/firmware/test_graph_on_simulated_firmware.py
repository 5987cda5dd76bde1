"""`robochlam run --rig` on both firmwares in simavr and a video-file camera: thrust and actuation.

The rig file points the actuator at the simulated motor controller and the strain gauge at the
simulated gauge ADC (500000 baud), each behind a stable symlink as /dev/serial/by-id gives;
the camera plays a video file. The bridge carries a known 1 Hz sine, so the calibrated thrust
must follow it; the actuator's joint states come from the simulated encoder.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robochlam_nodes.ros.qos import SENSOR, STATE

pytestmark = [pytest.mark.firmware, pytest.mark.graph]

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
GAIN_N_PER_V, ZERO_V = 1e-3, 2.5       # the calibration file
AMPLITUDE_UV, AMP_GAIN = 2000.0, 500.0  # bridge sine and amplifier gain: 1 V at the ADC
CRANK_RADIUS_M, LEVER_LENGTH_M = 0.0093, 0.02
EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "rig_example"  # its calibration files


def _write_video(path) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    for k in range(30):
        writer.write(np.full((120, 160, 3), 100 + k, np.uint8))
    writer.release()


def test_run_on_the_simulated_gauge_and_motor_gives_thrust_and_actuation(
    ros, procs, sim_devices, tmp_path
):
    motor_link, adc_link = tmp_path / "usb-robochlam-motor", tmp_path / "usb-robochlam-adc"
    motor_sim = sim_devices("motor", "--link", str(motor_link))
    sim_devices("gauge", "--link", str(adc_link), "--amplitude-uv", str(AMPLITUDE_UV),
                "--offset-uv", "0", "--frequency-hz", "1", "--gain", str(AMP_GAIN),
                "--ref-mv", str(ZERO_V * 1000))
    _write_video(tmp_path / "tail.avi")
    (tmp_path / "gauge_calibration.yaml").write_text(
        f"gain_n_per_v: {GAIN_N_PER_V}\noffset_v: {ZERO_V}\n")
    config = tmp_path / "rig.yaml"
    config.write_text(
        f"actuator: {{backend: serial, port: {motor_link}, baudrate: 115200, timeout_s: 2.0,\n"
        f"  counts_per_rev: 4096, crank_radius_m: {CRANK_RADIUS_M},"
        f" lever_length_m: {LEVER_LENGTH_M}}}\n"
        f"strain_gauge: {{backend: serial, port: {adc_link}, baudrate: 500000,\n"
        "  calibration_file: gauge_calibration.yaml}\n"
        "camera: {backend: file, source: tail.avi, loop: true, fps: 30,\n"
        f"  calibration_file: {EXAMPLE / 'tail_calibration.yaml'},\n"
        f"  camera_info_file: {EXAMPLE / 'camera_info.yaml'}}}\n")

    # No ramp: the motor turns at the actuation's omega as soon as it is started.
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--single-process",
                              "--rig", str(config), "--ros-args", "-p", "ramp_time_s:=0.0"])
    thrust = ros.collect(WrenchStamped, "/robochlam/thrust/measured", SENSOR)
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    client = ros.node("starter").create_client(Trigger, "/robochlam/actuator/start")
    ros.spin_until(lambda: client.service_is_ready(), timeout_s=60,
                   what=f"the actuator's start service\n{run.output()}")
    assert ros.call(client, Trigger.Request()).success
    n_thrust, n_joints = len(thrust), len(joints)
    # a second and a half of thrust (the sine's full swing) and of encoder angles
    ros.spin_until(lambda: len(thrust) >= n_thrust + 1500 and len(joints) >= n_joints + 100,
                   timeout_s=60, what=f"thrust and joint states\n{run.output()}")
    shaft = np.array(motor_sim.records("shaft"))
    assert shaft[-1, 2] == pytest.approx(1.31, abs=0.05)  # turning at the actuator's omega
    assert run.stop() == 0, run.output()

    force = np.array([m.wrench.force.x for m in thrust[n_thrust:]])
    assert np.all(np.isfinite(force))
    peak_n = GAIN_N_PER_V * AMP_GAIN * AMPLITUDE_UV * 1e-6  # 1 mN
    lsb_n = GAIN_N_PER_V * 5.0 / 1024
    assert force.max() == pytest.approx(peak_n, abs=2 * lsb_n)
    assert force.min() == pytest.approx(-peak_n, abs=2 * lsb_n)
    assert {m.header.frame_id for m in thrust} == {"swimmer_body"}

    psi = np.array([m.position[0] for m in joints[n_joints:]])
    amplitude = math.atan(CRANK_RADIUS_M / LEVER_LENGTH_M)
    assert np.all(np.isfinite(psi)) and np.all(np.abs(psi) <= amplitude + 1e-9)
    assert np.ptp(psi) > 0.1  # the encoder moved the lever
