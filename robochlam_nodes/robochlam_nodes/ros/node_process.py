"""One node in a process of its own: ``python -m robochlam_nodes.ros.node_process MODULE ...``.

The signal handlers are installed before the node module (and numpy, scipy, OpenCV) is imported,
so SIGINT or SIGTERM during a slow start-up ends the process cleanly with exit code 0 instead of a
KeyboardInterrupt traceback.
"""

import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    """Import MODULE, then spin its ``NODE`` with the remaining (ROS) arguments."""
    argv = sys.argv if argv is None else argv
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: stop.set())
    if len(argv) < 2:
        print(
            "usage: python -m robochlam_nodes.ros.node_process MODULE [--ros-args ...]",
            file=sys.stderr,
        )
        return 2
    import importlib

    module = importlib.import_module(argv[1])
    if stop.is_set():
        return 0
    from robochlam_nodes.ros.compose import spin_nodes

    return spin_nodes([module.NODE], args=[argv[0], *argv[2:]], stop=stop)


if __name__ == "__main__":
    raise SystemExit(main())
