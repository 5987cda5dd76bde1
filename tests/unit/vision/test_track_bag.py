"""`robochlam track` reads the camera/image_raw topic of a bag (no DDS)."""

import json
import math

import numpy as np

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, qos_profile
from robochlam_nodes.cli import main as cli
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.rig.render import RenderConfig, TailRenderer
from robochlam_nodes.vision.calibration import TailCalibration, save_calibration


def _image(t, frame):
    return serialize(
        make(
            "sensor_msgs/msg/Image",
            header=header(t, "camera"),
            height=frame.shape[0],
            width=frame.shape[1],
            encoding="mono8",
            is_bigendian=0,
            step=frame.shape[1],
            data=frame.ravel(),
        )
    )


def test_track_command_follows_the_tail_in_a_bag_of_rendered_frames(tmp_path, capsys):
    cal = TailCalibration(0.2 / 480.0, (150.0, 240.0), 0.0, 0.2)
    save_calibration(cal, tmp_path / "cal.yaml")
    renderer = TailRenderer(cal, RenderConfig(), seed=3)
    pred = predict(paper_scene(1.31, 0.435), method="linear")
    bag = tmp_path / "bag"
    phases = np.linspace(0, 2 * math.pi, 6, endpoint=False)
    with BagRecorder(bag) as rec:
        rec.add_topic(
            "/robochlam/camera/image_raw", "sensor_msgs/msg/Image", [qos_profile("best_effort")]
        )
        for k, phase in enumerate(phases):
            _, x, y = pred.shape_at(phase)
            frame = renderer.render(x, y, k)
            rec.write(
                "/robochlam/camera/image_raw",
                round((10 + k / 30) * 1e9),
                _image(10 + k / 30, frame),
            )
    out = tmp_path / "shapes.json"
    code = cli.main(
        [
            "track",
            str(bag),
            "--calibration",
            str(tmp_path / "cal.yaml"),
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0, capsys.readouterr().err
    shapes = json.loads(out.read_text())
    assert len(shapes) == len(phases) and all(s["valid"] for s in shapes)
    assert abs(shapes[1]["t"] - (10 + 1 / 30)) < 1e-8  # the header stamp (ns)
    for shape, phase in zip(shapes, phases, strict=True):
        _, x, y = pred.shape_at(phase)
        assert abs(shape["y"][-1] - y[-1]) < 1e-3  # tip within 1 mm of the true one


def test_bag_without_camera_topic_is_a_clear_error(tmp_path, capsys):
    bag = tmp_path / "bag"
    with BagRecorder(bag) as rec:
        rec.add_topic("/robochlam/thrust/measured", "geometry_msgs/msg/WrenchStamped")
    (tmp_path / "cal.yaml").write_text(
        "meters_per_pixel: 0.0004\nbase_pixel: [150, 240]\nrest_direction_deg: 0\n"
        "tail_length_m: 0.2\n"
    )
    code = cli.main(
        [
            "track",
            str(bag),
            "--calibration",
            str(tmp_path / "cal.yaml"),
            "--out",
            str(tmp_path / "s.json"),
        ]
    )
    assert code == 1
    assert "no camera/image_raw" in capsys.readouterr().err
