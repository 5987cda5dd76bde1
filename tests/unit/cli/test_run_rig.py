import math

import pytest

from robochlam_nodes.cli.run import CAMERA, VIRTUAL_RIG, _graph, rig_parameters
from robochlam_nodes.rig.config import load_rig_config
from robochlam_nodes.rig.errors import ActuationLimitError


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


def test_each_device_has_one_settings_dataclass_for_its_rig_section_and_its_node():
    """The rig file's section, the backend's settings and the node's parameters are one class:
    every key of a section is a field of it, and every field is a declared node parameter."""
    import dataclasses

    from robochlam_nodes.nodes.actuator_node import ActuatorParams
    from robochlam_nodes.nodes.camera_node import CameraParams
    from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeParams
    from robochlam_nodes.rig.config import SECTIONS
    from robochlam_nodes.settings import parameter_names

    nodes = {"actuator": ActuatorParams, "strain_gauge": StrainGaugeParams,
             "camera": CameraParams}
    assert set(SECTIONS) == set(nodes)
    for name, settings in SECTIONS.items():
        held = [f for f in dataclasses.fields(nodes[name])
                if isinstance(getattr(nodes[name](), f.name), settings)]
        assert len(held) == 1, name  # the node holds the device's settings once
        own = {f.name for f in dataclasses.fields(nodes[name])} - {held[0].name}
        names = parameter_names(settings)
        assert len(set(names.values())) == len(names), name
        assert not own & set(names.values()), name  # no parameter declared twice


def test_a_rig_file_with_every_key_set_passes_each_value_to_its_node(tmp_path):
    for name in ("gauge.yaml", "tail.yaml", "ost.yaml"):
        (tmp_path / name).write_text("")
    config = tmp_path / "rig.yaml"
    config.write_text(
        "actuator: {backend: serial, port: /dev/ttyACM0, baudrate: 57600, timeout_s: 0.3,"
        " watchdog_s: 0.2, counts_per_rev: 2048, crank_radius_m: 0.0093,"
        " lever_length_m: 0.02, motor_id: 3}\n"
        "strain_gauge: {backend: serial, port: /dev/ttyUSB0, baudrate: 9600,"
        " calibration_file: gauge.yaml}\n"
        "camera: {backend: v4l2, source: /dev/video2, loop: true, realtime: false, width: 640,"
        " height: 400, fps: 25, mono: false, calibration_file: tail.yaml,"
        " camera_info_file: ost.yaml}\n"
    )
    params = rig_parameters(load_rig_config(config))
    assert params["actuator"] == {
        "motor_backend": "serial", "motor_port": "/dev/ttyACM0", "motor_baudrate": 57600,
        "motor_timeout_s": 0.3, "watchdog_s": 0.2, "counts_per_rev": 2048,
        "crank_radius_m": 0.0093, "lever_length_m": 0.02, "motor_id": 3,
        "amplitude_rad": params["actuator"]["amplitude_rad"],
        "servo_zero_position": 2048, "servo_direction": 1,
        "servo_min_angle_rad": -math.pi / 2, "servo_max_angle_rad": math.pi / 2,
        "servo_profile_velocity_rad_s": 4.0,
    }
    assert params["strain_gauge"] == {
        "backend": "serial", "port": "/dev/ttyUSB0", "baudrate": 9600,
        "calibration_file": str(tmp_path / "gauge.yaml"),
    }
    assert params["camera"] == {
        "backend": "v4l2", "source": "/dev/video2", "loop": True, "realtime": False,
        "width": 640, "height": 400, "fps": 25.0, "mono": False, "rate_factor": 1.0,
        "calibration_file": str(tmp_path / "tail.yaml"),
        "camera_info_file": str(tmp_path / "ost.yaml"),
    }


def test_a_servo_rig_passes_its_servo_keys_and_leaves_the_amplitude_to_the_actuator(tmp_path):
    from robochlam_nodes.nodes.actuator_node import ActuatorParams

    config = tmp_path / "rig.yaml"
    config.write_text(
        "actuator: {backend: dynamixel, port: /dev/ttyUSB1, baudrate: 1000000, motor_id: 4,"
        " zero_position: 1000, direction: -1, min_angle_rad: -0.8, max_angle_rad: 0.9,"
        " profile_velocity_rad_s: 3.0}\n"
    )
    params = rig_parameters(load_rig_config(config))["actuator"]
    assert "amplitude_rad" not in params  # a servo realises the commanded a0 sin(omega t)
    assert {k: params[k] for k in ("motor_backend", "motor_baudrate", "motor_id",
                                   "servo_zero_position", "servo_direction",
                                   "servo_min_angle_rad", "servo_max_angle_rad",
                                   "servo_profile_velocity_rad_s")} == {
        "motor_backend": "dynamixel", "motor_baudrate": 1000000, "motor_id": 4,
        "servo_zero_position": 1000, "servo_direction": -1, "servo_min_angle_rad": -0.8,
        "servo_max_angle_rad": 0.9, "servo_profile_velocity_rad_s": 3.0,
    }
    node = ActuatorParams(drive=load_rig_config(config).actuator)
    assert node.limits().max_amplitude_rad == 0.8  # the servo's limits tighten the actuator's
    assert node.limits().max_base_rate_rad_s == 3.0
    assert node.drive.direction == -1


def test_servo_actuator_parameters_the_servo_cannot_use_are_refused_with_the_reason():
    from robochlam_nodes.nodes.actuator_node import ActuatorParams
    from robochlam_nodes.rig.drive import DriveSettings

    servo = {"port": "/dev/ttyUSB1", "backend": "dynamixel"}
    with pytest.raises(ValueError, match="direction must be \\+1 or -1, got 0"):
        DriveSettings(**servo, direction=0)
    with pytest.raises(ValueError, match="baudrate must be one of"):
        DriveSettings(**servo, baudrate=250000)
    with pytest.raises(ActuationLimitError, match="max_amplitude_rad"):
        # the default a0 = 0.435 rad is beyond the servo's limit
        ActuatorParams(drive=DriveSettings(**servo, max_angle_rad=0.3))


def test_namespace_moves_the_node_entries_of_a_params_file(tmp_path):
    import yaml

    from robochlam_nodes.cli.run import namespaced_params_file

    source = tmp_path / "p.yaml"
    source.write_text(
        "/robochlam/actuator: {ros__parameters: {amplitude_rad: 0.3}}\n"
        "/**: {ros__parameters: {use_sim_time: false}}\n"
    )
    moved = namespaced_params_file(source, "/rigA", tmp_path / "moved.yaml")
    assert yaml.safe_load(moved.read_text()) == {
        "/rigA/actuator": {"ros__parameters": {"amplitude_rad": 0.3}},
        "/**": {"ros__parameters": {"use_sim_time": False}},
    }
    assert namespaced_params_file(source, "/robochlam", tmp_path / "same.yaml") == source


def test_run_options_become_ros_arguments_for_every_node(tmp_path):
    import argparse

    import yaml

    from robochlam_nodes.cli.run import _ros_args, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        ["--namespace", "rigA", "--start", "--ros-args", "-r", "a:=b", "-p", "x:=1"]
    )
    out = _ros_args(args, None, tmp_path)
    assert out[-4:] == ["-r", "__ns:=/rigA", "-r", "a:=b"]
    files = [out[k + 1] for k, v in enumerate(out) if v == "--params-file"]
    assert len(files) == 1
    merged = yaml.safe_load(open(files[0]))
    assert merged["/rigA/actuator"]["ros__parameters"]["start_motor"] is True
    assert all(merged[f"/rigA/{n}"]["ros__parameters"]["x"] == 1
               for n in ("actuator", "model", "monitor"))
    assert not any(str(k).startswith("/robochlam/") or "*" in str(k) for k in merged)


def test_the_command_line_wins_over_the_default_params_file(tmp_path):
    import argparse

    import yaml

    from robochlam_nodes.cli.run import _ros_args, add_arguments

    user = tmp_path / "user.yaml"
    user.write_text("/**: {ros__parameters: {period_s: 2.5, angular_frequency_rad_s: 2.0}}\n")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        ["--ros-args", "-p", "amplitude_rad:=0.3", "--params-file", str(user),
         "-p", "stiffness_n_m2:=1e-3"]
    )
    out = _ros_args(args, None, tmp_path)
    files = [out[k + 1] for k, v in enumerate(out) if v == "--params-file"]
    assert "-p" not in out and str(user) not in out
    merged = yaml.safe_load(open(files[0]))
    actuator = merged["/robochlam/actuator"]["ros__parameters"]
    assert actuator["amplitude_rad"] == 0.3  # the default file's own entry says 0.435
    assert actuator["angular_frequency_rad_s"] == 2.0
    assert actuator["stiffness_n_m2"] == 1e-3  # 1e-3 is a float for rcl, not a string
    assert actuator["phase_rad"] == 0.0  # untouched defaults stay
    assert merged["/robochlam/monitor"]["ros__parameters"]["period_s"] == 2.5


def test_a_later_layer_wins_and_a_node_key_beats_a_wildcard_within_one():
    from robochlam_nodes.ros.params import resolve_node_parameters

    layers = [
        {"/robochlam/a": {"ros__parameters": {"x": 1}}, "/**": {"ros__parameters": {"x": 0}}},
        {"/**": {"ros__parameters": {"x": 2}}, "/robochlam/*": {"ros__parameters": {"y": 3}}},
        {"b": {"ros__parameters": {"z": 4}}, "/other/a": {"ros__parameters": {"x": 9}}},
    ]
    resolved = resolve_node_parameters(layers, ["/robochlam/a", "/b"])
    assert resolved == {"/robochlam/a": {"x": 2, "y": 3}, "/b": {"x": 2, "z": 4}}


def test_a_malformed_parameter_argument_is_refused():
    import pytest

    from robochlam_nodes.cli.run import split_parameter_arguments

    with pytest.raises(ValueError, match="name:=value"):
        split_parameter_arguments(["-p", "amplitude_rad=0.3"])
    with pytest.raises(ValueError, match="needs a file"):
        split_parameter_arguments(["--params-file"])


def test_bad_namespaces_are_refused_with_the_rule():
    import pytest

    from robochlam_nodes.ros.topics import namespace_of

    assert namespace_of("rigA/") == "/rigA"
    for bad in ("", "/", "1rig", "rig-A", "a//b"):
        with pytest.raises(ValueError, match="namespace must be"):
            namespace_of(bad)
