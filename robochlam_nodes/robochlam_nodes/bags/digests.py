"""Per-message digests of a bag (the sidecar ``robochlam_digests.tsv``) and their check.

Storage without chunk CRCs (sqlite3, mcap written by other tools) cannot tell a flipped bit from
data. :class:`~robochlam_nodes.bags.writer.BagRecorder` therefore writes, beside the storage
files of every bag it records, a text file listing each topic (name, type, CRC-32 of the
message definition and of the offered QoS) and each message (topic, bag time [ns], CRC-32 of
the serialized bytes). :func:`verify_digests` reads the whole bag back and compares: a message
whose bytes, time or topic changed is named (topic, index on its topic, bag time), a message
the sidecar lists that the bag no longer holds is counted, and a changed definition or QoS is
reported per topic. :func:`seal_bag` writes the sidecar of an existing bag the user trusts
(``robochlam repair --seal BAG``). The format is in docs/formats.md ("Message digests").

Messages match by (topic, bag time, CRC-32) as a multiset, so the order in which a storage
returns messages of equal time does not matter. A damaged sidecar line reads as a damaged
message: the bag is then reported damaged, never intact. A recorder killed mid-write may leave
a last line without its newline; that line is ignored.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any
from zlib import crc32

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2.metadata import dump_qos_v9

from robochlam_nodes.bags.errors import BagError

#: File name of the sidecar inside a bag directory.
SIDECAR_NAME = "robochlam_digests.tsv"
#: First line of the sidecar (format name, version, algorithm).
HEADER = "robochlam-digests\t1\tcrc32"
#: Damaged messages named one by one in a report (the rest are counted).
NAMED_MAX = 20


def sidecar_path(bag: str | Path) -> Path:
    """Where the sidecar of the bag directory ``bag`` is."""
    return Path(bag) / SIDECAR_NAME


def text_crc(text: str) -> str:
    """CRC-32 of a text (UTF-8) as 8 hex digits."""
    return f"{crc32(text.encode('utf8')):08x}"


def qos_crc(qos: Iterable[Qos]) -> str:
    """CRC-32 of offered QoS profiles in their rosbag2 version 9 form (as sorted JSON)."""
    return text_crc(json.dumps(dump_qos_v9(list(qos)), sort_keys=True))


class DigestWriter:
    """Writes a sidecar line by line while a bag is recorded (see the module docstring).

    Args:
        path: The sidecar file to create (must not exist).

    Raises:
        BagError: If the file exists or cannot be created.
    """

    def __init__(self, path: Path) -> None:
        try:
            self._fh: IO[str] | None = path.open("x", encoding="utf8", newline="\n")
        except OSError as exc:
            raise BagError(f"cannot create the digest sidecar {path}: {exc}") from None
        self.path = path
        self._ids: dict[str, int] = {}
        self._fh.write(HEADER + "\n")

    def add_topic(self, name: str, msgtype: str, msgdef: str, qos: Iterable[Qos]) -> None:
        """Declare a topic (once; later calls for the same name are ignored)."""
        if name in self._ids or self._fh is None:
            return
        tid = self._ids[name] = len(self._ids)
        self._fh.write(f"topic\t{tid}\t{name}\t{msgtype}\t{text_crc(msgdef)}\t{qos_crc(qos)}\n")

    def add(self, topic: str, t_ns: int, raw: bytes | bytearray | memoryview) -> None:
        """Record the digest of one message of a declared topic."""
        if self._fh is not None:
            self._fh.write(f"{self._ids[topic]}\t{t_ns}\t{crc32(raw):08x}\n")

    def flush(self, sync: bool = False) -> None:
        """Hand the lines written so far to the operating system (and the disk if ``sync``)."""
        if self._fh is not None:
            self._fh.flush()
            if sync:
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Flush and close (idempotent)."""
        fh, self._fh = self._fh, None
        if fh is not None:
            fh.flush()
            os.fsync(fh.fileno())
            fh.close()


@dataclass(frozen=True, slots=True)
class TopicDigest:
    """One topic as the sidecar lists it."""

    name: str
    msgtype: str
    definition_crc: str
    qos_crc: str


@dataclass(slots=True)
class Sidecar:
    """A parsed sidecar: topics, message keys (topic, bag time [ns], CRC) and bad lines."""

    topics: dict[str, TopicDigest] = field(default_factory=dict)
    messages: Counter[tuple[str, int, int]] = field(default_factory=Counter)
    bad_lines: list[int] = field(default_factory=list)


def read_sidecar(path: Path) -> Sidecar:
    """Parse a sidecar file.

    Raises:
        BagError: If the file is not a robochlam digest sidecar (its first line).
    """
    try:
        text = path.read_text("utf8", errors="replace")
    except OSError as exc:
        raise BagError(f"cannot read the digest sidecar {path}: {exc}") from None
    lines = text.split("\n")
    if lines[0] != HEADER:
        raise BagError(f"{path} is not a robochlam digest sidecar (its first line is "
                       f"{lines[0][:40]!r}, not {HEADER!r})")
    # The text after the last newline is a line the writer never finished (a kill): ignored.
    body = lines[1:-1]
    out = Sidecar()
    names: dict[str, str] = {}
    for number, line in enumerate(body, start=2):
        fields = line.split("\t")
        try:
            if fields[0] == "topic" and len(fields) == 6:
                names[fields[1]] = fields[2]
                out.topics[fields[2]] = TopicDigest(fields[2], fields[3], fields[4], fields[5])
                continue
            if len(fields) == 3 and fields[0] in names:
                out.messages[(names[fields[0]], int(fields[1]), int(fields[2], 16))] += 1
                continue
        except ValueError:
            pass
        out.bad_lines.append(number)
    return out


@dataclass(frozen=True, slots=True)
class DamagedMessage:
    """A message whose bytes, bag time or topic no longer match the sidecar."""

    topic: str
    index: int
    t_ns: int

    def describe(self) -> str:
        """``message 12 on /topic (bag time 1700000000.123456789 s)``."""
        seconds, ns = divmod(self.t_ns, 1_000_000_000)
        return f"message {self.index} on {self.topic} (bag time {seconds}.{ns:09d} s)"


@dataclass(slots=True)
class DigestCheck:
    """What :func:`verify_digests` found.

    Attributes:
        checked: Messages read and compared.
        damaged: Messages that match no digest, in bag order.
        missing: Messages per topic the sidecar lists that the bag does not hold.
        topic_problems: Topics whose definition, type or QoS changed, or that the sidecar
            does not list, one sentence each.
        bad_lines: Sidecar lines that do not parse (their messages count as missing).
        read_error: Why reading stopped early (None: the whole bag was read).
        verified: Messages per topic that match their digest.
    """

    checked: int = 0
    damaged: list[DamagedMessage] = field(default_factory=list)
    missing: dict[str, int] = field(default_factory=dict)
    topic_problems: list[str] = field(default_factory=list)
    bad_lines: list[int] = field(default_factory=list)
    read_error: str | None = None
    verified: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every message and topic matches and nothing is missing."""
        return not (self.damaged or self.missing or self.topic_problems or self.bad_lines
                    or self.read_error)

    def damaged_topics(self) -> dict[str, int]:
        """Damaged messages per topic."""
        return dict(Counter(d.topic for d in self.damaged))

    def problems(self) -> list[str]:
        """One sentence per kind of damage (damaged messages named, up to :data:`NAMED_MAX`)."""
        out = list(self.topic_problems)
        if self.damaged:
            named = "; ".join(d.describe() for d in self.damaged[:NAMED_MAX])
            more = len(self.damaged) - NAMED_MAX
            n = len(self.damaged)
            what = "1 message does not match its" if n == 1 else f"{n} messages do not match their"
            out.append(f"{what} recorded digest: {named}"
                       + (f"; and {more} more" if more > 0 else ""))
        for topic, n in sorted(self.missing.items()):
            out.append(f"{topic}: {n} recorded messages are missing from the storage")
        if self.bad_lines:
            out.append(f"{SIDECAR_NAME}: {len(self.bad_lines)} lines do not parse (first: line "
                       f"{self.bad_lines[0]})")
        if self.read_error:
            out.append(f"reading stopped: {self.read_error}")
        return out


def is_payload(raw: object) -> bool:
    """True for message bytes; a damaged sqlite3 cell can hand out an int or a text instead."""
    return isinstance(raw, bytes | bytearray | memoryview)


def _reader_errors() -> tuple[type[BaseException], ...]:
    from robochlam_nodes.bags.reader import _STORAGE_ERRORS

    return _STORAGE_ERRORS


def connection_digest(conn: Connection) -> TopicDigest:
    """The sidecar entry of one rosbags connection (its definition and QoS as read)."""
    qos = getattr(conn.ext, "offered_qos_profiles", []) or []
    return TopicDigest(conn.topic, conn.msgtype, text_crc(conn.msgdef.data), qos_crc(qos))


def verify_digests(bag: Path, sidecar: Sidecar) -> DigestCheck:
    """Read every message of ``bag`` and compare it with ``sidecar`` (see the module docstring).

    A storage that cannot be read to its end is reported in ``read_error``, never raised.
    """
    from rosbags.rosbag2 import Reader

    check = DigestCheck(bad_lines=list(sidecar.bad_lines))
    remaining = Counter(sidecar.messages)
    index: Counter[str] = Counter()
    verified: Counter[str] = Counter()
    try:
        with Reader(bag) as reader:
            seen: set[str] = set()
            for conn in reader.connections:
                if conn.topic in seen:
                    continue
                seen.add(conn.topic)
                recorded = sidecar.topics.get(conn.topic)
                found = connection_digest(conn)
                if recorded is None:
                    check.topic_problems.append(
                        f"topic {conn.topic} ({conn.msgtype}) is not in the recorded digests")
                elif recorded.msgtype != found.msgtype:
                    check.topic_problems.append(
                        f"topic {conn.topic}: type {found.msgtype!r} where "
                        f"{recorded.msgtype!r} was recorded")
                elif recorded.definition_crc != found.definition_crc:
                    check.topic_problems.append(
                        f"topic {conn.topic}: its message definition differs from the one "
                        "recorded")
                elif recorded.qos_crc != found.qos_crc:
                    check.topic_problems.append(
                        f"topic {conn.topic}: its offered QoS differs from the one recorded")
            for conn, t_ns, raw in reader.messages():
                i = index[conn.topic]
                index[conn.topic] += 1
                check.checked += 1
                key = (conn.topic, int(t_ns), crc32(raw)) if is_payload(raw) else None
                if key is not None and remaining[key] > 0:
                    remaining[key] -= 1
                    verified[conn.topic] += 1
                else:
                    check.damaged.append(DamagedMessage(conn.topic, i, int(t_ns)))
    except Exception as exc:  # damaged bytes raise anything inside rosbags: reported, not raised
        check.read_error = f"{type(exc).__name__}: {exc}"
    missing: Counter[str] = Counter()
    for (topic, _, _), n in remaining.items():
        if n > 0:
            missing[topic] += n
    # A message whose bytes changed counts as damaged, not also as missing: the sidecar's
    # unmatched entries on a topic beyond its damaged ones are the missing ones.
    damaged = check.damaged_topics()
    check.missing = {t: n - damaged.get(t, 0) for t, n in missing.items()
                     if n > damaged.get(t, 0)}
    check.verified = dict(verified)
    return check


def matches(sidecar: Sidecar) -> Any:
    """A predicate ``keep(topic, t_ns, raw)`` that accepts each recorded message once."""
    remaining = Counter(sidecar.messages)

    def keep(topic: str, t_ns: int, raw: bytes) -> bool:
        key = (topic, int(t_ns), crc32(raw))
        if remaining[key] > 0:
            remaining[key] -= 1
            return True
        return False

    return keep


def seal_bag(bag: str | Path) -> tuple[Path, int]:
    """Write the sidecar of an existing bag directory from what it holds now.

    For a bag the user trusts (recorded by another tool, or before sidecars existed): from then
    on any change to its bytes is found. The bag's storage files are not touched.

    Returns:
        (the sidecar written, messages listed).

    Raises:
        BagError: If ``bag`` is not a bag directory, already has a sidecar, or cannot be read to
            its end.
    """
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if not (bag.is_dir() and (bag / "metadata.yaml").is_file()):
        raise BagError(f"{bag} is not a closed rosbag2 bag directory: only those can be sealed")
    target = sidecar_path(bag)
    if target.exists():
        raise BagError(f"{bag} is sealed already ({target} exists); nothing was written")
    tmp = target.with_name(f".{target.name}.partial")
    tmp.unlink(missing_ok=True)
    writer = DigestWriter(tmp)
    count = 0
    try:
        with Reader(bag) as reader:
            for conn in reader.connections:
                writer.add_topic(conn.topic, conn.msgtype, conn.msgdef.data,
                                 getattr(conn.ext, "offered_qos_profiles", []) or [])
            for conn, t_ns, raw in reader.messages():
                if not is_payload(raw):
                    raise ValueError(f"a message on {conn.topic} at {t_ns} ns holds a "
                                     f"{type(raw).__name__}, not bytes")
                writer.add(conn.topic, int(t_ns), raw)
                count += 1
        writer.close()
        tmp.rename(target)
    except _reader_errors() as exc:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise BagError(f"cannot seal {bag}: it cannot be read to its end ({type(exc).__name__}: "
                       f"{exc}); nothing was written") from None
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    return target, count
