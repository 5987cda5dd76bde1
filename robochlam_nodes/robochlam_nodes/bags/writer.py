"""Recorder core: writes serialized CDR bytes (as rclpy delivers them with ``raw=True``) to a bag.

Layout on disk: one rosbag2 directory (version 9) holding one or more storage files
``<name>_<i>.mcap`` (or ``.db3``) and one ``metadata.yaml`` that lists them, as rosbag2's own
recorder splits. rosbags' ``Reader`` opens it and yields the files' messages in order. Every
storage file carries the message definitions (robochlam_msgs included) and each topic's offered
QoS profiles.

Crash safety: the storage of the open file is finished only by :meth:`BagRecorder.close`, so a
process must reach ``close()`` when it is asked to stop. Two signal-safe paths exist:

* a :class:`StopFlag` installed as the SIGINT/SIGTERM handler only records the request; the
  writing loop sees it and calls ``close()`` from normal code;
* a signal handler may also call ``close()`` directly: if the signal interrupted a storage
  operation (``write()``, ``add_topic()``) on the same thread, the close is deferred to the end
  of that operation, so no half-written record ever reaches the file; from another thread it
  waits for the operation. Writes after the close raise :class:`RecorderClosedError`.

Files finished by a split are listed in ``metadata.yaml`` at once, so they stay readable even if
the process is killed without a chance to close. The open file is flushed at least every
``flush_period_s`` (mcap: the open chunk is closed and the file synced; sqlite3: the transaction
is committed), on the next write or on :meth:`BagRecorder.flush_if_due` from a timer, so a
SIGKILL or a power cut loses at most that last span; ``robochlam repair`` (:mod:`.repair`) then
rebuilds the footer of the cut file and the bag's ``metadata.yaml``.

Digests: beside the storage files the recorder writes ``robochlam_digests.tsv``
(:mod:`.digests`), one CRC-32 per message and per topic definition, flushed before each flush
of the storage, so that every recorded byte can be checked later whatever the storage (sqlite3
has no CRC of its own).
"""

from __future__ import annotations

import shutil
import signal
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Literal

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from robochlam_nodes.bags.digests import DigestWriter, sidecar_path
from robochlam_nodes.bags.errors import BagError, BagWriteError, UnknownMessageTypeError
from robochlam_nodes.bags.storage import DurableMcapWriter, DurableWriter
from robochlam_nodes.bags.typestore import get_typestore

BAG_VERSION: Literal[9] = 9
_STORAGES: dict[str, tuple[StoragePlugin, str]] = {
    "mcap": (StoragePlugin.MCAP, ".mcap"),
    "sqlite3": (StoragePlugin.SQLITE3, ".db3"),
}
# Per-message bytes on disk besides the payload (mcap record header + message index entry),
# used only to decide when a size split is due.
_RECORD_OVERHEAD_BYTES = 40
#: Default longest span [s] of messages that a kill of the recorder may lose.
FLUSH_PERIOD_S = 0.5

QosSpec = str | Qos | Mapping[str, Any] | Sequence[Qos | Mapping[str, Any]]


class RecorderClosedError(BagWriteError):
    """A write after the recorder was closed (for instance by a signal handler)."""


def qos_profile(
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
    liveliness: str = "automatic",
) -> Qos:
    """One offered QoS profile, as recorded in the bag metadata (rosbag2 version 9).

    Args:
        reliability: "reliable", "best_effort", "system_default".
        durability: "volatile", "transient_local", "system_default".
        history: "keep_last", "keep_all", "system_default".
        depth: History depth (>= 0).
        liveliness: "automatic", "manual_by_topic", "system_default".

    Returns:
        A rosbags ``Qos`` record with infinite deadline, lifespan and lease.

    Raises:
        ValueError: For an unknown policy name or a negative depth.
    """
    if depth < 0:
        raise ValueError(f"depth must be >= 0, got {depth}")

    def pick(enum: Any, name: str, value: str) -> Any:
        try:
            return enum.__members__[value.upper()]
        except KeyError:
            allowed = ", ".join(m.lower() for m in enum.__members__ if m != "UNKNOWN")
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}") from None

    infinite = QosTime(sec=0, nsec=0)
    return Qos(
        history=pick(QosHistory, "history", history),
        depth=int(depth),
        reliability=pick(QosReliability, "reliability", reliability),
        durability=pick(QosDurability, "durability", durability),
        deadline=infinite,
        lifespan=infinite,
        liveliness=pick(QosLiveliness, "liveliness", liveliness),
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


def _normalize_qos(spec: QosSpec) -> list[Qos]:
    if isinstance(spec, Qos):
        return [spec]
    if isinstance(spec, Mapping):
        spec = [spec]
    if isinstance(spec, str):
        if not spec.strip():
            return []
        try:
            return parse_qos(spec)
        except ReaderError as exc:
            raise ValueError(f"offered_qos_profiles is not valid QoS YAML: {exc}") from None
    items = list(spec)
    try:
        return [x if isinstance(x, Qos) else parse_qos([dict(x)])[0] for x in items]  # type: ignore[list-item]
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"offered_qos_profiles entries must be Qos or dicts: {exc}") from None


class StopFlag:
    """A stop request that a SIGINT/SIGTERM handler may set (it only stores a bool).

    Use as a context manager to install it for the given signals and restore the previous
    handlers on exit; the writing loop checks ``if flag:`` and closes the recorder.
    """

    def __init__(self, signals: Iterable[signal.Signals] = (signal.SIGINT, signal.SIGTERM)):
        self._signals = tuple(signals)
        self._previous: dict[signal.Signals, Any] = {}
        self.signal_number: int | None = None
        self._set = False

    def set(self, signum: int | None = None, _frame: FrameType | None = None) -> None:
        """Record the stop request (the signal handler)."""
        self._set = True
        self.signal_number = signum

    def __bool__(self) -> bool:
        return self._set

    def __enter__(self) -> StopFlag:
        for sig in self._signals:
            self._previous[sig] = signal.signal(sig, self.set)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


@dataclass(slots=True)
class _Topic:
    name: str
    msgtype: str
    msgdef: str
    rihs01: str
    qos: list[Qos]
    count: int = 0


@dataclass(slots=True)
class FileInfo:
    """One storage file as ``metadata.yaml`` lists it (times [ns])."""

    path: str
    start_ns: int
    end_ns: int
    count: int


@dataclass(slots=True)
class _Part:
    index: int
    writer: DurableWriter
    file_name: str
    connections: dict[str, Any] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int = 0
    count: int = 0
    bytes: int = 0


class BagRecorder:
    """Writes raw serialized messages to a rosbag2 bag, optionally split by size or duration.

    Args:
        path: Bag directory to create (must not exist).
        storage: "mcap" (default) or "sqlite3".
        split_size_bytes: Start a new storage file once the current one holds about this many
            bytes of messages (None: no size split).
        split_duration_s: Start a new storage file once the current one spans this many
            seconds of message timestamps (None: no duration split).
        typestore: Typestore giving the message definitions; None uses :func:`get_typestore`.
        flush_period_s: Longest time [s] between flushes of the open file (what a kill loses).
        sync: ``fsync`` the mcap file on each flush (survives a power cut, not only a kill).
        clock: Monotonic clock [s] deciding when a flush is due (injected by tests).

    Example:
        >>> with BagRecorder(path) as bag:  # doctest: +SKIP
        ...     bag.add_topic("/robochlam/thrust/measured", "geometry_msgs/msg/WrenchStamped")
        ...     bag.write("/robochlam/thrust/measured", stamp_ns, raw_bytes)
    """

    def __init__(
        self,
        path: str | Path,
        storage: Literal["mcap", "sqlite3"] = "mcap",
        split_size_bytes: int | None = None,
        split_duration_s: float | None = None,
        typestore: Typestore | None = None,
        flush_period_s: float = FLUSH_PERIOD_S,
        sync: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if storage not in _STORAGES:
            raise ValueError(f"storage must be one of {', '.join(_STORAGES)}, got {storage!r}")
        if split_size_bytes is not None and split_size_bytes <= 0:
            raise ValueError(f"split_size_bytes must be > 0 B, got {split_size_bytes}")
        if split_duration_s is not None and not split_duration_s > 0.0:
            raise ValueError(f"split_duration_s must be > 0 s, got {split_duration_s}")
        if not 0.0 < flush_period_s <= 60.0:
            raise ValueError(f"flush_period_s must be in (0, 60] s, got {flush_period_s}")
        self.path = Path(path)
        self.flush_period_s = float(flush_period_s)
        self._sync = sync
        self._clock = clock
        self._last_flush = clock()
        self._dirty = False
        self.storage = storage
        self.split_size_bytes = split_size_bytes
        self.split_duration_ns = (
            None if split_duration_s is None else round(split_duration_s * 1e9)
        )
        self._typestore = typestore or get_typestore()
        self._topics: dict[str, _Topic] = {}
        self._files: list[FileInfo] = []
        self._part: _Part | None = None
        self._digests: DigestWriter | None = None
        # Re-entrant, so that a signal handler interrupting this thread inside write() can still
        # enter close(); ``_in_storage`` then tells it to defer (see close()).
        self._lock = threading.RLock()
        self._in_storage = False
        self._close_pending = False
        self._opened = False
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------------

    def open(self) -> BagRecorder:
        """Create the bag directory and the first storage file.

        Raises:
            BagWriteError: If the path exists or cannot be created, or the recorder was used.
        """
        if self._opened:
            raise BagWriteError(f"recorder for {self.path} was already opened")
        if self.path.exists():
            raise BagWriteError(f"{self.path} exists already; a recorder only creates new bags")
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagWriteError(f"cannot create bag directory {self.path}: {exc}") from None
        self._opened = True
        try:
            self._digests = DigestWriter(sidecar_path(self.path))
        except BagError as exc:
            raise BagWriteError(str(exc)) from None
        self._start_part(0)
        return self

    def __enter__(self) -> BagRecorder:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has finished the bag."""
        return self._closed

    def close(self) -> None:
        """Finish the open storage file and write ``metadata.yaml``; idempotent.

        Safe to call from a signal handler: if the handler interrupted :meth:`write` on this
        thread, the close happens when that write returns.
        """
        if self._closed or not self._opened:
            return
        with self._lock:
            if self._in_storage:
                # This thread was interrupted inside a storage operation (we hold the RLock
                # re-entrantly): finishing the file now could cut a record in half.
                self._close_pending = True
                return
            self._in_storage = True
            try:
                self._close_locked()
            finally:
                self._in_storage = False

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._finish_part()
        if self._digests is not None:
            self._digests.close()
        self._write_metadata()
        self._closed = True

    # -- topics and messages -----------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, offered_qos_profiles: QosSpec = ()) -> None:
        """Declare a topic before writing to it.

        Args:
            topic: Full topic name, e.g. "/robochlam/thrust/measured".
            msgtype: "pkg/msg/Type" (the "pkg/Type" short form is accepted).
            offered_qos_profiles: The publishers' QoS: rosbags ``Qos`` records (see
                :func:`qos_profile`), dicts in rosbag2 metadata form, or the YAML string that
                rosbag2 stores; recorded per topic in the metadata and in each storage file.

        Raises:
            UnknownMessageTypeError: If the typestore has no definition of ``msgtype``.
            BagWriteError: If the topic was added with another type or the recorder is closed.
            ValueError: If the QoS profiles cannot be parsed.
        """
        msgtype = _full_type_name(msgtype)
        self._require_open()
        if msgtype not in self._typestore.types:
            raise UnknownMessageTypeError(
                f"unknown message type {msgtype!r} for topic {topic!r}: the typestore has no "
                "definition for it"
            )
        qos = _normalize_qos(offered_qos_profiles)
        with self._lock:
            if self._closed:
                raise RecorderClosedError(f"recorder for {self.path} is closed")
            if (known := self._topics.get(topic)) is not None:
                if known.msgtype != msgtype:
                    raise BagWriteError(
                        f"topic {topic!r} was added as {known.msgtype}, not {msgtype}"
                    )
                return
            msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
            rihs01 = self._typestore.hash_rihs01(msgtype)
            self._in_storage = True
            try:
                self._topics[topic] = _Topic(topic, msgtype, msgdef, rihs01, qos)
                if self._digests is not None:
                    self._digests.add_topic(topic, msgtype, msgdef, qos)
                assert self._part is not None
                self._add_connection(self._part, self._topics[topic])
                self._dirty = True
            finally:
                self._in_storage = False
                if self._close_pending:
                    self.close()

    def write(self, topic: str, timestamp_ns: int, raw: bytes | bytearray | memoryview) -> None:
        """Write one serialized message (CDR bytes, as rclpy delivers with ``raw=True``).

        Args:
            topic: A topic declared with :meth:`add_topic`.
            timestamp_ns: Receive time [ns] (rosbag2's message timestamp).
            raw: The serialized message.

        Raises:
            RecorderClosedError: If the recorder was closed (e.g. by a signal handler).
            BagWriteError: If the topic was not added or the storage write fails.
        """
        if self._closed:
            raise RecorderClosedError(f"recorder for {self.path} is closed")
        with self._lock:
            self._in_storage = True
            try:
                self._write_locked(topic, int(timestamp_ns), raw)
            finally:
                self._in_storage = False
                if self._close_pending:
                    self.close()

    def _write_locked(
        self, topic: str, timestamp_ns: int, raw: bytes | bytearray | memoryview
    ) -> None:
        if self._closed:
            raise RecorderClosedError(f"recorder for {self.path} is closed")
        if not self._opened:
            raise BagWriteError("recorder is not open; use it as a context manager or open()")
        info = self._topics.get(topic)
        if info is None:
            raise BagWriteError(f"topic {topic!r} was not added; call add_topic first")
        if timestamp_ns < 0:
            raise BagWriteError(f"timestamp_ns must be >= 0, got {timestamp_ns}")
        part = self._part
        assert part is not None
        if part.count and self._split_due(part, timestamp_ns):
            self._finish_part()
            self._write_metadata()
            part = self._start_part(part.index + 1)
        data = bytes(raw)
        try:
            part.writer.write(part.connections[topic], timestamp_ns, data)
        except WriterError as exc:
            raise BagWriteError(f"cannot write to {self.path}: {exc}") from None
        if self._digests is not None:
            self._digests.add(topic, timestamp_ns, data)
        part.count += 1
        self._dirty = True
        part.bytes += len(data) + _RECORD_OVERHEAD_BYTES
        part.start_ns = timestamp_ns if part.start_ns is None else min(part.start_ns, timestamp_ns)
        part.end_ns = max(part.end_ns, timestamp_ns)
        info.count += 1
        if self._clock() - self._last_flush >= self.flush_period_s:
            self._flush_locked()

    def flush_if_due(self) -> bool:
        """Flush the open file if the flush period has passed since the last flush.

        For a timer of the writing process, so that the last messages before a quiet spell are
        also made durable. Returns True when it flushed.
        """
        if self._closed or not self._opened:
            return False
        with self._lock:
            if self._in_storage or self._closed:
                return False
            if self._clock() - self._last_flush < self.flush_period_s:
                return False
            self._in_storage = True
            try:
                self._flush_locked()
            finally:
                self._in_storage = False
                if self._close_pending:
                    self.close()
            return True

    def _flush_locked(self) -> None:
        self._last_flush = self._clock()
        if not self._dirty or self._part is None:
            return
        try:
            # Digests first: after a kill they cover at least what the storage holds.
            if self._digests is not None:
                self._digests.flush(self._sync)
            self._part.writer.flush(self._sync)
        except (OSError, sqlite3.Error) as exc:
            raise BagWriteError(f"cannot flush {self.path}: {exc}") from None
        self._dirty = False

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return {name: t.count for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written in total so far."""
        return sum(t.count for t in self._topics.values())

    @property
    def files(self) -> list[Path]:
        """Storage files finished so far (all of them after :meth:`close`)."""
        return [self.path / f.path for f in self._files]

    # -- internals ---------------------------------------------------------------------------

    def _require_open(self) -> None:
        if not self._opened:
            raise BagWriteError("recorder is not open; use it as a context manager or open()")
        if self._closed:
            raise RecorderClosedError(f"recorder for {self.path} is closed")

    def _split_due(self, part: _Part, timestamp_ns: int) -> bool:
        if self.split_size_bytes is not None and part.bytes >= self.split_size_bytes:
            return True
        return (
            self.split_duration_ns is not None
            and part.start_ns is not None
            and timestamp_ns - part.start_ns >= self.split_duration_ns
        )

    def _start_part(self, index: int) -> _Part:
        plugin, suffix = _STORAGES[self.storage]
        stem = f"{self.path.name}_{index}"
        writer = DurableWriter(self.path / stem, version=BAG_VERSION, storage_plugin=plugin)
        try:
            writer.open()
        except WriterError as exc:
            raise BagWriteError(f"cannot open storage in {self.path}: {exc}") from None
        part = _Part(index=index, writer=writer, file_name=stem + suffix)
        if isinstance(writer.storage, DurableMcapWriter) and self._digests is not None:
            writer.storage.before_chunk = self._digests.flush
        for info in self._topics.values():
            self._add_connection(part, info)
        self._part = part
        self._dirty = True
        return part

    def _add_connection(self, part: _Part, info: _Topic) -> None:
        try:
            part.connections[info.name] = part.writer.add_connection(
                info.name,
                info.msgtype,
                msgdef=info.msgdef,
                rihs01=info.rihs01,
                offered_qos_profiles=info.qos,
            )
        except WriterError as exc:
            raise BagWriteError(f"cannot add topic {info.name!r}: {exc}") from None

    def _finish_part(self) -> None:
        part, self._part = self._part, None
        if part is None:
            return
        try:
            part.writer.close()
        except (WriterError, OSError) as exc:
            raise BagWriteError(f"cannot finish storage file in {self.path}: {exc}") from None
        inner = self.path / part.file_name.rsplit(".", 1)[0]
        (inner / part.file_name).replace(self.path / part.file_name)
        shutil.rmtree(inner)
        start = part.start_ns if part.start_ns is not None else 0
        self._files.append(FileInfo(part.file_name, start, part.end_ns, part.count))

    def _write_metadata(self) -> None:
        # Called only while no storage file is open, so every count is in a finished file.
        per_topic = self.counts
        topics = [
            TopicEntry(t.name, t.msgtype, tuple(t.qos), t.rihs01, per_topic.get(t.name, 0))
            for t in self._topics.values()
        ]
        write_metadata(self.path, self.storage, self._files, topics)


@dataclass(frozen=True, slots=True)
class TopicEntry:
    """One topic as ``metadata.yaml`` lists it (its offered QoS profiles as rosbags records)."""

    name: str
    msgtype: str
    qos: tuple[Qos, ...]
    rihs01: str
    count: int


def write_metadata(
    path: Path, storage: str, files: Sequence[FileInfo], topics: Sequence[TopicEntry]
) -> None:
    """Write (atomically) the rosbag2 version 9 ``metadata.yaml`` of the bag directory ``path``."""
    count = sum(f.count for f in files)
    with_messages = [f for f in files if f.count]
    start = min((f.start_ns for f in with_messages), default=0)
    end = max((f.end_ns for f in with_messages), default=0)
    metadata = {
        "rosbag2_bagfile_information": {
            "version": BAG_VERSION,
            "storage_identifier": storage,
            "relative_file_paths": [f.path for f in files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(list(t.qos)),
                        "type_description_hash": t.rihs01,
                    },
                    "message_count": t.count,
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                    "duration": {"nanoseconds": max(0, f.end_ns - f.start_ns)},
                    "message_count": f.count,
                }
                for f in files
            ],
            "custom_data": None,
            "ros_distro": "jazzy",
        }
    }
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    text = StringIO()
    yaml.dump(metadata, text)
    target = path / "metadata.yaml"
    tmp = target.with_suffix(".yaml.tmp")
    tmp.write_text(text.getvalue(), "utf8")
    tmp.replace(target)


def _full_type_name(msgtype: str) -> str:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype
