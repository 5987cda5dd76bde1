"""The drive backend table: a name picks a class that opens its device from DriveSettings."""

import pytest

from robochlam_nodes.devices.motor import FakeMotorController
from robochlam_nodes.rig.actuation import ActuationConfig, ActuationGenerator
from robochlam_nodes.rig.drive import DRIVES, DriveError, DriveSettings, open_drive
from robochlam_nodes.rig.errors import DeviceError
from robochlam_nodes.rig.motor_serial import MotorDrive

pytestmark = pytest.mark.timeout(20)


def test_unknown_backend_names_the_registered_ones(monkeypatch):
    with pytest.raises(ValueError, match="backend must be one of dynamixel, serial, virtual, "
                                         "got 'stepper'"):
        DriveSettings(backend="stepper", port="/dev/null")
    settings = DriveSettings(backend="serial", port="/dev/null", crank_radius_m=0.01,
                             lever_length_m=0.02)
    monkeypatch.delitem(DRIVES, "serial")  # a table changed after the settings were made
    with pytest.raises(DriveError, match="unknown drive backend 'serial'; registered: dynamixel"):
        open_drive(settings)


def test_every_registered_backend_names_a_class_with_the_drive_methods():
    import importlib

    for name, target in DRIVES.items():
        module, _, cls = target.partition(":")
        drive_type = getattr(importlib.import_module(module), cls)
        for method in ("from_settings", "connect", "command", "read", "stop",
                       "emergency_stop", "heartbeat", "close"):
            assert callable(getattr(drive_type, method, None)), f"{name}: {method}"


def test_serial_backend_opens_the_fake_and_arms_its_watchdog():
    with FakeMotorController() as motor:
        settings = DriveSettings(port=motor.port, watchdog_s=0.25, crank_radius_m=0.0093,
                                 lever_length_m=0.02)
        drive = open_drive(settings)
        assert isinstance(drive, MotorDrive)
        assert drive.connect().endswith(" 2")
        assert motor.watchdog_timeout_ms == 250
        generator = ActuationGenerator(ActuationConfig(0.435, 1.0, 0.0, 0.0))
        generator.start(0.0)
        assert drive.command(generator.sample(0.0))
        assert motor.speed_rad_s == 1.0
        drive.emergency_stop()
        assert motor.speed_rad_s == 0.0
        reading = drive.read()
        assert reading.t_device_s > 0.0 and abs(reading.base_angle_rad) < 0.5
        drive.close()


def test_serial_backend_with_a_missing_port_is_a_device_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open motor controller"):
        open_drive(DriveSettings(port=str(tmp_path / "none"), crank_radius_m=0.01,
                                 lever_length_m=0.02))
