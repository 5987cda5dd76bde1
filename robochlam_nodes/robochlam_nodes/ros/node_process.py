"""Nodes in a process of their own: ``python -m robochlam_nodes.ros.node_process MODULE...``.

One module is one node in its process; several are composed in one context and one executor
(``robochlam run``'s analysis group). Everything from ``--ros-args`` on goes to the nodes.

A process still running ``STACKS_AFTER_STOP_S`` after its stop began prints the stack of every
thread to stderr (``faulthandler``), so a stop that hangs says where. rclpy's part of each
node's destruction and the interpreter's exit (the DDS participant's destruction) are bounded
by SIGALRM (``compose.rmw_teardown_bounded``, ``EXIT_BOUND_S``): rmw has been seen to hang there.

The signal handlers are installed before the node module (and numpy, scipy, OpenCV) is imported,
so SIGINT or SIGTERM during a slow start-up ends the process cleanly with exit code 0 instead of a
KeyboardInterrupt traceback.

A node that cannot be created as configured (a bad parameter value or params file, a malformed
calibration, impossible rig geometry, an existing output folder) prints one line,
``ERROR: <node>: <reason>``, and exits with ``supervise.CONFIG_EXIT`` (2): the supervisor of
``robochlam run`` does not restart it. Any other failure keeps its traceback (a bug).

A node run alone (``robochlam node NAME``, or its executable ``lib/robochlam_nodes/NAME`` that
``ros2 run robochlam_nodes NAME`` starts: :func:`run_alone`) confines DDS first, as the
``robochlam`` command does; under ``robochlam run`` the supervisor has prepared the environment
and this module leaves it as it is.
"""

import os
import signal
import sys
import threading

from robochlam_nodes.ros.stop_signals import (
    StopOnSignal,
    end_process_after,
    ignore_stop_signals,
    request_stack_dump,
)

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
    """Import each MODULE, then spin their ``NODE``s with the remaining (ROS) arguments."""
    try:
        return _serve(sys.argv if argv is None else argv)
    finally:
        ignore_stop_signals()
        # The interpreter's exit destroys the DDS participant (rmw_context_fini), which can hang
        # as a node's destruction can (``compose.rmw_teardown_bounded``): bounded the same way.
        end_process_after(EXIT_BOUND_S)


def run_alone(module: str, ros_args: list[str], dds: str, program: str = "robochlam-node") -> int:
    """Run one node module on its own, DDS confined as ``dds`` says; the exit code.

    Args:
        module: The node module (``robochlam_nodes.nodes.NODES`` values).
        ros_args: What follows ``--ros-args`` (remaps, ``-p``, ``--params-file``).
        dds: A ``--dds`` mode (``robochlam_nodes.ros.dds``); ``system`` keeps the environment.
        program: The program name rclpy is given.

    Returns:
        0 on a stop by signal, ``CONFIG_EXIT`` when the DDS mode or the node's configuration is
        refused (one ``ERROR:`` line says why).
    """
    from robochlam_nodes.ros.dds import apply_dds_mode, describe_environment

    try:
        apply_dds_mode(dds)
    except ValueError as error:
        print(f"ERROR: {error}", file=sys.stderr, flush=True)
        return CONFIG_EXIT
    print(f"[robochlam] {describe_environment(dds)}", file=sys.stderr, flush=True)
    return main([program, module, "--ros-args", *ros_args])


def node_main(node_type: type, args: list[str] | None = None) -> int:
    """The shared ``main()`` of every node module: its executable in ``lib/robochlam_nodes``.

    ``ros2 run robochlam_nodes NAME [--ros-args ...]`` starts it. DDS is confined as
    ``ROBOCHLAM_DDS`` says, loopback when unset (the project's default, as for the ``robochlam``
    command); ``ROBOCHLAM_DDS=system`` keeps a lab's own ROS environment as it is.

    Args:
        node_type: The node class (its module's ``NODE``).
        args: The command line (default ``sys.argv``); only what follows ``--ros-args`` is used.
    """
    argv = sys.argv if args is None else args
    ros_args = argv[argv.index("--ros-args") + 1:] if "--ros-args" in argv else []
    dds = os.environ.get("ROBOCHLAM_DDS", "loopback")
    return run_alone(node_type.__module__, ros_args, dds, program=argv[0] if argv else "node")


#: Longest time [s] the interpreter's exit may take once the nodes are gone (SIGALRM past it).
EXIT_BOUND_S = 5.0
#: Time [s] after the stop began at which a process still running prints every thread's stack
#: to stderr (the supervisor kills a node process 10 s after its SIGINT, without a word on why).
STACKS_AFTER_STOP_S = 7.0


def _stacks_if_slow_to_stop(stop: threading.Event) -> None:
    stop.wait()
    request_stack_dump(STACKS_AFTER_STOP_S)


def _serve(argv: list[str]) -> int:
    stop = threading.Event()
    on_signal = StopOnSignal(stop)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    threading.Thread(target=_stacks_if_slow_to_stop, args=(stop,), name="stop-report",
                     daemon=True).start()
    end = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names = argv[1:end]
    if not names:
        print(
            "usage: python -m robochlam_nodes.ros.node_process MODULE... [--ros-args ...]",
            file=sys.stderr,
        )
        return 2
    import importlib

    modules = [importlib.import_module(name) for name in names]
    if stop.is_set():
        return 0
    from robochlam_nodes.ros.compose import spin_nodes
    from robochlam_nodes.ros.supervise import node_name

    errors = _configuration_errors()

    def factory(name: str, module: object):
        def create():
            try:
                return module.NODE()  # type: ignore[attr-defined]
            except errors as error:
                raise _StartupError(f"{node_name(name)}: {_reason(error)}") from error

        return create

    try:
        return spin_nodes([factory(n, m) for n, m in zip(names, modules, strict=True)],
                          args=[argv[0], *argv[end:]], stop=stop)
    except _StartupError as error:
        print(f"ERROR: {error}", file=sys.stderr, flush=True)
        return CONFIG_EXIT


if __name__ == "__main__":
    raise SystemExit(main())
