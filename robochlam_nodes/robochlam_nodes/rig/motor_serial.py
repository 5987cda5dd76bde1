"""Motor controller over a serial line: the host client and a faithful fake device on a pty.

Protocol (docs/serial_protocols.md, "Motor controller"): newline-terminated ASCII frames with an
XOR checksum (:mod:`.lineproto`), one reply per command::

    ID?            -> ID <name> <protocol version>
    SPEED <rad/s>  -> OK            crank angular speed, signed, |w| <= the device's maximum
    SPEED?         -> SPEED <rad/s>
    STOP           -> OK            speed 0 (immediate)
    ANGLE?         -> ANGLE <counts> <t_us>   accumulated encoder counts, device clock [us]
    HB             -> OK            heartbeat (feeds the watchdog only)
    WATCHDOG <ms>  -> OK            watchdog timeout: 0 (off) or 50..60000 ms
    WATCHDOG?      -> WATCHDOG <ms> <tripped>
    anything wrong -> ERR <reason> [detail]

The watchdog (protocol version 2): every valid frame of a known command feeds it; when no such
frame has arrived for longer than the timeout, the controller sets the speed to 0 at once and
sets ``tripped`` (cleared by the next ``SPEED``). Power-up timeout: 500 ms.

The crank angle is ``counts * 2 pi / counts_per_rev``; the base (lever) angle follows from the
Scotch-yoke kinematics (:class:`robochlam_nodes.rig.actuation.ScotchYokeLever`).
"""

from __future__ import annotations

import contextlib
import math
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, TypeVar

import serial

from robochlam_nodes.rig.actuation import ActuationSample, ActuationState, ScotchYokeLever
from robochlam_nodes.rig.errors import (
    DeviceError,
    DeviceReplyError,
    DeviceTimeoutError,
    WatchdogTrippedError,
)
from robochlam_nodes.rig.lineproto import FrameError, frame, unframe

if TYPE_CHECKING:
    from robochlam_nodes.rig.drive import DriveSettings

PROTOCOL_VERSION = 2
DEFAULT_COUNTS_PER_REV = 4096
#: Watchdog timeout of a controller at power-up [ms].
DEFAULT_WATCHDOG_MS = 500
#: How often a turning drive asks the controller whether its watchdog stopped the motor [s].
WATCHDOG_POLL_S = 0.25
#: Accepted non-zero watchdog timeouts [ms] (0 turns the watchdog off).
WATCHDOG_RANGE_MS = (50, 60000)
#: The command words of the protocol (a valid frame of one of these feeds the watchdog).
COMMANDS = ("ID?", "SPEED", "SPEED?", "STOP", "ANGLE?", "HB", "WATCHDOG", "WATCHDOG?")


_T = TypeVar("_T")


def reply_fits(command: str, reply: str) -> bool:
    """Whether ``reply`` (a payload) can answer ``command``.

    A query (``ID?``, ``SPEED?``, ``ANGLE?``, ``WATCHDOG?``) is answered by its word without the
    ``?`` (``ANGLE 12 3400``), every other command by ``OK``; ``ERR ...`` can answer any.
    """
    word = command.split(" ", 1)[0]
    if reply.startswith("ERR"):
        return True
    if word.endswith("?"):
        return reply.startswith(word[:-1] + " ")
    return reply == "OK"


class MotorLinkError(DeviceError):
    """The motor controller's port failed or is gone (unplugged): reconnecting may help."""


@dataclass(frozen=True, slots=True)
class WatchdogState:
    """The controller's watchdog (``WATCHDOG?``).

    Attributes:
        timeout_ms: Timeout [ms]; 0 when off.
        tripped: True if the watchdog stopped the motor since the last ``SPEED``.
    """

    timeout_ms: int
    tripped: bool


def watchdog_ms(timeout_s: float) -> int:
    """The ``WATCHDOG`` argument for a timeout in seconds (0: off).

    Raises:
        ValueError: Unless 0 or within 0.05..60 s.
    """
    if not math.isfinite(timeout_s):
        raise ValueError(f"watchdog timeout must be finite, got {timeout_s}")
    ms = round(timeout_s * 1000.0)
    if ms != 0 and not WATCHDOG_RANGE_MS[0] <= ms <= WATCHDOG_RANGE_MS[1]:
        raise ValueError(
            f"watchdog timeout must be 0 (off) or {WATCHDOG_RANGE_MS[0] / 1000:g}.."
            f"{WATCHDOG_RANGE_MS[1] / 1000:g} s, got {timeout_s} s"
        )
    return ms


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
        self._open_port = open_port
        self._settings = {"baudrate": baudrate, "timeout": timeout_s, "write_timeout": timeout_s}
        self._clock = time.monotonic
        #: Host monotonic time of the last command written [s] (heartbeat bookkeeping).
        self.last_command_s = -math.inf
        #: Reply lines skipped because they did not answer the command sent (late replies).
        self.stale_replies = 0
        self._serial = self._open()

    def _open(self) -> serial.SerialBase:
        try:
            return self._open_port(self._port_name, **self._settings)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise MotorLinkError(
                f"cannot open motor controller at {self._port_name}: {exc}"
            ) from None

    @property
    def port(self) -> str:
        """The port path or URL."""
        return self._port_name

    def reopen(self) -> None:
        """Close the port and open it again (after an unplug).

        Raises:
            MotorLinkError: When the port cannot be opened (still unplugged).
        """
        with self._lock:
            with contextlib.suppress(serial.SerialException, OSError):
                self._serial.close()
            self._serial = self._open()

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

    def silence_s(self) -> float:
        """Time since the last command was written [s] (inf before the first).

        What the controller's watchdog has counted, on the clock ``last_command_s`` is read from.
        """
        return self._clock() - self.last_command_s

    def transact(self, command: str) -> str:
        """Send one command and return the reply payload.

        Raises:
            DeviceTimeoutError: No complete reply within the timeout.
            DeviceReplyError: The device answered ``ERR <reason>``.
            MotorLinkError: The port failed (the device is gone).
            DeviceError: The port is closed or the reply is not a valid frame.
        """
        with self._lock:
            if not self._serial.is_open:
                raise DeviceError(f"motor controller port {self._port_name} is closed")
            try:
                self._serial.reset_input_buffer()
                self._serial.write(frame(command))
                self.last_command_s = self._clock()
                reply = self._read_reply(command)
            # termios.error: flushing a terminal that has just gone (an unplugged USB adapter,
            # a closed pty) fails in tcflush, whose error is not an OSError.
            except (serial.SerialException, OSError, termios.error) as exc:
                raise MotorLinkError(f"motor controller {self._port_name}: {exc}") from None
        if reply.startswith("ERR"):
            reason = reply[3:].strip()
            raise DeviceReplyError(f"motor controller refused {command!r}: {reason}", reason)
        return reply

    def _read_reply(self, command: str) -> str:
        """The first reply line that can answer ``command``, within the timeout.

        A reply that came after its command's timeout arrives before the next command's: a
        line that does not fit ``command`` (another query's reply, or the tail of a late one
        cut by the input flush) is skipped and counted in ``stale_replies``.
        """
        deadline = self._clock() + float(self._serial.timeout or 0.0)
        skipped: list[bytes] = []
        while True:
            line = self._serial.read_until(b"\n")
            if not line.endswith(b"\n"):
                late = (f" (skipped {len(skipped)} stale line(s): {skipped[-1]!r})"
                        if skipped else "")
                raise DeviceTimeoutError(
                    f"motor controller {self._port_name} did not answer {command!r} within "
                    f"{self._serial.timeout} s{late}"
                )
            try:
                reply = unframe(line, require_checksum=True)
            except FrameError:
                reply = None
            if reply is not None and reply_fits(command, reply):
                return reply
            skipped.append(line)
            self.stale_replies += 1
            if self._clock() >= deadline:
                raise DeviceError(
                    f"motor controller sent no reply that answers {command!r} within "
                    f"{self._serial.timeout} s, only {len(skipped)} stale or invalid line(s), "
                    f"the last {line!r}"
                )

    def identify(self) -> str:
        """The device's ``ID`` reply (name and protocol version)."""
        reply = self.transact("ID?")
        if not reply.startswith("ID "):
            raise DeviceError(f"unexpected reply to ID?: {reply!r}")
        return reply[3:]

    def protocol_version(self) -> int:
        """The protocol version the device states in its ``ID`` reply."""
        ident = self.identify()
        try:
            return int(ident.rsplit(" ", 1)[1])
        except (IndexError, ValueError):
            raise DeviceError(f"no protocol version in the ID reply {ident!r}") from None

    def set_watchdog(self, timeout_s: float) -> None:
        """Set the controller's watchdog timeout [s] (0: off; else 0.05..60 s).

        Raises:
            ValueError: For a timeout the protocol cannot express.
            DeviceReplyError: When the device refuses it.
        """
        self._expect_ok(self.transact(f"WATCHDOG {watchdog_ms(timeout_s)}"))

    def read_watchdog(self) -> WatchdogState:
        """The watchdog timeout and whether it stopped the motor since the last SPEED."""
        reply = self.transact("WATCHDOG?")
        parts = reply.split()
        if len(parts) != 3 or parts[0] != "WATCHDOG" or parts[2] not in ("0", "1"):
            raise DeviceError(f"unexpected reply to WATCHDOG?: {reply!r}")
        try:
            return WatchdogState(int(parts[1]), parts[2] == "1")
        except ValueError:
            raise DeviceError(f"unexpected reply to WATCHDOG?: {reply!r}") from None

    def heartbeat(self) -> None:
        """Feed the watchdog (``HB``) when there is nothing else to say."""
        self._expect_ok(self.transact("HB"))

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
    when the speed changes by more than ``speed_tolerance_rad_s``. This is the ``serial``
    backend of :mod:`robochlam_nodes.rig.drive`.

    The link reconnects by itself, like the ADC reader: after a port failure every call first
    tries to reopen the port (no more often than the backoff, 50 ms doubling up to 1 s), then
    identifies the device and sets the watchdog again; until then calls raise
    :class:`MotorLinkError`. After a reconnect the next `command` sends the speed again (the
    controller's watchdog stopped the motor while the link was down). The encoder zero is kept:
    a controller that lost power meanwhile needs a new zero (`set_zero`).

    Args:
        controller: An open motor controller.
        yoke: The mechanism.
        zero_counts: Encoder counts at which the lever is at psi = 0 moving up (theta = 0);
            None takes the position at the first `connect` as the zero.
        speed_tolerance_rad_s: Smallest speed change worth a command [rad/s].
        counts_per_rev: Encoder counts per crank revolution.
        watchdog_s: Controller watchdog timeout [s] set by `connect` (0: off).
        clock: Host clock for the reconnect backoff [s].
    """

    #: The base angle follows the yoke's law (``rig.drive.drives_a_yoke``).
    YOKE = True

    def __init__(
        self,
        controller: MotorController,
        yoke: ScotchYokeLever,
        *,
        zero_counts: int | None = None,
        speed_tolerance_rad_s: float = 1e-3,
        counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
        watchdog_s: float = DEFAULT_WATCHDOG_MS / 1000.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        watchdog_ms(watchdog_s)  # validates
        self._controller = controller
        self._yoke = yoke
        self._zero = 0 if zero_counts is None else int(zero_counts)
        self._zero_at_connect = zero_counts is None
        self._tolerance = float(speed_tolerance_rad_s)
        self._counts_per_rev = int(counts_per_rev)
        self._speed: float | None = None
        self._watchdog_s = float(watchdog_s)
        self._clock = clock
        self._linked = True
        self._backoff_s = 0.05
        self._next_attempt_s = -math.inf
        self._watchdog_read_s = -math.inf  # when WATCHDOG? was last asked [clock s]
        #: A silence of the watchdog's timeout ended while the motor turned, not yet asked.
        self._silent = False
        #: Successful reconnects since construction.
        self.reconnects = 0
        #: The ``ID`` reply of the last `connect`.
        self.identity = ""

    @classmethod
    def from_settings(cls, settings: DriveSettings) -> MotorDrive:
        """Open the controller of a drive's settings (the ``serial`` backend of rig.drive).

        Raises:
            MotorLinkError: When the port cannot be opened.
            ValueError: For a mechanism or watchdog the settings cannot describe.
        """
        yoke = ScotchYokeLever(settings.crank_radius_m, settings.lever_length_m)
        controller = MotorController(settings.port, baudrate=settings.baudrate,
                                     timeout_s=settings.timeout_s,
                                     counts_per_rev=settings.counts_per_rev)
        return cls(controller, yoke, counts_per_rev=settings.counts_per_rev,
                   watchdog_s=settings.watchdog_s)

    @property
    def connected(self) -> bool:
        """False from a port failure until the reconnect succeeds."""
        return self._linked

    @property
    def mechanism_amplitude_rad(self) -> float:
        """The base-angle amplitude the yoke realises [rad]."""
        return float(self._yoke.amplitude_rad)

    @property
    def watchdog_s(self) -> float:
        """The watchdog timeout set on the controller [s] (0: off)."""
        return self._watchdog_s

    def connect(self) -> str:
        """Identify the controller (protocol version 2 or later) and set its watchdog.

        The first connect also takes the encoder zero when none was given.

        Returns:
            The ``ID`` reply (name and version).

        Raises:
            DeviceError: When the device does not answer, answers an older protocol
                (no watchdog), or refuses the watchdog.
        """
        ident = self._controller.identify()
        version = ident.rsplit(" ", 1)[-1]
        if not version.isdigit() or int(version) < PROTOCOL_VERSION:
            raise DeviceError(
                f"motor controller {self._controller.port} speaks protocol {version!r} "
                f"({ident!r}); version {PROTOCOL_VERSION} (with the watchdog) is required"
            )
        self._controller.set_watchdog(self._watchdog_s)
        self.identity = ident
        if self._zero_at_connect:
            self._zero = self._controller.read_angle().counts
            self._zero_at_connect = False
        return ident

    def _call(self, action: Callable[[], _T]) -> _T:
        if not self._linked:
            self._reconnect()
        self._note_silence()
        try:
            return action()
        except MotorLinkError:
            self._linked = False
            self._speed = None
            self._next_attempt_s = self._clock() + self._backoff_s
            raise

    def _reconnect(self) -> None:
        now = self._clock()
        if now < self._next_attempt_s:
            raise MotorLinkError(
                f"motor controller {self._controller.port} is disconnected; next reconnect "
                f"attempt in {self._next_attempt_s - now:.2f} s"
            )
        try:
            self._controller.reopen()
            self.connect()
        except DeviceError as error:
            self._next_attempt_s = now + self._backoff_s
            self._backoff_s = min(1.0, 2.0 * self._backoff_s)
            raise MotorLinkError(f"reconnecting: {error}") from None
        self._linked = True
        self._backoff_s = 0.05
        self._speed = None
        # The next speed asks the watchdog first: a controller that kept its power through a
        # link loss longer than the timeout has stopped the motor, and a SPEED would restart
        # it (one that rebooted, replugged, reports no trip and resumes).
        self._silent = self._watchdog_s > 0.0
        self.reconnects += 1

    def command(self, sample: ActuationSample) -> bool:
        """Bring the motor speed to the sample's; True when a command was sent.

        Raises:
            WatchdogTrippedError: A new speed after a silence of the watchdog's timeout, and
                the controller's watchdog had stopped the motor (nothing sent: it stays
                stopped; the drive takes its speed as 0).
            DeviceError: (and subclasses) when the controller fails or refuses.
        """
        speed = self.speed_for(sample)
        # A change within the tolerance is not worth a command, except the one to 0: the last
        # speeds of a ramp down differ by less than it, and the motor would keep the last one.
        if (self._speed is not None and abs(speed - self._speed) <= self._tolerance
                and (speed == 0.0) == (self._speed == 0.0)):
            return False
        self._note_silence()
        if speed != 0.0 and self._silent:
            # No frame for a whole watchdog timeout while the motor turned (the host stalled,
            # mid-ramp): the controller may have stopped it, and a new SPEED would restart it
            # (and clear the trip) before `read` asks. Ask first.
            self._check_watchdog()
        if speed == 0.0:
            self._call(self._controller.stop)
        else:
            self._call(lambda: self._controller.set_speed(speed))
        self._speed = speed
        return True

    @staticmethod
    def speed_for(sample: ActuationSample) -> float:
        """The crank speed for a sample [rad/s].

        The yoke fixes the amplitude, so the generator's amplitude ramps become speed ramps:
        while ramping up or stopping, the crank turns at omega times the ramp's fraction
        (effective / target amplitude); a stop thus sends decreasing SPEED values, then STOP.
        """
        if sample.state == ActuationState.IDLE:
            return 0.0
        omega = sample.angular_frequency_rad_s
        if sample.state in (ActuationState.RAMPING, ActuationState.STOPPING):
            if sample.amplitude_rad > 0.0:
                fraction = sample.effective_amplitude_rad / sample.amplitude_rad
                return omega * min(1.0, max(0.0, fraction))
        return omega

    def stop(self) -> None:
        """Stop the motor (speed 0; the generator's ramp-down precedes it)."""
        self._call(self._controller.stop)
        self._speed = 0.0

    def emergency_stop(self) -> None:
        """Speed 0 at once (``STOP``)."""
        self._speed = None
        self._call(self._controller.stop)
        self._speed = 0.0

    def heartbeat(self) -> bool:
        """Feed the watchdog unless a command went out within a third of its timeout.

        Returns:
            True when an ``HB`` was sent.
        """
        if self._watchdog_s <= 0.0:
            return False
        if self._controller.silence_s() < self._watchdog_s / 3.0:
            return False
        self._call(self._controller.heartbeat)
        return True

    def set_zero(self) -> int:
        """Take the current encoder position as theta = 0; returns its counts."""
        self._zero = self._call(self._controller.read_angle).counts
        return self._zero

    def read(self) -> LeverReading:
        """Read the encoder and convert it to the lever angle.

        While the motor should turn, the watchdog is asked too (``WATCHDOG?``, every
        ``WATCHDOG_POLL_S``): a host stalled longer than its timeout leaves the motor stopped
        by the controller, which a later ``HB`` or unchanged speed would not undo.

        Raises:
            WatchdogTrippedError: The controller's watchdog has stopped the motor (the drive
                takes its speed as 0: the next moving sample sends its speed again).
            DeviceError: (and subclasses) when the controller fails.
        """
        now = self._clock()
        self._note_silence()
        if (self._watchdog_s > 0.0 and self._speed not in (None, 0.0)
                and (self._silent or now - self._watchdog_read_s >= WATCHDOG_POLL_S)):
            self._check_watchdog()
        reading = self._call(self._controller.read_angle)
        theta = (reading.counts - self._zero) * 2.0 * math.pi / self._counts_per_rev
        return LeverReading(reading.t_us * 1e-6, theta, float(self._yoke.angle(theta)))

    def _note_silence(self) -> None:
        """Before a frame: note a silence of the watchdog's timeout while the motor turned.

        Whatever frame ends it (a heartbeat first, on a host that resumes), the next speed or
        read asks the watchdog before anything else (``_silent``): a frame resets the
        controller's silence but not its trip, which only a SPEED clears.
        """
        if (self._watchdog_s > 0.0 and self._speed not in (None, 0.0)
                and self._controller.silence_s() >= self._watchdog_s):
            self._silent = True

    def _check_watchdog(self) -> None:
        """Ask the controller's watchdog; WatchdogTrippedError (speed taken as 0) if it tripped."""
        self._watchdog_read_s = self._clock()
        tripped = self._call(self._controller.read_watchdog).tripped
        self._silent = False
        if tripped:
            self._speed = 0.0
            raise WatchdogTrippedError(
                f"the controller's watchdog ({self._watchdog_s:g} s) stopped the motor")

    def close(self) -> None:
        """Stop the motor if the link allows, then close the port (idempotent)."""
        try:
            if self._linked and self._controller.is_open:
                self._controller.stop()
        finally:
            self._controller.close()
