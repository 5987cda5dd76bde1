"""``robochlam repair`` never destroys: the input stays byte for byte as it was, in every case.

It writes the repaired bag beside the input (``BAG.repaired``, ``NAME.repaired.mcap``), refuses
with one line a file that is not what its name says, and never writes over an earlier repair.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from robochlam_nodes.bags import BagReader
from robochlam_nodes.bags.integrity import check_bag
from robochlam_nodes.bags.repair import repair_bag
from robochlam_nodes.cli.main import main
from unit.bags.test_bag_integrity import N, write_bag


def _hashes(path: Path) -> dict[str, str]:
    """SHA-256 of every file under ``path`` (or of ``path`` itself), by relative name."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path.parent)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files}


def _repair_cli(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["repair", str(path)])
    captured = capsys.readouterr()
    return code, captured.out.strip(), captured.err.strip()


@pytest.fixture(scope="module")
def good_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("good") / "bag")


def _cut(source: Path, target: Path, fraction: float) -> Path:
    """The bag as a killed recorder leaves it: no metadata.yaml, the file in its own folder."""
    data = (source / "bag_0.mcap").read_bytes()
    (target / "cut_0").mkdir(parents=True)
    (target / "cut_0" / "cut_0.mcap").write_bytes(data[: int(len(data) * fraction)])
    return target


def test_a_text_file_named_mcap_is_refused_and_left_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("trial 3: oil at 21.5 C, tail B\n" * 50)
    before = _hashes(path)
    code, out, err = _repair_cli(path, capsys)
    assert code == 1 and not out
    assert err.count("\n") == 0 and err.startswith("ERROR: ") and "is not an mcap file" in err
    assert _hashes(path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.mcap"], "nothing written"


@pytest.mark.parametrize("layout", ["file", "folder"])
def test_a_bag_with_one_bit_of_its_magic_flipped_is_refused_and_left_as_it_was(
    good_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], layout: str
) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(good_mcap, bag)
    raw = bytearray((bag / "bag_0.mcap").read_bytes())
    raw[1] ^= 0x04  # 'M' of the magic
    (bag / "bag_0.mcap").write_bytes(bytes(raw))
    target = bag / "bag_0.mcap" if layout == "file" else bag
    before = _hashes(bag)
    code, out, err = _repair_cli(target, capsys)
    assert code == 1 and not out and err.count("\n") == 0
    assert "is not an mcap file" in err and "nothing was written" in err
    assert _hashes(bag) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_a_truncated_bag_is_repaired_into_a_new_bag_beside_it(
    good_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _cut(good_mcap, tmp_path / "cut", 0.7)
    before = _hashes(bag)
    code, out, _ = _repair_cli(bag, capsys)
    repaired = tmp_path / "cut.repaired"
    assert code == 0 and out.startswith(f"repaired {bag} into {repaired}")
    assert _hashes(bag) == before
    seqs = [int(m.msg.wrench.force.x) for m in BagReader(repaired).open().messages()]
    assert 0 < len(seqs) < N and seqs == list(range(len(seqs)))
    assert check_bag(repaired).ok
    # A second repair writes over nothing: the first one's result stays too.
    first = _hashes(repaired)
    code, out, err = _repair_cli(bag, capsys)
    assert code == 1 and "exists already" in err
    assert _hashes(bag) == before and _hashes(repaired) == first


def test_a_truncated_single_mcap_file_is_rebuilt_beside_it(
    good_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = (good_mcap / "bag_0.mcap").read_bytes()
    path = tmp_path / "run.mcap"
    path.write_bytes(data[: len(data) // 2])
    before = _hashes(path)
    report = repair_bag(path)
    assert report.output == tmp_path / "run.repaired.mcap" and report.rebuilt == ["run.mcap"]
    assert _hashes(path) == before
    assert 0 < report.message_count < N


def test_a_good_bag_is_reported_intact_and_nothing_is_written(
    good_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(good_mcap, bag)
    before = _hashes(bag)
    code, out, _ = _repair_cli(bag, capsys)
    assert code == 0 and "is intact" in out and f"{N} messages" in out
    assert _hashes(bag) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_a_sqlite3_bag_cut_short_is_repaired_beside_it_and_left_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = write_bag(tmp_path / "src", "sqlite3")
    bag = tmp_path / "killed"
    (bag / "killed_0").mkdir(parents=True)
    shutil.copyfile(source / "src_0.db3", bag / "killed_0" / "killed_0.db3")
    before = _hashes(bag)
    code, out, _ = _repair_cli(bag, capsys)
    assert code == 0 and f"into {tmp_path / 'killed.repaired'}" in out
    assert _hashes(bag) == before
    with BagReader(tmp_path / "killed.repaired") as reader:
        assert reader.message_count == N
    # The intact original: nothing to repair, nothing written.
    before = _hashes(source)
    code, out, _ = _repair_cli(source, capsys)
    assert code == 0 and "is intact" in out and _hashes(source) == before
    assert not (tmp_path / "src.repaired").exists()


def test_a_text_file_named_db3_in_a_bag_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.db3").write_text("not a database\n")
    before = _hashes(bag)
    code, _, err = _repair_cli(bag, capsys)
    assert code == 1 and "is not an sqlite3 database" in err
    assert _hashes(bag) == before and not (tmp_path / "bag.repaired").exists()
