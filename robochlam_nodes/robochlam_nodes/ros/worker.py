"""One background computation at a time for a node, on a thread that never holds up its exit.

A node's slow work (a nonlinear prediction, a live fit) runs off the executor so callbacks keep
their latency. ``concurrent.futures.ThreadPoolExecutor`` is the wrong home for it: its threads
are joined when the interpreter exits, so a computation of tens of seconds keeps a node alive
long after SIGINT (the supervisor then kills it and reports a failed stop). ``LatestWorker``
runs jobs on a daemon thread, keeps only the newest queued job (an older one is cancelled: its
inputs are stale), and ``shutdown`` waits a bounded time and then abandons a running job.

The worker thread runs at a lower CPU priority than the node's other threads (``nice``, +10 by
default): a refit that needs a whole core for half a second must not take it from the data path
(on a 2-core machine a 10 s-periodic live fit at the same priority delayed the virtual rig's ADC
and the strain gauge by up to 0.3 s: bench/results/graph.md).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

T = TypeVar("T")

#: Nice increment of a worker thread: background work yields the CPU to the data path.
BACKGROUND_NICE = 10


def lower_thread_priority(increment: int) -> bool:
    """Raise the calling thread's nice value by ``increment`` (capped at 19).

    Linux keeps a nice value per thread (``setpriority`` on the thread id), so only this
    thread yields. Returns False where that is not possible (no thread ids, not permitted).
    """
    if increment <= 0:
        return False
    try:
        tid = threading.get_native_id()
        current = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, current + increment))
    except (AttributeError, OSError):
        return False
    return True


class LatestWorker:
    """A daemon worker thread running the newest submitted job.

    Args:
        name: The thread's name.
        nice: Nice increment of the thread (0: the node's own priority).
    """

    def __init__(self, name: str, nice: int = BACKGROUND_NICE) -> None:
        self._cond = threading.Condition()
        self._job: tuple[Future[Any], Callable[..., Any], tuple[Any, ...], dict[str, Any]] | None
        self._job = None
        self._closed = False
        self._nice = nice
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> Future[T]:
        """Queue ``fn(*args, **kwargs)``; a job still queued (not running) is cancelled."""
        future: Future[T] = Future()
        with self._cond:
            if self._closed:
                raise RuntimeError("worker is shut down")
            if self._job is not None:
                self._job[0].cancel()
            self._job = (future, fn, args, kwargs)
            self._cond.notify()
        return future

    def _run(self) -> None:
        lower_thread_priority(self._nice)
        while True:
            with self._cond:
                while self._job is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                assert self._job is not None
                future, fn, args, kwargs = self._job
                self._job = None
            if not future.set_running_or_notify_cancel():
                continue
            try:
                result = fn(*args, **kwargs)
            except BaseException as error:  # handed to whoever reads the future
                future.set_exception(error)
            else:
                future.set_result(result)

    def shutdown(self, timeout_s: float = 1.0) -> bool:
        """Cancel a queued job and wait up to ``timeout_s`` for a running one.

        Returns True when the thread has ended; False when a job was still running and is
        abandoned (the daemon thread does not keep the process alive).
        """
        with self._cond:
            self._closed = True
            if self._job is not None:
                self._job[0].cancel()
                self._job = None
            self._cond.notify_all()
        self._thread.join(max(timeout_s, 0.0))
        return not self._thread.is_alive()
