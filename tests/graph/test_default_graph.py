"""The default `robochlam run` graph (virtual rig), started once and observed by each test.

Every test here only watches the graph: its topics, processes, sockets and output. One graph
serves them all, and it must stop on SIGINT with exit code 0 and no traceback at the end, as each
test's own graph had to. A test that stops, kills, loads or reconfigures a graph belongs in a
module of its own (test_run_command.py, test_faults_*.py): two graphs in one domain and namespace
would mix their topics.
"""

import signal
from collections.abc import Iterator

import pytest
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from view_harness import ROBOCHLAM

from robochlam_msgs.msg import Residuals
from robochlam_nodes.ros.qos import STATE
from ros_harness import (
    ROOT,
    GraphProcess,
    ProcessPool,
    descendants,
    environment_without_robochlam,
    sockets_off_loopback,
    udp_sockets,
)


@pytest.fixture(scope="module")
def graph(tmp_path_factory) -> Iterator[GraphProcess]:
    """`robochlam run` with its defaults (the status line on), for this module's tests."""
    pool = ProcessPool(tmp_path_factory.mktemp("default_graph"))
    try:
        run = pool.start("run", [*ROBOCHLAM, "run"])
        yield run
        assert run.running(), f"the graph exited while it was observed:\n{run.output()}"
        assert run.stop(signal.SIGINT) == 0, run.output()
        assert "Traceback" not in run.output(), run.output()
    finally:
        pool.close()


@pytest.mark.graph
def test_run_composes_the_analysis_nodes_in_one_process_and_they_all_work(ros, graph):
    from fault_injection import load

    faults = load()
    predicted = ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE)
    residuals = ros.collect(Residuals, "/robochlam/comparator/residuals", STATE)
    ros.spin_until(lambda: len(predicted) >= 5 and len(residuals) >= 2, timeout_s=90,
                   what="predictions and residuals from the composed analysis process")
    # The monitor prints its first line a period after it starts, from that process too.
    ros.spin_until(lambda: "[robochlam] base angle" in graph.output(), timeout_s=30,
                   what="the monitor's status line")
    pids = faults.node_pids(graph.popen.pid)
    assert pids["model"] == pids["comparator"] == pids["monitor"]
    assert len({pids[n] for n in ("actuator", "strain_gauge", "tracker", "model")}) == 4


@pytest.mark.graph
def test_default_run_binds_every_dds_socket_to_loopback(ros, graph):
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    ros.spin_until(lambda: len(joints) >= 5, timeout_s=60, what="joint states from the graph")
    pids = descendants(graph.popen.pid)
    assert udp_sockets(pids), "expected DDS UDP sockets in loopback mode"
    assert sockets_off_loopback(pids) == []


@pytest.mark.graph
def test_listener_without_robochlam_msgs_follows_the_strain_gauge_of_the_running_graph(
    procs, tmp_path, graph
):
    listener = procs.python(
        "listener", str(ROOT / "examples" / "thrust_listener.py"), "--count", "50",
        env=environment_without_robochlam(), cwd=tmp_path,
    )
    assert listener.popen.wait(timeout=90) == 0, listener.output() + graph.output()
    lines = [line for line in listener.output().splitlines() if "thrust" in line]
    assert len(lines) == 50 and all(line.endswith("(swimmer_body)") for line in lines)
