"""`robochlam run` as a user runs it: a process tree, stopped by signals, confined to loopback.

What the default graph does while it runs (composition, loopback sockets) is observed on one
shared graph in test_default_graph.py; the tests here start, stop or configure their own.
"""

import signal
import sys

import pytest
from sensor_msgs.msg import JointState

from robochlam_nodes.ros.qos import STATE
from ros_harness import alive, descendants

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]


def _wait_for_joint_states(ros, count=5):
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(joints) >= count, timeout_s=60, what="joint states from the graph")
    return joints


@pytest.mark.graph
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_run_in_one_process_brings_the_graph_up_and_stops_cleanly_on_signal(ros, procs, sig):
    run = procs.start("run", [*ROBOCHLAM, "run", "--single-process"])
    joints = _wait_for_joint_states(ros)
    assert joints[-1].name == ["tail_base"]
    assert run.stop(sig) == 0, run.output()
    assert "Traceback" not in run.output()


@pytest.mark.graph
def test_run_with_one_process_per_node_leaves_no_stray_process(ros, procs):
    run = procs.start("run", [*ROBOCHLAM, "run", "--process-per-node"])
    _wait_for_joint_states(ros)
    children = [p for p in descendants(run.popen.pid) if p != run.popen.pid]
    assert len(children) >= 2
    assert run.stop(signal.SIGTERM) == 0, run.output()
    for pid in children:
        assert not alive(pid), f"node process {pid} still running"


@pytest.mark.graph
def test_run_stops_by_itself_after_duration(procs):
    run = procs.start("run", [*ROBOCHLAM, "run", "--single-process", "--duration", "6"])
    code = run.popen.wait(timeout=60)
    assert code == 0, run.output()
    assert "[robochlam] base angle" in run.output()


@pytest.mark.graph
def test_rig_configuration_replaces_the_virtual_camera_by_a_video_file(ros, procs, tmp_path):
    import cv2
    import numpy as np
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    video = tmp_path / "tail.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    for k in range(30):
        writer.write(np.full((120, 160, 3), 100 + k, np.uint8))
    writer.release()
    import shutil

    from ros_harness import ROOT

    for name in ("tail_calibration.yaml", "camera_info.yaml"):
        shutil.copy(ROOT / "docs" / "rig_example" / name, tmp_path / name)
    config = tmp_path / "rig.yaml"
    config.write_text(
        "camera: {backend: file, source: tail.avi, loop: true, fps: 30, calibration_file: "
        "tail_calibration.yaml, camera_info_file: camera_info.yaml}\n"
        "actuator: {backend: virtual}\nstrain_gauge: {backend: virtual}\n"
    )
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--rig", str(config)])
    frames = ros.collect(Image, "/robochlam/camera/image_raw",
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(frames) >= 10 and len(joints) >= 10, timeout_s=60,
                   what="frames of the file and joint states of the virtual actuator")
    assert {(f.width, f.height) for f in frames} == {(160, 120)}  # no 720x480 virtual frame
    assert run.stop() == 0, run.output()
