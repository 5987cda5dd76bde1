"""Two CPU hogs for 30 s: the virtual rig's lag is reported truly, stays bounded, Ctrl-C exits 0.

Either the rig keeps up (the status line says ~0 s behind) or it falls behind (the line says by
how much, the rig drops simulated time past its 2 s bound and the stamps catch up): both pass,
as long as what the status line reports agrees with the thrust/measured stamps this test sees.
"""

import re
import signal
import sys
import time

import numpy as np
import pytest
from fault_injection import load

from ros_harness import alive, descendants

#: Two CPU hogs of its own: run with the machine to itself (`make test`'s last pass).
pytestmark = pytest.mark.alone

faults = load()
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
LOAD_S = 30.0
LINE = re.compile(r"thrust measured .*?\(.*?(\d+\.\d+) s behind\)")
#: How far the lag on a status line may differ from the lag of the stamps this test received
#: when it read the line [s]: the line is printed up to a drain period (50 ms) after the
#: monitor's newest sample and read here up to a poll (0.1 s) later; on starved cores each
#: process runs late by up to a few hundred ms more.
AGREEMENT_S = 1.0
#: The rig drops simulated time 2 s behind (lag_drop_s): the stamps stay within a few times
#: that of the clock (without the drop they fell 98 s behind).
BOUNDED_S = 10.0


class StampLog:
    """(receive time, header stamp) [s] of every thrust/measured this test takes."""

    def __init__(self, ros):
        from geometry_msgs.msg import WrenchStamped

        from robochlam_nodes.ros.qos import SENSOR_DEEP

        self.pairs: list[tuple[float, float]] = []
        ros.node("stamps").create_subscription(
            WrenchStamped, "/robochlam/thrust/measured",
            lambda raw: self.pairs.append((time.time(), faults.header_stamp(raw))),
            SENSOR_DEEP, raw=True,
        )

    def behind_at(self, t: float) -> float | None:
        """Lag of the newest stamp received by ``t`` behind ``t`` [s] (None: none yet)."""
        stamps = [s for r, s in self.pairs if r <= t]
        return t - max(stamps) if stamps else None


def _poll_lines(run, seen: int, out: list[tuple[float, float]]) -> int:
    """Append (read time, reported lag) of the whole lines printed since line ``seen``."""
    lines = run.output().split("\n")[:-1]  # the last one may be partly written
    now = time.time()
    for line in lines[seen:]:
        match = LINE.search(line)
        if match:
            out.append((now, float(match.group(1))))
    return len(lines)


@pytest.mark.graph
@pytest.mark.timeout(300)
def test_under_two_cpu_hogs_the_lag_is_reported_truly_and_sigint_stops_every_node(ros, procs):
    stamps = StampLog(ros)
    log = faults.DiagnosticsLog(ros)
    run = procs.start("run", [*ROBOCHLAM, "run"])
    ros.spin_until(lambda: (len(stamps.pairs) > 500 and "s behind)" in run.output())
                   or not run.running(), timeout_s=120, what="thrust/measured and a status line")
    assert run.running(), run.output()
    pids = faults.node_pids(run.popen.pid)
    assert "virtual_rig" in pids, pids
    seen = _poll_lines(run, 0, [])
    reported: list[tuple[float, float]] = []
    hogs = faults._cpu_hogs(2)
    try:
        deadline = time.monotonic() + LOAD_S
        next_poll = 0.0
        while time.monotonic() < deadline:
            ros.executor.spin_once(timeout_sec=0.01)
            if time.monotonic() >= next_poll:
                seen = _poll_lines(run, seen, reported)
                next_poll = time.monotonic() + 0.1
        load_end = time.time()
        # Ctrl-C while the cores are still starved: every node stops within its bound.
        code = run.stop(signal.SIGINT, timeout_s=60)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=10)
    output = run.output()
    assert code == 0, output[-3000:]
    assert "did not stop" not in output and "killed" not in output, output[-3000:]
    for name, pid in pids.items():
        assert pid not in descendants(run.popen.pid) and not alive(pid), f"{name} still runs"

    load_start = load_end - LOAD_S
    during = [(r, lag) for r, lag in reported if r >= load_start]
    assert len(during) >= 5, f"{len(during)} status lines in {LOAD_S} s of load:\n{output[-3000:]}"
    observed = np.array([stamps.behind_at(r) for r, _ in during], dtype=float)
    lags = np.array([lag for _, lag in during])
    # What the line says is what the stamps say (within the lines' and the reads' latency).
    assert np.all(np.abs(lags - observed) <= AGREEMENT_S), list(zip(lags, observed, strict=True))
    # And the stamps never ran away from the clock.
    pairs = np.array([(r, s) for r, s in stamps.pairs if r >= load_start])
    assert pairs.size and np.max(pairs[:, 0] - pairs[:, 1]) < BOUNDED_S

    rig = [e for e in log.entries if e[1] == "robochlam/virtual_rig: real_time"]
    assert rig, "no real_time report of the virtual rig"
    jumps = max(int(e[4]["jumps"]) for e in rig)
    if jumps:
        # A drop is counted and said, with its length; the stamps after it caught up.
        assert any("dropped" in e[3] and float(e[4]["last_jump_s"]) > 0.0 for e in rig), rig[-5:]
    else:
        # Kept up: no report past the drop bound, and the line said so.
        assert all(float(e[4]["worst_behind_s"]) <= 2.0 for e in rig if e[0] >= load_start)
    print(f"lines {len(during)}: reported lag up to {lags.max():.2f} s (stamps {observed.max():.2f}"
          f" s), {jumps} jumps, largest stamp lag {np.max(pairs[:, 0] - pairs[:, 1]):.2f} s")

