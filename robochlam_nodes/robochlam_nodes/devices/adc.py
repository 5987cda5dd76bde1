"""The strain-gauge ADC's microcontroller played on a pty (tests, the virtual rig, benches).

It prints the ADC stream of :mod:`robochlam_nodes.rig.adc_serial` (docs/serial_protocols.md,
"ADC stream"); the host side is the real
:class:`~robochlam_nodes.rig.adc_serial.AdcStreamReader`.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import select
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from robochlam_nodes.devices.pty import PtyDevice
from robochlam_nodes.rig.adc_serial import SEQ_MODULUS, format_adc_sample
from robochlam_nodes.rig.errors import DeviceError
from robochlam_nodes.rig.gauge_records import AdcSample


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

    def head_due_s(self) -> float | None:
        """Due time of the oldest waiting frame [s]; None when nothing waits."""
        return self._frames[0][0] if self._frames else None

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


class PtyAdcDevice(PtyDevice):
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
        super().__init__(link_path, name="fake-adc", nonblocking=True)
        self._tx_capacity = int(tx_buffer_bytes)
        self._tx = bytearray()
        self._clock = clock
        self._due = DueQueue(min_interval_s=min_write_interval_s)
        self._tx_wake = threading.Event()
        self._write_timeout = float(write_timeout_s)
        self._overrun = False
        self.dropped_bytes = 0
        self._period = int(sample_period_us)
        self._microvolts = microvolts
        self._stream_stop = threading.Event()
        self._stream_thread: threading.Thread | None = None
        self.seq = 0

    def connect(self) -> None:
        """Open a new pty and point the symlink at its slave (and start the transmit thread)."""
        super().connect()
        if self._tx_capacity and not self.running:
            self._start_thread()

    def disconnect(self) -> None:
        """Remove the symlink and close the pty (idempotent); the transmit queue is lost."""
        self._stop_thread(2.0)
        with self._pty_lock:
            self.dropped_bytes += len(self._tx) + self._due.clear()
            self._tx.clear()
            super().disconnect()

    def start(self) -> None:
        """Connect (the device prints only when told: `emit`, `start_streaming`)."""
        self.connect()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop streaming and disconnect (idempotent)."""
        self.stop_streaming(timeout_s)
        self.disconnect()

    def _stop_thread(self, timeout_s: float) -> None:
        self._halt.set()
        self._tx_wake.set()  # the transmit thread waits on this event, not on the halt
        super()._stop_thread(timeout_s)

    def _serve(self) -> None:  # the transmit thread
        timeout = 0.05
        while not self._halt.is_set():
            self._tx_wake.wait(timeout)
            timeout = 0.05  # bounds the stop latency
            master = None
            with self._pty_lock:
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

    def sample_line(self, seq: int) -> bytes:
        """The frame the device prints for sample ``seq``."""
        return format_adc_sample(seq, seq * self._period, int(self._microvolts(seq)))

    def emit(self, n: int, *, drop_byte_in: frozenset[int] = frozenset()) -> list[AdcSample]:
        """Print the next ``n`` samples; lines whose index is in ``drop_byte_in`` lose a byte.

        Returns:
            The samples that were sent intact (the ground truth a reader must recover).
        """
        with self._pty_lock:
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
        with self._pty_lock:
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
            # The transmit thread sleeps until the head of the queue is due: it needs waking only
            # for frames due before that head (or for an empty queue). Waking it at every call
            # cost the caller's thread a quarter of its time on a loaded machine.
            head = self._due.head_due_s()
            wake = n > 0 and (head is None or float(due_s[0]) < head)
            self._due.put(due_s[:n], frames[:n])
        if wake:
            self._tx_wake.set()

    def skip(self, n: int) -> None:
        """Advance the sequence by ``n`` without printing (samples lost on the device)."""
        self.seq += n

    def emit_raw(self, data: bytes) -> None:
        """Write bytes as they are (what finds no room within the write timeout is dropped).

        Raises:
            DeviceError: While disconnected.
        """
        with self._pty_lock:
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
                with self._pty_lock:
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
