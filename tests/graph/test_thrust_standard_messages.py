"""Other robot software follows thrust with geometry_msgs only: examples/thrust_listener.py.

The listener beside the running default graph is in test_default_graph.py.
"""

import pytest
from geometry_msgs.msg import WrenchStamped

from robochlam_nodes.ros.convert import thrust_to_wrench
from robochlam_nodes.ros.qos import SENSOR
from ros_harness import ROOT, environment_without_robochlam, wait_for_output


@pytest.mark.graph
def test_listener_without_robochlam_msgs_receives_thrust_as_wrench_stamped(ros, procs, tmp_path):
    env = environment_without_robochlam()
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
