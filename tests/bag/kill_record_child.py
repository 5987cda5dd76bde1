"""Child process for the SIGKILL tests and bench/faults_bags.py: records until it is killed.

Usage: kill_record_child.py BAG STORAGE PROGRESS_FILE [SPLIT_S]. Writes one
geometry_msgs/WrenchStamped per millisecond (force.x = sequence number, bag time = wall clock)
with :class:`BagRecorder` and, just before each write, stores ``(first bag time, sequence, bag
time)`` ([ns]) of that message in the 24-byte PROGRESS_FILE through a shared memory map, which
outlives a SIGKILL: the last message the recorder was given (a kill inside that write may
have made it durable already, so the progress must not lag behind the write).
A second thread calls ``flush_if_due()`` as the recorder node's timer does.
"""

from __future__ import annotations

import mmap
import signal
import struct
import subprocess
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


def record_and_kill(
    work: Path, storage: str, delay_s: float, split_s: float | None
) -> tuple[Path, int, int, int]:
    """Run this script as a child in ``work``, SIGKILL it ``delay_s`` after its first message.

    Returns:
        (bag path, first bag time [ns], sequence number of the last message given to the
        recorder, its bag time [ns]).
    """
    work.mkdir(parents=True)
    bag, progress = work / "bag", work / "progress"
    cmd = [sys.executable, __file__, str(bag), storage, str(progress)]
    if split_s is not None:
        cmd.append(str(split_s))
    child = subprocess.Popen(cmd)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and child.poll() is None:
            if progress.is_file() and struct.unpack("<qqq", progress.read_bytes()[:24])[1] >= 0:
                break
            time.sleep(0.02)
        if child.poll() is not None:
            raise RuntimeError(f"the recording child ended with {child.returncode} before the kill")
        time.sleep(delay_s)  # the random moment of the kill
        child.send_signal(signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=10)
    first_ns, last_seq, last_ns = struct.unpack("<qqq", progress.read_bytes()[:24])
    return bag, first_ns, last_seq, last_ns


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
        first_ns = first_ns or t_ns
        shared[:24] = struct.pack("<qqq", first_ns, k, t_ns)
        bag.write(TOPIC, t_ns, raw(k, t_ns * 1e-9))
        k += 1
        next_t += PERIOD_S
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


if __name__ == "__main__":
    sys.exit(main())
