"""Serial ADC stream of the strain-gauge bridge: parser, resilient reader, the device on a pty.

Each sample is one frame (docs/serial_protocols.md, "ADC stream")::

    <seq>,<t_us>,<microvolts>*<HH>   (newline-terminated)

``seq`` counts samples (uint32, wraps), ``t_us`` is the microcontroller's clock [us] and
``microvolts`` the bridge-amplifier output [uV] (signed integer). The parser counts and skips
garbage and damaged lines (a lost byte breaks the checksum or the format; a lost newline merges
two lines into one bad line), detects sequence gaps and device restarts, and never yields a
sample that did not arrive intact. The reader runs the parser on a thread that the caller starts
and stops, survives the device disappearing (reopens the port path with exponential backoff)
and reports a status fit for /diagnostics. Another line format is one :class:`LineParser` class
(one line in, its sample out) and one entry of ``rig.gauge_source.GAUGES``: the reader and the
stream parser take it as they are.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import select
import threading
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from types import TracebackType
from typing import Protocol

import serial

from robochlam_nodes.rig.errors import DeviceError
from robochlam_nodes.rig.gauge_records import (
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    AdcSample,
    AdcStats,
    AdcStatus,
    GaugeSettings,
    LinkState,
)
from robochlam_nodes.rig.lineproto import FrameError, frame, unframe

SEQ_MODULUS = 2**32
MAX_ADC_LINE_BYTES = 48


def parse_adc_payload(payload: str) -> tuple[int, int, int]:
    """Split ``seq,t_us,microvolts`` into integers.

    Raises:
        FrameError: When the payload does not hold exactly three integers in range.
    """
    parts = payload.split(",")
    if len(parts) != 3:
        raise FrameError(f"expected seq,t_us,microvolts, got {payload!r}")
    try:
        seq, t_us, microvolts = map(int, parts)
    except ValueError:
        raise FrameError(f"expected three integers, got {payload!r}") from None
    if not 0 <= seq < SEQ_MODULUS or t_us < 0:
        raise FrameError(f"seq or t_us out of range in {payload!r}")
    return seq, t_us, microvolts


def format_adc_sample(seq: int, t_us: int, microvolts: int) -> bytes:
    """Encode one sample frame as the device prints it."""
    return frame(f"{seq % SEQ_MODULUS},{t_us},{microvolts}")


class LineParser(Protocol):
    """One ADC line protocol: one line in, its sample out (the stream parser does the rest).

    The stream parser (:class:`AdcStreamParser`) splits the bytes into lines, drops overlong and
    damaged ones, counts, and checks the sequence numbers; a line protocol only decodes one
    line. A protocol without sequence numbers numbers its lines itself (then a lost line is
    counted as garbage, not as a gap).

    Attributes:
        max_line_bytes: Longest acceptable line [bytes], the newline excluded.
    """

    max_line_bytes: int

    def parse_line(self, line: bytes) -> AdcSample:
        """The sample of one line (without its newline).

        Raises:
            FrameError: When the line is damaged or not of this protocol.
        """


class AdcFrameParser:
    """The project's ADC line: ``<seq>,<t_us>,<microvolts>*<HH>`` (docs/serial_protocols.md)."""

    max_line_bytes = MAX_ADC_LINE_BYTES

    def parse_line(self, line: bytes) -> AdcSample:
        """The sample of one checksummed frame (see :class:`LineParser`)."""
        seq, t_us, microvolts = parse_adc_payload(unframe(line, require_checksum=True))
        return AdcSample(seq, t_us, microvolts * 1e-6)


class AdcStreamParser:
    """Incremental parser of an ADC byte stream (not thread-safe; one per reader).

    Each `feed` takes every line its bytes complete in one pass, and counts in plain integers
    (`stats` is a snapshot): the per-sample work is the line protocol's decoding and the
    sequence check.

    Args:
        parser: The line protocol (:class:`AdcFrameParser`, the project's, by default).
        max_line_bytes: Longest acceptable line (default: the protocol's); a longer run without
            a newline is garbage and the parser resynchronises at the next newline.
    """

    def __init__(self, parser: LineParser | None = None,
                 max_line_bytes: int | None = None) -> None:
        self._line_parser: LineParser = AdcFrameParser() if parser is None else parser
        self._max = int(self._line_parser.max_line_bytes if max_line_bytes is None
                        else max_line_bytes)
        self._buffer = bytearray()
        self._skipping = False
        self._last_seq: int | None = None
        self._counts = dict.fromkeys((f.name for f in fields(AdcStats)), 0)

    @property
    def stats(self) -> AdcStats:
        """Counters so far."""
        return AdcStats(**self._counts)

    def feed(self, data: bytes) -> list[AdcSample]:
        """Consume received bytes; return the intact samples completed by them, in order."""
        counts = self._counts
        counts["bytes_received"] += len(data)
        buffer = self._buffer
        buffer += data
        end = buffer.rfind(b"\n")
        samples: list[AdcSample] = []
        if end >= 0:
            lines = bytes(memoryview(buffer)[:end]).split(b"\n")
            del buffer[: end + 1]
            if self._skipping:  # the first line ends an overlong run
                self._skipping = False
                del lines[0]
            for line in lines:
                sample = self._parse_line(line)
                if sample is not None:
                    samples.append(sample)
        if len(buffer) > self._max:  # no newline within the longest line: resynchronise
            buffer.clear()
            if not self._skipping:
                counts["garbage_lines"] += 1
            self._skipping = True
        return samples

    def _parse_line(self, line: bytes) -> AdcSample | None:
        counts = self._counts
        if len(line) > self._max:
            counts["garbage_lines"] += 1
            return None
        try:
            sample = self._line_parser.parse_line(line)
        except FrameError:
            counts["garbage_lines"] += 1
            return None
        seq = sample.seq
        if self._last_seq is not None:
            step = (seq - self._last_seq) % SEQ_MODULUS
            if step == 0:
                counts["duplicates"] += 1
                return None
            if step > SEQ_MODULUS // 2:
                counts["restarts"] += 1
            elif step > 1:
                counts["gaps"] += 1
                counts["missing_samples"] += step - 1
        self._last_seq = seq
        counts["samples"] += 1
        return sample

    def discard_partial(self) -> None:
        """Drop an unterminated line (the link went down mid-line); count it if non-empty."""
        if self._buffer and not self._skipping:
            self._counts["partial_lines"] += 1
        self._buffer.clear()
        self._skipping = False


#: Most bytes taken by one read of a port's file descriptor (a burst of ~2000 ADC lines).
READ_CHUNK_BYTES = 65536


def read_burst(port: serial.SerialBase, timeout_s: float) -> bytes:
    """The bytes a port has now, waiting up to ``timeout_s`` for the first one (b"": none).

    A port with a file descriptor (a serial device, a pseudo-terminal) is polled and read with
    one system call each, whatever is waiting at once: pyserial's own ``read`` costs about
    twice the CPU per wake (its timeout objects, ``in_waiting`` ioctls, a second read for the
    rest of a burst), which at 1 kHz is a few percent of a core. Other ports (pyserial URLs
    such as ``loop://``, a test's fake) are read through pyserial, the rest of a burst at once.

    Raises:
        serial.SerialException: The device reported data and gave none (unplugged).
        OSError: The read failed (unplugged, closed).
    """
    try:
        fd = port.fileno()
    except (AttributeError, ValueError, OSError, serial.SerialException):
        fd = None
    if isinstance(fd, int) and fd >= 0:
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        if not poller.poll(timeout_s * 1e3):
            return b""
        data = os.read(fd, READ_CHUNK_BYTES)
        if not data:  # readable, yet nothing: the device went away (pyserial says the same)
            raise serial.SerialException(
                "device reports readiness to read but returned no data "
                "(device disconnected or multiple access on port?)")
        return data
    waiting = port.in_waiting
    data = port.read(waiting if waiting > 0 else 1)
    if waiting == 0 and data:
        # Woken by the first byte of a burst: take the rest of it now, one delivery (and one
        # pass of the parser) per burst, not two.
        waiting = port.in_waiting
        if waiting > 0:
            data += port.read(waiting)
    return data


class AdcStreamReader:
    """Reads the ADC stream on a thread; the caller drains samples and polls the status.

    The thread only runs between `start` and `stop` (or inside ``with``). When the port fails
    (the device was unplugged), the unterminated line is discarded, the port is closed and
    reopened at the same path with exponential backoff; every sample that arrived intact is
    kept in order.

    Args:
        port: Serial port path (a stable symlink such as /dev/serial/by-id/...) or pyserial URL.
        baudrate: Line speed [baud].
        read_timeout_s: Blocking read timeout [s] (bounds the stop latency).
        backoff_initial_s: First reconnect delay [s].
        backoff_max_s: Largest reconnect delay [s].
        max_buffered: Largest number of undrained samples kept.
        open_port: Port factory (``serial.serial_for_url``).
        parser: The line protocol (:class:`AdcFrameParser`, the project's, by default).
    """

    def __init__(
        self,
        port: str | Path,
        *,
        baudrate: int = 115200,
        read_timeout_s: float = 0.05,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 1.0,
        max_buffered: int = 1_000_000,
        open_port: Callable[..., serial.SerialBase] = serial.serial_for_url,
        parser: LineParser | None = None,
    ) -> None:
        for name, value in (("read_timeout_s", read_timeout_s),
                            ("backoff_initial_s", backoff_initial_s),
                            ("backoff_max_s", backoff_max_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0 s, got {value}")
        if max_buffered < 1:
            raise ValueError(f"max_buffered must be >= 1, got {max_buffered}")
        self._port = str(port)
        self._baudrate = baudrate
        self._read_timeout = read_timeout_s
        self._backoff_initial = backoff_initial_s
        self._backoff_max = max(backoff_max_s, backoff_initial_s)
        self._open_port = open_port
        self._parser = AdcStreamParser(parser)
        self._buffer: collections.deque[AdcSample] = collections.deque()
        self._max_buffered = int(max_buffered)
        self._overflowed = 0
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = LinkState.STOPPED
        self._ever_connected = False
        self._reconnects = 0
        self._last_error = ""
        self._reported = AdcStats()
        self._listener: Callable[[], None] | None = None

    @classmethod
    def from_settings(cls, settings: GaugeSettings,
                      parser: LineParser | None = None) -> AdcStreamReader:
        """The reader of a line-protocol gauge backend (``rig.gauge_source.GAUGES``)."""
        return cls(settings.port, baudrate=settings.baudrate, parser=parser)

    def __enter__(self) -> AdcStreamReader:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def set_listener(self, listener: Callable[[], None] | None) -> bool:
        """Call ``listener()`` on the reader thread each time new samples can be drained.

        Returns True: this source notifies.
        """
        self._listener = listener
        return True

    def start(self) -> None:
        """Start the reader thread (once)."""
        if self._thread is not None:
            raise DeviceError("AdcStreamReader.start called twice")
        self._set_state(LinkState.CONNECTING)
        self._thread = threading.Thread(target=self._run, name="adc-reader", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and close the port; joined within ``timeout_s`` (idempotent).

        Raises:
            DeviceError: When the thread does not end in time.
        """
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise DeviceError(f"ADC reader thread did not stop within {timeout_s} s")
        self._set_state(LinkState.STOPPED)

    def _set_state(self, state: LinkState) -> None:
        with self._cond:
            self._state = state
            self._cond.notify_all()

    def drain(self, max_samples: int | None = None) -> list[AdcSample]:
        """Take the buffered samples (oldest first), at most ``max_samples``."""
        with self._cond:
            if max_samples is None or max_samples >= len(self._buffer):
                samples = list(self._buffer)
                self._buffer.clear()
                return samples
            return [self._buffer.popleft() for _ in range(max_samples)]

    def status(self) -> AdcStatus:
        """The link status now (WARN reflects damage since the previous call)."""
        with self._cond:
            stats, state = self._parser.stats, self._state
            damage_lines = stats.garbage_lines - self._reported.garbage_lines
            damage_lines += stats.partial_lines - self._reported.partial_lines
            missing = stats.missing_samples - self._reported.missing_samples
            self._reported = stats
            buffered, overflowed = len(self._buffer), self._overflowed
            reconnects, last_error = self._reconnects, self._last_error
        if state is LinkState.CONNECTED:
            if damage_lines or missing:
                level = LEVEL_WARN
                message = (f"stream damaged: {damage_lines} bad lines, {missing} samples missing "
                           "since the last report")
            else:
                level, message = LEVEL_OK, f"streaming from {self._port}"
        elif state is LinkState.STOPPED:
            level, message = LEVEL_WARN, "reader stopped"
        else:
            level = LEVEL_ERROR
            message = f"{state.value} to {self._port}: {last_error or 'not open yet'}"
        return AdcStatus(state, level, message, reconnects, last_error, buffered, overflowed,
                         stats)

    def wait_for(self, condition: Callable[[AdcStatus], bool], timeout_s: float) -> bool:
        """Block until ``condition(status)`` holds or ``timeout_s`` passes; True if it held.

        The status passed to ``condition`` does not reset the WARN accounting of `status`.
        """
        def check() -> bool:
            stats = self._parser.stats
            snapshot = AdcStatus(self._state, LEVEL_OK, "", self._reconnects, self._last_error,
                                 len(self._buffer), self._overflowed, stats)
            return condition(snapshot)

        with self._cond:
            return self._cond.wait_for(check, timeout_s)

    def _open(self) -> serial.SerialBase | None:
        try:
            port = self._open_port(self._port, baudrate=self._baudrate,
                                   timeout=self._read_timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            with self._cond:
                self._last_error = str(exc)
                self._cond.notify_all()
            return None
        with self._cond:
            if self._ever_connected:
                self._reconnects += 1
            self._ever_connected = True
        self._set_state(LinkState.CONNECTED)
        return port

    def _run(self) -> None:
        port: serial.SerialBase | None = None
        backoff = self._backoff_initial
        try:
            while not self._stop.is_set():
                if port is None:
                    port = self._open()
                    if port is None:
                        self._stop.wait(backoff)
                        backoff = min(2.0 * backoff, self._backoff_max)
                        continue
                    backoff = self._backoff_initial
                try:
                    data = read_burst(port, self._read_timeout)
                except (serial.SerialException, OSError) as exc:
                    with contextlib.suppress(serial.SerialException, OSError):
                        port.close()
                    port = None
                    with self._cond:
                        self._parser.discard_partial()
                        self._last_error = str(exc)
                        self._state = LinkState.RECONNECTING
                        self._cond.notify_all()
                    continue
                if data:
                    self._deliver(data)
        finally:
            if port is not None:
                with contextlib.suppress(serial.SerialException, OSError):
                    port.close()

    def _deliver(self, data: bytes) -> None:
        with self._cond:
            samples = self._parser.feed(data)
            room = self._max_buffered - len(self._buffer)
            if len(samples) > room:
                self._overflowed += len(samples) - room
                samples = samples[:room]
            self._buffer.extend(samples)
            self._cond.notify_all()
        listener = self._listener
        if samples and listener is not None:
            listener()
