"""Repair a bag cut short (the equivalent of ``ros2 bag reindex``): ``robochlam repair BAG``.

A recorder killed with SIGKILL (or a power cut) leaves its open storage file where rosbags'
writer keeps it while writing, ``BAG/BAG_<i>/BAG_<i>.mcap`` (or ``.db3``), without a footer,
and the bag's ``metadata.yaml`` missing or listing only the files finished by earlier splits.
:func:`repair_bag` never writes into the bag it repairs: it builds a new bag beside it,
``BAG.repaired`` (``NAME.repaired.mcap`` for a single file; never over an existing path), in
which

* every mcap file that is not intact is rebuilt from its intact chunks (message indexes,
  summary and footer, :func:`~robochlam_nodes.bags.storage.rebuild_mcap`), skipping chunks that
  fail their CRC and a cut-off tail; intact files are copied;
* every sqlite3 file is a copy, opened read-write so that sqlite rolls an interrupted
  transaction back in the copy, and checked;
* ``metadata.yaml`` is written from what the files hold;
* when the bag has its digest sidecar (:mod:`.digests`), every message is checked against it
  and the bag is written anew (same storage, a new sidecar) without the messages that do not
  match: each dropped message is counted in ``lost``, and a topic whose recorded type or
  definition was damaged gets the recorded type back.

A bag whose storage has no chunk CRCs and that has no sidecar is reported *unverifiable*, not
intact: its structure can be checked, its bytes cannot (``robochlam repair --seal BAG`` writes
the sidecar of a bag the user trusts, :func:`~robochlam_nodes.bags.digests.seal_bag`).

It first checks that every storage file is one (an mcap's magic, sqlite3's header) and refuses
the bag otherwise, writing nothing. An intact bag is left alone and nothing is written. The new
bag is built under a hidden name and renamed into place: an interrupted repair leaves no
half-written bag under the final name, and the input as it was in every case.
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

from robochlam_nodes.bags.digests import (
    DamagedMessage,
    Sidecar,
    is_payload,
    matches,
    read_sidecar,
    sidecar_path,
    verify_digests,
)
from robochlam_nodes.bags.errors import BagError, BagNotFoundError, UnknownMessageTypeError
from robochlam_nodes.bags.storage import MAGIC, McapScan, rebuild_mcap, scan_mcap
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.bags.writer import FileInfo, TopicEntry, write_metadata

SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
#: The first bytes of an sqlite3 database file.
SQLITE_MAGIC = b"SQLite format 3\x00"
#: Files sqlite keeps beside a database while a transaction is open (copied with it).
SQLITE_SIDE_FILES = ("-journal", "-wal", "-shm")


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
        path: The bag (never modified).
        output: The repaired bag written beside it (None when nothing needed repair).
        recovered: Messages per topic in the repaired bag.
        lost: Messages per topic known to be lost (listed by damaged chunks' indexes).
        problems: What was wrong, one sentence per file and damage.
        rebuilt: Files rewritten or moved.
        was_intact: True when nothing needed repair.
        unverifiable: True when the bag has neither chunk CRCs nor a digest sidecar, so that
            "intact" means only that its structure and counts are.
        dropped: Messages left out because they do not match their digest (named).
    """

    path: Path
    output: Path | None = None
    recovered: dict[str, int] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    rebuilt: list[str] = field(default_factory=list)
    was_intact: bool = False
    unverifiable: bool = False
    dropped: list[DamagedMessage] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        """Messages in the repaired bag."""
        return sum(self.recovered.values())

    def summary_line(self) -> str:
        """One line for the terminal."""
        if self.was_intact and self.unverifiable:
            return (
                f"bag {self.path} is unverifiable: its structure and counts are intact "
                f"({self.message_count} messages on {len(self.recovered)} topics) but it has "
                "no chunk CRCs and no digest sidecar, so a changed byte cannot be found; "
                f"'robochlam repair --seal {self.path}' writes the sidecar of a bag you trust"
            )
        if self.was_intact:
            return (
                f"bag {self.path} is intact ({self.message_count} messages on "
                f"{len(self.recovered)} topics): nothing to repair"
            )
        text = (
            f"repaired {self.path} into {self.output} (the original is left as it was): "
            f"recovered {self.message_count} messages on {len(self.recovered)} topics"
        )
        if self.rebuilt:
            text += f" (rebuilt {', '.join(self.rebuilt)})"
        if lost := sum(self.lost.values()):
            text += f"; {lost} messages lost"
        if self.dropped:
            first = "; ".join(d.describe() for d in self.dropped[:5])
            text += (f" ({len(self.dropped)} dropped for not matching their digest: {first}"
                     + ("; ..." if len(self.dropped) > 5 else "") + ")")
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


def repaired_path(path: Path) -> Path:
    """Where the repair of ``path`` goes: ``BAG.repaired`` or ``NAME.repaired.mcap``."""
    if path.is_file():
        return path.with_name(f"{path.stem}.repaired{path.suffix}")
    return path.with_name(f"{path.name}.repaired")


def _recognised(item: StorageFile, label: str, report: RepairReport) -> bool:
    """True for a storage file of its kind; False for an unfinished one never written.

    Raises:
        BagRepairError: For a file that is not what its name says (nothing is written then).
    """
    magic = MAGIC if item.storage == "mcap" else SQLITE_MAGIC
    with item.path.open("rb") as fh:
        head = fh.read(len(magic))
    if head == magic:
        return True
    if not head and item.unfinished:
        # Killed while the file was being created: it holds no message.
        report.problems.append(f"{label}: created but never written (left out)")
        return False
    kind = "an mcap file" if item.storage == "mcap" else "an sqlite3 database"
    what = "is empty" if not head else f"begins with {head[:8]!r}"
    raise BagRepairError(
        f"{item.path} is not {kind} (it {what}, not the {item.storage} magic): cannot repair "
        "what it cannot recognise; nothing was written"
    )


def _sqlite_content(path: Path, mode: str, label: str, report: RepairReport) -> _Content | None:
    """What an sqlite3 file holds (None: created but never written); ``mode`` ro or rw."""
    try:
        conn = sqlite3.connect(f"file:{path}?mode={mode}", uri=True)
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
            if mode == "rw":
                # The copy ends as a closed database: a WAL checkpointed, no journal beside it.
                conn.execute("PRAGMA journal_mode=DELETE")
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        if "no such table" in str(exc):
            report.problems.append(f"{label}: created but never written (left out)")
            return None
        raise BagRepairError(f"{label} is not a readable sqlite3 bag file: {exc}") from None
    if check != "ok":
        report.problems.append(f"{label}: sqlite integrity check: {check}")
    counts = {name: int(n) for name, n, _, _ in rows}
    start = min((int(r[2]) for r in rows), default=0)
    end = max((int(r[3]) for r in rows), default=0)
    return _Content(FileInfo(path.name, start, end, sum(counts.values())), topics, counts)


def _qos(text: str | None) -> tuple[Qos, ...]:
    try:
        return tuple(parse_qos(text)) if text and text.strip() else ()
    except ReaderError:
        return ()


def _side_files(path: Path) -> list[Path]:
    """The non-empty journal, WAL and shared-memory files beside an sqlite3 file."""
    return [p for p in (Path(f"{path}{s}") for s in SQLITE_SIDE_FILES)
            if p.is_file() and p.stat().st_size > 0]


def _new_output(path: Path, output: Path | None) -> Path:
    target = repaired_path(path) if output is None else Path(output)
    if target.exists():
        raise BagRepairError(
            f"{target} exists already (an earlier repair?): remove it or choose --output; "
            "nothing was written"
        )
    if not target.resolve().parent.is_dir():
        raise BagRepairError(f"{target}: the folder {target.resolve().parent} does not exist")
    return target


def repair_bag(path: str | Path, output: str | Path | None = None) -> RepairReport:
    """Write a repaired copy of a bag cut short or damaged (see the module docstring).

    Args:
        path: The bag directory (or a single .mcap file); never modified.
        output: Where the repaired bag goes (default :func:`repaired_path`); must not exist.

    Returns:
        The report; ``output`` is the new bag (None when the bag was intact), its
        ``summary_line()`` says how many messages were recovered.

    Raises:
        BagNotFoundError: If the path does not exist or holds no storage file.
        BagRepairError: If a storage file is not one or cannot be read at all, or the output
            exists.
    """
    bag = Path(path)
    if not bag.exists():
        raise BagNotFoundError(f"bag {bag} does not exist")
    if bag.is_file():
        return _repair_single_mcap(bag, None if output is None else Path(output))
    metadata = read_metadata(bag)
    files = storage_files(bag, metadata)
    if not files:
        raise BagNotFoundError(f"{bag} holds no .mcap or .db3 storage file: nothing to repair")
    if len({f.storage for f in files}) > 1:
        raise BagRepairError(f"{bag} mixes mcap and sqlite3 files; repair one storage at a time")
    report = RepairReport(bag)
    labels = {f.path: str(f.path.relative_to(bag)) for f in files}
    kept = [f for f in files if _recognised(f, labels[f.path], report)]
    # First pass, read-only: is anything damaged?
    scans: dict[Path, McapScan] = {}
    contents: list[_Content] = []
    damaged = False
    for item in kept:
        label = labels[item.path]
        if item.storage == "mcap":
            scan = scans[item.path] = scan_mcap(item.path)
            if scan.problems or item.unfinished:
                report.problems += [f"{label}: {p}" for p in scan.problems] or [
                    f"{label}: not closed"]
                damaged = True
            else:
                contents.append(_mcap_content(scan, item.path.name))
        elif item.unfinished or _side_files(item.path):
            report.problems.append(
                f"{label}: not closed" if item.unfinished
                else f"{label}: a transaction was not finished (journal beside it)")
            damaged = True
        elif (content := _sqlite_content(item.path, "ro", label, report)) is not None:
            contents.append(content)
    sidecar = _sidecar(bag, report)
    if sidecar is not None and not damaged:
        check = verify_digests(bag, sidecar)
        if not check.ok:
            report.problems += check.problems()
            damaged = True
    if not damaged:
        recovered = _merge_counts(contents)
        if metadata is None:
            report.problems.append("metadata.yaml missing")
        elif listed_counts(metadata) != recovered or any(not f.listed for f in kept):
            report.problems.append("metadata.yaml out of date")
        if not report.problems:
            report.recovered = recovered
            report.was_intact = True
            report.unverifiable = sidecar is None and (
                any(f.storage != "mcap" for f in kept)
                or any(len(scan.chunks) > scan.crc_chunks for scan in scans.values()))
            return report
    target = _new_output(bag, None if output is None else Path(output))
    staging = target.with_name(f".{target.name}.partial")
    if staging.exists():
        shutil.rmtree(staging)  # our own leftover of an interrupted repair
    staging.mkdir()
    try:
        contents = []
        for item in kept:
            content = _copy_repaired(item, labels[item.path], scans.get(item.path),
                                     staging / item.path.name, report)
            if content is not None:
                contents.append(content)
        _write_repaired_metadata(staging, kept[0].storage if kept else files[0].storage,
                                 contents)
        if sidecar is None:
            staging.rename(target)
            report.recovered = _merge_counts(contents)
        else:
            report.recovered = _rewrite_verified(staging, target, sidecar, report)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(staging, ignore_errors=True)
    report.output = target
    return report


def _sidecar(bag: Path, report: RepairReport) -> Sidecar | None:
    """The bag's parsed digest sidecar (None without one; a malformed one is a problem)."""
    path = sidecar_path(bag)
    if not path.is_file():
        return None
    try:
        return read_sidecar(path)
    except BagError as exc:
        report.problems.append(str(exc))
        return None


def _rewrite_verified(
    source: Path, target: Path, sidecar: Sidecar, report: RepairReport
) -> dict[str, int]:
    """Write ``source`` anew at ``target`` with only the messages that match ``sidecar``.

    Returns the messages kept per topic; the dropped ones go to ``report.lost`` and
    ``report.dropped``, the messages the sidecar lists that ``source`` lacks to ``report.lost``.
    """
    from rosbags.rosbag2 import Reader

    from robochlam_nodes.bags.reader import _STORAGE_ERRORS, BagReader
    from robochlam_nodes.bags.writer import BagRecorder

    with BagReader(source) as probe:  # a storage it cannot open is a BagFormatError
        store = probe.typestore
    storage = "sqlite3" if any(source.glob("*.db3")) else "mcap"
    holder = target.with_name(f".{target.name}.rewrite")
    shutil.rmtree(holder, ignore_errors=True)
    holder.mkdir()
    keep = matches(sidecar)
    kept: dict[str, int] = defaultdict(int)
    index: dict[str, int] = defaultdict(int)
    try:
        with Reader(source) as reader, BagRecorder(holder / target.name, storage=storage,  # type: ignore[arg-type]
                                                   typestore=store, sync=False) as out:
            usable: set[str] = set()
            for conn in reader.connections:
                recorded = sidecar.topics.get(conn.topic)
                msgtype = recorded.msgtype if recorded is not None else conn.msgtype
                qos = getattr(conn.ext, "offered_qos_profiles", []) or []
                try:
                    out.add_topic(conn.topic, msgtype, qos)
                except UnknownMessageTypeError as exc:
                    report.problems.append(f"{conn.topic} left out: {exc}")
                    continue
                usable.add(conn.topic)
            try:
                for conn, t_ns, raw in reader.messages():
                    i = index[conn.topic]
                    index[conn.topic] += 1
                    data = bytes(raw) if is_payload(raw) else None
                    if (data is not None and conn.topic in usable
                            and keep(conn.topic, int(t_ns), data)):
                        out.write(conn.topic, int(t_ns), data)
                        kept[conn.topic] += 1
                    else:
                        report.dropped.append(DamagedMessage(conn.topic, i, int(t_ns)))
            except Exception as exc:  # damaged bytes raise anything inside rosbags
                # What was read so far is kept; what the sidecar lists beyond it counts as lost.
                report.problems.append(f"reading stopped ({type(exc).__name__}: {exc}); the "
                                       "messages after that point are lost")
        (holder / target.name).rename(target)
    except _STORAGE_ERRORS as exc:
        raise BagRepairError(f"{source}: its storage cannot be opened ({type(exc).__name__}: "
                             f"{exc}); nothing was written") from None
    finally:
        shutil.rmtree(holder, ignore_errors=True)
    listed: dict[str, int] = defaultdict(int)
    for (topic, _, _), n in sidecar.messages.items():
        listed[topic] += n
    for topic in set(listed) | set(kept):
        if (gone := listed.get(topic, 0) - kept.get(topic, 0)) > 0:
            report.lost[topic] = max(report.lost.get(topic, 0), gone)
    return {k: v for k, v in kept.items() if v}


def _copy_repaired(
    item: StorageFile, label: str, scan: McapScan | None, target: Path, report: RepairReport
) -> _Content | None:
    """One storage file of the repaired bag at ``target``: copied, or rebuilt."""
    if item.storage == "mcap":
        assert scan is not None
        if not scan.problems and not item.unfinished:
            shutil.copyfile(item.path, target)
            return _mcap_content(scan, target.name)
        rebuilt = rebuild_mcap(item.path, target)
        for topic, n in rebuilt.topic_lost().items():
            report.lost[topic] = report.lost.get(topic, 0) + n
        report.rebuilt.append(label)
        return _mcap_content(scan_mcap(target), target.name)
    shutil.copyfile(item.path, target)
    for side in _side_files(item.path):
        shutil.copyfile(side, Path(f"{target}{side.name[len(item.path.name):]}"))
    # A read-write open of the copy rolls back a transaction the recorder did not commit
    # (a hot journal); a journal left after that is not hot (its header was zeroed).
    content = _sqlite_content(target, "rw", label, report)
    for leftover in (Path(f"{target}{s}") for s in SQLITE_SIDE_FILES):
        leftover.unlink(missing_ok=True)
    if item.unfinished or content is None:
        report.rebuilt.append(label)
    if content is None:
        target.unlink()
    return content


def _repair_single_mcap(path: Path, output: Path | None) -> RepairReport:
    report = RepairReport(path)
    label = path.name
    item = StorageFile(path, "mcap", True)
    _recognised(item, label, report)
    scan = scan_mcap(path)
    if not scan.problems:
        report.recovered = dict(scan.topic_counts())
        report.was_intact = True
        report.unverifiable = len(scan.chunks) > scan.crc_chunks
        return report
    report.problems += [f"{label}: {p}" for p in scan.problems]
    target = _new_output(path, output)
    staging = target.with_name(f".{target.name}.partial")
    staging.unlink(missing_ok=True)
    try:
        rebuilt = rebuild_mcap(path, staging)
        staging.rename(target)
    except BaseException:
        staging.unlink(missing_ok=True)
        raise
    report.lost = dict(rebuilt.topic_lost())
    report.rebuilt.append(label)
    report.recovered = dict(scan_mcap(target).topic_counts())
    report.output = target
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
