"""Bag reader: topics, types and counts, and messages decoded with the project's typestore.

Opens a rosbag2 directory (mcap or sqlite3, split or not) or a single ``.mcap`` / ``.db3``
file. Types unknown to the typestore are taken from the definitions embedded in the bag when
it carries them; otherwise decoding them raises :class:`UnknownMessageTypeError`.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import apsw
from rosbags.interfaces import Connection, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.errors import (
    BagError,
    BagFormatError,
    BagNotClosedError,
    BagNotFoundError,
    EmptyTopicError,
    UnknownMessageTypeError,
    UnknownTopicError,
)
from robochlam_nodes.bags.messages import deserialize
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE

# What a damaged storage file raises from inside rosbags (bad records, short reads, bad SQL;
# rosbags reads sqlite3 through apsw).
_STORAGE_ERRORS = (
    ReaderError,
    struct.error,
    sqlite3.DatabaseError,
    apsw.Error,
    EOFError,
    OSError,
    KeyError,
    IndexError,
    ValueError,
    AssertionError,
    OverflowError,  # a damaged length field: a read of more bytes than an index can hold
)


@dataclass(frozen=True, slots=True)
class TopicSummary:
    """One topic of a bag.

    Attributes:
        name: Topic name.
        msgtype: "pkg/msg/Type".
        count: Messages on the topic.
        qos: Offered QoS profiles recorded for it.
        has_definition: True when the bag embeds the message definition.
    """

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...]
    has_definition: bool


@dataclass(frozen=True, slots=True)
class RawBagMessage:
    """One serialized message: topic, bag timestamp [ns], CDR bytes, type."""

    topic: str
    t_ns: int
    raw: bytes
    msgtype: str


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One decoded message: topic, bag timestamp [ns], the message object, type."""

    topic: str
    t_ns: int
    msg: Any
    msgtype: str


class BagReader:
    """Read a bag written by :class:`~robochlam_nodes.bags.writer.BagRecorder` or rosbag2.

    Args:
        path: Bag directory, or a single ``.mcap`` / ``.db3`` storage file.
        typestore: Typestore for decoding; None uses the project's (Jazzy + robochlam_msgs).

    Raises:
        BagNotFoundError: On :meth:`open` if the path does not exist or holds no bag.
        BagFormatError: On :meth:`open` or while reading if the bag is malformed or truncated.
    """

    def __init__(self, path: str | Path, typestore: Typestore | None = None) -> None:
        self.path = Path(path)
        self._base_store = typestore
        self._store: Typestore | None = None
        self._reader: Reader | None = None
        self._ros1 = False
        self._ros1_source: Typestore | None = None
        self._converters: dict[str, Any] = {}

    def open(self) -> BagReader:
        """Open the bag and check its metadata and storage files."""
        if not self.path.exists():
            raise BagNotFoundError(f"bag {self.path} does not exist")
        if self.path.suffix == ".bag" and self.path.is_file():
            return self._open_ros1()
        if self.path.is_dir() and not (self.path / "metadata.yaml").exists():
            if _holds_storage(self.path):
                raise BagNotClosedError(
                    f"bag {self.path} was not closed (no metadata.yaml; was the recorder "
                    f"killed?): run 'robochlam repair {self.path}'"
                )
            raise BagNotFoundError(
                f"{self.path} is not a rosbag2 bag: it has no metadata.yaml"
            )
        try:
            reader = Reader(self.path)
            reader.open()
        except FileNotFoundError as exc:
            raise BagNotFoundError(f"cannot open bag {self.path}: {exc}") from None
        except BagError:
            raise
        except _STORAGE_ERRORS as exc:
            raise BagFormatError(
                f"bag {self.path} is malformed or truncated ({type(exc).__name__}: {exc}): "
                f"run 'robochlam repair {self.path}'"
            ) from None
        self._reader = reader
        self._store = self._build_store(reader.connections)
        return self

    def close(self) -> None:
        """Close the bag (idempotent)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- metadata ----------------------------------------------------------------------------

    @property
    def typestore(self) -> Typestore:
        """The typestore used to decode (project types plus any embedded in the bag)."""
        self._check_open()
        assert self._store is not None
        return self._store

    @property
    def message_count(self) -> int:
        """Messages in the bag."""
        return self._open_reader().message_count

    @property
    def start_ns(self) -> int:
        """Timestamp of the first message [ns] (0 for an empty bag)."""
        reader = self._open_reader()
        return reader.start_time if reader.message_count else 0

    @property
    def end_ns(self) -> int:
        """Timestamp just after the last message [ns] (0 for an empty bag)."""
        reader = self._open_reader()
        return reader.end_time if reader.message_count else 0

    def topics(self) -> dict[str, TopicSummary]:
        """Every topic of the bag with its type, message count and QoS."""
        reader = self._open_reader()
        out: dict[str, TopicSummary] = {}
        for name, info in sorted(reader.topics.items()):
            conns = info.connections
            qos: list[Qos] = []
            for conn in conns:
                qos.extend(getattr(conn.ext, "offered_qos_profiles", []) or [])
            out[name] = TopicSummary(
                name=name,
                msgtype=info.msgtype or conns[0].msgtype,
                count=int(info.msgcount),
                qos=tuple(qos),
                has_definition=info.msgdef.format != MessageDefinitionFormat.NONE,
            )
        return out

    def require(self, topic: str) -> TopicSummary:
        """The summary of ``topic``, which must exist and hold messages.

        Raises:
            UnknownTopicError: If the bag has no such topic.
            EmptyTopicError: If it holds no message.
        """
        topics = self.topics()
        if topic not in topics:
            raise UnknownTopicError(
                f"bag {self.path} has no topic {topic!r}; it has: {', '.join(topics) or 'none'}"
            )
        if topics[topic].count == 0:
            raise EmptyTopicError(f"topic {topic!r} in bag {self.path} holds no messages")
        return topics[topic]

    def find_topic(self, relative_name: str, msgtype: str) -> str | None:
        """The topic ending in ``relative_name`` with type ``msgtype`` (None if absent).

        A rig's namespace may differ from /robochlam, so topics match by suffix; when several
        match, /robochlam/<relative_name> wins, then the shortest name.
        """
        relative_name = relative_name.strip("/")
        matches = [
            t.name
            for t in self.topics().values()
            if t.msgtype == msgtype
            and (t.name.strip("/") == relative_name or t.name.endswith("/" + relative_name))
        ]
        if not matches:
            return None
        preferred = f"{DEFAULT_NAMESPACE}/{relative_name}"
        return preferred if preferred in matches else min(matches, key=len)

    # -- messages ----------------------------------------------------------------------------

    def iter_raw(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[RawBagMessage]:
        """Serialized messages in bag order, optionally of some topics and a time range.

        Raises:
            UnknownTopicError: If a requested topic is not in the bag.
            BagFormatError: If a storage file is damaged.
        """
        reader = self._open_reader()
        conns = self._connections(topics)
        try:
            for conn, t_ns, raw in reader.messages(conns, start=start_ns, stop=stop_ns):
                if not isinstance(raw, bytes | bytearray | memoryview):
                    # A damaged sqlite3 cell: bytes(an int) would be that many zero bytes.
                    raise BagFormatError(
                        f"bag {self.path} is damaged: the message on {conn.topic!r} at t = "
                        f"{int(t_ns)} ns holds a {type(raw).__name__}, not bytes"
                    )
                data = self._ros1_to_cdr(conn, raw) if self._ros1 else raw
                yield RawBagMessage(conn.topic, int(t_ns), bytes(data), conn.msgtype)
        except _STORAGE_ERRORS as exc:
            raise BagFormatError(
                f"bag {self.path} is damaged while reading: {type(exc).__name__}: {exc}"
            ) from None

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Decoded messages in bag order.

        Raises:
            UnknownTopicError: If a requested topic is not in the bag.
            UnknownMessageTypeError: If a message's type has no definition.
            BagFormatError: If a storage file is damaged or a message does not decode.
        """
        store = self.typestore
        for item in self.iter_raw(topics, start_ns, stop_ns):
            yield BagMessage(item.topic, item.t_ns, self._decode(store, item), item.msgtype)

    def decode(self, item: RawBagMessage) -> Any:
        """Decode one serialized message of this bag (see :meth:`messages` for the errors)."""
        return self._decode(self.typestore, item)

    def _decode(self, store: Typestore, item: RawBagMessage) -> Any:
        if item.msgtype not in store.types:
            raise UnknownMessageTypeError(
                f"topic {item.topic!r} has type {item.msgtype!r}, which neither the typestore "
                "nor the bag defines"
            )
        try:
            return deserialize(item.raw, item.msgtype, store)
        except (SerdeError, struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:
            raise BagFormatError(
                f"message on {item.topic!r} at t = {item.t_ns} ns does not decode as "
                f"{item.msgtype}: {type(exc).__name__}: {exc}"
            ) from None

    # -- internals ---------------------------------------------------------------------------

    def _open_ros1(self) -> BagReader:
        from rosbags.rosbag1 import Reader as Ros1Reader
        from rosbags.rosbag1 import ReaderError as Ros1ReaderError

        try:
            reader = Ros1Reader(self.path)
            reader.open()
        except (Ros1ReaderError, *_STORAGE_ERRORS) as exc:
            raise BagFormatError(
                f"ROS 1 bag {self.path} cannot be read: {type(exc).__name__}: {exc}"
            ) from None
        source = _rosbags_typestore(Stores.ROS1_NOETIC)
        for conn in reader.connections:
            try:
                source.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            except (ValueError, KeyError, TypeError):
                continue  # such a topic fails with a clear error only if it is read
        self._reader = reader  # type: ignore[assignment]
        self._ros1_source = source
        self._ros1 = True
        self._store = self._base_store or get_typestore()
        return self

    @property
    def is_ros1(self) -> bool:
        """True for a ROS 1 ``.bag`` (its messages are handed out converted to ROS 2 CDR)."""
        return self._ros1

    def _ros1_to_cdr(self, conn: Connection, raw: bytes | memoryview) -> memoryview:
        """ROS 2 CDR bytes of a ROS 1 message (the header's seq dropped, as rosbags converts)."""
        from rosbags.convert.converter import generate_message_converter

        convert = self._converters.get(conn.msgtype)
        if convert is None:
            store = self.typestore
            assert self._ros1_source is not None
            if conn.msgtype not in store.types or conn.msgtype not in self._ros1_source.types:
                raise UnknownMessageTypeError(
                    f"topic {conn.topic!r} of ROS 1 bag {self.path} has type {conn.msgtype!r}, "
                    "which the ROS 2 typestore does not define"
                )
            convert = generate_message_converter(
                self._ros1_source, store, conn.msgtype, conn.msgtype, {},
                src_is2=False, dst_is2=True,
            )
            self._converters[conn.msgtype] = convert
        try:
            return convert(raw)
        except (SerdeError, struct.error, IndexError, ValueError, KeyError) as exc:
            raise BagFormatError(
                f"message on {conn.topic!r} does not decode as ROS 1 {conn.msgtype}: {exc}"
            ) from None

    def _check_open(self) -> None:
        if self._reader is None:
            raise BagError(f"bag {self.path} is not open; use BagReader as a context manager")

    def _open_reader(self) -> Reader:
        self._check_open()
        assert self._reader is not None
        return self._reader

    def _connections(self, topics: Iterable[str] | None) -> list[Connection]:
        reader = self._open_reader()
        if topics is None:
            return list(reader.connections)
        wanted = list(dict.fromkeys(topics))
        known = {c.topic for c in reader.connections}
        if missing := [t for t in wanted if t not in known]:
            raise UnknownTopicError(
                f"bag {self.path} has no topic {', '.join(map(repr, missing))}; it has: "
                f"{', '.join(sorted(known)) or 'none'}"
            )
        return [c for c in reader.connections if c.topic in wanted]

    def _build_store(self, connections: list[Connection]) -> Typestore:
        base = self._base_store or get_typestore()
        missing = [
            c
            for c in connections
            if c.msgtype not in base.types
            and c.msgdef.format == MessageDefinitionFormat.MSG
            and c.msgdef.data.strip()
        ]
        if not missing:
            return base
        # A private store, so that a bag's foreign types never leak into the shared one.
        store = _rosbags_typestore(Stores.ROS2_JAZZY)
        store.register({k: v for k, v in base.fielddefs.items() if k not in store.types})
        for conn in missing:
            try:
                store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            except (ValueError, KeyError, TypeError) as exc:
                raise BagFormatError(
                    f"embedded definition of {conn.msgtype!r} in {self.path} does not parse: {exc}"
                ) from None
        return store


def _holds_storage(path: Path) -> bool:
    """True for a directory holding rosbag2 storage files (finished or not)."""
    suffixes = (".mcap", ".db3")
    return any(p.suffix in suffixes for p in path.iterdir()) or any(
        (d / f"{d.name}{s}").is_file() for d in path.iterdir() if d.is_dir() for s in suffixes
    )
