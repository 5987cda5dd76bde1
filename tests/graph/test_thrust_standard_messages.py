"""Other robot software follows thrust with geometry_msgs only: examples/thrust_listener.py."""

import os

import pytest
from geometry_msgs.msg import WrenchStamped

from robochlam_nodes.ros.convert import thrust_to_wrench
from robochlam_nodes.ros.qos import SENSOR
from ros_harness import ROOT, wait_for_output


def _environment_without_robochlam() -> dict[str, str]:
    """This session's environment with the robochlam workspace removed from every path."""
    env = os.environ.copy()
    for key in ("AMENT_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "CMAKE_PREFIX_PATH"):
        kept = [p for p in env.get(key, "").split(os.pathsep) if p and "ros_ws" not in p]
        env[key] = os.pathsep.join(kept)
    return env


@pytest.mark.graph
def test_listener_without_robochlam_msgs_receives_thrust_as_wrench_stamped(ros, procs, tmp_path):
    env = _environment_without_robochlam()
    probe = procs.python(
        "import_probe", "-c", "import robochlam_msgs.msg", env=env, cwd=tmp_path
    )
    assert probe.popen.wait(timeout=60) != 0, "robochlam_msgs must not be importable here"

    listener = procs.python(
        "listener", str(ROOT / "examples" / "thrust_listener.py"), "--count", "3",
        env=env, cwd=tmp_path,
    )
    node = ros.node("thrust_source")
    pub = node.create_publisher(WrenchStamped, "/robochlam/thrust/measured", SENSOR)
    ros.wait_for_subscribers(pub, timeout_s=60)
    sent = 0

    def publish_and_check() -> bool:
        nonlocal sent
        sent += 1
        pub.publish(thrust_to_wrench(100.0 + sent * 0.001, 1.5e-4))
        return not listener.running()

    ros.spin_until(publish_and_check, timeout_s=60, what="the listener got 3 messages and exited")
    assert listener.popen.wait(timeout=10) == 0, listener.output()
    wait_for_output(listener, "thrust +0.1500 mN  (swimmer_body)")


@pytest.mark.graph
def test_listener_without_robochlam_msgs_follows_the_strain_gauge_of_the_running_graph(
    procs, tmp_path
):
    run = procs.python("run", "-m", "robochlam_nodes.cli.main", "run", "--quiet")
    listener = procs.python(
        "listener", str(ROOT / "examples" / "thrust_listener.py"), "--count", "50",
        env=_environment_without_robochlam(), cwd=tmp_path,
    )
    assert listener.popen.wait(timeout=90) == 0, listener.output() + run.output()
    lines = [line for line in listener.output().splitlines() if "thrust" in line]
    assert len(lines) == 50 and all(line.endswith("(swimmer_body)") for line in lines)
    assert run.stop() == 0, run.output()
