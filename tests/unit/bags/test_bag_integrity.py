"""Damaged bags are caught: chunk CRCs, a cut tail, counts against metadata.yaml; repair salvages.

Bags are written with the project's recorder (one WrenchStamped per millisecond, force.x the
sequence number); damage is made by flipping bits at seeded random offsets or cutting files.
"""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest

from robochlam_nodes.bags import BagReader
from robochlam_nodes.bags.errors import BagDamagedError, BagError, BagNotClosedError
from robochlam_nodes.bags.integrity import check_bag, readable_bag
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.repair import repair_bag
from robochlam_nodes.bags.storage import scan_mcap
from robochlam_nodes.bags.writer import BagRecorder

TOPIC = "/robochlam/thrust/measured"
N = 4000


def _raw(k: int) -> bytes:
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(1.0 + k * 1e-3),
                          wrench=make("geometry_msgs/msg/Wrench", force=force)))


def _clock():
    """A fake monotonic clock that advances 1 ms per call (a flush every 0.5 s of bag time)."""
    state = {"t": 0.0}

    def now() -> float:
        state["t"] += 1e-3
        return state["t"]

    return now


def write_bag(path: Path, storage: str = "mcap", n: int = N) -> Path:
    with BagRecorder(path, storage=storage, sync=False, clock=_clock()) as bag:  # type: ignore[arg-type]
        bag.add_topic(TOPIC, "geometry_msgs/msg/WrenchStamped")
        for k in range(n):
            bag.write(TOPIC, 1_000_000_000 + k * 1_000_000, _raw(k))
    return path


def _read_all(path: Path) -> list[tuple[int, bytes]]:
    with BagReader(path) as reader:
        return [(m.t_ns, m.raw) for m in reader.iter_raw()]


@pytest.fixture(scope="module")
def clean_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("clean") / "bag")


def test_recorded_mcap_chunks_carry_crcs_and_the_check_passes(clean_bag: Path) -> None:
    scan = scan_mcap(clean_bag / "bag_0.mcap")
    assert scan.problems == [] and scan.complete
    assert len(scan.chunks) >= 4 and scan.crc_chunks == len(scan.chunks)
    integrity = check_bag(clean_bag)
    assert integrity.ok and integrity.found == {TOPIC: N} == integrity.expected


@pytest.mark.slow
def test_bit_flips_are_detected_or_harmless(clean_bag: Path, tmp_path: Path) -> None:
    """200 seeded 2-bit flips: each is reported by the check, or reading gives the same data."""
    original = _read_all(clean_bag)
    data = (clean_bag / "bag_0.mcap").read_bytes()
    rng = random.Random(2026)
    detected = harmless = 0
    for trial in range(200):
        bag = tmp_path / f"flip{trial}"
        shutil.copytree(clean_bag, bag)
        flipped = bytearray(data)
        for _ in range(2):
            pos = rng.randrange(len(flipped))
            flipped[pos] ^= 1 << rng.randrange(8)
        (bag / "bag_0.mcap").write_bytes(bytes(flipped))
        if not check_bag(bag).ok:
            detected += 1
        else:
            try:
                same = _read_all(bag) == original
            except BagError:
                same = False
            assert same, f"flip {trial} passed the check but changed what is read"
            harmless += 1
        shutil.rmtree(bag)
    assert detected + harmless == 200
    assert detected > 150  # nearly every byte of the file is message data under a CRC


def test_a_flip_in_a_chunk_names_the_chunk_and_allow_damaged_reports_the_loss(
    clean_bag: Path, tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(clean_bag, bag)
    scan = scan_mcap(bag / "bag_0.mcap")
    chunk = scan.chunks[1]
    raw = bytearray((bag / "bag_0.mcap").read_bytes())
    raw[chunk.offset + chunk.length // 2] ^= 0x10
    (bag / "bag_0.mcap").write_bytes(bytes(raw))
    with pytest.raises(BagDamagedError, match=rf"chunk at byte {chunk.offset} fails its CRC"):
        with readable_bag(bag):
            pass
    with readable_bag(bag, allow_damaged=True) as (path, integrity):
        assert integrity.salvaged and not integrity.ok
        lost = integrity.lost[TOPIC]
        assert 0 < lost < N
        seqs = [int(m.msg.wrench.force.x) for m in BagReader(path).open().messages()]
    assert len(seqs) == N - lost
    assert (bag / "bag_0.mcap").read_bytes() == bytes(raw), "the original is left untouched"
    report = repair_bag(bag)
    assert report.lost == {TOPIC: lost} and report.message_count == N - lost
    assert report.output is not None and check_bag(report.output).ok
    assert (bag / "bag_0.mcap").read_bytes() == bytes(raw), "repair writes beside the bag"


def test_counts_that_disagree_with_metadata_are_damage(clean_bag: Path, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(clean_bag, bag)
    meta = (bag / "metadata.yaml").read_text()
    wrong = meta.replace(f"message_count: {N}", f"message_count: {N + 5}")
    (bag / "metadata.yaml").write_text(wrong)
    integrity = check_bag(bag)
    assert not integrity.ok
    assert any("metadata.yaml lists 4005 messages" in p for p in integrity.problems)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_file_cut_at_random_lengths_is_repaired_to_its_intact_prefix(
    tmp_path: Path, storage: str
) -> None:
    source = write_bag(tmp_path / "src", storage)
    suffix = ".mcap" if storage == "mcap" else ".db3"
    data = (source / f"src_0{suffix}").read_bytes()
    rng = random.Random(7)
    for trial in range(3 if storage == "mcap" else 1):
        bag = tmp_path / f"cut{trial}"
        (bag / "cut_0").mkdir(parents=True)
        cut = rng.randrange(len(data) // 4, len(data)) if storage == "mcap" else len(data)
        (bag / "cut_0" / f"cut_0{suffix}").write_bytes(data[:cut])
        with pytest.raises(BagNotClosedError, match=f"robochlam repair {bag}"):
            BagReader(bag).open()
        report = repair_bag(bag)
        assert report.output is not None
        seqs = [int(m.msg.wrench.force.x) for m in BagReader(report.output).open().messages()]
        assert seqs == list(range(len(seqs))) and len(seqs) == report.message_count
        assert check_bag(report.output).ok
