"""Child process for the SIGKILL tests and bench/faults_bags.py: records until it is killed.

Usage: kill_record_child.py BAG STORAGE PROGRESS_FILE [SPLIT_S]. Writes one
geometry_msgs/WrenchStamped per millisecond (force.x = sequence number, bag time = wall clock)
with :class:`BagRecorder` and, after each write, stores ``(first bag time, sequence, bag time)``
([ns]) in the 24-byte PROGRESS_FILE through a shared memory map, which outlives a SIGKILL.
A second thread calls ``flush_if_due()`` as the recorder node's timer does.
"""

from __future__ import annotations

import mmap
import struct
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "robochlam_nodes"))

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder

TOPIC = "/robochlam/thrust/measured"
PERIOD_S = 1e-3


def raw(k: int, t_s: float) -> bytes:
    """A WrenchStamped with force.x = k, stamped t_s."""
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    wrench = make("geometry_msgs/msg/Wrench", force=force)
    return serialize(make("geometry_msgs/msg/WrenchStamped",
                          header=header(t_s, "swimmer_body"), wrench=wrench))


def main() -> int:
    path, storage, progress_path = sys.argv[1], sys.argv[2], Path(sys.argv[3])
    split = float(sys.argv[4]) if len(sys.argv) > 4 else None
    progress_path.write_bytes(b"\xff" * 24)
    with progress_path.open("r+b") as fh:
        shared = mmap.mmap(fh.fileno(), 24)
    bag = BagRecorder(path, storage=storage, split_duration_s=split).open()  # type: ignore[arg-type]
    bag.add_topic(TOPIC, "geometry_msgs/msg/WrenchStamped")

    def flusher() -> None:
        while not bag.closed:
            bag.flush_if_due()
            time.sleep(0.1)

    threading.Thread(target=flusher, daemon=True).start()
    k = 0
    first_ns = 0
    next_t = time.monotonic()
    while True:
        t_ns = time.time_ns()
        bag.write(TOPIC, t_ns, raw(k, t_ns * 1e-9))
        first_ns = first_ns or t_ns
        shared[:24] = struct.pack("<qqq", first_ns, k, t_ns)
        k += 1
        next_t += PERIOD_S
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


if __name__ == "__main__":
    sys.exit(main())
