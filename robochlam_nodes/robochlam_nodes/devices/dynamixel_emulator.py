"""An X-series servo (Protocol 2.0) played by a thread on a pseudo-terminal, for tests and demos.

The emulator answers the real ``dynamixel_sdk`` (its ``PortHandler`` opens
:attr:`FakeDynamixel.port` like a U2D2's ``/dev/ttyUSB0``) byte for byte as a servo does:

* Packets: header ``FF FF FD 00``, ID, a 16-bit little-endian length (instruction, parameters
  and CRC), the instruction, parameters, CRC-16 (polynomial 0x8005, MSB first, initial 0,
  no reflection, over everything from the header on) low byte first. ``FF FF FD`` inside a
  packet is sent as ``FF FF FD FD`` (byte stuffing) and the length counts the stuffed bytes.
* Status packets: instruction 0x55, an error byte (bit 7: hardware alert, bits 0-6: 1 result
  fail, 2 instruction, 3 CRC, 4 data range, 5 data length, 6 data limit, 7 access), then the
  parameters.
* Instructions: PING (model number, firmware version), READ, WRITE, SYNC_READ, SYNC_WRITE,
  REBOOT; BROADCAST_ID 0xFE is answered only by PING and SYNC_READ; Status Return Level (68)
  0/1/2 as on the servo (0: PING only, 1: PING and reads, 2: everything). A reply waits the
  Return Delay Time (9; 2 us per unit).
* The control table of an XM430-W350 (model 1020) up to Present Temperature (146); EEPROM items
  are writable only with the torque off (access error otherwise), read-only items refuse
  writes (access error), out-of-range values get a data range error, and in position control
  mode (Operating Mode 3) a Goal Position outside [Min Position Limit (52), Max Position Limit
  (48)] gets a data limit error and is not taken. A write is all or nothing.
* Motion: with the torque on in position mode the position follows the goal with a first-order
  lag of time constant ``lag_s`` and at most the velocity set by Profile Velocity (112) (or
  Velocity Limit (44) when it is 0), on the injectable ``clock``; with the torque off it stays
  where it is and a goal is stored but not followed. Present Velocity (128), Moving (122) (|goal -
  present| > Moving Threshold (24)) and Realtime Tick (120; ms, wraps at 32768) follow.
* Faults: :meth:`FakeDynamixel.inject_hardware_error` (Hardware Error Status (70); the bits named
  by Shutdown (63) turn the torque off and keep it off until REBOOT; every status packet then
  carries the alert bit), ``silent`` (no replies), ``corrupt_crc`` (replies with a wrong CRC)
  and ``truncate`` (replies cut in half).

Run it as a process (a servo for a graph or a demo)::

    python -m robochlam_nodes.devices.dynamixel_emulator --link /tmp/servo [--id 1] \
        [--position 2048]

prints ``ready <link> -> <pty>`` once it answers, then a line per item a write changed
(``write <host monotonic s> <value> <item name>``, in order), on SIGUSR1 the whole control
table (``state <host monotonic s> <JSON object: item name -> value>``), and ends on SIGINT or
SIGTERM (``stopped``). CLOCK_MONOTONIC is shared by the processes of one machine, so a test
can time the servo's writes against its own calls.

What it leaves out: indirect addresses, the bus watchdog, homing offset applied to the position,
velocity/current/PWM control dynamics, and the line's transmission time (a pty is instant).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from robochlam_nodes.devices.pty import PtyDevice

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 252
INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REBOOT = 0x08
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83

ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07
ERR_ALERT = 0x80

# Hardware Error Status (70) bits.
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20

MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
VELOCITY_UNIT_RPM = 0.229  # Profile Velocity, Velocity Limit and Present Velocity [rev/min]
TICK_WRAP_MS = 32768
XM430_W350 = 1020

_CRC_POLY = 0x8005


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """The Protocol 2.0 CRC-16 of ``data``: polynomial 0x8005, MSB first, initial ``crc``."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC_POLY) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Byte stuffing of a packet body (instruction, parameters): ``FF FF FD`` -> ``FF FF FD FD``."""
    out = bytearray()
    for i, byte in enumerate(body):
        out.append(byte)
        if byte == 0xFD and i >= 2 and body[i - 1] == 0xFF and body[i - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Undo :func:`stuff`: every ``FF FF FD FD`` becomes ``FF FF FD``."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if (body[i] == 0xFD and len(out) >= 3 and out[-2] == 0xFF and out[-3] == 0xFF
                and i + 1 < len(body) and body[i + 1] == 0xFD):
            i += 1
        i += 1
    return bytes(out)


def build_packet(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet: header, ID, length, stuffed instruction and parameters, CRC."""
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2
    head = HEADER + bytes([packet_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def build_status(packet_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55) with ``error`` and ``params``."""
    return build_packet(packet_id, INST_STATUS, bytes([error]) + params)


@dataclass(frozen=True, slots=True)
class Packet:
    """One received packet, unstuffed.

    Attributes:
        packet_id: The ID byte (0xFE: broadcast).
        instruction: The instruction byte.
        params: The parameters (after unstuffing).
        crc_ok: False when the CRC did not match (the parameters are then unreliable).
    """

    packet_id: int
    instruction: int
    params: bytes
    crc_ok: bool


class PacketReader:
    """Splits a byte stream into Protocol 2.0 packets (header search, length, CRC check)."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        """Append ``data``; return the packets it completes (noise before a header is skipped)."""
        self._buffer += data
        packets: list[Packet] = []
        while True:
            start = self._buffer.find(HEADER)
            if start < 0:
                # keep a possible partial header at the end
                del self._buffer[: max(0, len(self._buffer) - 3)]
                return packets
            del self._buffer[:start]
            if len(self._buffer) < 7:
                return packets
            length = self._buffer[5] | (self._buffer[6] << 8)
            if length < 3:
                del self._buffer[:4]
                continue
            total = 7 + length
            if len(self._buffer) < total:
                return packets
            raw = bytes(self._buffer[:total])
            del self._buffer[:total]
            crc = raw[-2] | (raw[-1] << 8)
            body = unstuff(raw[7:-2])
            packets.append(Packet(raw[4], body[0], body[1:], crc16(raw[:-2]) == crc))


@dataclass(frozen=True, slots=True)
class Item:
    """One control-table item.

    Attributes:
        address: Start address.
        size: Bytes (1, 2 or 4), little endian.
        name: The item's name in the servo's manual.
        writable: False for read-only items.
        eeprom: True for EEPROM items (writable only with the torque off).
        initial: Value at power-up.
        low: Smallest accepted value.
        high: Largest accepted value.
        signed: Two's complement.
        choices: When not empty, the only accepted values.
    """

    address: int
    size: int
    name: str
    writable: bool
    eeprom: bool
    initial: int
    low: int = 0
    high: int = 0
    signed: bool = False
    choices: tuple[int, ...] = ()

    def accepts(self, value: int) -> bool:
        """True when ``value`` is in the item's range."""
        if self.choices:
            return value in self.choices
        return self.low <= value <= self.high


def _ro(address: int, size: int, name: str, initial: int = 0, *, eeprom: bool = False,
        signed: bool = False) -> Item:
    return Item(address, size, name, False, eeprom, initial, signed=signed)


def _rw(address: int, size: int, name: str, initial: int, low: int, high: int, *,
        eeprom: bool = False, signed: bool = False, choices: tuple[int, ...] = ()) -> Item:
    return Item(address, size, name, True, eeprom, initial, low, high, signed, choices)


def x_series_table(model_number: int = XM430_W350, firmware_version: int = 48) -> tuple[Item, ...]:
    """The XM430-W350 control table (addresses, sizes, access, defaults and ranges)."""
    return (
        _ro(0, 2, "Model Number", model_number, eeprom=True),
        _ro(2, 4, "Model Information", 0, eeprom=True),
        _ro(6, 1, "Firmware Version", firmware_version, eeprom=True),
        _rw(7, 1, "ID", 1, 0, MAX_ID, eeprom=True),
        _rw(8, 1, "Baud Rate", 1, 0, 7, eeprom=True),
        _rw(9, 1, "Return Delay Time", 250, 0, 254, eeprom=True),
        _rw(10, 1, "Drive Mode", 0, 0, 13, eeprom=True),
        _rw(11, 1, "Operating Mode", MODE_POSITION, 0, 16, eeprom=True,
            choices=(0, 1, 3, 4, 5, 16)),
        _rw(12, 1, "Secondary(Shadow) ID", 255, 0, 255, eeprom=True),
        _rw(13, 1, "Protocol Type", 2, 1, 2, eeprom=True),
        _rw(20, 4, "Homing Offset", 0, -1044479, 1044479, eeprom=True, signed=True),
        _rw(24, 4, "Moving Threshold", 10, 0, 1023, eeprom=True),
        _rw(31, 1, "Temperature Limit", 80, 0, 100, eeprom=True),
        _rw(32, 2, "Max Voltage Limit", 160, 95, 160, eeprom=True),
        _rw(34, 2, "Min Voltage Limit", 95, 95, 160, eeprom=True),
        _rw(36, 2, "PWM Limit", 885, 0, 885, eeprom=True),
        _rw(38, 2, "Current Limit", 1193, 0, 1193, eeprom=True),
        _rw(44, 4, "Velocity Limit", 200, 0, 1023, eeprom=True),
        _rw(48, 4, "Max Position Limit", 4095, 0, 4095, eeprom=True),
        _rw(52, 4, "Min Position Limit", 0, 0, 4095, eeprom=True),
        _rw(63, 1, "Shutdown", 52, 0, 255, eeprom=True),
        _rw(64, 1, "Torque Enable", 0, 0, 1),
        _rw(65, 1, "LED", 0, 0, 1),
        _rw(68, 1, "Status Return Level", 2, 0, 2),
        _ro(69, 1, "Registered Instruction"),
        _ro(70, 1, "Hardware Error Status"),
        _rw(76, 2, "Velocity I Gain", 1920, 0, 16383),
        _rw(78, 2, "Velocity P Gain", 100, 0, 16383),
        _rw(80, 2, "Position D Gain", 0, 0, 16383),
        _rw(82, 2, "Position I Gain", 0, 0, 16383),
        _rw(84, 2, "Position P Gain", 800, 0, 16383),
        _rw(88, 2, "Feedforward 2nd Gain", 0, 0, 16383),
        _rw(90, 2, "Feedforward 1st Gain", 0, 0, 16383),
        _rw(100, 2, "Goal PWM", 885, -885, 885, signed=True),
        _rw(102, 2, "Goal Current", 0, -1193, 1193, signed=True),
        _rw(104, 4, "Goal Velocity", 0, -200, 200, signed=True),
        _rw(108, 4, "Profile Acceleration", 0, 0, 32767),
        _rw(112, 4, "Profile Velocity", 0, 0, 32767),
        _rw(116, 4, "Goal Position", 2048, -1048575, 1048575, signed=True),
        _ro(120, 2, "Realtime Tick"),
        _ro(122, 1, "Moving"),
        _ro(123, 1, "Moving Status"),
        _ro(124, 2, "Present PWM", signed=True),
        _ro(126, 2, "Present Current", signed=True),
        _ro(128, 4, "Present Velocity", signed=True),
        _ro(132, 4, "Present Position", 2048, signed=True),
        _ro(136, 4, "Velocity Trajectory", signed=True),
        _ro(140, 4, "Position Trajectory", signed=True),
        _ro(144, 2, "Present Input Voltage", 120),
        _ro(146, 1, "Present Temperature", 30),
    )


class FakeDynamixel(PtyDevice):
    """One Protocol 2.0 X-series servo on a pseudo-terminal (open :attr:`port` with the SDK).

    Args:
        servo_id: The ID (1 by default, as shipped).
        model_number: Model Number (0); 1020 is an XM430-W350.
        firmware_version: Firmware Version (6).
        initial_position: Present Position at power-up [counts]; Goal Position starts there.
        lag_s: Time constant of the position's first-order lag behind the goal [s], >= 0.
        clock: The servo's clock [s] (``time.monotonic`` by default; tests pass a manual one).
        link_path: A stable symlink to the pty (like ``/dev/serial/by-id/...``), removed by
            :meth:`stop`; :attr:`port` is then the symlink.

    Attributes:
        writes: Every item a write changed or set, as ``(host monotonic time [s], item name,
            value)`` in order (the test's view of what the bus did, and when).
    """

    def __init__(
        self,
        *,
        servo_id: int = 1,
        model_number: int = XM430_W350,
        firmware_version: int = 48,
        initial_position: int = 2048,
        lag_s: float = 0.01,
        clock: Callable[[], float] = time.monotonic,
        link_path: str | Path | None = None,
    ) -> None:
        super().__init__(link_path, name="fake-dynamixel")
        if not 0 <= servo_id <= MAX_ID:
            raise ValueError(f"servo_id must be in [0, {MAX_ID}], got {servo_id}")
        if not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise ValueError(f"lag_s must be >= 0 s, got {lag_s}")
        self._items = x_series_table(model_number, firmware_version)
        self._by_name = {item.name: item for item in self._items}
        self._by_address = {item.address: item for item in self._items}
        self._size = max(item.address + item.size for item in self._items)
        self._table = bytearray(self._size)
        self._lag = float(lag_s)
        self._clock = clock
        self._lock = threading.Lock()
        self._initial_position = int(initial_position)
        self._position = float(initial_position)
        self._velocity = 0.0
        self._t_last = clock()
        self._power_up(servo_id)
        self.writes: list[tuple[float, str, int]] = []
        self._reader = PacketReader()
        self.silent = False
        self.corrupt_crc = False
        self.truncate = False
        self.instructions: list[Packet] = []
        self.connect()

    # -- inspection and faults (the test's side of the bus) -------------------------------------
    def item(self, name: str) -> int:
        """The value of the control-table item ``name`` now (motion brought up to the clock)."""
        with self._lock:
            self._advance()
            return self._get(self._item(name))

    def set_item(self, name: str, value: int) -> None:
        """Set an item directly, as if configured beforehand (no range or access checks)."""
        with self._lock:
            self._advance()
            item = self._item(name)
            self._put(item, value)
            if item.name == "Present Position":
                self._position = float(value)

    @property
    def position_counts(self) -> float:
        """The shaft position now [counts] (not rounded)."""
        with self._lock:
            self._advance()
            return self._position

    def inject_hardware_error(self, bits: int) -> None:
        """Raise Hardware Error Status bits; those named by Shutdown (63) turn the torque off."""
        with self._lock:
            self._advance()
            status = self._get(self._item("Hardware Error Status")) | (bits & 0xFF)
            self._put(self._item("Hardware Error Status"), status)
            if status & self._get(self._item("Shutdown")):
                self._put(self._item("Torque Enable"), 0)

    # -- the servo ------------------------------------------------------------------------------
    def _item(self, name: str) -> Item:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no control-table item {name!r}") from None

    def _get(self, item: Item) -> int:
        raw = bytes(self._table[item.address: item.address + item.size])
        return int.from_bytes(raw, "little", signed=item.signed)

    def _put(self, item: Item, value: int) -> None:
        mask = (1 << (8 * item.size)) - 1
        self._table[item.address: item.address + item.size] = (int(value) & mask).to_bytes(
            item.size, "little")

    def _power_up(self, servo_id: int, *, keep_eeprom: bool = False) -> None:
        """Power-up (or REBOOT) values; a reboot keeps the EEPROM area and clears the RAM."""
        kept = {item.name: self._get(item) for item in self._items if item.eeprom}
        for item in self._items:
            self._put(item, kept[item.name] if keep_eeprom and item.eeprom else item.initial)
        if not keep_eeprom:
            self._put(self._item("ID"), servo_id)
        position = round(self._position)
        self._put(self._item("Present Position"), position)
        self._put(self._item("Goal Position"), position)
        self._velocity = 0.0

    def _speed_limit_counts_s(self) -> float:
        profile = self._get(self._item("Profile Velocity"))
        limit = self._get(self._item("Velocity Limit"))
        raw = profile if profile > 0 else limit
        raw = min(raw, limit) if limit > 0 else raw
        return raw * VELOCITY_UNIT_RPM / 60.0 * 4096.0

    def _following(self) -> bool:
        mode = self._get(self._item("Operating Mode"))
        return bool(self._get(self._item("Torque Enable"))) and mode in (
            MODE_POSITION, MODE_EXTENDED_POSITION)

    def _advance(self) -> None:
        """Bring the position up to the clock: first-order lag, rate limited."""
        now = self._clock()
        dt = max(0.0, now - self._t_last)
        self._t_last = now
        if not self._following():
            self._velocity = 0.0
        elif dt > 0.0:
            goal = float(self._get(self._item("Goal Position")))
            self._position, self._velocity = _follow(
                self._position, goal, dt, self._lag, self._speed_limit_counts_s())
        self._refresh(now)

    def _refresh(self, now: float) -> None:
        present = round(self._position)
        goal = self._get(self._item("Goal Position"))
        threshold = self._get(self._item("Moving Threshold"))
        moving = int(self._following() and abs(goal - self._position) > threshold)
        self._put(self._item("Present Position"), present)
        self._put(self._item("Position Trajectory"), goal if self._following() else present)
        rpm = self._velocity / 4096.0 * 60.0
        self._put(self._item("Present Velocity"), round(rpm / VELOCITY_UNIT_RPM))
        self._put(self._item("Moving"), moving)
        self._put(self._item("Moving Status"), 0 if moving else 1)
        self._put(self._item("Realtime Tick"), int(now * 1000.0) % TICK_WRAP_MS)

    def _serve(self) -> None:
        while not self._halt.is_set():
            data = self._receive(0.02)
            for packet in self._reader.feed(data or b""):
                reply = self._handle(packet)
                if reply is not None:
                    self._reply(reply)

    def _reply(self, reply: bytes) -> None:
        if self.silent:
            return
        with self._lock:
            delay_s = 2e-6 * self._get(self._item("Return Delay Time"))
        if delay_s > 0.0:
            time.sleep(delay_s)
        if self.corrupt_crc:
            reply = reply[:-2] + bytes([reply[-2] ^ 0xFF, reply[-1]])
        if self.truncate:
            reply = reply[: len(reply) // 2]
        self._write_to_host(reply)

    def _handle(self, packet: Packet) -> bytes | None:
        with self._lock:
            my_id = self._get(self._item("ID"))
            if packet.packet_id not in (my_id, BROADCAST_ID):
                return None
            self.instructions.append(packet)
            self._advance()
            level = self._get(self._item("Status Return Level"))
            broadcast = packet.packet_id == BROADCAST_ID
            if not packet.crc_ok:
                return None if broadcast else self._status(my_id, ERR_CRC)
            inst = packet.instruction
            if inst == INST_PING:
                params = self._get(self._item("Model Number")).to_bytes(2, "little") + bytes(
                    [self._get(self._item("Firmware Version"))])
                return self._status(my_id, 0, params)
            if inst == INST_SYNC_WRITE:
                self._sync_write(my_id, packet.params)
                return None
            if inst == INST_SYNC_READ:
                return self._sync_read(my_id, packet.params, level)
            if broadcast:
                if inst == INST_WRITE:
                    self._write(packet.params)
                return None
            if inst == INST_READ:
                error, data = self._read(packet.params)
                return self._status(my_id, error, data) if level >= 1 else None
            if inst == INST_WRITE:
                error = self._write(packet.params)
                return self._status(my_id, error) if level >= 2 else None
            if inst == INST_REBOOT:
                reply = self._status(my_id, 0) if level >= 2 else None
                self._power_up(my_id, keep_eeprom=True)
                return reply
            return self._status(my_id, ERR_INSTRUCTION) if level >= 2 else None

    def _status(self, my_id: int, error: int, params: bytes = b"") -> bytes:
        if self._get(self._item("Hardware Error Status")):
            error |= ERR_ALERT
        return build_status(my_id, error, params)

    def _read(self, params: bytes) -> tuple[int, bytes]:
        if len(params) != 4:
            return ERR_DATA_LENGTH, b""
        address = params[0] | (params[1] << 8)
        length = params[2] | (params[3] << 8)
        if length == 0 or address + length > self._size:
            return ERR_ACCESS, b""
        return 0, bytes(self._table[address: address + length])

    def _write(self, params: bytes) -> int:
        if len(params) < 3:
            return ERR_DATA_LENGTH
        address = params[0] | (params[1] << 8)
        return self._write_at(address, params[2:])

    def _write_at(self, address: int, data: bytes) -> int:
        """Check every item the write covers, then apply all or none; the status error byte."""
        end = address + len(data)
        if end > self._size:
            return ERR_ACCESS
        updates: list[tuple[Item, int]] = []
        cursor = address
        while cursor < end:
            item = self._by_address.get(cursor)
            if item is None:
                return ERR_ACCESS
            if cursor + item.size > end:
                return ERR_DATA_LENGTH
            value = int.from_bytes(data[cursor - address: cursor - address + item.size],
                                   "little", signed=item.signed)
            updates.append((item, value))
            cursor += item.size
        torque_on = bool(self._get(self._item("Torque Enable")))
        for item, value in updates:
            error = self._check_write(item, value, torque_on)
            if error:
                return error
        for item, value in updates:
            if item.name == "Torque Enable" and value == 1 and self._get(
                    self._item("Hardware Error Status")) & self._get(self._item("Shutdown")):
                continue  # held off until REBOOT; the status carries the alert bit
            self._put(item, value)
            self.writes.append((time.monotonic(), item.name, value))
        self._refresh(self._t_last)
        return 0

    def _check_write(self, item: Item, value: int, torque_on: bool) -> int:
        if not item.writable or (item.eeprom and torque_on):
            return ERR_ACCESS
        if not item.accepts(value):
            return ERR_DATA_RANGE
        if item.name == "Goal Position" and self._get(
                self._item("Operating Mode")) == MODE_POSITION:
            low = self._get(self._item("Min Position Limit"))
            high = self._get(self._item("Max Position Limit"))
            if not low <= value <= high:
                return ERR_DATA_LIMIT
        return 0

    def _sync_write(self, my_id: int, params: bytes) -> None:
        if len(params) < 4:
            return
        address = params[0] | (params[1] << 8)
        length = params[2] | (params[3] << 8)
        block = params[4:]
        step = 1 + length
        for i in range(0, len(block) - step + 1, step):
            if block[i] == my_id:
                self._write_at(address, block[i + 1: i + step])

    def _sync_read(self, my_id: int, params: bytes, level: int) -> bytes | None:
        if len(params) < 5 or my_id not in params[4:] or level < 1:
            return None
        error, data = self._read(params[:4])
        return self._status(my_id, error, data)


def _follow(position: float, goal: float, dt: float, lag_s: float,
            max_speed: float) -> tuple[float, float]:
    """Position and velocity after ``dt`` of v = clip((goal - x) / lag, +-max_speed), goal fixed.

    Solved exactly: at the speed limit while |goal - x| > max_speed * lag, then the exponential
    approach e(t) = e0 exp(-t / lag). ``max_speed`` <= 0 means no limit; ``lag_s`` = 0 a pure
    rate limit.
    """
    error = goal - position
    if error == 0.0:
        return position, 0.0
    sign = 1.0 if error > 0.0 else -1.0
    if max_speed > 0.0:
        linear_until = abs(error) - max_speed * lag_s
        if linear_until > 0.0:
            t_linear = linear_until / max_speed
            if dt <= t_linear:
                return position + sign * max_speed * dt, sign * max_speed
            dt -= t_linear
            error = sign * max_speed * lag_s
    if lag_s == 0.0:
        return goal, 0.0
    remaining = error * math.exp(-dt / lag_s)
    return goal - remaining, remaining / lag_s


def main(argv: list[str] | None = None) -> int:
    """Run one emulated servo until SIGINT or SIGTERM (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m robochlam_nodes.devices.dynamixel_emulator",
        description="An emulated Dynamixel X-series servo (Protocol 2.0) on a pseudo-terminal.")
    parser.add_argument("--link", required=True, help="symlink to create for the pty")
    parser.add_argument("--id", type=int, default=1, help="servo ID (default 1)")
    parser.add_argument("--position", type=int, default=2048,
                        help="Present Position at power-up [counts] (default 2048)")
    parser.add_argument("--lag", type=float, default=0.01,
                        help="position lag time constant [s] (default 0.01)")
    args = parser.parse_args(argv)
    stop = threading.Event()
    dump = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    signal.signal(signal.SIGUSR1, lambda *_: dump.set())
    try:
        servo = FakeDynamixel(servo_id=args.id, initial_position=args.position,
                              lag_s=args.lag, link_path=args.link)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    with servo:
        print(f"ready {servo.port} -> {servo.pty}", flush=True)
        seen = 0
        while not stop.wait(0.005):
            with servo._lock:
                new, seen = servo.writes[seen:], len(servo.writes)
            lines = [f"write {t:.6f} {value} {name}" for t, name, value in new]
            if dump.is_set():
                dump.clear()
                table = {item.name: servo.item(item.name) for item in servo._items}
                lines.append(f"state {time.monotonic():.6f} {json.dumps(table)}")
            if lines:
                print("\n".join(lines), flush=True)
    print("stopped", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
