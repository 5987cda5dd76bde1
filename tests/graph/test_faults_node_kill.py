"""A killed node is restarted by `robochlam run`, reported on /diagnostics; the rest keeps going."""

import os
import signal
import sys

import pytest
from fault_injection import load
from sensor_msgs.msg import JointState

from robochlam_nodes.ros.qos import STATE

faults = load()


@pytest.mark.graph
def test_sigkill_of_the_model_and_the_strain_gauge_is_survived_and_named_at_the_exit(ros, procs):
    result = faults.node_kill(ros, procs, nodes=["model", "strain_gauge"])
    assert result.tried == 2
    assert result.survived == 2, result.notes
    assert result.graph_stops == 0
    assert result.details["run_exit_code"] == 1
    assert result.details["exit_names_every_killed_node"]


@pytest.mark.graph
def test_no_respawn_leaves_a_killed_node_down_and_the_rest_running(ros, procs):
    log = faults.DiagnosticsLog(ros)
    joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
    run = procs.start("run", [sys.executable, "-m", "robochlam_nodes.cli.main", "run",
                              "--quiet", "--no-respawn"])
    ros.spin_until(lambda: len(joints) > 5, timeout_s=90, what="the graph")
    pid = faults.node_pids(run.popen.pid)["model"]
    os.kill(pid, signal.SIGKILL)
    ros.spin_until(
        lambda: log.first(lambda s, lvl, msg, _v: s == "robochlam/supervisor: model"
                          and lvl == 2 and "--no-respawn" in msg) is not None,
        timeout_s=30, what="the exit on /diagnostics",
    )
    n = len(joints)
    ros.spin_until(lambda: len(joints) > n + 20, timeout_s=30, what="the actuator still running")
    assert "model" not in faults.node_pids(run.popen.pid)
    assert run.running()
    code = run.stop(signal.SIGINT, timeout_s=30)
    out = run.output()
    assert code == 1, out
    assert "ERROR: model failed: killed by SIGKILL" in out
    assert "Traceback" not in out
