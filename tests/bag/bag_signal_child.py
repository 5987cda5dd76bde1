"""Child process for the signal tests: writes continuously and prints a counter after each write.

Usage: bag_signal_child.py BAG STORAGE MODE [SPLIT_BYTES]; MODE is "flag" (a StopFlag handler,
the loop closes) or "close" (the handler calls close() directly).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "robochlam_nodes"))

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, RecorderClosedError, StopFlag

TOPIC = "/robochlam/thrust/measured"


def raw(k: int) -> bytes:
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    wrench = make("geometry_msgs/msg/Wrench", force=force)
    stamped = make("geometry_msgs/msg/WrenchStamped", header=header(k * 1e-3, "swimmer_body"),
                   wrench=wrench)
    return serialize(stamped)


def main() -> int:
    path, storage, mode = sys.argv[1], sys.argv[2], sys.argv[3]
    split = int(sys.argv[4]) if len(sys.argv) > 4 else None
    bag = BagRecorder(path, storage=storage, split_size_bytes=split).open()
    bag.add_topic(TOPIC, "geometry_msgs/msg/WrenchStamped")
    k = 0
    if mode == "flag":
        with StopFlag() as stop:
            while not stop:
                bag.write(TOPIC, k * 1_000_000, raw(k))
                k += 1
                print(k, flush=True)
        bag.close()
    else:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: bag.close())
        try:
            while True:
                bag.write(TOPIC, k * 1_000_000, raw(k))
                k += 1
                print(k, flush=True)
        except RecorderClosedError:
            pass
    print("closed", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
