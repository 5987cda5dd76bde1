"""Ctrl-C to a command once it has made some progress, as a user interrupts a long run."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable


def interrupt_when(proc: subprocess.Popen, ready: Callable[[], bool], timeout_s: float,
                   poll_s: float = 0.1) -> str:
    """SIGINT ``proc`` once ``ready()`` holds (within ``timeout_s``); its stderr after it exits.

    The process must still be running when ``ready()`` holds (else an AssertionError with its
    output); it is killed if it outlives the interrupt by ``timeout_s``.
    """
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None and not ready():
            time.sleep(poll_s)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=timeout_s)
        return err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
