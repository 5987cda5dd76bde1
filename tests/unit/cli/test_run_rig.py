from robochlam_nodes.cli.run import CAMERA, VIRTUAL_RIG, _graph, rig_parameters
from robochlam_nodes.rig.config import load_rig_config


def test_a_full_hardware_rig_drops_the_virtual_rig_and_selects_every_backend(tmp_path):
    (tmp_path / "gauge.yaml").write_text("gain_n_per_v: 0.4\noffset_v: 0.1\n")
    config = tmp_path / "rig.yaml"
    config.write_text(
        "actuator: {backend: serial, port: /dev/ttyACM0, crank_radius_m: 0.0093,"
        " lever_length_m: 0.02}\n"
        "strain_gauge: {backend: serial, port: /dev/ttyUSB0, calibration_file: gauge.yaml}\n"
        "camera: {backend: v4l2, device: /dev/video2}\n"
    )
    rig = load_rig_config(config)
    graph = _graph(rig)
    assert VIRTUAL_RIG not in graph and CAMERA in graph
    params = rig_parameters(rig)
    assert params["actuator"]["motor_port"] == "/dev/ttyACM0"
    assert params["strain_gauge"]["calibration_file"] == str(tmp_path / "gauge.yaml")
    assert params["camera"]["source"] == "/dev/video2"


def test_a_rig_with_only_a_real_camera_keeps_the_virtual_rig_without_its_frames(tmp_path):
    config = tmp_path / "rig.yaml"
    config.write_text("camera: {backend: file, path: run.avi, loop: true}\n")
    rig = load_rig_config(config)
    assert VIRTUAL_RIG in _graph(rig) and CAMERA in _graph(rig)
    params = rig_parameters(rig)
    assert params["virtual_rig"]["frame_rate_hz"] == 0.0
    assert params["camera"]["source"] == str(tmp_path / "run.avi")
    assert "strain_gauge" not in params
