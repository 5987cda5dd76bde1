"""The stop-signal handler of node processes: sets the stop event once, never re-enters it."""

import signal
import threading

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
