"""The parts of one recording whose recorder was restarted: ``BAG``, ``BAG.part2``, ``BAG.part3``.

``robochlam run --record BAG`` restarts a recorder that dies (a crash, ``kill -9``) into a new
bag beside the first, since the killed one cannot be appended to: each part is a complete bag
of its own (every tool reads it), the killed part is repaired at the end of the run into
``BAG.repaired`` (:mod:`.repair`), and the span between two parts, in which nothing was
recorded, is a :class:`RecordingGap`, measured from the bag times of the last message before
and the first message after it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from robochlam_nodes.bags.digests import HEADER, sidecar_path

#: Bytes read from each end of a sidecar to find its first and last message.
_SPAN_BYTES = 1 << 16


def part_path(bag: Path, number: int) -> Path:
    """Part ``number`` (1 = the bag itself) of the recording ``bag``."""
    return bag if number == 1 else bag.with_name(f"{bag.name}.part{number}")


def _message_times(lines: list[str]) -> list[int]:
    out = []
    for line in lines:
        fields = line.split("\t")
        if len(fields) == 3 and fields[0].isdigit():
            try:
                out.append(int(fields[1]))
            except ValueError:
                continue
    return out


def sidecar_span(bag: Path) -> tuple[int, int] | None:
    """(first, last) bag time [ns] of the messages a bag's digest sidecar lists so far.

    Readable while the bag is still being written (the sidecar is flushed at least as often as
    the storage). None when there is no sidecar or no message in it yet.
    """
    path = sidecar_path(bag)
    try:
        with path.open("rb") as fh:
            head = fh.read(_SPAN_BYTES).decode("utf8", errors="replace")
            size = fh.seek(0, 2)
            fh.seek(max(0, size - _SPAN_BYTES))
            tail = fh.read().decode("utf8", errors="replace")
    except OSError:
        return None
    if not head.startswith(HEADER):
        return None
    # Only whole lines: the last one may be unfinished, the tail's first one cut.
    first = _message_times(head.split("\n")[:-1])
    last = _message_times(tail.split("\n")[1:-1] if size > _SPAN_BYTES else
                          tail.split("\n")[:-1])
    if not first or not last:
        return None
    return min(first), max(last)


@dataclass(frozen=True, slots=True)
class RecordingGap:
    """Nothing was recorded between two parts of a recording.

    Attributes:
        before: The part that ended (its recorder died).
        after: The part that followed.
        last_ns: Bag time of the last message before the gap [ns].
        first_ns: Bag time of the first message after it [ns].
    """

    before: Path
    after: Path
    last_ns: int
    first_ns: int

    @property
    def length_s(self) -> float:
        """Length of the gap [s]."""
        return (self.first_ns - self.last_ns) * 1e-9

    def describe(self) -> str:
        """One sentence naming both parts and the length."""
        return (f"recording gap of {self.length_s:.2f} s between {self.before.name} (last "
                f"message at bag time {self.last_ns * 1e-9:.3f} s) and {self.after.name} (first "
                f"at {self.first_ns * 1e-9:.3f} s)")


@dataclass
class RecordingParts:
    """The parts of a recording as its recorder is restarted (for ``run --record``).

    Args:
        bag: The first part (the ``--record`` folder).
    """

    bag: Path
    parts: list[Path] = field(default_factory=list)
    gaps: list[RecordingGap] = field(default_factory=list)
    _waiting: tuple[Path, int] | None = None

    def start(self) -> Path:
        """The path of the next part (the bag itself first; then ``BAG.partN`` not in use)."""
        number = len(self.parts) + 1
        while number > 1 and part_path(self.bag, number).exists():
            number += 1
        path = part_path(self.bag, number)
        if self.parts:
            span = sidecar_span(self.parts[-1])
            self._waiting = (self.parts[-1], span[1] if span is not None else 0)
        self.parts.append(path)
        return path

    def poll(self) -> RecordingGap | None:
        """The gap before the newest part, once that part holds its first message (else None).

        The last message before it is taken from the ended part's sidecar, which may list up
        to the last flush span more than the storage kept: the gap found here can be shorter
        than the one :meth:`measured_gap` gives after the repair of that part.
        """
        if self._waiting is None:
            return None
        before, last_ns = self._waiting
        span = sidecar_span(self.parts[-1])
        if span is None:
            return None
        self._waiting = None
        gap = RecordingGap(before, self.parts[-1], last_ns, span[0])
        self.gaps.append(gap)
        return gap


def measured_gap(before: Path, after: Path) -> RecordingGap | None:
    """The gap between two closed bags from what their storage holds (metadata.yaml times)."""
    from robochlam_nodes.bags.repair import read_metadata

    first, second = read_metadata(before), read_metadata(after)
    if first is None or second is None:
        return None
    try:
        end = int(first["starting_time"]["nanoseconds_since_epoch"]) + int(
            first["duration"]["nanoseconds"])
        start = int(second["starting_time"]["nanoseconds_since_epoch"])
    except (KeyError, TypeError, ValueError):
        return None
    if not (first.get("message_count") and second.get("message_count")):
        return None
    return RecordingGap(before, after, end, start)
