"""A recorder stopped by SIGINT/SIGTERM mid-stream leaves a complete bag with every acknowledged
message (the child prints a counter after each write; the bag must hold at least that many)."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from robochlam_nodes.bags.reader import BagReader

CHILD = Path(__file__).with_name("bag_signal_child.py")
WRITES_BEFORE_SIGNAL = 300


@pytest.mark.parametrize(
    "sig, mode, storage, split",
    [
        (signal.SIGTERM, "flag", "mcap", None),
        (signal.SIGINT, "flag", "mcap", None),
        (signal.SIGINT, "close", "mcap", 4000),
        (signal.SIGTERM, "close", "sqlite3", None),
    ],
    ids=["sigterm-flag-mcap", "sigint-flag-mcap", "sigint-close-split-mcap",
         "sigterm-close-sqlite3"],
)
def test_signal_mid_stream_leaves_a_readable_bag_with_every_acknowledged_message(
    tmp_path, sig, mode, storage, split
):
    bag = tmp_path / "bag"
    args = [sys.executable, str(CHILD), str(bag), storage, mode]
    if split is not None:
        args.append(str(split))
    child = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        acknowledged = 0
        for line in child.stdout:
            acknowledged = int(line)
            if acknowledged >= WRITES_BEFORE_SIGNAL:
                break
        child.send_signal(sig)
        rest, _ = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    lines = rest.split()
    assert lines and lines[-1] == "closed"
    counts = [int(x) for x in lines[:-1]]
    if counts:
        acknowledged = counts[-1]
    assert child.returncode == 0
    assert acknowledged >= WRITES_BEFORE_SIGNAL

    with Reader(bag) as reader:
        assert reader.message_count >= acknowledged
        stored = reader.message_count
    with BagReader(bag) as reader:
        forces = [m.msg.wrench.force.x for m in reader.messages()]
    assert len(forces) == stored
    assert forces == [float(k) for k in range(stored)]
    if split is not None:
        assert len(list(bag.glob("*.mcap"))) > 1
