"""Entry points of a ROS install: one node alone (robochlam node NAME, the node's executable
that ``ros2 run robochlam_nodes NAME`` starts), each confined to loopback on its own, and ROS
arguments passed through robochlam run to every node."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from robochlam_nodes.nodes import NODES
from robochlam_nodes.ros.dds import PROFILE_ENV
from robochlam_nodes.ros.qos import STATE
from robochlam_nodes.ros.thrust_input import SOURCE_CHECK_S
from ros_harness import ROOT, GraphProcess, descendants, sockets_off_loopback, udp_sockets

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
#: What a node needs to start on its own: a bag to replay, a bag to write, free ports.
ALONE_ARGS = {
    "player": ["-p", f"bag_path:={ROOT / 'bags' / 'virtual_rig_calL3.11'}", "-p", "loop:=true"],
    "recorder": ["-p", "bag_path:={tmp}/bag"],
    "view_bridge": ["-p", "view_port:=0", "-p", "web_port:=0"],
}


def ros2_run_executable(name: str) -> Path:
    """The file ``ros2 run robochlam_nodes NAME`` executes.

    As ros2run does (ros2pkg ``get_executable_paths``): the package's prefix from the ament
    index, then ``<prefix>/lib/robochlam_nodes/NAME``, which must be an executable file.
    """
    path = Path(get_package_prefix("robochlam_nodes")) / "lib" / "robochlam_nodes" / name
    assert path.is_file() and os.access(path, os.X_OK), f"{path} is not an executable file"
    return path


def unconfined_environment() -> dict[str, str]:
    """This session's environment without the DDS profile the conftest sets (nor
    ROBOCHLAM_DDS): a process started with it is confined only by what it does itself."""
    env = os.environ.copy()
    env.pop(PROFILE_ENV, None)
    env.pop("ROBOCHLAM_DDS", None)
    return env


def assert_on_loopback_only(proc: GraphProcess) -> None:
    """The process holds DDS UDP sockets, every one of them on loopback."""
    pids = descendants(proc.popen.pid)
    assert udp_sockets(pids), f"expected DDS UDP sockets in {proc.name}"
    assert sockets_off_loopback(pids) == [], proc.output()


def test_robochlam_is_on_path_and_the_node_executables_are_not():
    # install/setup.bash puts <prefix>/bin on PATH: it holds the robochlam command only, the node
    # executables (camera, model, monitor, ...: names too common for PATH) are in lib/
    prefix = Path(get_package_prefix("robochlam_nodes"))
    found = shutil.which("robochlam")
    assert found is not None and Path(found).parent == prefix / "bin", found
    done = subprocess.run([found, "--version"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("robochlam "), done
    for name in NODES:
        on_path = shutil.which(name)
        assert on_path is None or not Path(on_path).resolve().is_relative_to(prefix), on_path


@pytest.mark.graph
@pytest.mark.parametrize("how", ["robochlam node", "ros2 run executable"])
def test_one_node_alone_takes_ros_arguments(ros, procs, how):
    if how == "ros2 run executable":
        argv = [str(ros2_run_executable("actuator"))]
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
                              "-r", "thrust/measured:=thrust/gauge",
                              "-r", "thrust/measured_batch:=thrust/gauge_batch"])
    remapped = ros.collect(WrenchStamped, "/robochlam/thrust/gauge", BEST_EFFORT)
    ros.spin_until(lambda: len(remapped) >= 50, timeout_s=90, what="remapped thrust")
    probe = ros.node("remap_probe")
    assert probe.get_publishers_info_by_topic("/robochlam/thrust/measured") == []
    # the comparator follows the remap of the batches it reads: its subscription (held by its
    # queued-inputs node) moved with it, once its process (the analysis nodes, slower to start)
    # is up; with the batches there, it does not take the per-sample stream

    def subscribers(topic: str) -> set[str]:
        return {i.node_name for i in probe.get_subscriptions_info_by_topic(topic)}

    ros.spin_until(lambda: "comparator_inputs" in subscribers("/robochlam/thrust/gauge_batch"),
                   timeout_s=90, what="the comparator's subscription on the remapped topic")
    assert "comparator_inputs" not in subscribers("/robochlam/thrust/measured_batch")
    ros.spin_for(2.5 * SOURCE_CHECK_S)  # two looks at the publishers: no switch
    assert "comparator_inputs" not in subscribers("/robochlam/thrust/gauge")
    assert run.stop() == 0, run.output()


@pytest.mark.graph
@pytest.mark.parametrize("name", sorted(NODES))
def test_ros2_run_executable_starts_the_node_on_loopback_and_sigint_stops_it(
    ros, procs, tmp_path, name
):
    namespace = f"/ros2run_{name}"
    args = [a.replace("{tmp}", str(tmp_path)) for a in ALONE_ARGS.get(name, [])]
    node = procs.start(name, [str(ros2_run_executable(name)), "--ros-args",
                              "-r", f"__ns:={namespace}", *args], env=unconfined_environment())
    probe = ros.node("ros2run_probe")

    def on_graph() -> bool:
        assert node.running(), node.output()
        return (name, namespace) in probe.get_node_names_and_namespaces()

    ros.spin_until(on_graph, timeout_s=90, what=f"{namespace}/{name} on the graph")
    # no ROBOCHLAM_DDS and no profile in its environment: the project's default, loopback
    assert_on_loopback_only(node)
    assert "DDS loopback" in node.output()
    assert node.stop(signal.SIGINT, timeout_s=30) == 0, node.output()
    assert "Traceback" not in node.output()


@pytest.mark.graph
@pytest.mark.parametrize("how", ["default", "--dds", "ROBOCHLAM_DDS"])
def test_robochlam_node_confines_dds_as_the_dds_option_says(ros, procs, how):
    env = unconfined_environment()
    argv = [*ROBOCHLAM, "node", "actuator"]
    expected = "loopback"
    if how == "--dds":
        argv = [*ROBOCHLAM, "--dds", "peers:127.0.0.1", "node", "actuator"]
        expected = "peers:127.0.0.1"
    elif how == "ROBOCHLAM_DDS":
        env["ROBOCHLAM_DDS"] = expected = "peers:127.0.0.1"
    node = procs.start("node", [*argv, "--ros-args", "-r", "__ns:=/confined"], env=env)
    joints = ros.collect(JointState, "/confined/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(joints) >= 5, timeout_s=60, what="joint states of the node")
    assert_on_loopback_only(node)
    # the profile in force is the one of the mode asked for (peers: a generated one)
    line = re.search(rf"DDS {re.escape(expected)}: .*{PROFILE_ENV}=(\S+?),", node.output())
    assert line is not None, node.output()
    assert ("fastdds_loopback.xml" in line.group(1)) == (expected == "loopback")
    assert node.stop() == 0, node.output()
