"""A lifecycle shutdown of a hardware node does not leave it finalized for the rest of the run.

Its process exits with the reason and `robochlam run`'s supervisor restarts it: the node is
active again in a new process.
"""

import signal
import sys
import time

import pytest
from fault_injection import load
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

faults = load()
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]


def _call(ros, client, request, timeout_s=15.0):
    ros.spin_until(client.service_is_ready, timeout_s=90, what=f"service {client.srv_name}")
    future = client.call_async(request)
    ros.spin_until(future.done, timeout_s=timeout_s, what=f"reply of {client.srv_name}")
    return future.result()


@pytest.mark.graph
def test_a_lifecycle_shutdown_of_the_gauge_or_the_actuator_restarts_its_process(ros, procs):
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet"])
    probe = ros.node("lifecycle_probe")
    for node in ("strain_gauge", "actuator"):
        get_state = probe.create_client(GetState, f"/robochlam/{node}/get_state")
        change = probe.create_client(ChangeState, f"/robochlam/{node}/change_state")
        ros.spin_until(lambda g=get_state: g.service_is_ready()
                       and _call(ros, g, GetState.Request()).current_state.label == "active",
                       timeout_s=90, what=f"{node} active")
        pid = faults.node_pids(run.popen.pid)[node]
        reply = _call(ros, change, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVE_SHUTDOWN)))
        assert reply.success
        ros.spin_until(lambda n=node: f"{n} exited 3 (lifecycle shutdown: finalized)"
                       in run.output(), timeout_s=30, what=f"{node}'s exit")
        assert f"ERROR: {node}: lifecycle shutdown: the node is finalized" in run.output()

        def back(n=node, old=pid, get_state=get_state):
            new = faults.node_pids(run.popen.pid).get(n)
            if new in (None, old) or not get_state.service_is_ready():
                return False
            future = get_state.call_async(GetState.Request())
            deadline = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < deadline:
                ros.executor.spin_once(timeout_sec=0.05)
            return future.done() and future.result().current_state.label == "active"

        ros.spin_until(back, timeout_s=90, poll_s=0.5, what=f"{node} active in a new process")
    # Like a crash, the restarts are named in the exit summary (exit code 1).
    assert run.stop(signal.SIGINT) == 1, run.output()
