"""``robochlam track`` on a small MJPG video written with cv2.VideoWriter."""

from __future__ import annotations

import io
import json

import cv2
import numpy as np

from robochlam_nodes.cli import track as track_cli
from robochlam_nodes.vision import TailCalibration, save_calibration
from unit.vision.wire_scenes import (
    CONDITIONS,
    lateral_and_tip_errors,
    render_sequence,
    scene_calibration_values,
)

MM = 1e-3


def _write_video(path, frames, fps=30.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (720, 480))
    assert writer.isOpened()
    for _, frame, _ in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()


def test_track_command_writes_shapes_json_from_an_mjpg_video(tmp_path, capsys):
    scene = CONDITIONS["clean"]
    frames = render_sequence(scene, 6, seed=11)
    video = tmp_path / "tail.avi"
    _write_video(video, frames)
    cal_path = tmp_path / "cal.yaml"
    save_calibration(TailCalibration(*scene_calibration_values(scene)), cal_path)
    out = tmp_path / "out" / "shapes.json"

    code = track_cli.main([str(video), "--calibration", str(cal_path), "--out", str(out),
                           "--samples", "41"])

    assert code == 0
    err = capsys.readouterr().err
    assert "track [" in err and "6/6" in err
    data = json.loads(out.read_text())
    assert len(data) == 6
    for entry, (t, _, _) in zip(data, frames, strict=True):
        assert set(entry) >= {"t", "valid", "s", "x", "y"}
        assert entry["t"] == np.float64(t).item() or abs(entry["t"] - t) < 1e-9
        assert entry["valid"] is True
        assert len(entry["s"]) == len(entry["x"]) == len(entry["y"]) == 41
        d, tip = lateral_and_tip_errors(scene, t, np.array(entry["s"]), np.array(entry["x"]),
                                        np.array(entry["y"]))
        assert np.sqrt(np.mean(d**2)) < 0.03 * MM  # MJPG at OpenCV's default quality
        assert tip < 0.2 * MM


def test_track_command_reports_a_missing_video(tmp_path, capsys):
    cal_path = tmp_path / "cal.yaml"
    save_calibration(TailCalibration(4e-4, (10.0, 10.0), 0.0, 0.2), cal_path)
    code = track_cli.main([str(tmp_path / "none.avi"), "--calibration", str(cal_path),
                           "--out", str(tmp_path / "s.json"), "--quiet"])
    assert code == 1
    assert capsys.readouterr().err.startswith("ERROR: video")


def test_track_command_reports_a_bad_calibration(tmp_path, capsys):
    bad = tmp_path / "cal.yaml"
    bad.write_text("meters_per_pixel: 0.0004\n")
    code = track_cli.main([str(tmp_path / "v.avi"), "--calibration", str(bad),
                           "--out", str(tmp_path / "s.json"), "--quiet"])
    assert code == 1
    assert "ERROR:" in capsys.readouterr().err


def test_track_frames_accepts_any_iterable_of_time_and_frame():
    scene = CONDITIONS["inverted"]
    frames = render_sequence(scene, 3, seed=2)
    seen = []
    shapes = track_cli.track_frames(
        ((t, f) for t, f, _ in frames), TailCalibration(*scene_calibration_values(scene)),
        on_frame=lambda i, s: seen.append(i),
    )
    assert seen == [0, 1, 2]
    assert all(s.valid for s in shapes)


def test_progress_bar_without_a_known_total_counts_frames():
    stream = io.StringIO()
    bar = track_cli.ProgressBar(None, stream=stream)
    bar.update(3)
    bar.close()
    assert stream.getvalue() == "\rtrack 3 \n"
