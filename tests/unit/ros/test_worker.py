"""LatestWorker: newest job wins, results and errors reach the future, shutdown never hangs,
and its thread yields the CPU to the node's other threads."""

import os
import subprocess
import sys
import textwrap
import threading

import pytest

from robochlam_nodes.ros.worker import BACKGROUND_NICE, LatestWorker


def test_result_and_exception_reach_the_future():
    worker = LatestWorker("t")
    try:
        assert worker.submit(lambda a, b=0: a + b, 2, b=3).result(timeout=5) == 5
        failing = worker.submit(lambda: 1 / 0)
        with pytest.raises(ZeroDivisionError):
            failing.result(timeout=5)
    finally:
        assert worker.shutdown(timeout_s=5)


def test_a_queued_job_is_cancelled_by_a_newer_one_and_a_running_one_finishes():
    worker = LatestWorker("t")
    release = threading.Event()
    started = threading.Event()

    def block() -> str:
        started.set()
        release.wait(5)
        return "first"

    try:
        running = worker.submit(block)
        assert started.wait(5)
        stale = worker.submit(lambda: "stale")
        newest = worker.submit(lambda: "newest")
        assert stale.cancelled()
        release.set()
        assert running.result(timeout=5) == "first"
        assert newest.result(timeout=5) == "newest"
    finally:
        release.set()
        worker.shutdown(timeout_s=5)


def test_shutdown_abandons_a_running_job_after_its_timeout_and_refuses_new_ones():
    worker = LatestWorker("t")
    release = threading.Event()
    started = threading.Event()
    finished = threading.Event()
    worker.submit(lambda: (started.set(), release.wait(30), finished.set()))
    assert started.wait(5)
    queued = worker.submit(lambda: None)
    assert worker.shutdown(timeout_s=0.2) is False
    assert not finished.is_set()  # it returned while the job still ran, not after it
    assert queued.cancelled()
    with pytest.raises(RuntimeError):
        worker.submit(lambda: None)
    release.set()


def test_a_process_exits_at_once_while_its_worker_computes():
    script = textwrap.dedent(
        """
        import time
        from robochlam_nodes.ros.worker import LatestWorker
        w = LatestWorker("busy")
        w.submit(time.sleep, 60)
        time.sleep(0.2)
        w.shutdown(timeout_s=0.1)
        """
    )
    # The job sleeps 60 s: a process that waited for it would hit this timeout and fail.
    subprocess.run([sys.executable, "-c", script], check=True, timeout=20)


def _nice_of_this_thread() -> int:
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def test_jobs_run_at_a_lower_cpu_priority_than_the_thread_that_submits_them():
    worker = LatestWorker("nice", nice=BACKGROUND_NICE)
    try:
        own = _nice_of_this_thread()
        job_nice = worker.submit(_nice_of_this_thread).result(timeout=10)
        assert job_nice == min(19, own + BACKGROUND_NICE)
        assert _nice_of_this_thread() == own  # only the worker's thread yields
    finally:
        worker.shutdown()


def test_a_worker_with_nice_zero_keeps_the_priority_of_its_process():
    worker = LatestWorker("same", nice=0)
    try:
        assert worker.submit(_nice_of_this_thread).result(timeout=10) == _nice_of_this_thread()
    finally:
        worker.shutdown()
