"""What a node process does with stop signals (imports only the standard library)."""

from __future__ import annotations

import faulthandler
import itertools
import signal
import threading
import time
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


#: Stack dumps asked for: token -> monotonic time [s] it is due. faulthandler keeps one dump
#: timer per process (a second ``dump_traceback_later`` replaces the first), so the one armed is
#: always the soonest asked for: the stop report's 7 s, armed on another thread a moment after a
#: teardown bound's 4 s, had replaced it and the process ended at its bound without the stacks.
_dumps: dict[int, float] = {}
_dump_tokens = itertools.count()
_dump_lock = threading.Lock()
_end_token: int | None = None


def _rearm_locked() -> None:
    now = time.monotonic()
    for token in [t for t, due in _dumps.items() if due <= now]:
        del _dumps[token]  # due: faulthandler has printed it (or is printing it)
    if _dumps:
        faulthandler.dump_traceback_later(max(min(_dumps.values()) - now, 1e-3), exit=False)
    else:
        faulthandler.cancel_dump_traceback_later()


def request_stack_dump(delay_s: float) -> int:
    """Print every thread's stack to stderr ``delay_s`` [s] from now (faulthandler); a token.

    Any thread may ask; requests do not replace each other (the soonest is armed, then the
    next). ``cancel_stack_dump(token)`` withdraws one.
    """
    with _dump_lock:
        token = next(_dump_tokens)
        _dumps[token] = time.monotonic() + max(delay_s, 0.0)
        _rearm_locked()
        return token


def cancel_stack_dump(token: int) -> None:
    """Withdraw the stack dump of ``token`` (one already printed, or unknown: nothing)."""
    with _dump_lock:
        _dumps.pop(token, None)
        _rearm_locked()


def end_process_after(bound_s: float) -> None:
    """Have the kernel end this process (SIGALRM, default action) ``bound_s`` [s] from now.

    For a call that may hang holding the GIL (rmw's teardown), which no Python thread can
    bound. Every thread's stack is printed to stderr (faulthandler) one second before.
    ``cancel_end_process`` disarms both. Call from the main thread.
    """
    global _end_token
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    if _end_token is not None:
        cancel_stack_dump(_end_token)
    _end_token = request_stack_dump(max(bound_s - 1.0, 0.1))
    signal.setitimer(signal.ITIMER_REAL, bound_s)


def cancel_end_process() -> None:
    """Disarm :func:`end_process_after` (the timer and its stack dump)."""
    global _end_token
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    if _end_token is not None:
        cancel_stack_dump(_end_token)
        _end_token = None
