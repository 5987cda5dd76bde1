"""rig-sim's ROS-free parts: the tail coupling, the files it writes, the shaft records."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robochlam_nodes.devices.rig_sim import (
    RigSim,
    RigSimConfig,
    TailCoupling,
    firmware_commands,
    parse_shaft,
    shaft_records,
    write_rig_files,
)
from robochlam_nodes.rig.config import validate_rig_file
from robochlam_nodes.rig.strain_gauge import load_gauge_calibration
from robochlam_nodes.rig.virtual import VirtualRig


def test_coupling_steps_the_virtual_rigs_tail_on_the_yoke_angle_of_each_shaft_record():
    config = RigSimConfig(stiffness_factor=1.0, drift_n_per_s=2e-4)
    coupling = TailCoupling(config)
    omega, dt = 1.31, config.step_ms * 1e-3

    def psi(theta: float) -> float:
        return float(np.arctan(math.tan(config.yoke.amplitude_rad) * math.sin(theta)))

    # the tail starts straight at the first record's base angle
    reference = VirtualRig(config.virtual_rig(), t0_s=2 * dt, base_angle_rad=psi(2 * omega * dt))
    for k in range(2, 400):  # shaft records every 5 ms from 10 ms on
        t, theta = k * dt, omega * k * dt
        uv = coupling.bridge_uv(t, theta)
        if k > 2:
            reference.advance(t, psi(theta))
            volts = (config.bridge_offset_uv * 1e-6 + config.bridge_v_per_n * reference.thrust_n
                     + config.drift_n_per_s * config.bridge_v_per_n * (t - 2 * dt))
            # 1e-3 uV = 1e-8 N: the solver amplifies the last-digit difference of the two angles
            assert uv == pytest.approx(volts * 1e6, abs=1e-3)
    assert coupling.steps == 397 and coupling.resets == 0
    assert coupling.bridge_uv(0.5, 0.0) == uv  # a record from the past changes nothing


def test_the_calibration_file_inverts_the_simulated_sensor_chain():
    config = RigSimConfig()
    cal = config.gauge_calibration
    force = 3.2e-3
    a0_v = 1e-3 * config.reference_mv + config.amplifier_gain * (
        config.bridge_offset_uv * 1e-6 + config.bridge_v_per_n * force)
    assert cal.gain_n_per_v * (a0_v - cal.offset_v) == pytest.approx(force, rel=1e-12)
    # the noise per sample spread over the firmware's 8 conversions
    assert config.conversion_noise_uv / math.sqrt(8) == pytest.approx(
        config.noise_n * config.bridge_v_per_n * 1e6)


def test_written_rig_file_passes_the_rig_check_once_the_links_exist(tmp_path):
    config = RigSimConfig(fps=10.0)
    rig_file = write_rig_files(config, tmp_path)
    _, problems = validate_rig_file(rig_file)
    assert problems and all("port" in p for p in problems)  # the simulators are not running
    for link in ("motor", "gauge"):
        (tmp_path / link).symlink_to("/dev/null")
    assert validate_rig_file(rig_file)[1] == []
    assert load_gauge_calibration(tmp_path / "gauge_calibration.yaml") == config.gauge_calibration
    video = cv2.VideoCapture(str(tmp_path / "tail.avi"))
    frames = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    video.release()
    assert frames == round(2 * math.pi / config.angular_frequency_rad_s * config.fps)  # one period


def test_harness_command_lines_carry_the_configuration(tmp_path):
    config = RigSimConfig(noise_n=1e-4, seed=4)
    commands = firmware_commands(config, tmp_path / "build", tmp_path)
    gauge = commands["gauge"]
    assert "--bridge-stdin" in gauge and gauge[gauge.index("--seed") + 1] == "4"
    assert float(gauge[gauge.index("--noise-uv") + 1]) == pytest.approx(config.conversion_noise_uv)
    assert commands["motor"][commands["motor"].index("--link") + 1] == str(tmp_path / "motor")


@pytest.mark.parametrize("line,expected", [
    ("shaft 5000.0 0.5 1.31 0.1234 333", (0.005, 0.5, 1.31, 0.1234, 333)),
    ("shaft 5000.0 nan 1.31 0.1234 333", None),
    ("shaft 5000.0 0.5 1.31 0.1234", None),
    ("motor tau_s=0.06", None),
    ("shaft a b c d e", None),
])
def test_shaft_lines_parse_or_are_refused(line, expected):
    assert parse_shaft(line) == expected


@pytest.mark.parametrize("field,value", [
    ("bridge_v_per_n", 0.0), ("noise_n", -1.0), ("reference_mv", 5000.0), ("step_ms", 50.0),
    ("counts_per_rev", 0), ("crank_radius_m", -0.01), ("drift_n_per_s", math.inf),
])
def test_configuration_out_of_range_is_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        RigSimConfig(**{field: value})


def test_shaft_records_of_the_current_run_start_after_the_last_pty_line(tmp_path):
    log = tmp_path / "motor.log"
    log.write_text("Loaded 1 .text\npty /dev/pts/3\nshaft 5000 0.1 1.0 0.1 2\n"
                   "shaft 10000 0.2 1.0 0.1 4\npty /dev/pts/4\nshaft 5000 0 0 0 0\n"
                   "shaft 10000 0 0 0 0\nshaft 150")  # the last line still being written
    assert shaft_records(log).shape == (4, 5)
    fresh = shaft_records(log, current_run=True)
    assert fresh.shape == (2, 5) and np.all(fresh[:, 3] == 0.0)
    assert list(fresh[:, 0]) == [0.005, 0.01]


def test_unplug_and_plug_refuse_an_unknown_device_or_the_wrong_state(tmp_path):
    sim = RigSim(RigSimConfig(), tmp_path / "build", tmp_path)
    with pytest.raises(ValueError, match="unknown device 'camera': motor or gauge"):
        sim.unplug("camera")
    with pytest.raises(ValueError, match="the gauge is plugged in"):
        sim.plug("gauge")
    sim.unplugged.add("motor")
    with pytest.raises(ValueError, match="the motor is unplugged already"):
        sim.unplug("motor")


class _Sim:
    """RigSim's unplug/plug, recorded."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []

    def unplug(self, name: str) -> None:
        self.calls.append(("unplug", name))

    def plug(self, name: str) -> str:
        if name == "gauge":
            raise ValueError("the gauge is plugged in")
        self.calls.append(("plug", name))
        return "/dev/pts/9"


def test_control_lines_pull_and_plug_a_device_and_report_what_they_cannot_do(tmp_path, capsys):
    from robochlam_nodes.cli.rig_sim import _control

    sim = _Sim()
    for line in ("unplug motor", "  ", "plug motor", "unplug", "shake motor", "plug gauge"):
        _control(sim, line, tmp_path)  # type: ignore[arg-type]
    assert sim.calls == [("unplug", "motor"), ("plug", "motor")]
    out, err = capsys.readouterr()
    assert f"[rig-sim] motor unplugged ({tmp_path / 'motor'} removed)" in out
    assert f"[rig-sim] motor plugged in: {tmp_path / 'motor'} -> /dev/pts/9" in out
    assert err.splitlines() == [
        "ERROR: control: 'unplug' is not a command (unplug|plug motor|gauge)",
        "ERROR: control: 'shake motor' is not a command (unplug|plug motor|gauge)",
        "ERROR: control: the gauge is plugged in",
    ]
