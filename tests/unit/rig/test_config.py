"""Rig configuration file: sections, defaults, validation, relative paths, camera factory."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from robochlam_nodes.rig.camera_source import CameraSourceError, VideoFileSource, open_camera
from robochlam_nodes.rig.config import RigConfig, RigConfigError, load_rig_config

EXAMPLE = {
    "actuator": {"backend": "serial", "port": "/dev/ttyACM0", "crank_radius_m": 0.0093,
                 "lever_length_m": 0.02},
    "strain_gauge": {"backend": "serial", "port": "/dev/ttyACM1",
                     "calibration_file": "gauge.yaml"},
    "camera": {"backend": "v4l2", "source": 0, "width": 720, "height": 480, "fps": 30},
}


def _write(tmp_path, data):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_full_configuration_loads_with_relative_paths_resolved(tmp_path):
    cfg = load_rig_config(_write(tmp_path, EXAMPLE))
    assert cfg.actuator.backend == "serial" and cfg.actuator.counts_per_rev == 4096
    assert cfg.actuator.yoke().amplitude_rad == pytest.approx(np.arctan(0.0093 / 0.02))
    assert cfg.strain_gauge.calibration_file == str((tmp_path / "gauge.yaml").resolve())
    assert cfg.camera.source == "0" and cfg.camera.fps == 30.0
    assert not cfg.needs_virtual_rig


def test_missing_sections_default_to_the_virtual_rig(tmp_path):
    cfg = load_rig_config(_write(tmp_path, {"camera": {"backend": "file", "source": "a.avi"}}))
    assert cfg.camera.source == str(tmp_path / "a.avi")
    assert cfg.actuator.backend == "virtual" and cfg.strain_gauge.backend == "virtual"
    assert cfg.needs_virtual_rig
    assert load_rig_config(_write(tmp_path, None)) == RigConfig()


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"motor": {}}, "unknown sections \\['motor'\\]"),
        ({"actuator": {"backend": "serial", "port": "x", "crank_radius_m": 0.01}},
         "actuator.lever_length_m must be > 0"),
        ({"actuator": {"backend": "stepper"}},
         "actuator.backend must be one of dynamixel, serial, virtual"),
        ({"actuator": {"backend": "dynamixel", "port": "x", "direction": 0}},
         "actuator: direction must be \\+1 or -1, got 0"),
        ({"actuator": {"backend": "dynamixel", "port": "x", "zero_position": 4096}},
         "actuator: zero_position must be in \\[0, 4095\\]"),
        ({"actuator": {"backend": "dynamixel", "port": "x", "crank_radius_m": 0.01}},
         "describe a Scotch yoke"),
        ({"strain_gauge": {"backend": "serial"}}, "strain_gauge.port is required"),
        ({"strain_gauge": {"baudrate": 9600.5}}, "strain_gauge.baudrate must be an integer"),
        ({"strain_gauge": {"baudrate": 9600}}, "strain_gauge.backend is required"),
        ({"strain_gauge": {"backend": "virtual", "port": "/dev/ttyACM1"}},
         "strain_gauge.port names a device, but the virtual rig serves this gauge"),
        ({"camera": {"backend": "v4l2", "colour": 1}}, "camera: unknown keys \\['colour'\\]"),
        ({"camera": {"mono": "yes"}}, "camera.mono must be true or false"),
        ({"camera": {"backend": "file"}}, "camera.source is required with backend file"),
        ({"camera": {"backend": "file", "path": "a.avi", "source": "b.avi"}},
         "camera: path and source name the same key \\(source\\): keep one"),
        ({"camera": {"backend": "v4l2", "source": "/dev/video0", "fps": -1}},
         "camera.fps must be >= 0, got -1"),
    ],
)
def test_invalid_configurations_name_the_key(tmp_path, data, message):
    with pytest.raises(RigConfigError, match=message):
        load_rig_config(_write(tmp_path, data))


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(RigConfigError, match="cannot read"):
        load_rig_config(tmp_path / "none.yaml")


def test_file_camera_backend_opens_a_video_source(tmp_path):
    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (32, 24))
    for k in range(3):
        writer.write(np.full((24, 32, 3), 50 * k, np.uint8))
    writer.release()
    cfg = load_rig_config(_write(tmp_path, {"camera": {"backend": "file", "source": "v.avi",
                                                       "realtime": False}}))
    with open_camera(cfg.camera) as src:
        assert isinstance(src, VideoFileSource)
        frames = list(src)
    assert len(frames) == 3 and frames[0].image.ndim == 2
    with pytest.raises(CameraSourceError, match="virtual camera"):
        open_camera(RigConfig().camera)


def test_older_rig_files_name_the_camera_source_device_or_path(tmp_path):
    v4l2 = load_rig_config(_write(tmp_path, {"camera": {"backend": "v4l2", "device": 2}}))
    assert v4l2.camera.source == "2"
    video = load_rig_config(_write(tmp_path, {"camera": {"backend": "file", "path": "v.avi"}}))
    assert video.camera.source == str(tmp_path / "v.avi")
