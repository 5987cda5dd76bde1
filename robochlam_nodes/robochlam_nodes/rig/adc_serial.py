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
import time
import tty
from collections.abc import Callable, Iterable, Sequence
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

    def set_listener(self, listener: Callable[[], None] | None) -> None:
        """Call ``listener()`` on the reader thread each time new samples can be drained."""
        self._listener = listener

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
                    waiting = port.in_waiting
                    data = port.read(waiting if waiting > 0 else 1)
                    if waiting == 0 and data:
                        # Woken by the first byte of a burst: take the rest of it now, one
                        # delivery (and one pass of the parser) per burst, not two.
                        waiting = port.in_waiting
                        if waiting > 0:
                            data += port.read(waiting)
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


class DueQueue:
    """Frames held until their due time and released in order: a device's output pacing.

    A converter prints each sample when it has been acquired, not when its producer computed
    it: `put` queues frames with their due times [s] (on the caller's clock), `take` returns
    the frames due by ``now_s`` as one write, at most one write per ``min_interval_s`` (at a
    high sample rate the due frames go out in batches, not one write per sample). Frames keep
    their order; a frame due more than ``max_hold_s`` ahead of ``now_s`` is not held (the
    clock went back: a restarted timeline does not wait for the old one).

    Args:
        min_interval_s: Shortest time between two writes [s], >= 0.
        max_hold_s: Longest a frame is held ahead of its due time [s], > 0.
    """

    def __init__(self, *, min_interval_s: float = 0.001, max_hold_s: float = 1.0) -> None:
        if not (math.isfinite(min_interval_s) and min_interval_s >= 0.0):
            raise ValueError(f"min_interval_s must be >= 0 s, got {min_interval_s}")
        if not (math.isfinite(max_hold_s) and max_hold_s > 0.0):
            raise ValueError(f"max_hold_s must be > 0 s, got {max_hold_s}")
        self._interval = float(min_interval_s)
        self._max_hold = float(max_hold_s)
        self._frames: collections.deque[tuple[float, bytes]] = collections.deque()
        self._bytes = 0
        self._last_write = -math.inf

    def __len__(self) -> int:
        """Frames waiting."""
        return len(self._frames)

    @property
    def pending_bytes(self) -> int:
        """Bytes waiting."""
        return self._bytes

    def put(self, due_s: Iterable[float], frames: Iterable[bytes]) -> None:
        """Queue ``frames`` (oldest first), each due at the matching time of ``due_s`` [s]."""
        for due, data in zip(due_s, frames, strict=True):
            self._frames.append((float(due), data))
            self._bytes += len(data)

    def clear(self) -> int:
        """Drop every waiting frame; return the bytes dropped."""
        dropped, self._bytes = self._bytes, 0
        self._frames.clear()
        return dropped

    def wake_s(self, now_s: float) -> float | None:
        """Time of the next write [s] (<= ``now_s``: due now); None when nothing waits."""
        if not self._frames:
            return None
        due = self._frames[0][0]
        if due > now_s + self._max_hold:
            due = now_s
        return max(due, self._last_write + self._interval)

    def take(self, now_s: float) -> bytes:
        """The frames due by ``now_s``, oldest first, as one write (b"" before `wake_s`)."""
        wake = self.wake_s(now_s)
        if wake is None or wake > now_s:
            return b""
        out = []
        frames = self._frames
        while frames and not (now_s < frames[0][0] <= now_s + self._max_hold):
            out.append(frames.popleft()[1])
        data = b"".join(out)
        self._bytes -= len(data)
        # The next write one interval after this one was due, but never a backlog of writes
        # after the caller was late (a CPU stall).
        self._last_write = max(wake, now_s - self._interval)
        return data


class PtyAdcDevice:
    """A microcontroller printing ADC samples on a pseudo-terminal behind a stable symlink.

    A test drives it explicitly: `emit` writes samples, `emit_raw` writes arbitrary bytes,
    `disconnect` closes the pty (the device disappears) and `connect` opens a new one and points
    the symlink at it. For live use, `start_streaming` prints samples at a rate on a thread
    (samples due while disconnected are lost, as on the device: the sequence shows the gap),
    and `emit_at` (with a ``clock``) prints frames computed ahead each at its due time.

    Args:
        link_path: The stable path readers open (a symlink to the current pty slave).
        sample_period_us: Device time between samples [us].
        microvolts: Value of sample ``seq`` [uV] (a function of the sequence number).
        write_timeout_s: Longest wait for room in the pty buffer (about 16 kB) per write [s];
            what does not fit then is dropped and counted in ``dropped_bytes``, as a device's
            UART drops bytes a host does not read (0: never block the caller). After a drop the
            device stops waiting until a write fits again: a reader that is gone (or never
            came) costs the caller one timeout, not one per write.
        tx_buffer_bytes: With > 0, the device's transmit buffer: `emit_raw` only queues (never
            blocks, drops and counts what exceeds the buffer) and a thread writes the queue to
            the pty as fast as the reader takes it, so a burst larger than the pty buffer
            (the simulation catching up after a CPU stall) reaches a reader that keeps up.
        clock: With a transmit buffer, the clock [s] of the due times of `emit_at`: the
            transmit thread writes each frame once ``clock()`` reaches its due time (a
            producer that computes samples ahead, printed as a converter prints them).
        min_write_interval_s: Shortest time between two paced writes [s] (at high rates the
            due frames go out together, one write per interval).
    """

    def __init__(
        self,
        link_path: str | Path,
        *,
        sample_period_us: int = 1000,
        microvolts: Callable[[int], int] = lambda seq: 1000 + seq % 7,
        write_timeout_s: float = 0.0,
        tx_buffer_bytes: int = 0,
        clock: Callable[[], float] | None = None,
        min_write_interval_s: float = 0.001,
    ) -> None:
        if not (math.isfinite(write_timeout_s) and write_timeout_s >= 0.0):
            raise ValueError(f"write_timeout_s must be >= 0 s, got {write_timeout_s}")
        if tx_buffer_bytes < 0:
            raise ValueError(f"tx_buffer_bytes must be >= 0, got {tx_buffer_bytes}")
        if clock is not None and not tx_buffer_bytes:
            raise ValueError("a clock paces the transmit thread: it needs tx_buffer_bytes > 0")
        self._tx_capacity = int(tx_buffer_bytes)
        self._tx = bytearray()
        self._clock = clock
        self._due = DueQueue(min_interval_s=min_write_interval_s)
        self._tx_wake = threading.Event()
        self._tx_stop = threading.Event()
        self._tx_thread: threading.Thread | None = None
        self.link_path = Path(link_path)
        self._write_timeout = float(write_timeout_s)
        self._overrun = False
        self.dropped_bytes = 0
        self._period = int(sample_period_us)
        self._microvolts = microvolts
        self._fds: tuple[int, int] | None = None
        self._lock = threading.RLock()
        self._stream_stop = threading.Event()
        self._stream_thread: threading.Thread | None = None
        self.seq = 0

    def __enter__(self) -> PtyAdcDevice:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop_streaming()
        self.disconnect()

    @property
    def connected(self) -> bool:
        """True while a pty is open."""
        return self._fds is not None

    def connect(self) -> None:
        """Open a new pty and point the symlink at its slave."""
        with self._lock:
            self._connect()
        if self._tx_capacity and self._tx_thread is None:
            self._tx_stop.clear()
            self._tx_thread = threading.Thread(target=self._transmit, name="fake-adc-tx",
                                               daemon=True)
            self._tx_thread.start()

    def _transmit(self) -> None:
        timeout = 0.05
        while not self._tx_stop.is_set():
            self._tx_wake.wait(timeout)
            timeout = 0.05  # bounds the stop latency
            master = None
            with self._lock:
                self._tx_wake.clear()
                if self._fds is None:
                    continue
                if self._due and self._clock is not None:
                    now = self._clock()
                    self._tx.extend(self._due.take(now))
                    wake = self._due.wake_s(now)
                    if wake is not None:
                        timeout = min(max(wake - now, 0.0), timeout)
                if not self._tx:
                    continue
                master = self._fds[0]
                try:
                    del self._tx[: os.write(master, self._tx)]
                except BlockingIOError:
                    pass
                pending = bool(self._tx)
            if pending:
                # Wait for the reader to make room (outside the lock: emit_raw keeps queuing).
                with contextlib.suppress(OSError, ValueError):
                    select.select([], [master], [], 0.05)
                self._tx_wake.set()

    def _connect(self) -> None:
        if self._fds is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        tmp = self.link_path.with_name(self.link_path.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.link_path)
        self._fds = (master, slave)

    def disconnect(self) -> None:
        """Remove the symlink and close the pty (idempotent); the transmit queue is lost."""
        thread, self._tx_thread = self._tx_thread, None
        if thread is not None:
            self._tx_stop.set()
            self._tx_wake.set()
            thread.join(2.0)
        with self._lock:
            self.dropped_bytes += len(self._tx) + self._due.clear()
            self._tx.clear()
            self._disconnect()

    def _disconnect(self) -> None:
        if self._fds is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.link_path.unlink()
        master, slave = self._fds
        self._fds = None
        os.close(master)
        os.close(slave)

    def sample_line(self, seq: int) -> bytes:
        """The frame the device prints for sample ``seq``."""
        return format_adc_sample(seq, seq * self._period, int(self._microvolts(seq)))

    def emit(self, n: int, *, drop_byte_in: frozenset[int] = frozenset()) -> list[AdcSample]:
        """Print the next ``n`` samples; lines whose index is in ``drop_byte_in`` lose a byte.

        Returns:
            The samples that were sent intact (the ground truth a reader must recover).
        """
        with self._lock:
            return self._emit(n, drop_byte_in)

    def _emit(self, n: int, drop_byte_in: frozenset[int]) -> list[AdcSample]:
        data = bytearray()
        intact: list[AdcSample] = []
        for i in range(n):
            seq = self.seq
            line = self.sample_line(seq)
            if i in drop_byte_in:
                cut = len(line) // 2
                line = line[:cut] + line[cut + 1 :]
            else:
                intact.append(AdcSample(seq % SEQ_MODULUS, seq * self._period,
                                        int(self._microvolts(seq)) * 1e-6))
            data.extend(line)
            self.seq += 1
        self.emit_raw(bytes(data))
        return intact

    def emit_at(self, due_s: Sequence[float], frames: Sequence[bytes]) -> None:
        """Queue frames, each written once the clock reaches its due time [s] (in order).

        What exceeds the transmit buffer is dropped whole frames at a time and counted in
        ``dropped_bytes`` (the reader sees a sequence gap, not a damaged line).

        Raises:
            DeviceError: While disconnected.
            ValueError: Without a clock, or when the lengths differ.
        """
        if self._clock is None:
            raise ValueError("emit_at needs a device made with a clock")
        if len(due_s) != len(frames):
            raise ValueError(f"{len(due_s)} due times for {len(frames)} frames")
        with self._lock:
            if self._fds is None:
                raise DeviceError("fake ADC is disconnected")
            room = self._tx_capacity - len(self._tx) - self._due.pending_bytes
            n, size = 0, 0
            for data in frames:
                if size + len(data) > room:
                    break
                size += len(data)
                n += 1
            self.dropped_bytes += sum(len(data) for data in frames[n:])
            self._due.put(due_s[:n], frames[:n])
        self._tx_wake.set()

    def skip(self, n: int) -> None:
        """Advance the sequence by ``n`` without printing (samples lost on the device)."""
        self.seq += n

    def emit_raw(self, data: bytes) -> None:
        """Write bytes as they are (what finds no room within the write timeout is dropped).

        Raises:
            DeviceError: While disconnected.
        """
        with self._lock:
            if self._fds is None:
                raise DeviceError("fake ADC is disconnected")
            if self._tx_capacity:
                room = self._tx_capacity - len(self._tx) - self._due.pending_bytes
                self._tx.extend(data[: max(room, 0)])
                self.dropped_bytes += max(len(data) - max(room, 0), 0)
                self._tx_wake.set()
                return
            master = self._fds[0]
            view = memoryview(data)
            timeout = 0.0 if self._overrun else self._write_timeout
            deadline = time.monotonic() + timeout
            while view:
                try:
                    view = view[os.write(master, view) :]
                    continue
                except BlockingIOError:
                    pass
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not select.select([], [master], [], remaining)[1]:
                    self.dropped_bytes += len(view)
                    self._overrun = True
                    return
            self._overrun = False

    def start_streaming(
        self,
        rate_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        batch_s: float = 0.01,
    ) -> None:
        """Print samples at ``rate_hz`` by ``clock`` on a thread (until `stop_streaming`).

        Args:
            rate_hz: Sample rate [Hz] (the device's; sample_period_us should match it).
            clock: Clock [s] deciding how many samples are due.
            batch_s: Thread wake-up period [s] (samples are written in batches).
        """
        if self._stream_thread is not None:
            raise DeviceError("fake ADC is already streaming")
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0 Hz, got {rate_hz}")
        self._stream_stop.clear()
        t0, first = clock(), self.seq

        def run() -> None:
            while not self._stream_stop.is_set():
                due = first + math.floor((clock() - t0) * rate_hz)
                with self._lock:
                    if due > self.seq:
                        if self._fds is None:
                            self.skip(due - self.seq)
                        else:
                            self._emit(due - self.seq, frozenset())
                self._stream_stop.wait(batch_s)

        self._stream_thread = threading.Thread(target=run, name="fake-adc", daemon=True)
        self._stream_thread.start()

    def stop_streaming(self, timeout_s: float = 2.0) -> None:
        """Stop the streaming thread, joined within ``timeout_s`` (idempotent).

        Raises:
            DeviceError: When the thread does not end in time.
        """
        thread, self._stream_thread = self._stream_thread, None
        if thread is None:
            return
        self._stream_stop.set()
        thread.join(timeout_s)
        if thread.is_alive():
            raise DeviceError(f"fake ADC thread did not stop within {timeout_s} s")
