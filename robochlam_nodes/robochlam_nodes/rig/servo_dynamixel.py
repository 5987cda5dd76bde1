"""The tail's base angle driven by a position-controlled servo (Dynamixel X series, Protocol 2.0).

A servo needs no Scotch yoke: the actuation's base angle psi0(t) = a0 sin(omega t) is streamed
as Goal Position (116) at the publish rate and Present Position (132) is read back. Wiring,
control-table values and the rig file section are in docs/servo_dynamixel.md.

Angles: ``psi = direction * (counts - zero_position) * 2 pi / counts_per_rev`` [rad], i.e.
``counts = zero_position + direction * round(psi * counts_per_rev / (2 pi))``. The servo counts
up turning counter-clockwise as seen facing its horn. ``tail_base`` has z up and +y is +x turned
counter-clockwise seen from above, so ``direction = +1`` when the horn faces up (+z, servo below
the tail) and ``direction = -1`` when the horn faces down (servo above the tank, shaft into
the water, the usual mount). psi > 0 turns the tail towards tail_base +y.

Stop and safety: torque comes on at the first non-idle command (after Goal Position is set to
the present position, so enabling never jumps); :meth:`DynamixelDrive.stop`,
:meth:`~DynamixelDrive.emergency_stop` and :meth:`~DynamixelDrive.close` turn the torque off
(the tail is then free: the actuator's stop ramp has already brought it to rest at psi = 0).
If the host dies while streaming, the servo holds the last goal it received: it stops moving
but keeps its torque until power is cut or the next host turns it off. The X series has no
watchdog of its own that this drive could arm (the bus watchdog, item 98, is for velocity and
PWM control and does not release a position goal): :meth:`DynamixelDrive.heartbeat` only checks
the link.

As the ``"dynamixel"`` backend of ``rig.drive.DRIVES``, :meth:`DynamixelDrive.from_settings`
opens the port and :meth:`DynamixelDrive.connect` identifies and configures the servo.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import serial
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler
from dynamixel_sdk.port_handler import LATENCY_TIMER

from robochlam_nodes.checks import require_finite
from robochlam_nodes.rig.actuation import ActuationSample, ActuationState
from robochlam_nodes.rig.drive import DriveSettings
from robochlam_nodes.rig.errors import (
    ActuationLimitError,
    DeviceError,
    DeviceReplyError,
    DeviceTimeoutError,
)

PROTOCOL_VERSION = 2.0
# Baud rates both the X series (Baud Rate (8) values 0-6) and the SDK's PortHandler accept.
BAUD_RATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)
VELOCITY_UNIT_RPM = 0.229  # Profile Velocity (112) and Present Velocity (128) units [rev/min]
TICK_WRAP_S = 32.768  # Realtime Tick (120) counts ms modulo 32768

ADDR_MODEL_NUMBER = 0
ADDR_FIRMWARE_VERSION = 6
ADDR_OPERATING_MODE = 11
ADDR_MAX_POSITION_LIMIT = 48
ADDR_MIN_POSITION_LIMIT = 52
ADDR_TORQUE_ENABLE = 64
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_HARDWARE_ERROR_STATUS = 70
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_REALTIME_TICK = 120
ADDR_PRESENT_POSITION = 132
MODE_POSITION = 3
# Realtime Tick (120) .. Present Position (132): one READ gives time, motion and position.
_STATE_LENGTH = ADDR_PRESENT_POSITION + 4 - ADDR_REALTIME_TICK

MODEL_NAMES = {
    1000: "XH430-W350", 1010: "XH430-W210", 1020: "XM430-W350", 1030: "XM430-W210",
    1040: "XH430-V350", 1050: "XH430-V210", 1060: "XL430-W250", 1070: "XC430-W150",
    1080: "XC430-W240", 1090: "2XL430-W250", 1100: "XH540-W270", 1110: "XH540-W150",
    1120: "XM540-W270", 1130: "XM540-W150", 1190: "XL330-M077", 1200: "XL330-M288",
}
STATUS_ERRORS = {
    1: ("result-fail", "failed to process the instruction"),
    2: ("instruction", "undefined or malformed instruction"),
    3: ("crc", "CRC of the instruction did not match"),
    4: ("data-range", "value out of the item's range"),
    5: ("data-length", "data length does not match the item"),
    6: ("data-limit", "value beyond the configured limit"),
    7: ("access", "item not writable now (read-only, or EEPROM with the torque on)"),
}
HARDWARE_ERRORS = {
    0x01: "input voltage", 0x04: "overheating", 0x08: "motor encoder",
    0x10: "electrical shock", 0x20: "overload",
}
_ALERT = 0x80


@dataclass(frozen=True, slots=True)
class DynamixelConfig:
    """A Dynamixel X-series servo turning the tail base (position control, Protocol 2.0).

    Attributes:
        port: Serial port of the USB adapter (``/dev/ttyUSB0``, a ``/dev/serial/by-id`` path).
        baudrate: Line speed [baud], one of :data:`BAUD_RATES`; the servo ships at 57600.
        servo_id: The servo's ID on the bus, 0..252 (ships as 1).
        zero_position: Present Position at psi = 0 [counts] (2048: the horn's middle mark).
        counts_per_rev: Position counts per shaft turn (4096 on the X series).
        direction: +1 when psi > 0 turns the shaft counter-clockwise seen facing the horn, -1
            for the opposite (see the module docstring for tail_base +y).
        min_angle_rad: Smallest base angle the servo may reach [rad], < 0; written to the
            servo's Min/Max Position Limit, so the servo itself refuses beyond it.
        max_angle_rad: Largest base angle [rad], > 0.
        profile_velocity_rad_s: Largest shaft speed the servo's profile allows [rad/s];
            0 leaves it to the servo's Velocity Limit (44). Must exceed the peak base rate
            a0 omega of every actuation, or the servo would flatten the sine (refused).
        retries: Extra attempts of a transaction after a timeout or a corrupted reply, >= 0.
        timeout_margin_ms: Added to the SDK's reply timeout [ms], >= 0. The SDK waits
            2 x 16 ms (the USB adapter's default latency timer) + 2 ms + the line time of the
            reply; a busy host or a USB hub may need more.
    """

    port: str
    baudrate: int = 57600
    servo_id: int = 1
    zero_position: int = 2048
    counts_per_rev: int = 4096
    direction: int = 1
    min_angle_rad: float = -math.pi / 2
    max_angle_rad: float = math.pi / 2
    profile_velocity_rad_s: float = 4.0
    retries: int = 1
    timeout_margin_ms: float = 0.0

    def __post_init__(self) -> None:
        if not self.port:
            raise ValueError("port must name the servo's serial port, got an empty string")
        if self.baudrate not in BAUD_RATES:
            raise ValueError(f"baudrate must be one of {BAUD_RATES}, got {self.baudrate}")
        if not 0 <= self.servo_id <= 252:
            raise ValueError(f"servo_id must be in [0, 252], got {self.servo_id}")
        if self.counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be > 0, got {self.counts_per_rev}")
        if not 0 <= self.zero_position < self.counts_per_rev:
            raise ValueError(
                f"zero_position must be in [0, {self.counts_per_rev - 1}] counts, "
                f"got {self.zero_position}")
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {self.direction}")
        low = require_finite("min_angle_rad", self.min_angle_rad, "rad")
        high = require_finite("max_angle_rad", self.max_angle_rad, "rad")
        if not low < 0.0 < high:
            raise ValueError(
                f"the angle limits must enclose 0: min_angle_rad {low} < 0 < max_angle_rad {high}")
        lo_counts, hi_counts = sorted((self.angle_to_counts(low), self.angle_to_counts(high)))
        if lo_counts < 0 or hi_counts > self.counts_per_rev - 1:
            raise ValueError(
                f"angle limits [{low}, {high}] rad reach counts [{lo_counts}, {hi_counts}] with "
                f"zero_position {self.zero_position}: outside the servo's range "
                f"[0, {self.counts_per_rev - 1}]")
        speed = require_finite("profile_velocity_rad_s", self.profile_velocity_rad_s, "rad/s")
        if speed < 0.0 or self.profile_velocity_raw > 32767:
            raise ValueError(
                f"profile_velocity_rad_s must be in [0, "
                f"{32767 * VELOCITY_UNIT_RPM * 2 * math.pi / 60:.1f}] rad/s, got {speed}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        margin = require_finite("timeout_margin_ms", self.timeout_margin_ms, "ms")
        if margin < 0.0:
            raise ValueError(f"timeout_margin_ms must be >= 0 ms, got {margin}")

    def angle_to_counts(self, angle_rad: float) -> int:
        """Goal Position [counts] for the base angle ``angle_rad`` [rad]."""
        step = 2.0 * math.pi / self.counts_per_rev
        return self.zero_position + self.direction * round(angle_rad / step)

    def counts_to_angle(self, counts: int) -> float:
        """Base angle [rad] at Present Position ``counts``."""
        return self.direction * (counts - self.zero_position) * 2.0 * math.pi / self.counts_per_rev

    @property
    def position_limits_counts(self) -> tuple[int, int]:
        """(Min Position Limit, Max Position Limit) [counts] for the angle limits."""
        a, b = self.angle_to_counts(self.min_angle_rad), self.angle_to_counts(self.max_angle_rad)
        return (min(a, b), max(a, b))

    @property
    def profile_velocity_raw(self) -> int:
        """Profile Velocity (112) in the servo's unit (0.229 rev/min)."""
        return round(self.profile_velocity_rad_s * 60.0 / (2.0 * math.pi) / VELOCITY_UNIT_RPM)


@dataclass(frozen=True, slots=True)
class ServoReading:
    """The servo's state at one read (the fields of motor_serial.LeverReading, and more).

    Attributes:
        t_device_s: Servo clock [s] (Realtime Tick, unwrapped).
        crank_angle_rad: Equal to ``base_angle_rad`` (a servo has no crank).
        base_angle_rad: Tail base angle psi0 from Present Position [rad], tail_base about z.
        base_rate_rad_s: d psi0 / dt from Present Velocity [rad/s].
        present_counts: Present Position [counts].
        moving: The servo's Moving flag (|goal - present| > Moving Threshold).
    """

    t_device_s: float
    crank_angle_rad: float
    base_angle_rad: float
    base_rate_rad_s: float
    present_counts: int
    moving: bool


class _PortHandler(PortHandler):  # type: ignore[misc]
    """The SDK's port handler with ``margin_ms`` added to every reply timeout."""

    def __init__(self, port_name: str, margin_ms: float) -> None:
        super().__init__(port_name)
        self.margin_ms = margin_ms

    def setPacketTimeout(self, packet_length: int) -> None:
        super().setPacketTimeout(packet_length)
        self.packet_timeout += self.margin_ms


class DynamixelDrive:
    """Streams actuation samples to a position-controlled servo and reads the base angle back.

    The constructor opens the port, pings the servo and, with the torque off, brings Operating
    Mode (position control), Min/Max Position Limit and Profile Velocity to the configuration
    (EEPROM items only when they differ). The torque stays off until the first moving sample.

    Args:
        config: The servo's configuration.
        clock: Host clock [s] used to unwrap the servo's 32.768 s tick (``time.monotonic``).
        link_check_s: :meth:`heartbeat` pings the servo when no transaction happened for
            this long [s] (0: never).
        connect: Ping and configure the servo now (False: only open the port, and leave
            it to :meth:`connect`, as ``rig.drive.open_drive`` does).

    Raises:
        DeviceError: The port cannot be opened, or the servo does not answer or refuses the
            configuration (DeviceTimeoutError / DeviceReplyError).
    """

    def __init__(
        self,
        config: DynamixelConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        link_check_s: float = 0.5,
        connect: bool = True,
    ) -> None:
        self.config = config
        self._clock = clock
        self._link_check_s = link_check_s
        self._last_transaction_s = -math.inf
        self._lock = threading.Lock()  # one SDK transaction at a time
        self._motion = threading.RLock()  # a command and a stop never interleave
        self._armed = True  # False from an emergency stop until an idle sample
        self._packet = PacketHandler(PROTOCOL_VERSION)
        self._port = _PortHandler(config.port, config.timeout_margin_ms)
        self._open = False
        self._torque_on = False
        self._goal: int | None = None
        self._tick: tuple[float, float] | None = None  # (device s unwrapped, host s)
        try:
            opened = self._port.setBaudRate(config.baudrate)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open the servo port {config.port}: {exc}") from None
        if not opened:
            raise DeviceError(f"cannot open the servo port {config.port} at {config.baudrate} baud")
        self._open = True
        if connect:
            try:
                self._ping()
                self._configure()
            except DeviceError:
                self._port.closePort()
                self._open = False
                raise

    @staticmethod
    def config_from_settings(settings: DriveSettings) -> DynamixelConfig:
        """The servo configuration of a drive's settings (``motor_id`` is the servo ID).

        ``timeout_s`` is the least reply timeout: the margin added to the SDK's own (2 x the
        adapter's 16 ms latency timer + 2 ms + line time) brings it to ``timeout_s``.
        ``watchdog_s`` becomes the link-check period of :meth:`heartbeat` (the servo has no
        watchdog).

        Raises:
            ValueError: Naming the setting the servo cannot use and why.
        """
        return DynamixelConfig(
            port=settings.port,
            baudrate=settings.baudrate,
            servo_id=settings.motor_id,
            zero_position=settings.zero_position,
            counts_per_rev=settings.counts_per_rev,
            direction=settings.direction,
            min_angle_rad=settings.min_angle_rad,
            max_angle_rad=settings.max_angle_rad,
            profile_velocity_rad_s=settings.profile_velocity_rad_s,
            timeout_margin_ms=max(0.0, 1000.0 * settings.timeout_s - (2 * LATENCY_TIMER + 2)),
        )

    @classmethod
    def check_settings(cls, settings: DriveSettings) -> None:
        """Raise ValueError for settings the servo cannot use (nothing is opened)."""
        cls.config_from_settings(settings)

    @classmethod
    def from_settings(cls, settings: DriveSettings) -> DynamixelDrive:
        """Open the port of a drive's settings (the ``dynamixel`` backend of rig.drive).

        The servo is not contacted before :meth:`connect`.

        Raises:
            ValueError: For settings the servo cannot use.
            DeviceError: When the port cannot be opened.
        """
        return cls(cls.config_from_settings(settings), link_check_s=settings.watchdog_s,
                   connect=False)

    def __enter__(self) -> DynamixelDrive:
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
        """True until :meth:`close`."""
        return self._open

    @property
    def torque_on(self) -> bool:
        """True while the drive has the servo's torque on."""
        return self._torque_on

    # -- the drive interface ---------------------------------------------------------------------
    def connect(self) -> str:
        """Ping and configure the servo with the torque off; returns :meth:`identify`.

        Safe to call again (a reconfigure: EEPROM items are written only when they differ).
        There is no watchdog to arm: if the host dies the servo holds its last goal.

        Raises:
            DeviceError: (and subclasses) when the servo does not answer or refuses.
        """
        with self._motion:
            self._ping()
            self._configure()
            return self.identify()

    def identify(self) -> str:
        """Model, model number, firmware version and ID, e.g. ``XM430-W350 (model 1020) ...``."""
        model = self._ping()
        firmware = self._read(ADDR_FIRMWARE_VERSION, 1, "Firmware Version")[0]
        name = MODEL_NAMES.get(model, "Dynamixel")
        return (f"{name} (model {model}), firmware {firmware}, id {self.config.servo_id}, "
                f"protocol 2.0 at {self.config.baudrate} baud")

    def command(self, sample: ActuationSample) -> bool:
        """Send the sample's base angle as Goal Position; True when a goal was written.

        Idle samples before the first motion write nothing (torque stays off); the first moving
        sample turns the torque on. A goal equal to the last one is not sent again. After
        :meth:`emergency_stop`, moving samples are ignored (False) until an idle sample shows
        that the actuation has stopped too: samples already on their way cannot turn the torque
        back on.

        Raises:
            ActuationLimitError: The angle is outside [min_angle_rad, max_angle_rad], or the
                base rate exceeds profile_velocity_rad_s (the servo could not follow).
            ValueError: A non-finite angle.
            DeviceError: (and subclasses) when the servo fails or refuses.
        """
        angle = require_finite("base_angle_rad", sample.base_angle_rad, "rad")
        with self._motion:
            if sample.state == ActuationState.IDLE:
                self._armed = True
                if not self._torque_on:
                    return False
            elif not self._armed:
                return False
            return self._command_angle(angle, sample.base_rate_rad_s)

    def _command_angle(self, angle: float, rate: float) -> bool:
        cfg = self.config
        if not cfg.min_angle_rad <= angle <= cfg.max_angle_rad:
            raise ActuationLimitError(
                f"base angle {angle:.6g} rad is outside the servo's limits "
                f"[{cfg.min_angle_rad:.6g}, {cfg.max_angle_rad:.6g}] rad")
        speed = cfg.profile_velocity_rad_s
        if speed > 0.0 and abs(rate) > speed:
            raise ActuationLimitError(
                f"base rate {abs(rate):.6g} rad/s exceeds the servo's "
                f"profile velocity {speed:.6g} rad/s (profile_velocity_rad_s)")
        counts = cfg.angle_to_counts(angle)
        if not self._torque_on:
            self._enable_torque()
        if counts == self._goal:
            return False
        self._write(ADDR_GOAL_POSITION, 4, counts, "Goal Position")
        self._goal = counts
        return True

    def read(self) -> ServoReading:
        """Read Realtime Tick .. Present Position in one transaction.

        Raises:
            DeviceError: (and subclasses) when the servo fails; DeviceReplyError with reason
                ``hardware-alert`` when it reports a hardware error.
        """
        data = self._read(ADDR_REALTIME_TICK, _STATE_LENGTH, "Present Position")
        tick_ms = int.from_bytes(data[0:2], "little")
        moving = bool(data[2])
        velocity = int.from_bytes(data[8:12], "little", signed=True)
        counts = int.from_bytes(data[12:16], "little", signed=True)
        angle = self.config.counts_to_angle(counts)
        rate = self.config.direction * velocity * VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0
        return ServoReading(self._unwrap_tick(tick_ms * 1e-3), angle, angle, rate, counts, moving)

    def stop(self) -> None:
        """Turn the torque off (the tail is free; the stop ramp has brought it to psi = 0)."""
        with self._motion:
            self._torque_off()

    def emergency_stop(self) -> None:
        """Turn the torque off at once and ignore moving samples until an idle one.

        Waits at most for a command in progress (one transaction); retried on a timeout or a
        corrupted reply; raises only when the servo never confirms.
        """
        self._armed = False
        with self._motion:
            self._armed = False
            self._torque_off()

    def heartbeat(self) -> bool:
        """Check the link: PING when no transaction happened for ``link_check_s``.

        The servo has no watchdog to feed; this only finds a lost servo while the actuator
        is quiet.

        Returns:
            True when a PING was sent.

        Raises:
            DeviceTimeoutError: When the servo no longer answers.
        """
        if self._link_check_s <= 0.0:
            return False
        if self._clock() - self._last_transaction_s < self._link_check_s:
            return False
        self._ping()
        return True

    def close(self) -> None:
        """Turn the torque off, then close the port (idempotent; the port closes either way).

        Raises:
            DeviceError: When the torque-off was not confirmed (the port is closed all the same).
        """
        if not self._open:
            return
        try:
            self._torque_off()
        finally:
            with self._lock:
                self._port.closePort()
                self._open = False

    # -- internals ---------------------------------------------------------------------------
    def _configure(self) -> None:
        cfg = self.config
        self._status_for_every_instruction()
        self._torque_off()
        low, high = cfg.position_limits_counts
        for address, value, name in (
            (ADDR_OPERATING_MODE, MODE_POSITION, "Operating Mode"),
            (ADDR_MIN_POSITION_LIMIT, low, "Min Position Limit"),
            (ADDR_MAX_POSITION_LIMIT, high, "Max Position Limit"),
        ):
            size = 1 if address == ADDR_OPERATING_MODE else 4
            current = int.from_bytes(self._read(address, size, name), "little", signed=True)
            if current != value:
                self._write(address, size, value, name)
        self._write(ADDR_PROFILE_VELOCITY, 4, cfg.profile_velocity_raw, "Profile Velocity")

    def _status_for_every_instruction(self) -> None:
        """Status Return Level (68) 2: the drive confirms every write by its status packet.

        At level 1 the servo answers only PING and READ, so the level is written without
        waiting for a status and read back.
        """
        level = self._read(ADDR_STATUS_RETURN_LEVEL, 1, "Status Return Level")[0]
        if level >= 2:
            return
        with self._lock:
            self._packet.write1ByteTxOnly(self._port, self.config.servo_id,
                                          ADDR_STATUS_RETURN_LEVEL, 2)
            self._port.is_using = False
        if self._read(ADDR_STATUS_RETURN_LEVEL, 1, "Status Return Level")[0] != 2:
            raise DeviceError(
                f"servo {self.config.servo_id} keeps Status Return Level {level}: the drive "
                "needs 2 (a status packet for every instruction)")

    def _enable_torque(self) -> None:
        present = int.from_bytes(
            self._read(ADDR_PRESENT_POSITION, 4, "Present Position"), "little", signed=True)
        low, high = self.config.position_limits_counts
        if not low <= present <= high:
            raise ActuationLimitError(
                f"the servo stands at {self.config.counts_to_angle(present):.4g} rad, outside "
                f"its limits [{self.config.min_angle_rad:.4g}, {self.config.max_angle_rad:.4g}] "
                "rad: turn it back by hand (torque is off) before starting")
        self._write(ADDR_GOAL_POSITION, 4, present, "Goal Position")
        self._write(ADDR_TORQUE_ENABLE, 1, 1, "Torque Enable")
        if not self._read(ADDR_TORQUE_ENABLE, 1, "Torque Enable")[0]:
            raise DeviceError(f"servo {self.config.servo_id} did not turn its torque on")
        self._goal = present
        self._torque_on = True

    def _torque_off(self) -> None:
        self._torque_on = False
        self._goal = None
        self._write(ADDR_TORQUE_ENABLE, 1, 0, "Torque Enable", allow_alert=True)

    def _ping(self) -> int:
        model, _ = self._transact("PING", lambda: self._packet.ping(self._port,
                                                                    self.config.servo_id))
        return int(model)

    def _read(self, address: int, length: int, name: str) -> bytes:
        def call() -> tuple[Any, int, int]:
            data, result, error = self._packet.readTxRx(
                self._port, self.config.servo_id, address, length)
            if result == COMM_SUCCESS and len(data) != length:
                # The late status of an earlier, timed-out transaction: retried like corruption.
                return data, COMM_RX_CORRUPT, error
            return data, result, error

        data, _ = self._transact(f"READ {name}", call)
        if len(data) != length:
            raise DeviceError(
                f"servo {self.config.servo_id} sent {len(data)} bytes of {name}, expected {length}")
        return bytes(data)

    def _write(self, address: int, size: int, value: int, name: str, *,
               allow_alert: bool = False) -> None:
        data = list((value & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))
        self._transact(f"WRITE {name} = {value}", lambda: (None, *self._packet.writeTxRx(
            self._port, self.config.servo_id, address, size, data)), allow_alert=allow_alert)

    def _transact(self, what: str, call: Callable[[], tuple[Any, int, int]], *,
                  allow_alert: bool = False) -> tuple[Any, int]:
        """Run one SDK transaction (retried on timeout or corruption) and check its status."""
        cfg = self.config
        for attempt in range(cfg.retries + 1):
            with self._lock:
                if not self._open:
                    raise DeviceError(f"servo port {cfg.port} is closed")
                try:
                    self._port.clearPort()  # a late reply to a timed-out transaction
                    value, result, error = call()
                except (serial.SerialException, OSError) as exc:
                    raise DeviceError(f"servo port {cfg.port}: {exc}") from None
                finally:
                    self._port.is_using = False  # the SDK leaves it set after a failed write
                    self._last_transaction_s = self._clock()
            if result == COMM_SUCCESS:
                break
            retry = result in (COMM_RX_TIMEOUT, COMM_RX_CORRUPT) and attempt < cfg.retries
            if retry:
                continue
            if result == COMM_RX_TIMEOUT:
                raise DeviceTimeoutError(
                    f"servo {cfg.servo_id} on {cfg.port} did not answer {what} within the SDK's "
                    f"reply timeout ({2 * LATENCY_TIMER + 2 + cfg.timeout_margin_ms:g} ms + line "
                    f"time), {attempt + 1} attempt(s)")
            raise DeviceError(
                f"servo {cfg.servo_id} on {cfg.port}, {what}: "
                f"{self._packet.getTxRxResult(result)} ({attempt + 1} attempt(s))")
        code = error & ~_ALERT
        if code:
            reason, text = STATUS_ERRORS.get(code, (f"error-{code}", "unknown status error"))
            raise DeviceReplyError(f"servo {cfg.servo_id} refused {what}: {text}", reason)
        if error & _ALERT and not allow_alert:
            raise DeviceReplyError(
                f"servo {cfg.servo_id} reports a hardware error ({self._hardware_error_text()}) "
                f"at {what}; its torque is off until it is rebooted or power-cycled",
                "hardware-alert")
        return value, error

    def _hardware_error_text(self) -> str:
        try:
            data, _ = self._transact("READ Hardware Error Status", lambda: self._packet.readTxRx(
                self._port, self.config.servo_id, ADDR_HARDWARE_ERROR_STATUS, 1),
                allow_alert=True)
        except DeviceError as exc:
            return f"Hardware Error Status unreadable: {exc}"
        bits = data[0] if data else 0
        names = [name for bit, name in HARDWARE_ERRORS.items() if bits & bit]
        return ", ".join(names) or f"status 0x{bits:02X}"

    def _unwrap_tick(self, tick_s: float) -> float:
        """The servo's tick [s] made monotonic: the wrap count nearest the host's elapsed time."""
        now = self._clock()
        if self._tick is None:
            self._tick = (tick_s, now)
            return tick_s
        last_device, last_host = self._tick
        expected = last_device + (now - last_host)
        wraps = round((expected - tick_s) / TICK_WRAP_S)
        device = tick_s + wraps * TICK_WRAP_S
        self._tick = (device, now)
        return device
