"""What a node process does with stop signals (imports only the standard library)."""

from __future__ import annotations

import faulthandler
import signal
import threading
from types import FrameType


class StopOnSignal:
    """A SIGINT/SIGTERM handler that sets a stop event on the first signal and then does nothing.

    Python runs a handler on the main thread between two bytecodes, possibly inside a lock that
    thread holds. A handler that set the event on every signal was interrupted by the next one
    inside ``Event.set``, whose lock its outer call held: the inner call waited on that lock, each
    further signal nested one more call, and at the recursion limit the process aborted (SIGINT
    every millisecond during a stop, ``tests/graph/test_node_process_signals.py``). So the handler
    takes no lock but the event's, once, and the process's own code calls ``disarm`` before it
    touches the event itself.
    """

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.fired = False

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        """The handler: set the stop event unless a signal already did (or ``disarm``)."""
        if self.fired:
            return
        self.fired = True
        self.stop.set()

    def disarm(self) -> None:
        """From now on the handler does nothing (call before setting the event from this thread)."""
        self.fired = True


def ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on: for a node process whose stop has begun.

    A terminal's Ctrl-C reaches the whole process group and the supervisor (or ros2 launch) then
    signals each node process too; a second SIGINT could land while the interpreter finalizes,
    after it has put back the default action, and kill the process (exit -2: "killed by SIGINT
    at the stop").
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def end_process_after(bound_s: float) -> None:
    """Have the kernel end this process (SIGALRM, default action) ``bound_s`` [s] from now.

    For a call that may hang holding the GIL (rmw's teardown), which no Python thread can
    bound. Every thread's stack is printed to stderr (faulthandler) one second before.
    ``cancel_end_process`` disarms both. Call from the main thread.
    """
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    faulthandler.dump_traceback_later(max(bound_s - 1.0, 0.1), exit=False)
    signal.setitimer(signal.ITIMER_REAL, bound_s)


def cancel_end_process() -> None:
    """Disarm :func:`end_process_after` (the timer and the stack dump)."""
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    faulthandler.cancel_dump_traceback_later()
