"""The stop-signal handler of node processes: sets the stop event once, never re-enters it."""

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from robochlam_nodes.ros.stop_signals import StopOnSignal


def test_the_first_signal_sets_the_stop_event():
    stop = threading.Event()
    StopOnSignal(stop)(signal.SIGINT, None)
    assert stop.is_set()


def test_a_signal_landing_inside_the_event_lock_returns_without_waiting_on_that_lock():
    class _InterruptedEvent(threading.Event):
        """Event.set with the next signal landing while it holds its lock, as on a busy core."""

        def set(self) -> None:
            with self._cond:
                handler(signal.SIGINT, None)
                self._flag = True
                self._cond.notify_all()

    stop = _InterruptedEvent()
    handler = StopOnSignal(stop)
    # A handler that set the event again would wait forever on the lock its outer call holds.
    caller = threading.Thread(target=handler, args=(signal.SIGINT, None), daemon=True)
    caller.start()
    caller.join(timeout=5.0)
    assert not caller.is_alive(), "the nested handler waited on the event's lock"
    assert stop.is_set()


def test_a_disarmed_handler_leaves_the_event_alone():
    stop = threading.Event()
    handler = StopOnSignal(stop)
    handler.disarm()
    handler(signal.SIGTERM, None)
    assert not stop.is_set()


_HANG = """
import sys, threading, time
from robochlam_nodes.ros.stop_signals import end_process_after, request_stack_dump
order = sys.argv[1]
def later():
    request_stack_dump(6.0)  # the stop report's: due after the bound
if order == "report last":
    end_process_after(1.5)
    t = threading.Thread(target=later); t.start(); t.join()
else:
    t = threading.Thread(target=later); t.start(); t.join()
    end_process_after(1.5)
def _stuck_here():
    while True:
        pass
_stuck_here()
"""


@pytest.mark.parametrize("order", ["report last", "report first"])
def test_a_later_stack_dump_asked_for_does_not_replace_the_bound_s_sooner_one(order):
    """The bound's dump (due 0.5 s in) prints before SIGALRM whatever else asked for one since."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[3] / "robochlam_nodes"),
         os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", _HANG, order], capture_output=True, text=True,
                          timeout=30, env=env)
    assert done.returncode == -signal.SIGALRM, done.stderr
    assert "_stuck_here" in done.stderr, done.stderr  # the stack, printed before the end


def test_a_withdrawn_stack_dump_leaves_the_others_armed():
    from robochlam_nodes.ros import stop_signals

    first = stop_signals.request_stack_dump(60.0)
    second = stop_signals.request_stack_dump(30.0)
    try:
        stop_signals.cancel_stack_dump(second)
        assert list(stop_signals._dumps) == [first]
    finally:
        stop_signals.cancel_stack_dump(first)
    assert not stop_signals._dumps
