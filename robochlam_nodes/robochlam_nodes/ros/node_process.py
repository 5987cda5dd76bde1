"""One node in a process of its own: ``python -m robochlam_nodes.ros.node_process MODULE ...``.

The signal handlers are installed before the node module (and numpy, scipy, OpenCV) is imported,
so SIGINT or SIGTERM during a slow start-up ends the process cleanly with exit code 0 instead of a
KeyboardInterrupt traceback.

A node that cannot be created as configured (a bad parameter value or params file, a malformed
calibration, impossible rig geometry, an existing output folder) prints one line,
``ERROR: <node>: <reason>``, and exits with ``supervise.CONFIG_EXIT`` (2): the supervisor of
``robochlam run`` does not restart it. Any other failure keeps its traceback (a bug).
"""

import signal
import sys
import threading

#: Exit code of a configuration error (the value of ``supervise.CONFIG_EXIT``, kept here so
#: this module imports nothing before its signal handlers are installed).
CONFIG_EXIT = 2


class _StartupError(Exception):
    """The node's constructor refused its configuration (the cause says why)."""


def _configuration_errors() -> tuple[type[BaseException], ...]:
    from rclpy.exceptions import ParameterException

    from robochlam_nodes.errors import RobochlamError

    # UnicodeDecodeError is a ValueError: a binary file where text was expected.
    return (ValueError, TypeError, OSError, KeyError, RobochlamError, ParameterException)


def _reason(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    if isinstance(error, (KeyError, TypeError)):
        text = f"{type(error).__name__}: {text}"
    return text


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
    from robochlam_nodes.ros.supervise import node_name

    errors = _configuration_errors()

    def create():
        try:
            return module.NODE()
        except errors as error:
            raise _StartupError(_reason(error)) from error

    try:
        return spin_nodes([create], args=[argv[0], *argv[2:]], stop=stop)
    except _StartupError as error:
        print(f"ERROR: {node_name(argv[1])}: {error}", file=sys.stderr, flush=True)
        return CONFIG_EXIT


if __name__ == "__main__":
    raise SystemExit(main())
