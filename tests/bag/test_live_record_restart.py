"""A recorder SIGKILLed during ``run --record BAG`` is restarted into ``BAG.part2``.

The run goes on; the terminal says where the recording continues and how long the gap is;
/diagnostics carries ``robochlam/supervisor: recording`` at WARN with the gap and the status
line shows the recorder's trouble; at the end the killed part is repaired into
``BAG.repaired``, and both parts are readable bags, the second starting after the first ends.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile

from robochlam_nodes.bags.digests import read_sidecar, sidecar_path
from robochlam_nodes.bags.errors import BagError
from robochlam_nodes.bags.integrity import check_bag
from robochlam_nodes.bags.reader import BagReader
from ros_harness import descendants

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
THRUST = "/robochlam/thrust/measured"
RECORDER = b"robochlam_nodes.nodes.recorder_node"
pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.timeout(400)]


def _thrust_recorded_s(bag: Path) -> float:
    """The span [s] of thrust/measured the bag's digest sidecar lists so far (while recording).

    Not the bag's whole span: the thrust starts once the simulated gauge streams, seconds after
    the first topics on a cold start, and a kill loses the last flush interval (<= 0.5 s).
    """
    try:
        messages = read_sidecar(sidecar_path(bag)).messages
    except BagError:
        return 0.0  # not created yet
    times = [t for topic, t, _crc in messages if topic == THRUST]
    return (max(times) - min(times)) * 1e-9 if times else 0.0


def _wait(what: str, condition, run, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert run.running(), f"run exited while waiting for {what}:\n{run.output()}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s:\n{run.output()}"
        time.sleep(0.2)


def _recorder_pid(run_pid: int) -> int | None:
    pids = []
    for pid in descendants(run_pid):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if RECORDER in argv:
            pids.append(pid)
    return max(pids) if pids else None  # the wheels re-execute Python once: the innermost


def _thrust_count(bag: Path) -> int:
    with BagReader(bag) as reader:
        return sum(1 for _ in reader.iter_raw([THRUST]))


def test_a_killed_recorder_records_on_into_a_new_part_and_the_gap_is_reported(
    ros, procs, tmp_path: Path
) -> None:
    statuses: list[tuple[str, str]] = []
    node = ros.node("recording_watch")
    node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda msg: statuses.extend((s.name, s.message) for s in msg.status), QoSProfile(depth=200))
    bag = tmp_path / "bag"
    part2 = tmp_path / "bag.part2"
    run = procs.start("run", [*ROBOCHLAM, "run", "--record", str(bag), "--duration", "300"])
    _wait("2 s of recorded thrust", lambda: _thrust_recorded_s(bag) >= 2.0, run, 180.0)
    pid = _recorder_pid(run.popen.pid)
    assert pid is not None, run.output()
    os.kill(pid, signal.SIGKILL)
    killed_at = len(run.output())
    _wait("a second part with thrust", lambda: _thrust_recorded_s(part2) >= 2.0, run, 120.0)
    _wait("the gap on the terminal", lambda: "recording gap of" in run.output(), run, 30.0)

    def gap_on_diagnostics() -> bool:
        ros.spin_for(0.2)
        return any(name.endswith("supervisor: recording") and "recording gap of" in message
                   for name, message in statuses)

    _wait("the gap on /diagnostics", gap_on_diagnostics, run, 30.0)
    _wait("the status line naming the recorder",
          lambda: "supervisor: record" in run.output()[killed_at:], run, 30.0)
    code = run.stop(signal.SIGINT, timeout_s=120.0)
    out = run.output()
    assert "Traceback" not in out
    assert code == 1, out  # the run names the failure at its end
    assert "recorder failed: killed by SIGKILL" in out
    assert f"recording continues in {part2}" in out
    live = re.search(r"recording gap of (\d+\.\d+) s between bag \(.*?\) and bag\.part2", out)
    assert live is not None, out
    # At the end: the killed part repaired, the gap measured from what both parts hold.
    repaired = tmp_path / "bag.repaired"
    final = re.search(r"recording gap of (\d+\.\d+) s between bag\.repaired .* and bag\.part2",
                      out)
    assert final is not None, out
    assert float(final.group(1)) >= float(live.group(1)) >= 0.0
    assert float(final.group(1)) < 60.0
    assert check_bag(repaired).ok and check_bag(part2).ok
    assert _thrust_count(repaired) > 0 and _thrust_count(part2) > 0
    with BagReader(repaired) as first, BagReader(part2) as second:
        assert second.start_ns > first.end_ns - 1
