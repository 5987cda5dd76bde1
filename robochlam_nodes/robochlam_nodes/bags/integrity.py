"""Integrity of a bag before it is analysed or replayed: digests, chunk CRCs, counts.

:func:`check_bag` scans every storage file (mcap: each chunk's CRC, a cut-off tail, a summary
that disagrees with the data; sqlite3: ``PRAGMA quick_check``), compares the messages per
topic found in the intact parts with the counts ``metadata.yaml`` lists and, when the bag has
the digest sidecar its recorder wrote (:mod:`.digests`), reads every message and compares its
bytes, time and topic with the recorded digests, naming each message that differs. A bag with
neither chunk CRCs nor a sidecar (sqlite3 or mcap from another tool) is reported
*unverifiable*: its structure may be intact, its contents cannot be checked. :func:`readable_bag`
turns the result into what a tool reads: the bag itself when it is intact; an error naming
what is damaged (and pointing to ``robochlam repair``) when it is not; or, when the caller
allows damaged bags, a salvaged copy (:func:`~robochlam_nodes.bags.repair.repair_bag` writing
into a temporary directory) together with the report of every loss.
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
import sqlite3
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robochlam_nodes.bags.digests import (
    DamagedMessage,
    read_sidecar,
    sidecar_path,
    verify_digests,
)
from robochlam_nodes.bags.errors import (
    BagDamagedError,
    BagError,
    BagNotClosedError,
    BagNotFoundError,
)
from robochlam_nodes.bags.repair import (
    SUFFIXES,
    StorageFile,
    listed_counts,
    read_metadata,
    repair_bag,
    storage_files,
)
from robochlam_nodes.bags.storage import scan_mcap


@dataclass(frozen=True, slots=True)
class BagIntegrity:
    """Result of :func:`check_bag`.

    Attributes:
        path: The bag checked.
        files: Storage files checked.
        problems: What is damaged, one sentence each, naming the file.
        expected: Messages per topic that metadata.yaml lists.
        found: Messages per topic in the intact parts of the storage.
        crc_checked_chunks: mcap chunks whose CRC was verified.
        unchecked_chunks: mcap chunks without a CRC (written by other tools).
        salvaged: True when the data analysed is a salvaged copy of a damaged bag.
        notes: Remarks that are not damage (an unverifiable bag says so here).
        verification: How the contents were checked: ``"digests"`` (every message against
            the sidecar), ``"chunk CRCs"`` (every mcap chunk carries a CRC, no sidecar) or
            ``"unverifiable"`` (neither: only the structure and counts were checked).
        damaged_messages: Messages that do not match their digest (named, in bag order).
    """

    path: str
    files: tuple[str, ...]
    problems: tuple[str, ...]
    expected: dict[str, int]
    found: dict[str, int]
    crc_checked_chunks: int = 0
    unchecked_chunks: int = 0
    salvaged: bool = False
    notes: tuple[str, ...] = field(default=())
    verification: str = "unverifiable"
    damaged_messages: tuple[DamagedMessage, ...] = field(default=())

    @property
    def verifiable(self) -> bool:
        """False when nothing (no chunk CRC, no sidecar) could check the recorded bytes."""
        return self.verification != "unverifiable"

    @property
    def ok(self) -> bool:
        """True when nothing is damaged and the counts agree."""
        return not self.problems

    @property
    def lost(self) -> dict[str, int]:
        """Messages per topic listed in metadata.yaml but not readable."""
        return {
            t: n - self.found.get(t, 0) for t, n in self.expected.items()
            if n > self.found.get(t, 0)
        }

    def describe(self) -> str:
        """One sentence: what is damaged and what is lost."""
        text = "; ".join(self.problems)
        if lost := self.lost:
            text += "; lost: " + ", ".join(f"{n} on {t}" for t, n in sorted(lost.items()))
        return text

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "ok": self.ok,
            "salvaged": self.salvaged,
            "files": list(self.files),
            "problems": list(self.problems),
            "expected_messages": dict(self.expected),
            "found_messages": dict(self.found),
            "lost_messages": self.lost,
            "crc_checked_chunks": self.crc_checked_chunks,
            "unchecked_chunks": self.unchecked_chunks,
            "verification": self.verification,
            "damaged_messages": [
                {"topic": d.topic, "index": d.index, "bag_time_ns": d.t_ns}
                for d in self.damaged_messages
            ],
            "notes": list(self.notes),
        }


def _sqlite_counts(path: Path) -> tuple[dict[str, int], list[str]]:
    problems: list[str] = []
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            check = conn.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                problems.append(f"sqlite quick check: {check}")
            rows = conn.execute(
                "SELECT topics.name, count(*) FROM messages JOIN topics "
                "ON topics.id = messages.topic_id GROUP BY topics.name"
            ).fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        return {}, [f"not a readable sqlite3 file: {exc}"]
    return {str(name): int(n) for name, n in rows}, problems


def check_bag(path: str | Path) -> BagIntegrity:
    """Check a rosbag2 bag directory or a single .mcap/.db3 file (see the module docstring).

    Raises:
        BagNotFoundError: If the path does not exist or holds no storage file.
        BagNotClosedError: If it is a directory of storage files without metadata.yaml.
    """
    bag = Path(path)
    if not bag.exists():
        raise BagNotFoundError(f"bag {bag} does not exist")
    if bag.is_file():
        metadata = None
        files = [StorageFile(bag, SUFFIXES.get(bag.suffix, "mcap"), True)]
    else:
        metadata = read_metadata(bag)
        files = storage_files(bag, metadata)
        if metadata is None:
            if files:
                raise BagNotClosedError(
                    f"bag {bag} was not closed (no metadata.yaml; was the recorder killed?): "
                    f"run 'robochlam repair {bag}'"
                )
            raise BagNotFoundError(f"{bag} is not a rosbag2 bag: it has no metadata.yaml")
    problems: list[str] = []
    found: dict[str, int] = {}
    crc = unchecked = 0
    for item in files:
        label = item.path.name if bag.is_file() else str(item.path.relative_to(bag))
        if not item.path.is_file():
            problems.append(f"{label}: listed in metadata.yaml but missing")
            continue
        if not item.listed:
            problems.append(f"{label}: unfinished storage file not in metadata.yaml")
        if item.storage == "mcap":
            scan = scan_mcap(item.path)
            counts, file_problems = scan.topic_counts(), scan.problems
            crc += scan.crc_chunks
            unchecked += len(scan.chunks) - scan.crc_chunks
        else:
            counts, file_problems = _sqlite_counts(item.path)
        problems += [f"{label}: {p}" for p in file_problems]
        for topic, n in counts.items():
            found[topic] = found.get(topic, 0) + n
    expected = listed_counts(metadata) if metadata is not None else dict(found)
    for topic in sorted(set(expected) | set(found)):
        if expected.get(topic, 0) != found.get(topic, 0):
            problems.append(
                f"{topic}: metadata.yaml lists {expected.get(topic, 0)} messages, the storage "
                f"holds {found.get(topic, 0)} readable"
            )
    notes: list[str] = []
    damaged: tuple[DamagedMessage, ...] = ()
    sidecar = sidecar_path(bag) if bag.is_dir() else None
    if sidecar is not None and sidecar.is_file():
        verification = "digests"
        try:
            check = verify_digests(bag, read_sidecar(sidecar))
        except BagError as exc:
            problems.append(str(exc))
        else:
            problems += check.problems()
            damaged = tuple(check.damaged)
    elif files and all(f.storage == "mcap" for f in files) and not unchecked:
        verification = "chunk CRCs"
    else:
        verification = "unverifiable"
        notes.append(
            "unverifiable: the storage has no chunk CRCs and the bag no digest sidecar "
            f"({sidecar.name if sidecar is not None else 'a single file has none'}), so a "
            "changed byte cannot be found; 'robochlam repair --seal BAG' writes the sidecar of "
            "a bag you trust"
        )
    return BagIntegrity(str(bag), tuple(str(f.path) for f in files), tuple(problems), expected,
                        {k: v for k, v in found.items() if v}, crc, unchecked,
                        notes=tuple(notes), verification=verification,
                        damaged_messages=damaged)


def damaged_error(integrity: BagIntegrity, what: str | None = "--allow-damaged") -> BagDamagedError:
    """The one-line error for a damaged bag, naming the damage and the ways on.

    ``what`` names the option that reads what is intact (None: the tool has none).
    """
    way = (f", or pass {what} to use it with the losses reported" if what is not None
           else " into BAG.repaired, which this tool then reads")
    return BagDamagedError(
        f"bag {integrity.path} is damaged: {integrity.describe()}; 'robochlam repair "
        f"{integrity.path}' salvages what is intact{way}"
    )


def require_intact(path: str | Path) -> BagIntegrity | None:
    """Check a bag for a tool that reads it whole (``fit``, ``track``); None for a ROS 1 bag.

    Raises:
        BagDamagedError: If the bag is damaged (every damaged message named).
        BagNotClosedError: If it was never closed.
    """
    if Path(path).suffix == ".bag":
        return None
    integrity = check_bag(path)
    if not integrity.ok:
        raise damaged_error(integrity, None)
    return integrity


@contextlib.contextmanager
def readable_bag(
    path: str | Path, allow_damaged: bool = False
) -> Iterator[tuple[Path, BagIntegrity]]:
    """The bag to read and its integrity: the bag itself if intact, else a salvaged copy.

    Args:
        path: Bag directory or storage file.
        allow_damaged: Read a salvaged copy of a damaged or cut-short bag instead of failing.

    Yields:
        (path to read, integrity of the original bag with ``salvaged`` set when it is a copy).

    Raises:
        BagDamagedError: If the bag is damaged and ``allow_damaged`` is False.
        BagNotClosedError: If it was never closed and ``allow_damaged`` is False.
    """
    bag = Path(path)
    if bag.suffix == ".bag":
        yield bag, BagIntegrity(str(bag), (str(bag),), (), {}, {},
                                notes=("ROS 1 bag: checked by its reader only",))
        return
    try:
        integrity = check_bag(bag)
    except BagNotClosedError:
        if not allow_damaged:
            raise
        integrity = BagIntegrity(str(bag), (), ("metadata.yaml missing: the bag was not closed",),
                                 {}, {})
    if integrity.ok:
        yield bag, integrity
        return
    if not allow_damaged:
        raise damaged_error(integrity)
    tmp = Path(tempfile.mkdtemp(prefix="robochlam-salvage-"))
    try:
        copy = tmp / bag.name
        report = repair_bag(bag, copy)
        if report.output is None:  # intact to repair's eyes: the counts' problem remains
            copy = bag
        if not integrity.expected:
            integrity = _replace_expected(integrity, report.recovered)
        found = report.recovered
        yield copy, dataclasses.replace(integrity, found=found, salvaged=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _replace_expected(integrity: BagIntegrity, recovered: dict[str, int]) -> BagIntegrity:
    return dataclasses.replace(integrity, expected=dict(recovered), found=dict(recovered))
