"""Shared by the view graph tests: start the graph with the view and read its addresses."""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ros_harness import GraphProcess, ProcessPool

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
ADDRESSES = re.compile(
    r"Foxglove WebSocket ws://127\.0\.0\.1:(\d+) \| dashboard http://127\.0\.0\.1:(\d+)/"
)


def view_ports(proc: GraphProcess, timeout_s: float = 60.0) -> tuple[int, int]:
    """The (Foxglove, dashboard) ports the view printed (bounded wait)."""
    deadline = time.monotonic() + timeout_s
    while True:
        match = ADDRESSES.search(proc.output())
        if match:
            return int(match.group(1)), int(match.group(2))
        if not proc.running():
            raise AssertionError(f"{proc.name} exited before serving:\n{proc.output()}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"{proc.name} printed no view addresses in {timeout_s} s:\n"
                               f"{proc.output()[-3000:]}")
        time.sleep(0.1)


@contextmanager
def view_graph(log_dir: Path) -> Iterator[tuple[GraphProcess, str]]:
    """The virtual graph with the view (any free ports): (its process, the Foxglove URL).

    At the end it must stop with exit code 0 and no traceback; every process is killed anyway.
    """
    pool = ProcessPool(log_dir)
    try:
        run = pool.start("run", [*ROBOCHLAM, "run", "--quiet", "--view", "--view-port", "0",
                                 "--web-port", "0"])
        foxglove_port, _ = view_ports(run)
        yield run, f"ws://127.0.0.1:{foxglove_port}"
        assert run.stop() == 0, run.output()[-3000:]
        assert "Traceback" not in run.output(), run.output()[-3000:]
    finally:
        pool.close()
