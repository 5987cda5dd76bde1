"""The base of the test devices: a pseudo-terminal behind a stable symlink, served by a thread.

A fake device plays a microcontroller or a servo on a pty so that the real host code (pyserial,
``dynamixel_sdk``) talks to it unchanged. :class:`PtyDevice` owns what they all share: opening
the pty (raw mode), pointing a stable path at it atomically (as udev's ``/dev/serial/by-id``
does: a reader never sees a half-made link), unplugging and replugging (`disconnect` /
`connect`), the device's thread (`start` / `stop`, bounded) and the context manager.
"""

from __future__ import annotations

import abc
import contextlib
import os
import select
import threading
import tty
from pathlib import Path
from types import TracebackType
from typing import Self

from robochlam_nodes.rig.errors import DeviceError


class PtyDevice(abc.ABC):
    """A device on a pty (optionally behind the symlink ``link_path``) with one thread.

    `connect` opens a new pty and points the symlink at its slave (the device is plugged in),
    `disconnect` removes the symlink and closes the pty (unplugged; both idempotent). `start`
    connects and runs :meth:`_serve` on a thread until `stop`, which joins it within a timeout
    and disconnects; ``with`` does both. Subclasses implement :meth:`_serve`, which returns
    once :attr:`_halt` is set (within about one of its waits).

    Args:
        link_path: A stable symlink to the pty (None: :attr:`port` is the pty itself).
        name: The device's name (thread name and messages).
        nonblocking: Open the master side non-blocking (writes never wait for the reader).
    """

    def __init__(self, link_path: str | Path | None, *, name: str,
                 nonblocking: bool = False) -> None:
        self.link_path = None if link_path is None else Path(link_path)
        self._name = name
        self._nonblocking = nonblocking
        self._pty_lock = threading.RLock()
        self._fds: tuple[int, int] | None = None
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def connected(self) -> bool:
        """True while a pty is open."""
        return self._fds is not None

    @property
    def pty(self) -> str:
        """The pty slave's path (raises DeviceError while disconnected)."""
        fds = self._fds
        if fds is None:
            raise DeviceError(f"{self._name} is disconnected")
        return os.ttyname(fds[1])

    @property
    def port(self) -> str:
        """The path a host opens: the symlink if any, else the pty slave."""
        return self.pty if self.link_path is None else str(self.link_path)

    def connect(self) -> None:
        """Open a new pty and point the symlink at its slave (idempotent)."""
        with self._pty_lock:
            if self._fds is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)
            if self._nonblocking:
                os.set_blocking(master, False)
            if self.link_path is not None:
                tmp = self.link_path.with_name(self.link_path.name + ".new")
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                os.symlink(os.ttyname(slave), tmp)
                os.replace(tmp, self.link_path)
            self._fds = (master, slave)

    def disconnect(self) -> None:
        """Remove the symlink and close the pty (idempotent)."""
        with self._pty_lock:
            if self._fds is None:
                return
            if self.link_path is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.link_path.unlink()
            master, slave = self._fds
            self._fds = None
            os.close(master)
            os.close(slave)

    def start(self) -> None:
        """Connect and start the device's thread.

        Raises:
            DeviceError: When the thread runs already.
        """
        self.connect()
        self._start_thread()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (joined within ``timeout_s`` [s]) and disconnect (idempotent).

        Raises:
            DeviceError: When the thread does not end in time.
        """
        self._stop_thread(timeout_s)
        self.disconnect()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """True while the device's thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def _start_thread(self) -> None:
        if self.running:
            raise DeviceError(f"{self._name} is already running")
        self._halt.clear()
        self._thread = threading.Thread(target=self._serve, name=self._name, daemon=True)
        self._thread.start()

    def _stop_thread(self, timeout_s: float) -> None:
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._halt.set()
        thread.join(timeout_s)
        if thread.is_alive():
            self._thread = thread
            raise DeviceError(f"{self._name} thread did not stop within {timeout_s} s")

    @abc.abstractmethod
    def _serve(self) -> None:
        """The device's thread: loop until :attr:`_halt` is set."""

    def _receive(self, timeout_s: float) -> bytes | None:
        """What the host wrote, waiting at most ``timeout_s`` [s] (b"": nothing yet).

        Returns:
            None while unplugged or when the pty closed under the call (after waiting
            ``timeout_s``, so a loop on it does not spin).
        """
        fds = self._fds
        if fds is not None:
            try:
                ready, _, _ = select.select([fds[0]], [], [], timeout_s)
                return os.read(fds[0], 1024) if ready else b""
            except (OSError, ValueError):
                pass  # unplugged meanwhile (the descriptor closed under us)
        self._halt.wait(timeout_s)
        return None

    def _write_to_host(self, data: bytes) -> None:
        """Write ``data`` to the host; lost when unplugged meanwhile (as on a real line)."""
        fds = self._fds
        if fds is not None:
            with contextlib.suppress(OSError):
                os.write(fds[0], data)
