"""Serial ADC stream: parser robustness and a reader surviving a disconnect (pty fake)."""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest
from manual_clock import ManualClock

from robochlam_nodes.devices.adc import DueQueue, PtyAdcDevice
from robochlam_nodes.rig.adc_serial import (
    SEQ_MODULUS,
    AdcStreamParser,
    AdcStreamReader,
    format_adc_sample,
)
from robochlam_nodes.rig.gauge_records import (
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    AdcSample,
    AdcStats,
    LinkState,
)
from robochlam_nodes.rig.lineproto import FrameError

pytestmark = pytest.mark.timeout(30)
WAIT_S = 5.0


def _lines(seqs):
    return b"".join(format_adc_sample(s, 1000 * s, 500 + s) for s in seqs)


def test_parser_yields_intact_samples_across_split_reads():
    parser = AdcStreamParser()
    data = _lines(range(5))
    out = []
    for i in range(0, len(data), 3):
        out += parser.feed(data[i : i + 3])
    assert [s.seq for s in out] == [0, 1, 2, 3, 4]
    assert out[2].t_us == 2000 and out[2].voltage_v == pytest.approx(502e-6)
    assert parser.stats.garbage_lines == 0 and parser.stats.samples == 5


def test_parser_skips_and_counts_garbage_and_damaged_lines():
    parser = AdcStreamParser()
    good = _lines([0])
    damaged = format_adc_sample(1, 1000, 501)
    damaged = damaged[:4] + damaged[5:]  # a lost byte
    merged = format_adc_sample(2, 2000, 502)[:-1] + format_adc_sample(3, 3000, 503)  # lost \n
    noise = b"\x00\xff boot banner v1.2\n" + b"1,2,3\n" + b"x" * 200 + b"\n"
    out = parser.feed(good + damaged + merged + noise + _lines([4, 5]))
    assert [s.seq for s in out] == [0, 4, 5]
    st = parser.stats
    assert st.garbage_lines == 5  # damaged, merged, banner, unchecked line, overlong run
    assert st.gaps == 1 and st.missing_samples == 3


def test_parser_detects_gaps_duplicates_and_restarts():
    parser = AdcStreamParser()
    out = parser.feed(_lines([10, 11, 15, 15, 16, 0, 1]))
    assert [s.seq for s in out] == [10, 11, 15, 16, 0, 1]
    st = parser.stats
    assert (st.gaps, st.missing_samples, st.duplicates, st.restarts) == (1, 3, 1, 1)


def test_parser_sequence_wraps_without_a_gap():
    parser = AdcStreamParser()
    out = parser.feed(_lines([2**32 - 1]) + _lines([0]))
    assert len(out) == 2 and parser.stats.gaps == 0 and parser.stats.restarts == 0


def test_partial_line_discarded_at_disconnect_is_counted():
    parser = AdcStreamParser()
    parser.feed(_lines([0]) + format_adc_sample(1, 1000, 1)[:6])
    parser.discard_partial()
    assert [s.seq for s in parser.feed(_lines([2]))] == [2]
    assert parser.stats.partial_lines == 1 and parser.stats.missing_samples == 1


class _LineByLineParser:
    """The parser's contract written plainly: one line at a time, every check spelled out."""

    def __init__(self, max_line_bytes=48):
        self.max, self.buffer, self.skipping, self.last = max_line_bytes, b"", False, None
        self.counts = dict.fromkeys(AdcStats().__dataclass_fields__, 0)

    def feed(self, data):
        self.counts["bytes_received"] += len(data)
        self.buffer += data
        out = []
        while True:
            end = self.buffer.find(b"\n")
            if end < 0:
                if len(self.buffer) > self.max:
                    self.buffer = b""
                    self.counts["garbage_lines"] += not self.skipping
                    self.skipping = True
                return out
            line, self.buffer = self.buffer[:end], self.buffer[end + 1 :]
            if self.skipping:
                self.skipping = False
            elif (sample := self.parse(line)) is not None:
                out.append(sample)

    def parse(self, line):
        try:
            seq, t_us, uv = self.fields(line)
        except FrameError:
            self.counts["garbage_lines"] += 1
            return None
        if self.last is not None:
            step = (seq - self.last) % SEQ_MODULUS
            if step == 0:
                self.counts["duplicates"] += 1
                return None
            if step > SEQ_MODULUS // 2:
                self.counts["restarts"] += 1
            elif step > 1:
                self.counts["gaps"] += 1
                self.counts["missing_samples"] += step - 1
        self.last = seq
        self.counts["samples"] += 1
        return AdcSample(seq, t_us, uv * 1e-6)

    def fields(self, line):
        if len(line) > self.max:
            raise FrameError("overlong")
        line = line.rstrip(b"\r\n")
        if any(b < 0x20 or b > 0x7E for b in line):
            raise FrameError("non-printable")
        payload, star, tail = line.rpartition(b"*")
        if not star or len(tail) != 2:
            raise FrameError("no checksum")
        try:
            expected = int(tail, 16)
        except ValueError:
            raise FrameError("bad checksum") from None
        x = 0
        for b in payload:
            x ^= b
        if x != expected:
            raise FrameError("checksum mismatch")
        parts = payload.decode().split(",")
        if len(parts) != 3:
            raise FrameError("not three fields")
        try:
            seq, t_us, uv = (int(p, 10) for p in parts)
        except ValueError:
            raise FrameError("not integers") from None
        if not 0 <= seq < SEQ_MODULUS or t_us < 0:
            raise FrameError("out of range")
        return seq, t_us, uv


def _damaged_stream(rng, n_lines):
    """ADC lines with every kind of damage: lost, flipped and inserted bytes, lost newlines,
    CRs, bad and lower-case checksums, odd integers, sequence jumps, overlong runs."""
    out = bytearray()
    seq = 0
    for _ in range(n_lines):
        seq += int(rng.choice([1, 1, 1, 0, 2, 5, -3, 2**32 - 1]))
        line = bytearray(format_adc_sample(seq, int(rng.integers(0, 2**40)),
                                           int(rng.integers(-(10**7), 10**7))))
        kind = rng.integers(0, 14)
        if kind == 0:
            del line[int(rng.integers(0, len(line)))]  # a lost byte (maybe the newline)
        elif kind == 1:
            line[int(rng.integers(0, len(line) - 1))] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:
            line.insert(int(rng.integers(0, len(line))), int(rng.integers(0, 256)))
        elif kind == 3:
            line[-1:] = b"\r\r\n"
        elif kind == 4:
            line[-3:-1] = line[-3:-1].lower()
        elif kind == 5:
            payload = rng.choice([b" 7,1,2", b"+7,1_000,-2", b"7,1", b"-1,0,0", b"7,-1,0",
                                  b"7,1,2,3", b"", b"7,,2", b"4294967296,0,0", b"\xe9,1,2"])
            line = bytearray(payload + b"*%02X\n" % _xor(payload))
        elif kind == 6:
            line = bytearray(rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8))
        elif kind == 7:
            line = bytearray(b"x" * int(rng.integers(40, 130)) + b"\n")
        out += line
    return bytes(out)


def _xor(payload):
    x = 0
    for b in payload:
        x ^= b
    return x


def test_parser_takes_the_same_samples_and_counts_as_one_line_at_a_time(rng):
    for trial in range(40):
        data = _damaged_stream(rng, 300)
        parser, reference = AdcStreamParser(), _LineByLineParser()
        got, want = [], []
        start = 0
        while start < len(data):  # reads of every size: bytes, lines, bursts
            n = int(rng.choice([1, 2, 7, 25, 26, 60, 256, 4096]))
            chunk = data[start : start + n]
            start += n
            got += parser.feed(chunk)
            want += reference.feed(chunk)
            if rng.random() < 0.02:  # the link went down mid-line
                parser.discard_partial()
                reference.counts["partial_lines"] += bool(reference.buffer) and (
                    not reference.skipping)
                reference.buffer, reference.skipping = b"", False
        assert got == want, trial
        assert parser.stats == AdcStats(**reference.counts), trial
        assert parser.stats.garbage_lines > 0 and parser.stats.samples > 0


def _count(n):
    return lambda st: st.stats.samples >= n


def test_reader_streams_from_the_pty_fake_with_garbage_and_lost_bytes(tmp_path):
    link = tmp_path / "ttyADC"
    with PtyAdcDevice(link) as dev, AdcStreamReader(link, read_timeout_s=0.02) as reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
        truth = dev.emit(50, drop_byte_in=frozenset({7, 30}))
        dev.emit_raw(b"garbage!!\n")
        truth += dev.emit(50)
        assert reader.wait_for(lambda st: st.stats.samples >= len(truth), WAIT_S)
        got = reader.drain(0) + reader.drain(5) + reader.drain(len(truth))
        assert got == truth and reader.drain() == []
        status = reader.status()
        assert status.level == LEVEL_WARN and "3 bad lines" in status.message
        assert reader.status().level == LEVEL_OK
        assert status.stats.missing_samples == 2


def test_reader_survives_disconnect_and_loses_no_intact_sample(tmp_path):
    link = tmp_path / "ttyADC"
    dev = PtyAdcDevice(link)
    dev.connect()
    reader = AdcStreamReader(link, read_timeout_s=0.02, backoff_initial_s=0.01,
                             backoff_max_s=0.05)
    with reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
        truth = dev.emit(40)
        sent = sum(len(dev.sample_line(s)) for s in range(40)) + 5
        dev.emit_raw(dev.sample_line(dev.seq)[:5])  # the device dies mid-line
        dev.skip(1)
        assert reader.wait_for(lambda st: st.stats.bytes_received == sent, WAIT_S)
        dev.disconnect()
        assert reader.wait_for(lambda st: st.state is LinkState.RECONNECTING, WAIT_S)
        down = reader.status()
        assert down.level == LEVEL_ERROR and "reconnecting" in down.message
        dev.connect()
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED and st.reconnects == 1,
                               WAIT_S)
        truth += dev.emit(40)
        assert reader.wait_for(_count(80), WAIT_S)
        got = reader.drain()
    dev.disconnect()
    assert got == truth
    st = reader.status().stats
    assert st.partial_lines == 1 and st.missing_samples == 1 and st.gaps == 1
    assert reader.status().state is LinkState.STOPPED


def test_reader_reports_error_while_the_device_is_absent_and_stops_promptly(tmp_path):
    reader = AdcStreamReader(tmp_path / "absent", backoff_initial_s=0.01, backoff_max_s=0.02)
    with reader:
        assert reader.wait_for(lambda st: bool(st.last_error), WAIT_S)
        status = reader.status()
        assert status.level == LEVEL_ERROR and status.state is LinkState.CONNECTING
    assert reader.status().state is LinkState.STOPPED


def test_reader_and_fake_close_every_descriptor(tmp_path):
    before = set(os.listdir("/proc/self/fd"))
    link = tmp_path / "ttyADC"
    with PtyAdcDevice(link) as dev, AdcStreamReader(link, read_timeout_s=0.02) as reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
        dev.emit(5)
        assert reader.wait_for(_count(5), WAIT_S)
    assert set(os.listdir("/proc/self/fd")) <= before
    assert not link.exists()


def test_streaming_fake_prints_samples_due_by_its_clock(tmp_path):
    link = tmp_path / "ttyADC"
    clock = ManualClock(0.0)
    with PtyAdcDevice(link) as dev, AdcStreamReader(link, read_timeout_s=0.02) as reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
        dev.start_streaming(1000.0, clock=clock, batch_s=0.005)
        clock.t = 0.25
        assert reader.wait_for(_count(250), WAIT_S)
        clock.t = 0.5
        assert reader.wait_for(_count(500), WAIT_S)
        dev.stop_streaming()
        got = reader.drain()
    assert [s.seq for s in got] == list(range(500))
    assert got[-1].t_us == 499_000


def test_fake_drops_what_an_absent_reader_leaves_instead_of_blocking(tmp_path):
    with PtyAdcDevice(tmp_path / "ttyADC") as dev:
        dev.emit(5000)  # about 60 kB: more than the pty holds, nobody reads
        assert dev.dropped_bytes > 0
        assert dev.seq == 5000


def test_a_burst_larger_than_the_pty_buffer_reaches_the_reader_through_the_tx_buffer(tmp_path):
    # The virtual rig catching up after a CPU stall writes seconds of samples at once.
    n = 4000  # about 100 kB: far more than a pty holds
    for tx_buffer, expect_drop in ((0, True), (1 << 18, False)):
        link = tmp_path / f"adc{tx_buffer}"
        with PtyAdcDevice(link, tx_buffer_bytes=tx_buffer) as dev, AdcStreamReader(
            link, read_timeout_s=0.02
        ) as reader:
            assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
            truth = dev.emit(n)
            if expect_drop:
                assert dev.dropped_bytes > 0
                continue
            assert reader.wait_for(lambda st: st.stats.samples >= n, WAIT_S)
            got = reader.drain()
            assert dev.dropped_bytes == 0
        assert [s.seq for s in got] == [s.seq for s in truth]
        assert reader.status().stats.missing_samples == 0


def _run_paced(queue, now, end, late_s):
    """Play a transmit thread that sleeps until `wake_s` and wakes ``late_s`` after it.

    Returns the writes as (time, bytes).
    """
    writes = []
    while now <= end:
        wake = queue.wake_s(now)
        if wake is None:
            break
        now = max(now, wake) + late_s
        data = queue.take(now)
        assert data, "a wake at or after wake_s writes something"
        writes.append((now, data))
    return writes


@pytest.mark.parametrize("rate_hz", [1000.0, 2000.0, 20000.0])
def test_due_queue_releases_each_frame_once_due_in_order_in_batches_of_one_interval(rate_hz):
    n = int(0.2 * rate_hz)
    due = [k / rate_hz for k in range(n)]
    frames = [format_adc_sample(k, round(t * 1e6), k) for k, t in enumerate(due)]
    queue = DueQueue(min_interval_s=0.001)
    queue.put(due, frames)
    assert queue.pending_bytes == sum(map(len, frames))
    writes = _run_paced(queue, -0.05, 1.0, late_s=1e-4)
    # None lost, none duplicated, in order.
    assert b"".join(data for _, data in writes) == b"".join(frames)
    assert len(queue) == 0 and queue.pending_bytes == 0
    released = [t for t, data in writes for _ in range(data.count(b"\n"))]
    # Never before its due time, and not later than one write interval after it.
    assert all(0.0 <= r - d <= 0.001 + 1e-4 + 1e-12 for r, d in zip(released, due, strict=True))
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(writes)]
    assert min(gaps) >= 0.001 - 1e-12  # 20 kHz: 20 samples a write, not one write each
    assert len(writes) == pytest.approx(min(n, 0.2 / 0.001), abs=1)


def test_due_queue_holds_nothing_before_its_time_and_catches_up_after_a_stall():
    queue = DueQueue(min_interval_s=0.001)
    queue.put([0.010, 0.011, 0.012], [b"a\n", b"b\n", b"c\n"])
    assert queue.take(0.0099) == b""
    assert queue.wake_s(0.0099) == 0.010
    assert queue.take(0.5) == b"a\nb\nc\n"  # the caller was late: everything due at once
    queue.put([0.5005], [b"d\n"])
    assert queue.wake_s(0.5) == 0.5005  # no backlog of write intervals after the stall


def test_due_queue_does_not_hold_frames_of_a_clock_that_went_back():
    queue = DueQueue(max_hold_s=1.0)
    queue.put([100.0, 100.001, 0.2], [b"old1\n", b"old2\n", b"new\n"])
    assert queue.take(0.0) == b"old1\nold2\n"  # due 100 s ahead: the clock restarted
    assert queue.take(0.1) == b""  # 0.2 s ahead is within the hold
    assert queue.take(0.2) == b"new\n"


def test_paced_fake_writes_each_frame_when_its_clock_reaches_the_due_time(tmp_path):
    link = tmp_path / "ttyADC"
    clock = ManualClock(0.0)
    with PtyAdcDevice(link, tx_buffer_bytes=1 << 16, clock=clock) as dev, AdcStreamReader(
        link, read_timeout_s=0.02
    ) as reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, WAIT_S)
        due = [1.0 + k * 1e-3 for k in range(100)]
        dev.emit_at(due, [dev.sample_line(k) for k in range(100)])
        assert not reader.wait_for(_count(1), 0.2)  # the clock stands before the first
        clock.t = 1.0495
        assert reader.wait_for(_count(50), WAIT_S)
        assert not reader.wait_for(_count(51), 0.2)  # the 51st is due at 1.050 s
        clock.t = 2.0
        assert reader.wait_for(_count(100), WAIT_S)
        got = reader.drain()
    assert [s.seq for s in got] == list(range(100))
    assert reader.status().stats.missing_samples == 0 and dev.dropped_bytes == 0


def test_paced_fake_drops_whole_frames_beyond_its_buffer_and_needs_a_clock(tmp_path):
    line = format_adc_sample(0, 0, 0)
    with PtyAdcDevice(tmp_path / "a", tx_buffer_bytes=3 * len(line), clock=lambda: 0.0) as dev:
        dev.emit_at([1.0] * 5, [line] * 5)  # not due yet: three fit, two are dropped
        assert dev.dropped_bytes == 2 * len(line)
    with pytest.raises(ValueError, match="tx_buffer_bytes"):
        PtyAdcDevice(tmp_path / "b", clock=lambda: 0.0)
    with PtyAdcDevice(tmp_path / "c") as dev, pytest.raises(ValueError, match="clock"):
        dev.emit_at([0.0], [line])
