"""A rig file is checked whole before `robochlam run --rig` starts anything.

Every section present, every file parses, the video opens and has a frame, fps > 0, every
device path exists (unless --wait-for-devices); `run` refuses with one ERROR line per problem
and exit code 2, before any node process (and so any device) is opened.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from robochlam_nodes.cli.main import main
from robochlam_nodes.rig.config import validate_rig_file

EXAMPLE = Path(__file__).resolve().parents[3] / "docs" / "rig_example"


@pytest.fixture
def rig_dir(tmp_path: Path) -> Path:
    """The example rig's files, its ports pointing at files that exist, a 3-frame video."""
    for name in ("tail_calibration.yaml", "camera_info.yaml", "gauge_calibration.yaml"):
        shutil.copy(EXAMPLE / name, tmp_path / name)
    writer = cv2.VideoWriter(str(tmp_path / "tail.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0,
                             (160, 120))
    for k in range(3):
        writer.write(np.full((120, 160, 3), 100 + k, np.uint8))
    writer.release()
    (tmp_path / "motor").touch()
    (tmp_path / "adc").touch()
    return tmp_path


def _rig(rig_dir: Path, change=None) -> Path:
    rig = yaml.safe_load((EXAMPLE / "rig.yaml").read_text())
    rig["actuator"]["port"] = str(rig_dir / "motor")
    rig["strain_gauge"]["port"] = str(rig_dir / "adc")
    if change is not None:
        change(rig)
    path = rig_dir / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path


def test_the_example_rig_passes(rig_dir: Path) -> None:
    rig, errors = validate_rig_file(_rig(rig_dir))
    assert errors == [] and rig is not None and rig.camera.backend == "file"


def test_an_empty_rig_file_is_an_error_not_the_virtual_rig(tmp_path: Path) -> None:
    for text in ("", "# nothing yet\n", "{}\n"):
        (tmp_path / "rig.yaml").write_text(text)
        rig, errors = validate_rig_file(tmp_path / "rig.yaml")
        assert rig is None and len(errors) == 1 and "the rig file is empty" in errors[0]


def _drop(section: str, key: str | None = None):
    def change(rig: dict) -> None:
        if key is None:
            del rig[section]
        else:
            del rig[section][key]
    return change


def _set(section: str, key: str, value: object):
    def change(rig: dict) -> None:
        rig[section][key] = value
    return change


@pytest.mark.parametrize(("change", "key", "says"), [
    (_drop("strain_gauge"), "section strain_gauge missing", "backend: virtual"),
    (_set("camera", "fps", 0), "camera.fps must be > 0", "got 0"),
    (_drop("camera", "camera_info_file"), "camera.camera_info_file is required", ""),
    (_set("camera", "camera_info_file", "garbage.yaml"), "camera.camera_info_file:", ""),
    (_set("camera", "camera_info_file", "none.yaml"), "camera.camera_info_file:", "none.yaml"),
    (_set("camera", "source", "none.avi"), "camera.source:", "does not exist"),
    (_set("camera", "source", "empty.avi"), "camera.source:", "is empty"),
    (_set("camera", "source", "notes.avi"), "camera.source:", "notes.avi"),
    (_drop("camera", "calibration_file"), "camera.calibration_file is required", ""),
    (_set("strain_gauge", "calibration_file", "garbage.yaml"), "strain_gauge.calibration_file:",
     ""),
    (_set("actuator", "port", "/dev/serial/by-id/no-such-motor"), "actuator.port:",
     "does not exist"),
], ids=["no gauge section", "fps 0", "no camera_info", "garbage camera_info",
        "missing camera_info", "missing video", "empty video", "not a video",
        "no tail calibration", "garbage gauge calibration", "missing motor"])
def test_each_real_error_is_one_line_naming_its_key(rig_dir, change, key, says) -> None:
    (rig_dir / "garbage.yaml").write_text("image_width: [1, 2\n")
    (rig_dir / "empty.avi").touch()
    (rig_dir / "notes.avi").write_text("the tail video of trial 3 is on the lab drive\n" * 40)
    path = _rig(rig_dir, change)
    rig, errors = validate_rig_file(path)
    assert rig is None and len(errors) == 1, errors
    assert errors[0].startswith(f"{path}: ") and key in errors[0] and says in errors[0]


def test_a_missing_device_is_accepted_with_wait_for_devices(rig_dir: Path) -> None:
    path = _rig(rig_dir, _set("actuator", "port", str(rig_dir / "later")))
    assert validate_rig_file(path)[1] and not validate_rig_file(path, wait_for_devices=True)[1]


def test_run_refuses_every_error_at_once_with_exit_2_before_any_node_starts(
    rig_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import robochlam_nodes.ros.compose as compose

    def no_node(*args: object, **kwargs: object) -> None:
        raise AssertionError("a node process was started")

    monkeypatch.setattr(compose, "start_node_process", no_node)
    monkeypatch.setattr(compose, "spin_nodes", no_node)

    def change(rig: dict) -> None:
        rig["camera"]["fps"] = 0
        del rig["camera"]["calibration_file"]
        rig["strain_gauge"]["port"] = "/dev/serial/by-id/no-such-adc"

    path = _rig(rig_dir, change)
    assert main(["run", "--quiet", "--rig", str(path)]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ERROR: ")]
    assert len(lines) == 3, err
    assert any("strain_gauge.port" in line for line in lines)
    assert any("camera.fps" in line for line in lines)
    assert any("camera.calibration_file" in line for line in lines)
    assert "nothing was started" in err and "Traceback" not in err
    (path.parent / "empty.yaml").write_text("")
    assert main(["run", "--quiet", "--rig", str(path.parent / "empty.yaml")]) == 2
    assert "the rig file is empty" in capsys.readouterr().err
