"""The motor controller's firmware played by a thread on a pty (for tests and demos).

It answers the protocol of :mod:`robochlam_nodes.rig.motor_serial` (docs/serial_protocols.md,
"Motor controller") as the firmware does, watchdog included; the host side is the real
:class:`~robochlam_nodes.rig.motor_serial.MotorController`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

from robochlam_nodes.devices.pty import PtyDevice
from robochlam_nodes.rig.lineproto import FrameError, frame, unframe
from robochlam_nodes.rig.motor_serial import (
    COMMANDS,
    DEFAULT_COUNTS_PER_REV,
    DEFAULT_WATCHDOG_MS,
    PROTOCOL_VERSION,
    WATCHDOG_RANGE_MS,
)


class FakeMotorController(PtyDevice):
    """A motor controller played by a thread on a pseudo-terminal (for tests and demos).

    It integrates the crank angle from the commanded speed with its own clock and answers
    the protocol like the firmware does, watchdog included. Open ``port`` with
    :class:`MotorController`. With ``link_path`` the pty is reached through that symlink and
    `disconnect` / `connect` unplug and replug the device (the ``PtyAdcDevice`` way); the
    controller state (speed, angle, watchdog) survives, as on a device that kept its power.

    Args:
        counts_per_rev: Encoder counts per crank revolution.
        max_speed_rad_s: Largest accepted |speed| [rad/s]; beyond it the reply is ``ERR limit``.
        clock: The device clock [s] (``time.monotonic`` by default; tests pass a manual one).
        name: The ``ID`` name.
        link_path: A stable symlink to the pty (None: ``port`` is the pty itself).
        watchdog_ms: The power-up watchdog timeout [ms].
    """

    def __init__(
        self,
        *,
        counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
        max_speed_rad_s: float = 20.0,
        clock: Callable[[], float] = time.monotonic,
        name: str = "robochlam-fake-motor",
        link_path: str | Path | None = None,
        watchdog_ms: int = DEFAULT_WATCHDOG_MS,
    ) -> None:
        super().__init__(link_path, name="fake-motor")
        self._counts_per_rev = counts_per_rev
        self._max_speed = max_speed_rad_s
        self._clock = clock
        self._id_name = name
        self._lock = threading.Lock()
        self._speed = 0.0
        self._angle = 0.0
        self._t_last = clock()
        self._watchdog_ms = int(watchdog_ms)
        self._last_valid_s = clock()
        self.tripped = False
        #: Device times at which the watchdog stopped the motor [s].
        self.trips: list[float] = []
        self.silent = False
        #: A jammed (stalled) motor: the crank stays where it is while commanded to turn.
        self.jammed = False
        self.commands: list[str] = []
        #: (device time [s], command) of every command received.
        self.log: list[tuple[float, str]] = []
        # The version in the ID reply (a test plays an older firmware by lowering it).
        self._reply_version = PROTOCOL_VERSION
        self.connect()

    @property
    def crank_angle_rad(self) -> float:
        """The device's crank angle now [rad] (integrated up to its clock)."""
        with self._lock:
            self._integrate()
            return self._angle

    @property
    def speed_rad_s(self) -> float:
        """The crank speed the device holds now [rad/s] (after a watchdog check)."""
        self.check_watchdog()
        with self._lock:
            return self._speed

    @property
    def watchdog_timeout_ms(self) -> int:
        """The current watchdog timeout [ms] (0: off)."""
        return self._watchdog_ms

    def check_watchdog(self) -> bool:
        """Apply the watchdog at the device's time now; True if it stopped the motor now."""
        with self._lock:
            if self._watchdog_ms <= 0 or (self.tripped and self._speed == 0.0):
                return False
            now = self._clock()
            if now - self._last_valid_s <= self._watchdog_ms / 1000.0:
                return False
            self._integrate()
            self._speed = 0.0
            if not self.tripped:
                self.tripped = True
                self.trips.append(now)
            return True

    def _integrate(self) -> None:
        now = self._clock()
        if not self.jammed:  # a jammed shaft holds its angle whatever the speed command
            self._angle += self._speed * (now - self._t_last)
        self._t_last = now

    def _serve(self) -> None:
        buffer = b""
        while not self._halt.is_set():
            self.check_watchdog()
            data = self._receive(0.01)
            if data is None:  # unplugged: a replugged device starts a new line
                buffer = b""
                continue
            buffer += data
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                reply = self._handle(line)
                if reply is not None:
                    self._write_to_host(frame(reply))

    def _handle(self, line: bytes) -> str | None:
        try:
            command = unframe(line)
        except FrameError as exc:
            return f"ERR bad-frame {str(exc).replace('*', '')}"
        parts = command.split()
        word = parts[0] if parts else ""
        with self._lock:
            now = self._clock()
            self.commands.append(command)
            self.log.append((now, command))
            if word in COMMANDS:
                self._last_valid_s = now
        if self.silent:
            return None
        if not parts:
            return "ERR empty"
        with self._lock:
            self._integrate()
            return self._reply(word, parts)

    def _reply(self, word: str, parts: list[str]) -> str:
        if word == "ID?" and len(parts) == 1:
            return f"ID {self._id_name} {self._reply_version}"
        if word == "STOP" and len(parts) == 1:
            self._speed = 0.0
            return "OK"
        if word == "HB" and len(parts) == 1:
            return "OK"
        if word == "SPEED?" and len(parts) == 1:
            return f"SPEED {self._speed:.6f}"
        if word == "ANGLE?" and len(parts) == 1:
            counts = round(self._angle * self._counts_per_rev / (2.0 * math.pi))
            return f"ANGLE {counts} {round(self._t_last * 1e6)}"
        if word == "WATCHDOG?" and len(parts) == 1:
            return f"WATCHDOG {self._watchdog_ms} {int(self.tripped)}"
        if word == "WATCHDOG" and len(parts) == 2:
            text = parts[1]
            low, high = WATCHDOG_RANGE_MS
            if not text.isdigit() or not (int(text) == 0 or low <= int(text) <= high):
                return f"ERR bad-argument {text}"
            self._watchdog_ms = int(text)
            return "OK"
        if word == "SPEED" and len(parts) == 2:
            try:
                speed = float(parts[1])
            except ValueError:
                return f"ERR bad-argument {parts[1]}"
            if not math.isfinite(speed):
                return f"ERR bad-argument {parts[1]}"
            if abs(speed) > self._max_speed:
                return f"ERR limit {self._max_speed:.6f}"
            self._speed = speed
            self.tripped = False
            return "OK"
        return f"ERR unknown-command {word}"
