"""Motor controller over a serial line: the host client and a faithful fake device on a pty.

Protocol (docs/serial_protocols.md, "Motor controller"): newline-terminated ASCII frames with an
XOR checksum (:mod:`.lineproto`), one reply per command::

    ID?            -> ID <name> <protocol version>
    SPEED <rad/s>  -> OK            crank angular speed, signed, |w| <= the device's maximum
    SPEED?         -> SPEED <rad/s>
    STOP           -> OK            speed 0 (immediate)
    ANGLE?         -> ANGLE <counts> <t_us>   accumulated encoder counts, device clock [us]
    anything wrong -> ERR <reason> [detail]

The crank angle is ``counts * 2 pi / counts_per_rev``; the base (lever) angle follows from the
Scotch-yoke kinematics (:class:`robochlam_nodes.rig.actuation.ScotchYokeLever`).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType

import serial

from robochlam_nodes.rig.actuation import ActuationSample, ActuationState, ScotchYokeLever
from robochlam_nodes.rig.errors import DeviceError, DeviceReplyError, DeviceTimeoutError
from robochlam_nodes.rig.lineproto import FrameError, frame, unframe

PROTOCOL_VERSION = 1
DEFAULT_COUNTS_PER_REV = 4096


@dataclass(frozen=True, slots=True)
class EncoderReading:
    """One encoder read.

    Attributes:
        counts: Accumulated encoder counts since power-up (signed).
        t_us: Device clock at the read [us].
        crank_angle_rad: counts * 2 pi / counts_per_rev [rad] (unwrapped).
    """

    counts: int
    t_us: int
    crank_angle_rad: float


class MotorController:
    """Host side of the motor-controller protocol (pyserial).

    Args:
        port: A serial port path (``/dev/ttyACM0``, a pty) or a pyserial URL (``loop://``).
        baudrate: Line speed [baud].
        timeout_s: Reply timeout per command [s], > 0.
        counts_per_rev: Encoder counts per crank revolution.
        open_port: The port factory (``serial.serial_for_url`` by default).

    Raises:
        DeviceError: When the port cannot be opened.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout_s: float = 0.5,
        counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
        open_port: Callable[..., serial.SerialBase] = serial.serial_for_url,
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s must be > 0 s, got {timeout_s}")
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be > 0, got {counts_per_rev}")
        self._counts_per_rev = int(counts_per_rev)
        self._lock = threading.Lock()
        self._port_name = port
        try:
            self._serial = open_port(port, baudrate=baudrate, timeout=timeout_s,
                                     write_timeout=timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open motor controller at {port}: {exc}") from None

    def __enter__(self) -> MotorController:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        """True until `close`."""
        return bool(self._serial.is_open)

    def close(self) -> None:
        """Close the port (idempotent)."""
        with self._lock:
            self._serial.close()

    def transact(self, command: str) -> str:
        """Send one command and return the reply payload.

        Raises:
            DeviceTimeoutError: No complete reply within the timeout.
            DeviceReplyError: The device answered ``ERR <reason>``.
            DeviceError: The port failed or the reply is not a valid frame.
        """
        with self._lock:
            if not self._serial.is_open:
                raise DeviceError(f"motor controller port {self._port_name} is closed")
            try:
                self._serial.reset_input_buffer()
                self._serial.write(frame(command))
                line = self._serial.read_until(b"\n")
            except (serial.SerialException, OSError) as exc:
                raise DeviceError(f"motor controller {self._port_name}: {exc}") from None
        if not line.endswith(b"\n"):
            raise DeviceTimeoutError(
                f"motor controller {self._port_name} did not answer {command!r} within "
                f"{self._serial.timeout} s"
            )
        try:
            reply = unframe(line, require_checksum=True)
        except FrameError as exc:
            raise DeviceError(f"motor controller sent an invalid reply {line!r}: {exc}") from None
        if reply.startswith("ERR"):
            reason = reply[3:].strip()
            raise DeviceReplyError(f"motor controller refused {command!r}: {reason}", reason)
        return reply

    def identify(self) -> str:
        """The device's ``ID`` reply (name and protocol version)."""
        reply = self.transact("ID?")
        if not reply.startswith("ID "):
            raise DeviceError(f"unexpected reply to ID?: {reply!r}")
        return reply[3:]

    def set_speed(self, crank_rate_rad_s: float) -> None:
        """Command the crank angular speed [rad/s] (signed)."""
        if not math.isfinite(crank_rate_rad_s):
            raise ValueError(f"crank_rate_rad_s must be finite, got {crank_rate_rad_s}")
        self._expect_ok(self.transact(f"SPEED {crank_rate_rad_s:.6f}"))

    def stop(self) -> None:
        """Stop the motor now."""
        self._expect_ok(self.transact("STOP"))

    def read_speed(self) -> float:
        """The commanded crank speed the device holds [rad/s]."""
        reply = self.transact("SPEED?")
        parts = reply.split()
        if len(parts) != 2 or parts[0] != "SPEED":
            raise DeviceError(f"unexpected reply to SPEED?: {reply!r}")
        try:
            return float(parts[1])
        except ValueError:
            raise DeviceError(f"unexpected reply to SPEED?: {reply!r}") from None

    def read_angle(self) -> EncoderReading:
        """Read the encoder: counts, device time and the unwrapped crank angle."""
        reply = self.transact("ANGLE?")
        parts = reply.split()
        if len(parts) != 3 or parts[0] != "ANGLE":
            raise DeviceError(f"unexpected reply to ANGLE?: {reply!r}")
        try:
            counts, t_us = int(parts[1]), int(parts[2])
        except ValueError:
            raise DeviceError(f"unexpected reply to ANGLE?: {reply!r}") from None
        return EncoderReading(counts, t_us, counts * 2.0 * math.pi / self._counts_per_rev)

    @staticmethod
    def _expect_ok(reply: str) -> None:
        if reply != "OK":
            raise DeviceError(f"expected OK, got {reply!r}")


@dataclass(frozen=True, slots=True)
class LeverReading:
    """The mechanism's state read from the encoder.

    Attributes:
        t_device_s: Controller clock [s].
        crank_angle_rad: Crank angle from the zero [rad] (unwrapped).
        base_angle_rad: Lever (tail base) angle psi = atan(r sin(theta) / l) [rad].
    """

    t_device_s: float
    crank_angle_rad: float
    base_angle_rad: float


class MotorDrive:
    """Runs a Scotch-yoke motor from actuation samples and reads the actual base angle back.

    The crank turns at the sample's angular frequency (the crank phase is the actuation phase);
    the amplitude is set by the mechanism (r, l), not by the motor. A SPEED command is sent only
    when the speed changes by more than ``speed_tolerance_rad_s``.

    Args:
        controller: An open motor controller.
        yoke: The mechanism.
        zero_counts: Encoder counts at which the lever is at psi = 0 moving up (theta = 0).
        speed_tolerance_rad_s: Smallest speed change worth a command [rad/s].
        counts_per_rev: Encoder counts per crank revolution.
    """

    def __init__(
        self,
        controller: MotorController,
        yoke: ScotchYokeLever,
        *,
        zero_counts: int = 0,
        speed_tolerance_rad_s: float = 1e-3,
        counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
    ) -> None:
        self._controller = controller
        self._yoke = yoke
        self._zero = int(zero_counts)
        self._tolerance = float(speed_tolerance_rad_s)
        self._counts_per_rev = int(counts_per_rev)
        self._speed: float | None = None

    def command(self, sample: ActuationSample) -> bool:
        """Bring the motor speed to the sample's; True when a command was sent.

        Raises:
            DeviceError: (and subclasses) when the controller fails or refuses.
        """
        moving = sample.state != ActuationState.IDLE
        speed = sample.angular_frequency_rad_s if moving else 0.0
        if self._speed is not None and abs(speed - self._speed) <= self._tolerance:
            return False
        if speed == 0.0:
            self._controller.stop()
        else:
            self._controller.set_speed(speed)
        self._speed = speed
        return True

    def set_zero(self) -> int:
        """Take the current encoder position as theta = 0; returns its counts."""
        self._zero = self._controller.read_angle().counts
        return self._zero

    def read(self) -> LeverReading:
        """Read the encoder and convert it to the lever angle."""
        reading = self._controller.read_angle()
        theta = (reading.counts - self._zero) * 2.0 * math.pi / self._counts_per_rev
        return LeverReading(reading.t_us * 1e-6, theta, float(self._yoke.angle(theta)))


class FakeMotorController:
    """A motor controller played by a thread on a pseudo-terminal (for tests and demos).

    It integrates the crank angle from the commanded speed with its own clock and answers
    the protocol like the firmware does. Open ``port`` with :class:`MotorController`.

    Args:
        counts_per_rev: Encoder counts per crank revolution.
        max_speed_rad_s: Largest accepted |speed| [rad/s]; beyond it the reply is ``ERR limit``.
        clock: The device clock [s] (``time.monotonic`` by default; tests pass a manual one).
        name: The ``ID`` name.
    """

    def __init__(
        self,
        *,
        counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
        max_speed_rad_s: float = 20.0,
        clock: Callable[[], float] = time.monotonic,
        name: str = "robochlam-fake-motor",
    ) -> None:
        self._counts_per_rev = counts_per_rev
        self._max_speed = max_speed_rad_s
        self._clock = clock
        self._name = name
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-motor", daemon=True)
        self._lock = threading.Lock()
        self._speed = 0.0
        self._angle = 0.0
        self._t_last = clock()
        self.silent = False
        self.commands: list[str] = []
        self._closed = False

    def __enter__(self) -> FakeMotorController:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> None:
        """Start answering."""
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (joined within ``timeout_s``) and close the pty (idempotent).

        Raises:
            DeviceError: When the thread does not end in time.
        """
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise DeviceError(f"fake motor thread did not stop within {timeout_s} s")
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)

    @property
    def crank_angle_rad(self) -> float:
        """The device's crank angle now [rad] (integrated up to its clock)."""
        with self._lock:
            self._integrate()
            return self._angle

    def _integrate(self) -> None:
        now = self._clock()
        self._angle += self._speed * (now - self._t_last)
        self._t_last = now

    def _run(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return
            buffer += data
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                reply = self._handle(line)
                if reply is not None:
                    os.write(self._master, frame(reply))

    def _handle(self, line: bytes) -> str | None:
        try:
            command = unframe(line)
        except FrameError as exc:
            return f"ERR bad-frame {str(exc).replace('*', '')}"
        self.commands.append(command)
        if self.silent:
            return None
        parts = command.split()
        if not parts:
            return "ERR empty"
        word = parts[0]
        with self._lock:
            self._integrate()
            if word == "ID?" and len(parts) == 1:
                return f"ID {self._name} {PROTOCOL_VERSION}"
            if word == "STOP" and len(parts) == 1:
                self._speed = 0.0
                return "OK"
            if word == "SPEED?" and len(parts) == 1:
                return f"SPEED {self._speed:.6f}"
            if word == "ANGLE?" and len(parts) == 1:
                counts = round(self._angle * self._counts_per_rev / (2.0 * math.pi))
                return f"ANGLE {counts} {round(self._t_last * 1e6)}"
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
                return "OK"
        return f"ERR unknown-command {word}"
