"""Entry points of a ROS install: one node alone (robochlam node NAME, the per-node console
script) and ROS arguments passed through robochlam run to every node."""

from __future__ import annotations

import shutil
import sys

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from robochlam_nodes.ros.qos import STATE

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


@pytest.mark.graph
@pytest.mark.parametrize("how", ["robochlam node", "console script"])
def test_one_node_alone_takes_ros_arguments(ros, procs, how):
    if how == "console script":
        script = shutil.which("actuator")
        assert script is not None, "the actuator console script is not on PATH"
        argv = [script]
    else:
        argv = [*ROBOCHLAM, "node", "actuator"]
    node = procs.start("actuator", [*argv, "--ros-args", "-r", "__ns:=/solo",
                                    "-p", "amplitude_rad:=0.2"])
    joints = ros.collect(JointState, "/solo/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(joints) >= 200, timeout_s=60, what="joint states of the node")
    # the parameter reached the node: the base angle stays within its amplitude
    assert max(abs(m.position[0]) for m in joints) <= 0.2 + 1e-9
    assert max(abs(m.position[0]) for m in joints) > 0.0
    assert node.stop() == 0, node.output()


@pytest.mark.graph
def test_run_passes_remaps_to_every_node(ros, procs):
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--ros-args",
                              "-r", "thrust/measured:=thrust/gauge"])
    remapped = ros.collect(WrenchStamped, "/robochlam/thrust/gauge", BEST_EFFORT)
    ros.spin_until(lambda: len(remapped) >= 50, timeout_s=90, what="remapped thrust")
    probe = ros.node("remap_probe")
    assert probe.get_publishers_info_by_topic("/robochlam/thrust/measured") == []
    # the comparator follows the remap too: its subscription (held by its queued-inputs node)
    # moved with it, once its process (the analysis nodes, slower to start) is up

    def subscribers() -> set[str]:
        return {i.node_name for i in probe.get_subscriptions_info_by_topic(
            "/robochlam/thrust/gauge")}

    ros.spin_until(lambda: "comparator_inputs" in subscribers(), timeout_s=90,
                   what="the comparator's subscription on the remapped topic")
    assert not any(i.node_name == "comparator_inputs"
                   for i in probe.get_subscriptions_info_by_topic("/robochlam/thrust/measured"))
    assert run.stop() == 0, run.output()
