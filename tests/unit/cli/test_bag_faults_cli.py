"""Faults met by analyze, replay, track and repair: exit code 1 and one line naming the cause."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from robochlam_nodes.bags.storage import rebuild_mcap, scan_mcap
from robochlam_nodes.cli.main import main
from unit.analysis.any_lab_bag import CALIBRATION, write_any_lab_bag


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_any_lab_bag(tmp_path_factory.mktemp("lab") / "lab")


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("ERROR: "), err
    return err[0]


def _cut_short(lab: Path, target: Path) -> Path:
    """The bag as a killed recorder leaves it: no metadata.yaml, the file in its own folder."""
    (target / "cut_0").mkdir(parents=True)
    data = (lab / "lab.mcap").read_bytes()
    (target / "cut_0" / "cut_0.mcap").write_bytes(data[: int(len(data) * 0.9)])
    return target


@pytest.mark.slow
def test_analyze_replay_and_track_point_to_repair_for_a_cut_short_bag(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _cut_short(lab, tmp_path / "cut")
    for argv in (["analyze", str(bag), "--out", str(tmp_path / "r")],
                 ["replay", str(bag)],
                 ["track", str(bag), "--calibration", f"{lab}_calibration.yaml", "--out",
                  str(tmp_path / "s.json"), "--quiet"]):
        assert main(argv) == 1, argv
        line = _one_error_line(capsys)
        assert "was not closed" in line and f"robochlam repair {bag}" in line, line
    assert main(["repair", str(bag)]) == 0
    out = capsys.readouterr().out
    repaired = tmp_path / "cut.repaired"
    assert out.startswith(f"repaired {bag} into {repaired} (the original is left as it was): "
                          "recovered ") and "messages on 3 topics" in out
    assert main(["repair", str(bag)]) == 1, "a second repair never writes over the first"
    assert f"{repaired} exists already" in _one_error_line(capsys)
    assert main(["repair", str(repaired)]) == 0
    assert "nothing to repair" in capsys.readouterr().out
    assert main(["analyze", str(repaired), "--out", str(tmp_path / "r"),
                 "--no-theory-curves"]) == 0


@pytest.mark.slow
def test_a_damaged_bag_is_an_error_naming_the_chunk_unless_allowed(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "damaged"
    shutil.copytree(lab, bag)
    path = bag / "lab.mcap"
    # rosbags writes chunks without CRC; the project's writer (used by the rebuild) adds them.
    rebuild_mcap(lab / "lab.mcap", tmp_path / "with_crc.mcap")
    (tmp_path / "with_crc.mcap").replace(path)
    chunk = scan_mcap(path).chunks[2]
    raw = bytearray(path.read_bytes())
    raw[chunk.offset + 200] ^= 0x03
    path.write_bytes(bytes(raw))
    assert main(["analyze", str(bag), "--out", str(tmp_path / "r")]) == 1
    line = _one_error_line(capsys)
    assert f"lab.mcap: chunk at byte {chunk.offset} fails its CRC" in line
    assert "--allow-damaged" in line and "robochlam repair" in line
    assert main(["replay", str(bag)]) == 1
    assert "fails its CRC" in _one_error_line(capsys)
    code = main(["analyze", str(bag), "--out", str(tmp_path / "r"), "--json",
                 "--no-theory-curves", "--allow-damaged"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert not data["integrity"]["ok"] and data["integrity"]["salvaged"]
    assert sum(data["integrity"]["lost_messages"].values()) > 0
    assert any(n.startswith("DAMAGED BAG") for n in data["notes"])


def test_binary_and_unreadable_files_are_named(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blob = tmp_path / "blob.yaml"
    blob.write_bytes(bytes(range(256)) * 4)
    assert main(["analyze", str(lab), "--out", str(tmp_path / "r"), "--tail", str(blob)]) == 1
    assert f"tail description {blob} is not a text (YAML) file" in _one_error_line(capsys)
    assert main(["analyze", str(lab), "--out", str(tmp_path / "r"), "--calibration",
                 str(blob)]) == 1
    assert f"tail calibration {blob} is not a text (YAML) file" in _one_error_line(capsys)
    assert main(["track", str(lab), "--calibration", str(blob), "--out",
                 str(tmp_path / "s.json"), "--quiet"]) == 1
    assert str(blob) in _one_error_line(capsys)
    assert main(["track", str(lab), "--calibration", str(tmp_path / "missing.yaml"), "--out",
                 str(tmp_path / "s.json"), "--quiet"]) == 1
    assert "missing.yaml" in _one_error_line(capsys)


def test_track_refuses_an_off_frame_calibration_and_keeps_the_previous_output(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "shapes.json"
    out.write_text("[\"previous\"]")
    off = tmp_path / "off.yaml"
    import yaml

    off.write_text(yaml.safe_dump(dict(CALIBRATION, base_pixel=[300.0, 80.0])))
    assert main(["track", str(lab), "--calibration", str(off), "--out", str(out),
                 "--quiet"]) == 1
    line = _one_error_line(capsys)
    assert "puts the tail tip outside the 320x160 frame" in line and str(off) in line
    assert out.read_text() == "[\"previous\"]"
    assert main(["track", str(lab), "--calibration", str(off), "--out", str(out), "--quiet",
                 "--samples", "0"]) == 1
    assert "--samples must be in [2, 10000]" in _one_error_line(capsys)
    good = f"{lab}_calibration.yaml"
    assert main(["track", str(lab), "--calibration", good, "--out", str(out), "--quiet"]) == 0
    assert len(json.loads(out.read_text())) == 160
    assert not list(tmp_path.glob(".shapes.json.tmp"))
