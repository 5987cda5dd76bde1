"""A killed node is restarted by `robochlam run`, reported on /diagnostics; the rest keeps going."""

import os
import signal
import sys

import pytest
from fault_injection import load
from sensor_msgs.msg import JointState

from robochlam_nodes.ros.qos import STATE

faults = load()
#: The nodes of the composed analysis process.
ANALYSIS = ("model", "comparator", "estimator", "monitor")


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


@pytest.mark.graph
@pytest.mark.timeout(300)  # two graph start-ups' worth of waiting on a loaded machine
def test_sigkill_of_the_composed_analysis_process_brings_every_one_of_its_nodes_back(
    ros, procs, tmp_path
):
    from geometry_msgs.msg import WrenchStamped

    from robochlam_msgs.msg import ModelEstimate, Residuals, ThrustPrediction

    # A refit every 2 s instead of 10: model/estimate comes back within the test's patience.
    params = tmp_path / "estimator.yaml"
    params.write_text("/robochlam/estimator:\n  ros__parameters:\n    refit_period_s: 2.0\n")
    streams = {
        "thrust/predicted": ros.collect(WrenchStamped, "/robochlam/thrust/predicted", STATE),
        "model/prediction": ros.collect(ThrustPrediction, "/robochlam/model/prediction", STATE),
        "comparator/residuals": ros.collect(Residuals, "/robochlam/comparator/residuals", STATE),
        "model/estimate": ros.collect(ModelEstimate, "/robochlam/model/estimate", STATE),
    }
    run = procs.start("run", [sys.executable, "-m", "robochlam_nodes.cli.main", "run",
                              "--params", str(params)])
    ros.spin_until(lambda: all(streams.values()), timeout_s=120,
                   what=f"every stream of the analysis process ({', '.join(streams)})")
    pids = faults.node_pids(run.popen.pid)
    old = pids["model"]
    assert pids["comparator"] == pids["monitor"] == old

    os.kill(old, signal.SIGKILL)
    ros.spin_until(lambda: faults.node_pids(run.popen.pid).get("model", old) != old,
                   timeout_s=60, what="a new analysis process")
    new = faults.node_pids(run.popen.pid)
    assert new["comparator"] == new["monitor"] == new["model"]
    # Counted once the old process is gone: what arrives from here on is the new one's.
    counts = {topic: len(received) for topic, received in streams.items()}
    ros.spin_until(
        lambda: all(len(streams[t]) >= counts[t] + 2 for t in streams),
        timeout_s=120,
        what="every stream of the restarted analysis process",
    )
    restarted = run.output().rindex("monitor restarted")
    ros.spin_until(lambda: "[robochlam] base angle" in run.output()[restarted:], timeout_s=30,
                   what="the restarted monitor's status line")
    # Data flows again, not only matched: the measured thrust reached the restarted nodes.
    assert "thrust/measured" in run.output()[restarted:].rsplit("[robochlam] base angle", 1)[1]
    assert run.running()
    code = run.stop(signal.SIGINT, timeout_s=30)
    out = run.output()
    assert code == 1, out
    for name in ANALYSIS:  # every node of the killed process named, at the event and the exit
        assert f"{name} killed by SIGKILL" in out, out
        assert f"{name} failed: killed by SIGKILL" in out, out
    assert "Traceback" not in out
