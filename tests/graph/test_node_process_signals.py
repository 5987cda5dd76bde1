"""A node process stopped by more than one signal still exits cleanly.

A terminal's Ctrl-C reaches the whole process group of `robochlam run`, and the supervisor then
sends SIGINT to each node process as well: the second signal can arrive while the first one's
shutdown is finishing, when the interpreter has put back the default action of SIGINT (which
kills the process: the supervisor reported "killed by SIGINT at the stop").

A node whose destruction never ends (rmw's ``rcl_node_fini`` was seen to hang) still lets its
process stop within the teardown bound, after its own clean-up, saying which node and where.
"""

import os
import signal
import time
from pathlib import Path

import pytest

from robochlam_nodes.ros.compose import TEARDOWN_BOUND_S
from robochlam_nodes.ros.supervise import TEARDOWN_BOUND_EXIT
from ros_harness import descendants, wait_for_output


@pytest.mark.graph
def test_a_node_process_exits_0_when_sigints_keep_coming_during_its_shutdown(procs):
    proc = procs.python("monitor", "-m", "robochlam_nodes.ros.node_process",
                        "robochlam_nodes.nodes.monitor_node", "--ros-args",
                        "-p", "period_s:=0.2")
    wait_for_output(proc, "[robochlam]", timeout_s=60)
    pids = descendants(proc.popen.pid)
    os.killpg(proc.popen.pid, signal.SIGINT)  # the terminal's Ctrl-C
    deadline = time.monotonic() + 20.0
    # The supervisor's SIGINT, and more: one every millisecond until the process is gone.
    while proc.popen.poll() is None and time.monotonic() < deadline:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        time.sleep(0.001)
    assert proc.popen.poll() is not None, "the node process did not stop within 20 s"
    assert proc.popen.returncode == 0, proc.output()
    assert "Traceback" not in proc.output()


@pytest.mark.graph
def test_a_node_whose_rmw_teardown_hangs_still_ends_within_the_bound_and_says_where(procs):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    proc = procs.python("stuck", "-m", "robochlam_nodes.ros.node_process", "stuck_teardown_child",
                        env=env)
    wait_for_output(proc, "[stuck_teardown] up", timeout_s=60)
    proc.popen.send_signal(signal.SIGINT)
    deadline = time.monotonic() + TEARDOWN_BOUND_S + 10.0
    while proc.popen.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.popen.poll() is not None, "the node process did not end within the bound"
    out = proc.output()
    assert proc.popen.returncode == TEARDOWN_BOUND_EXIT, out  # what `robochlam run` accepts
    assert "[stuck_teardown] outputs closed" in out  # its own clean-up ran first
    assert "_hanging_destroy_node" in out  # the stack of where it hung, printed before
