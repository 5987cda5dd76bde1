"""One background computation at a time for a node, on a thread that never holds up its exit.

A node's slow work (a nonlinear prediction, a live fit) runs off the executor so callbacks keep
their latency. ``concurrent.futures.ThreadPoolExecutor`` is the wrong home for it: its threads
are joined when the interpreter exits, so a computation of tens of seconds keeps a node alive
long after SIGINT (the supervisor then kills it and reports a failed stop). ``LatestWorker``
runs jobs on a daemon thread, keeps only the newest queued job (an older one is cancelled: its
inputs are stale), and ``shutdown`` waits a bounded time and then abandons a running job.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

T = TypeVar("T")


class LatestWorker:
    """A daemon worker thread running the newest submitted job."""

    def __init__(self, name: str) -> None:
        self._cond = threading.Condition()
        self._job: tuple[Future[Any], Callable[..., Any], tuple[Any, ...], dict[str, Any]] | None
        self._job = None
        self._closed = False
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
