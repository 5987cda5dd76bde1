"""Repair a bag cut short (the equivalent of ``ros2 bag reindex``): ``robochlam repair BAG``.

A recorder killed with SIGKILL (or a power cut) leaves its open storage file where rosbags'
writer keeps it while writing, ``BAG/BAG_<i>/BAG_<i>.mcap`` (or ``.db3``), without a footer,
and the bag's ``metadata.yaml`` missing or listing only the files finished by earlier splits.
:func:`repair_bag`

* rebuilds every mcap file that is not intact from its intact chunks (a new file with message
  indexes, summary and footer, :func:`~robochlam_nodes.bags.storage.rebuild_mcap`), skipping
  chunks that fail their CRC and a cut-off tail;
* opens every sqlite3 file read-write, so that sqlite rolls an interrupted transaction back,
  and checks it;
* moves unfinished files beside ``metadata.yaml`` and writes ``metadata.yaml`` from what the
  files hold.

Every step writes a new file and renames it into place, so an interrupted repair leaves the
bag as it was or repaired.
"""

from __future__ import annotations

import shutil
import sqlite3
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import get_qos
from ruamel.yaml import YAML

from robochlam_nodes.bags.errors import BagError, BagNotFoundError
from robochlam_nodes.bags.storage import McapScan, rebuild_mcap, scan_mcap
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.bags.writer import FileInfo, TopicEntry, write_metadata

SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}


class BagRepairError(BagError):
    """A bag that cannot be repaired (nothing readable in it, mixed storages)."""


@dataclass(frozen=True, slots=True)
class StorageFile:
    """A storage file of a bag directory: where it is and whether the bag lists it."""

    path: Path
    storage: str
    listed: bool

    @property
    def unfinished(self) -> bool:
        """True for a file still in the writer's per-file folder (never closed)."""
        return self.path.parent.name == self.path.stem


@dataclass
class RepairReport:
    """What :func:`repair_bag` did.

    Attributes:
        path: The bag.
        recovered: Messages per topic in the repaired bag.
        lost: Messages per topic known to be lost (listed by damaged chunks' indexes).
        problems: What was wrong, one sentence per file and damage.
        rebuilt: Files rewritten or moved.
        was_intact: True when nothing needed repair.
    """

    path: Path
    recovered: dict[str, int] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    rebuilt: list[str] = field(default_factory=list)
    was_intact: bool = False

    @property
    def message_count(self) -> int:
        """Messages in the repaired bag."""
        return sum(self.recovered.values())

    def summary_line(self) -> str:
        """One line for the terminal."""
        if self.was_intact:
            return (
                f"bag {self.path} is intact ({self.message_count} messages on "
                f"{len(self.recovered)} topics): nothing to repair"
            )
        text = (
            f"repaired {self.path}: recovered {self.message_count} messages on "
            f"{len(self.recovered)} topics"
        )
        if self.rebuilt:
            text += f" (rebuilt {', '.join(self.rebuilt)})"
        if lost := sum(self.lost.values()):
            text += f"; {lost} messages lost in damaged chunks"
        if self.problems:
            text += "; found: " + "; ".join(self.problems)
        return text


def read_metadata(bag: Path) -> dict[str, Any] | None:
    """The ``rosbag2_bagfile_information`` mapping of a bag's metadata.yaml (None if absent).

    Raises:
        BagError: If the file exists but is not rosbag2 metadata.
    """
    path = bag / "metadata.yaml"
    if not path.is_file():
        return None
    try:
        doc = YAML(typ="safe").load(path.read_text("utf8"))
        info = doc["rosbag2_bagfile_information"]
    except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f"{path} is not rosbag2 metadata: {exc}") from None
    if not isinstance(info, dict):
        raise BagError(f"{path} is not rosbag2 metadata")
    return info


def storage_files(bag: Path, metadata: dict[str, Any] | None) -> list[StorageFile]:
    """Storage files of a bag directory: those listed, stray ones, and unfinished ones."""
    listed = [str(p) for p in (metadata or {}).get("relative_file_paths") or []]
    out = [
        StorageFile(bag / rel, SUFFIXES.get(Path(rel).suffix, "mcap"), True) for rel in listed
    ]
    known = {f.path.resolve() for f in out}
    candidates = [p for p in bag.iterdir() if p.suffix in SUFFIXES and p.is_file()]
    candidates += [
        d / f"{d.name}{suffix}" for d in bag.iterdir() if d.is_dir() for suffix in SUFFIXES
    ]
    for path in sorted(candidates, key=_file_order):
        if path.is_file() and path.resolve() not in known:
            out.append(StorageFile(path, SUFFIXES[path.suffix], False))
    return out


def _file_order(path: Path) -> tuple[int, str]:
    tail = path.stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, path.name)


@dataclass
class _Content:
    """What one storage file holds, for metadata.yaml."""

    info: FileInfo
    topics: dict[str, tuple[str, tuple[Qos, ...], str]]  # name -> (type, QoS, rihs01)
    counts: dict[str, int]


def _mcap_content(scan: McapScan, name: str) -> _Content:
    store = get_typestore()
    topics: dict[str, tuple[str, tuple[Qos, ...], str]] = {}
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        msgtype = schema.name if schema is not None else ""
        rihs01 = store.hash_rihs01(msgtype) if msgtype in store.types else ""
        qos = tuple(get_qos(channel.metadata)) if channel.metadata else ()
        topics.setdefault(channel.topic, (msgtype, qos, rihs01))
    counts = scan.topic_counts()
    return _Content(FileInfo(name, scan.start_ns, scan.end_ns, scan.message_count), topics,
                    counts)


def _repair_mcap(item: StorageFile, target: Path, report: RepairReport) -> _Content:
    scan = scan_mcap(item.path)
    if not scan.problems and not item.unfinished:
        return _mcap_content(scan, target.name)
    label = item.path.relative_to(report.path)
    report.problems += [f"{label}: {p}" for p in scan.problems] or [f"{label}: not closed"]
    tmp = target.with_name(f".{target.name}.repair")
    tmp.unlink(missing_ok=True)
    rebuilt = rebuild_mcap(item.path, tmp)
    tmp.replace(target)
    if item.path != target:
        item.path.unlink()
    for topic, n in rebuilt.topic_lost().items():
        report.lost[topic] = report.lost.get(topic, 0) + n
    report.rebuilt.append(str(label))
    return _mcap_content(scan_mcap(target), target.name)


def _qos(text: str | None) -> tuple[Qos, ...]:
    try:
        return tuple(parse_qos(text)) if text and text.strip() else ()
    except ReaderError:
        return ()


def _repair_sqlite(item: StorageFile, target: Path, report: RepairReport) -> _Content | None:
    label = item.path.relative_to(report.path)
    try:
        # A read-write open rolls back a transaction the recorder did not commit (hot journal).
        conn = sqlite3.connect(f"file:{item.path}?mode=rw", uri=True)
        try:
            check = conn.execute("PRAGMA integrity_check").fetchone()[0]
            topics = {
                row[0]: (row[1], _qos(row[2]), row[3] or "")
                for row in conn.execute(
                    "SELECT name, type, offered_qos_profiles, type_description_hash FROM topics"
                )
            }
            rows = conn.execute(
                "SELECT topics.name, count(*), min(timestamp), max(timestamp) FROM messages "
                "JOIN topics ON topics.id = messages.topic_id GROUP BY topics.name"
            ).fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        if item.unfinished and "no such table" in str(exc):
            # Killed while the file was being created: it holds no message.
            report.problems.append(f"{label}: created but never written (removed)")
            report.rebuilt.append(str(label))
            item.path.unlink()
            return None
        raise BagRepairError(f"{item.path} is not a readable sqlite3 bag file: {exc}") from None
    if check != "ok":
        report.problems.append(f"{label}: sqlite integrity check: {check}")
    counts = {name: int(n) for name, n, _, _ in rows}
    start = min((int(r[2]) for r in rows), default=0)
    end = max((int(r[3]) for r in rows), default=0)
    if item.path != target:
        report.problems.append(f"{label}: not closed")
        item.path.replace(target)
        report.rebuilt.append(str(label))
    return _Content(FileInfo(target.name, start, end, sum(counts.values())), topics, counts)


def repair_bag(path: str | Path) -> RepairReport:
    """Repair a bag directory cut short or damaged (see the module docstring).

    Args:
        path: The bag directory (or a single .mcap file, rebuilt in place).

    Returns:
        The report; its ``summary_line()`` says how many messages were recovered.

    Raises:
        BagNotFoundError: If the path does not exist or holds no storage file.
        BagRepairError: If a storage file cannot be read at all.
    """
    bag = Path(path)
    if not bag.exists():
        raise BagNotFoundError(f"bag {bag} does not exist")
    if bag.is_file():
        return _repair_single_mcap(bag)
    metadata = read_metadata(bag)
    files = storage_files(bag, metadata)
    if not files:
        raise BagNotFoundError(f"{bag} holds no .mcap or .db3 storage file: nothing to repair")
    if len({f.storage for f in files}) > 1:
        raise BagRepairError(f"{bag} mixes mcap and sqlite3 files; repair one storage at a time")
    report = RepairReport(bag)
    contents: list[_Content] = []
    for item in files:
        target = bag / item.path.name
        if item.storage == "mcap":
            contents.append(_repair_mcap(item, target, report))
        elif (content := _repair_sqlite(item, target, report)) is not None:
            contents.append(content)
        if item.unfinished and item.path.parent.is_dir() and not any(
            p.suffix in SUFFIXES for p in item.path.parent.iterdir()
        ):
            shutil.rmtree(item.path.parent)
    listed = listed_counts(metadata)
    recovered = _merge_counts(contents)
    report.recovered = recovered
    if metadata is None:
        report.problems.append("metadata.yaml missing")
    elif listed != recovered or any(not f.listed for f in files):
        report.problems.append("metadata.yaml out of date")
    report.was_intact = not report.problems and not report.rebuilt
    if not report.was_intact:
        _write_repaired_metadata(bag, files[0].storage, contents)
    return report


def _repair_single_mcap(path: Path) -> RepairReport:
    report = RepairReport(path.parent)
    item = StorageFile(path, "mcap", True)
    content = _repair_mcap(item, path, report)
    report.recovered = dict(content.counts)
    report.path = path
    report.was_intact = not report.problems
    return report


def listed_counts(metadata: dict[str, Any] | None) -> dict[str, int]:
    """Messages per topic (non-zero) that a bag's metadata lists."""
    out: dict[str, int] = {}
    for entry in (metadata or {}).get("topics_with_message_count") or []:
        try:
            out[str(entry["topic_metadata"]["name"])] = int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            continue
    return {k: v for k, v in out.items() if v}


def _merge_counts(contents: list[_Content]) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for c in contents:
        for topic, n in c.counts.items():
            counts[topic] += n
    return {k: v for k, v in counts.items() if v}


def _write_repaired_metadata(bag: Path, storage: str, contents: list[_Content]) -> None:
    counts = _merge_counts(contents)
    described: dict[str, tuple[str, tuple[Qos, ...], str]] = {}
    for c in contents:
        for name, desc in c.topics.items():
            described.setdefault(name, desc)
    topics = [
        TopicEntry(name, desc[0], desc[1], desc[2], counts.get(name, 0))
        for name, desc in described.items()
    ]
    write_metadata(bag, storage, [c.info for c in contents], topics)
