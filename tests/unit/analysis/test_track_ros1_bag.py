"""`robochlam track` reads a ROS 1 bag's camera frames like the rosbag2 original's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robochlam_nodes.cli.main import main
from unit.analysis.any_lab_bag import write_any_lab_bag


@pytest.mark.slow
def test_track_gives_the_same_shapes_from_the_ros1_copy(tmp_path: Path) -> None:
    from rosbags.convert import convert

    lab = write_any_lab_bag(tmp_path / "lab")
    ros1 = tmp_path / "lab.bag"
    convert([lab], ros1, "", 2, None, "none", None, None, [], [], [], [])
    cal = f"{lab}_calibration.yaml"
    assert main(["track", str(lab), "--calibration", cal, "--out", str(tmp_path / "a.json"),
                 "--quiet"]) == 0
    assert main(["track", str(ros1), "--calibration", cal, "--out", str(tmp_path / "b.json"),
                 "--quiet"]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    assert len(a) == len(b) == 160 and a == b
