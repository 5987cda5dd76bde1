"""Storage files that survive a kill, and a record-level mcap scanner that checks and salvages them.

Writers (used by :class:`~robochlam_nodes.bags.writer.BagRecorder` through
:class:`DurableWriter`):

* :class:`DurableMcapWriter` writes every chunk with the CRC-32 of its records (rosbags' writer
  leaves it 0, "not computed") and :meth:`~DurableMcapWriter.flush` closes the open chunk and
  hands the file to the operating system (``fsync``), so a SIGKILL or a power cut loses only
  what arrived after the last flush;
* :class:`DurableSqlite3Writer` commits its transaction on :meth:`~DurableSqlite3Writer.flush`.

Reader side: :func:`scan_mcap` walks an mcap file record by record (the data section, then the
summary), checks each chunk's CRC, counts the messages per channel, and reports every problem
(a truncated tail, a chunk that fails its CRC, a summary that disagrees with the data); with a
``sink`` it also hands out the schemas, channels and messages of the intact chunks, which
:func:`rebuild_mcap` writes into a new, complete file (the repair of a cut-short file).

mcap layout (the parts used here): magic, then records ``opcode u8, length u64, body``; a chunk
(0x06) holds schema (0x03), channel (0x04) and message (0x05) records; message indexes (0x07)
follow each chunk; DataEnd (0x0F) closes the data section; the summary repeats schemas and
channels and holds chunk indexes (0x08) and statistics (0x0B); a footer (0x02) and the magic
end the file.
"""

from __future__ import annotations

import mmap
import os
import sqlite3
import struct
from binascii import crc32
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapWriter,
    PendingChunk,
    Schema,
    write_channel,
    write_record,
    write_schema,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0F
# The largest record this scanner accepts; a larger length field is damage, not data.
_MAX_RECORD_BYTES = 1 << 34


class DurableMcapWriter(McapWriter):
    """rosbags' mcap storage writer with chunk CRCs and an explicit :meth:`flush`.

    ``before_chunk`` (if set) is called before each chunk goes to the file: the recorder
    flushes the digest sidecar there, so that after a kill it lists every message the file holds.
    """

    before_chunk: Callable[[], None] | None = None

    def close_chunk(self) -> None:
        """Write the pending chunk (with the CRC-32 of its records) and its message indexes."""
        if self.before_chunk is not None:
            self.before_chunk()
        data = self.chunk.bio.getvalue()
        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, len(data))
        write_uint32(rec, crc32(data))
        compressed = self.compressor(data)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        write_record(self.bio, OP_CHUNK, rec)
        chunk_end = self.bio.tell()
        offsets: list[tuple[int, int]] = []
        for cid, msgs in self.chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            rec = BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, len(msgs) * 16)
            for ts, offset in msgs:
                write_uint64(rec, ts)
                write_uint64(rec, offset)
            write_record(self.bio, OP_MESSAGE_INDEX, rec)
        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, chunk_start)
        write_uint64(rec, chunk_end - chunk_start)
        write_uint32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            write_uint16(rec, cid)
            write_uint64(rec, offset)
        write_uint64(rec, self.bio.tell() - chunk_end)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        write_uint64(rec, len(data))
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def flush(self, sync: bool = True) -> None:
        """Close the open chunk (if it holds anything) and push the file to the disk."""
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio.flush()
        if sync:
            os.fsync(self.bio.fileno())


class DurableSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage writer with an explicit :meth:`flush` (a commit).

    The connection may be used from any thread (a flush timer, a signal-time close): the
    recorder serializes every call with its own lock.
    """

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression == CompressionMode.STORAGE:
            raise WriterError("SQLITE3 writer does not support storage-side compression.")
        self.path = path / f"{path.name}.db3"
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True, check_same_thread=False)
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()

    def flush(self, sync: bool = True) -> None:
        """Commit the messages written so far (sqlite's commit is durable by default)."""
        del sync
        self.conn.commit()


class DurableWriter(Writer):
    """rosbags' rosbag2 Writer using the durable storage writers of this module."""

    STORAGE_PLUGINS = {  # type: ignore[assignment]  # noqa: RUF012
        StoragePlugin.SQLITE3: DurableSqlite3Writer,
        StoragePlugin.MCAP: DurableMcapWriter,
    }

    def flush(self, sync: bool = True) -> None:
        """Make every message written so far survive a kill of the process."""
        if self.storage is not None:
            self.storage.flush(sync)  # type: ignore[attr-defined]


# -- scanning ----------------------------------------------------------------------------------


class McapChannel(NamedTuple):
    """A channel record: id, schema id, topic, message encoding, raw metadata map bytes."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: bytes


class McapSchema(NamedTuple):
    """A schema record: id, name (the message type), encoding, definition text."""

    id: int
    name: str
    encoding: str
    data: str


class McapChunk(NamedTuple):
    """Where a chunk sits and what it says of itself (for the summary cross-check)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    crc: int
    intact: bool


class McapSink(NamedTuple):
    """Callbacks receiving the content of the intact chunks, in file order."""

    schema: Callable[[McapSchema], None]
    channel: Callable[[McapChannel], None]
    message: Callable[[int, int, bytes], None]


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in one file.

    Attributes:
        path: The file.
        schemas: Schema records by id.
        channels: Channel records by id.
        counts: Messages per channel id in the intact chunks.
        lost: Messages per channel id listed by the message indexes of damaged chunks.
        problems: One sentence per damage found (empty: the file is intact).
        complete: True when the file ends with a DataEnd record, summary, footer and magic.
        chunks: The chunks of the data section.
        crc_chunks: Chunks that carry a CRC (the others could not be checked).
        start_ns: First message time [ns] (0 if none).
        end_ns: Last message time [ns] (0 if none).
    """

    path: Path
    schemas: dict[int, McapSchema] = field(default_factory=dict)
    channels: dict[int, McapChannel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    lost: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    problems: list[str] = field(default_factory=list)
    complete: bool = False
    chunks: list[McapChunk] = field(default_factory=list)
    crc_chunks: int = 0
    start_ns: int = 0
    end_ns: int = 0

    @property
    def message_count(self) -> int:
        """Messages in the intact chunks."""
        return sum(self.counts.values())

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic in the intact chunks."""
        out: dict[str, int] = defaultdict(int)
        for cid, n in self.counts.items():
            out[self.channels[cid].topic if cid in self.channels else f"channel {cid}"] += n
        return dict(out)

    def topic_lost(self) -> dict[str, int]:
        """Messages per topic listed in damaged chunks' indexes."""
        out: dict[str, int] = defaultdict(int)
        for cid, n in self.lost.items():
            out[self.channels[cid].topic if cid in self.channels else f"channel {cid}"] += n
        return dict(out)


class _Cursor:
    """Little-endian reads from a bytes buffer; a short buffer raises ``struct.error``."""

    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes | memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def take(self, fmt: str) -> Any:
        values = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += struct.calcsize(fmt)
        return values[0] if len(values) == 1 else values

    def raw(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.buf):
            raise struct.error(f"{n} bytes wanted at {self.pos}, {len(self.buf) - self.pos} left")
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def string(self) -> str:
        return self.raw(self.take("<I")).decode("utf8")


def _records(buf: bytes | memoryview, start: int, end: int) -> Any:
    """Yield (opcode, body offset, body length) of the records in buf[start:end]."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            raise _Truncated(pos, f"a record header cut short at byte {pos}")
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if length > _MAX_RECORD_BYTES or pos + 9 + length > end:
            raise _Truncated(pos, f"a record of {length} B at byte {pos} runs past the end")
        yield op, pos, pos + 9, length
        pos += 9 + length


def record_offsets(path: str | Path) -> list[tuple[int, int, int]]:
    """(opcode, file offset, body length) of every record of an intact mcap file, in file order.

    The records inside uncompressed chunks are listed after their chunk (with their offsets in
    the file); compressed chunks are listed as one record. For fault injection: where a given
    byte class (a message's payload, its header, a schema) sits in the file.

    Raises:
        ValueError: If the file is not an mcap file or its records run past its end.
    """
    data = Path(path).read_bytes()
    if data[:len(MAGIC)] != MAGIC:
        raise ValueError(f"{path} is not an mcap file")
    out: list[tuple[int, int, int]] = []
    try:
        for op, pos, at, length in _records(data, len(MAGIC), len(data) - len(MAGIC)):
            out.append((op, pos, length))
            if op != OP_CHUNK:
                continue
            (comp_len,) = struct.unpack_from("<I", data, at + 28)
            if comp_len:
                continue
            first = at + 32 + 8
            (size,) = struct.unpack_from("<Q", data, at + 32)
            out += [(o, p, n) for o, p, _, n in _records(data, first, first + size)]
    except _Truncated as exc:
        raise ValueError(f"{path}: {exc}") from None
    return out


class _Truncated(Exception):
    """A record running past the end of its buffer (internal control flow)."""

    def __init__(self, offset: int, text: str) -> None:
        super().__init__(text)
        self.offset = offset


def _schema(body: _Cursor) -> McapSchema:
    sid = body.take("<H")
    name, encoding = body.string(), body.string()
    data = body.raw(body.take("<I")).decode("utf8", errors="replace")
    return McapSchema(sid, name, encoding, data)


def _channel(body: _Cursor) -> McapChannel:
    cid, sid = body.take("<HH")
    topic, encoding = body.string(), body.string()
    return McapChannel(cid, sid, topic, encoding, body.raw(body.take("<I")))


def _chunk_records(scan: McapScan, data: bytes, sink: McapSink | None) -> None:
    for op, _, at, length in _records(data, 0, len(data)):
        body = _Cursor(data[at:at + length])
        if op == OP_SCHEMA:
            schema = _schema(body)
            scan.schemas[schema.id] = schema
            if sink is not None:
                sink.schema(schema)
        elif op == OP_CHANNEL:
            channel = _channel(body)
            scan.channels[channel.id] = channel
            if sink is not None:
                sink.channel(channel)
        elif op == OP_MESSAGE:
            cid, _seq, log_time, _pub = body.take("<HIQQ")
            scan.counts[cid] += 1
            scan.start_ns = log_time if not scan.start_ns else min(scan.start_ns, log_time)
            scan.end_ns = max(scan.end_ns, log_time)
            if sink is not None:
                sink.message(cid, log_time, body.raw(length - 22))


def _open_chunk(buf: memoryview, at: int, length: int) -> tuple[McapChunk, bytes | None, str]:
    body = _Cursor(buf[at:at + length])
    start_ns, end_ns, size, crc = body.take("<QQQI")
    compression = body.string()
    payload = body.raw(body.take("<Q"))
    chunk = McapChunk(at - 9, length + 9, start_ns, end_ns, crc, False)
    if compression:
        try:
            payload = _decompress(payload, compression, size)
        except (ValueError, RuntimeError) as exc:
            return chunk, None, f"does not decompress ({compression}): {exc}"
    if len(payload) != size:
        return chunk, None, f"holds {len(payload)} B instead of {size} B"
    if crc and crc32(payload) != crc:
        return chunk, None, "fails its CRC"
    return chunk._replace(intact=True), payload, ""


def _decompress(payload: bytes, compression: str, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(payload))
    raise ValueError(f"unknown chunk compression {compression!r}")


def _data_section(scan: McapScan, buf: memoryview, sink: McapSink | None) -> int | None:
    """Scan the data section; returns the offset after DataEnd (None if the file is cut)."""
    damaged_chunk: int | None = None
    try:
        for op, _, at, length in _records(buf, len(MAGIC), len(buf)):
            if op == OP_CHUNK:
                chunk, payload, why = _open_chunk(buf, at, length)
                scan.chunks.append(chunk)
                scan.crc_chunks += int(chunk.crc != 0)
                damaged_chunk = None
                if payload is None:
                    damaged_chunk = chunk.offset
                    scan.problems.append(f"chunk at byte {chunk.offset} {why}")
                    continue
                try:
                    _chunk_records(scan, payload, sink)
                except (_Truncated, struct.error, UnicodeDecodeError) as exc:
                    scan.problems.append(f"chunk at byte {chunk.offset} has a bad record: {exc}")
            elif op == OP_MESSAGE_INDEX and damaged_chunk is not None:
                body = _Cursor(buf[at:at + length])
                cid = body.take("<H")
                scan.lost[cid] += body.take("<I") // 16
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                _chunk_records(scan, bytes(buf[at - 9:at + length]), sink)
            elif op == OP_DATA_END:
                return at + length
    except (_Truncated, struct.error, UnicodeDecodeError) as exc:
        scan.problems.append(f"file cut short or damaged after byte {_offset(exc)}: {exc}")
    return None


def _offset(exc: Exception) -> int:
    return exc.offset if isinstance(exc, _Truncated) else -1


def _summary_section(scan: McapScan, buf: memoryview, start: int) -> None:
    """Check the summary's chunk indexes and statistics against the data section."""
    indexed: list[tuple[int, int, int, int]] = []
    stats_count: int | None = None
    footer = False
    try:
        for op, _, at, length in _records(buf, start, len(buf) - len(MAGIC)):
            body = _Cursor(buf[at:at + length])
            if op == OP_CHUNK_INDEX:
                t0, t1, offset, chunk_len = body.take("<QQQQ")
                indexed.append((offset, chunk_len, t0, t1))
            elif op == OP_STATISTICS:
                stats_count = body.take("<Q")
            elif op == OP_FOOTER:
                footer = True
    except (_Truncated, struct.error) as exc:
        scan.problems.append(f"summary damaged: {exc}")
        return
    if not footer or bytes(buf[len(buf) - len(MAGIC):]) != MAGIC:
        scan.problems.append("no footer: the file was not closed")
        return
    actual = [(c.offset, c.length, c.start_ns, c.end_ns) for c in scan.chunks]
    if indexed != actual:
        scan.problems.append(
            f"summary's chunk index ({len(indexed)} entries) disagrees with the "
            f"{len(actual)} chunks of the data section"
        )
    read = scan.message_count + sum(scan.lost.values())
    if stats_count is not None and stats_count != read:
        scan.problems.append(
            f"summary's statistics count {stats_count} messages, the chunks hold {read}"
        )
    scan.complete = not scan.problems


def scan_mcap(path: str | Path, sink: McapSink | None = None) -> McapScan:
    """Walk an mcap file, check it, count its messages and optionally hand out its content.

    Args:
        path: The .mcap file.
        sink: Receives the schemas, channels and messages of the intact chunks, in file order.

    Returns:
        The scan; ``problems`` is empty for an intact, complete file.

    Raises:
        OSError: If the file cannot be read.
    """
    path = Path(path)
    scan = McapScan(path)
    with path.open("rb") as fh:
        if fh.seek(0, os.SEEK_END) < len(MAGIC):
            scan.problems.append("is shorter than the mcap magic")
            return scan
        # Mapped, not read: a bag of camera frames may be larger than the memory.
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
            buf = memoryview(mapped)
            try:
                _scan_buffer(scan, buf, sink)
            finally:
                buf.release()
    return scan


def _scan_buffer(scan: McapScan, buf: memoryview, sink: McapSink | None) -> None:
    if bytes(buf[:len(MAGIC)]) != MAGIC:
        scan.problems.append("does not start with the mcap magic")
        return
    end = _data_section(scan, buf, sink)
    if end is None:
        if not any("cut short" in p for p in scan.problems):
            scan.problems.append("no DataEnd record: the file was not closed")
    else:
        _summary_section(scan, buf, end)


def rebuild_mcap(source: str | Path, target: str | Path, rosbag2_metadata: str = "") -> McapScan:
    """Write the intact content of ``source`` into a new, complete mcap file ``target``.

    Args:
        source: A possibly cut-short or damaged .mcap file.
        target: The file to create (must not exist); its directory must exist.
        rosbag2_metadata: Serialized metadata to embed (rosbag2 stores its own there).

    Returns:
        The scan of ``source`` (what was recovered and what was not).
    """
    target = Path(target)
    staging = target.parent / f".{target.stem}.rebuild"
    staging.mkdir()
    writer = DurableMcapWriter(staging, CompressionMode.NONE)
    written_schemas: set[int] = set()
    channels: dict[int, McapChannel] = {}
    pending: dict[int, McapChannel] = {}

    def add_schema(schema: McapSchema) -> None:
        if schema.id in written_schemas:
            return
        written_schemas.add(schema.id)
        item = Schema(schema.id, schema.name, schema.encoding, schema.data)
        writer.schemas.append(item)
        write_schema(writer.chunk.bio, item)

    def add_channel(channel: McapChannel) -> None:
        if channel.id in channels:
            return
        schema_name = next((s.name for s in writer.schemas if s.id == channel.schema_id), None)
        if schema_name is None:
            pending[channel.id] = channel
            return
        channels[channel.id] = channel
        item = Channel(channel.id, schema_name, channel.topic, channel.message_encoding,
                       channel.metadata)
        writer.channels.append(item)
        writer.channel_stats[channel.id] = 0
        write_channel(writer.chunk.bio, item, writer.schemas)

    def add_message(cid: int, t_ns: int, data: bytes) -> None:
        if cid not in channels:
            return
        writer.write(_ChannelRef(cid), t_ns, data)  # type: ignore[arg-type]

    try:
        scan = scan_mcap(source, McapSink(add_schema, add_channel, add_message))
        writer.close(9, rosbag2_metadata)
        (staging / f"{staging.name}.mcap").replace(target)
    finally:
        for leftover in staging.glob("*"):
            leftover.unlink()
        staging.rmdir()
    return scan


class _ChannelRef(NamedTuple):
    """The one attribute of a rosbags Connection that McapWriter.write reads."""

    id: int
