"""The parts of a recording whose recorder was restarted, and the gap between them."""

from __future__ import annotations

from pathlib import Path

from manual_clock import ManualClock

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.parts import RecordingParts, measured_gap, part_path, sidecar_span
from robochlam_nodes.bags.writer import BagRecorder

TOPIC = "/robochlam/thrust/measured"


def _raw(k: int) -> bytes:
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(1.0 + k * 1e-3)))


def _record(path: Path, first_ns: int, n: int, close: bool = True) -> BagRecorder:
    """``n`` messages 1 ms apart, the recorder's clock following them (a flush every 0.5 s)."""
    clock = ManualClock(0.0)
    bag = BagRecorder(path, sync=False, clock=clock).open()
    bag.add_topic(TOPIC, "geometry_msgs/msg/WrenchStamped")
    for k in range(n):
        clock.t = k * 1e-3
        bag.write(TOPIC, first_ns + k * 1_000_000, _raw(k))
    if close:
        bag.close()
    return bag


def test_parts_are_numbered_beside_the_bag_skipping_paths_in_use(tmp_path: Path) -> None:
    parts = RecordingParts(tmp_path / "bag")
    assert parts.start() == tmp_path / "bag"
    (tmp_path / "bag.part2").mkdir()
    assert parts.start() == tmp_path / "bag.part3"
    assert part_path(tmp_path / "bag", 1) == tmp_path / "bag"


def test_the_gap_is_found_once_the_new_part_holds_a_message(tmp_path: Path) -> None:
    parts = RecordingParts(tmp_path / "bag")
    first = _record(parts.start(), 5_000_000_000, 2000, close=False)  # killed: never closed
    span = sidecar_span(parts.parts[0])
    assert span is not None and span[0] == 5_000_000_000
    assert 5_000_000_000 + 1000 * 1_000_000 <= span[1] <= 5_000_000_000 + 1999 * 1_000_000
    second_path = parts.start()
    assert parts.poll() is None  # nothing recorded in the new part yet
    _record(second_path, 9_000_000_000, 10)
    gap = parts.poll()
    assert gap is not None and abs(gap.length_s - (9.0 - span[1] * 1e-9)) < 1e-9
    assert f"recording gap of {gap.length_s:.2f} s between bag" in gap.describe()
    # Closed after all, it holds every message (after a kill its storage keeps at most what
    # its sidecar lists, so the measured gap is then the longer one).
    first.close()
    measured = measured_gap(parts.parts[0], second_path)
    assert measured is not None and abs(measured.length_s - (9.0 - 6.999)) < 1e-9
    assert measured.length_s <= gap.length_s + 1e-9


def test_no_sidecar_or_no_message_gives_no_span(tmp_path: Path) -> None:
    assert sidecar_span(tmp_path / "none") is None
    _record(tmp_path / "empty", 0, 0)
    assert sidecar_span(tmp_path / "empty") is None
