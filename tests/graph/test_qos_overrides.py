"""QoS override parameters through robochlam run: other robot software subscribing with the
default QoS (reliable) gets the measured thrust once the user asks the publisher for it."""

import sys

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import ReliabilityPolicy

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
THRUST = "/robochlam/thrust/measured"
RELIABLE_THRUST = f"qos_overrides.{THRUST}.publisher.reliability:=reliable"


@pytest.mark.graph
def test_a_default_qos_subscriber_gets_thrust_once_run_is_told_to_publish_it_reliable(ros, procs):
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--ros-args", "-p", RELIABLE_THRUST])
    received: list[WrenchStamped] = []
    subscriber = ros.node("default_qos_subscriber")
    subscriber.create_subscription(WrenchStamped, THRUST, received.append, 10)

    def enough() -> bool:
        assert run.running(), run.output()
        return len(received) >= 50

    ros.spin_until(enough, timeout_s=90, what="thrust on a default-QoS subscription")
    offered = subscriber.get_publishers_info_by_topic(THRUST)
    assert [i.qos_profile.reliability for i in offered] == [ReliabilityPolicy.RELIABLE]
    assert all(m.header.frame_id == "swimmer_body" for m in received)
    assert run.stop() == 0, run.output()


@pytest.mark.graph
@pytest.mark.parametrize("command", [["run", "--quiet"], ["node", "strain_gauge"]],
                         ids=["robochlam run", "robochlam node"])
def test_a_bad_override_value_stops_the_command_with_one_error_line(procs, command):
    bogus = f"qos_overrides.{THRUST}.publisher.reliability:=bogus"
    run = procs.start("run", [*ROBOCHLAM, *command, "--ros-args", "-p", bogus])
    code = run.popen.wait(timeout=120)
    out = run.output()
    errors = [line for line in out.splitlines() if line.startswith("ERROR")]
    assert code != 0 and "Traceback" not in out, out
    assert len(errors) == 1, out
    assert f"qos_overrides.{THRUST}.publisher.reliability: 'bogus' is not one of" in errors[0]
