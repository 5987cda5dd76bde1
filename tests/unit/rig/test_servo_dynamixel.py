"""Servo backend: the real dynamixel_sdk against the X-series emulator on a pty."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    Protocol2PacketHandler,
)
from manual_clock import ManualClock

from robochlam_nodes.devices.dynamixel_emulator import (
    ERR_DATA_LIMIT,
    HW_OVERLOAD,
    INST_PING,
    INST_WRITE,
    FakeDynamixel,
    PacketReader,
    build_packet,
    build_status,
    crc16,
    stuff,
    unstuff,
)
from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationSample,
    ActuationState,
)
from robochlam_nodes.rig.drive import DriveSettings, open_drive
from robochlam_nodes.rig.errors import (
    ActuationLimitError,
    DeviceError,
    DeviceReplyError,
    DeviceTimeoutError,
)
from robochlam_nodes.rig.servo_dynamixel import DynamixelConfig, DynamixelDrive, _PortHandler

pytestmark = pytest.mark.timeout(30)

COUNT = 2.0 * math.pi / 4096  # rad per count
LAG_S = 0.01
MARGIN_MS = 200.0

# Packets printed in the Protocol 2.0 documentation (instruction and status examples).
DOCUMENTED_PACKETS = [
    "FF FF FD 00 01 03 00 01 19 4E",  # PING ID 1
    "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D",  # its status: model 1030, firmware 38
    "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",  # READ Present Position (132), 4 bytes
    "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",  # its status: 166
    "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",  # WRITE Goal Position (116) = 512
    "FF FF FD 00 01 04 00 55 00 A1 0C",  # its status
    "FF FF FD 00 FE 03 00 01 31 42",  # broadcast PING
]


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def servo(clock):
    with FakeDynamixel(clock=clock, lag_s=LAG_S) as fake:
        yield fake


def _config(servo: FakeDynamixel, **kwargs) -> DynamixelConfig:
    """The servo's configuration, with room in the reply timeout for a busy test machine."""
    return DynamixelConfig(servo.port, timeout_margin_ms=MARGIN_MS, **kwargs)


@pytest.fixture
def drive(servo, clock):
    with DynamixelDrive(_config(servo), clock=clock) as d:
        yield d
        servo.silent = servo.corrupt_crc = servo.truncate = False


@pytest.fixture
def sdk(servo):
    """The SDK's own port and packet handlers on the emulator, for raw instructions."""
    port = _PortHandler(servo.port, MARGIN_MS)
    assert port.setBaudRate(57600)
    yield port, PacketHandler(2.0)
    port.closePort()


def _sample(angle: float, state: ActuationState = ActuationState.RUNNING,
            rate: float = 0.0) -> ActuationSample:
    return ActuationSample(0.0, angle, rate, 0.0, 0.4, 0.4, 1.0, state, 0, ())


@pytest.mark.parametrize("text", DOCUMENTED_PACKETS)
def test_crc_matches_the_documented_packets_and_the_sdk(text):
    packet = bytes.fromhex(text)
    expected = packet[-2] | (packet[-1] << 8)
    assert crc16(packet[:-2]) == expected
    assert Protocol2PacketHandler().updateCRC(0, list(packet[:-2]), len(packet) - 2) == expected


def test_packet_builders_reproduce_the_documented_packets():
    assert build_packet(1, 0x01) == bytes.fromhex(DOCUMENTED_PACKETS[0])
    assert build_status(1, 0, bytes([0x06, 0x04, 0x26])) == bytes.fromhex(DOCUMENTED_PACKETS[1])
    assert build_packet(1, INST_WRITE, bytes([0x74, 0, 0, 2, 0, 0])) == bytes.fromhex(
        DOCUMENTED_PACKETS[4])


def test_byte_stuffing_round_trips_and_agrees_with_the_sdk():
    body = bytes([INST_WRITE, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD])
    stuffed = stuff(body)
    assert stuffed == body[:6] + b"\xfd" + body[6:] + b"\xfd"
    assert unstuff(stuffed) == body
    sdk_packet = [0xFF, 0xFF, 0xFD, 0x00, 1, len(body) + 2, 0, *body, 0, 0]
    sdk_packet = Protocol2PacketHandler().addStuffing(sdk_packet)
    assert bytes(sdk_packet[7:-2]) == stuffed
    assert PacketReader().feed(b"\x00\x12" + build_packet(1, INST_WRITE, body[1:]))[0].params == (
        body[1:])


def test_packet_reader_flags_a_bad_crc_and_waits_for_a_split_packet():
    reader = PacketReader()
    good = build_packet(1, 0x01)
    assert reader.feed(good[:5]) == []
    (packet,) = reader.feed(good[5:])
    assert (packet.packet_id, packet.instruction, packet.crc_ok) == (1, 0x01, True)
    (bad,) = reader.feed(good[:-1] + bytes([good[-1] ^ 1]))
    assert not bad.crc_ok


def test_identify_names_model_firmware_and_id(drive):
    assert drive.identify() == (
        "XM430-W350 (model 1020), firmware 48, id 1, protocol 2.0 at 57600 baud")


def test_opening_configures_position_mode_limits_and_profile_with_torque_off(servo, clock):
    servo.set_item("Operating Mode", 1)  # velocity mode, as a previous user left it
    config = _config(servo, min_angle_rad=-0.5, max_angle_rad=0.8,
                             profile_velocity_rad_s=3.0)
    with DynamixelDrive(config, clock=clock):
        assert servo.item("Operating Mode") == 3
        assert servo.item("Min Position Limit") == 2048 - round(0.5 / COUNT)
        assert servo.item("Max Position Limit") == 2048 + round(0.8 / COUNT)
        assert servo.item("Profile Velocity") == round(3.0 * 60 / (2 * math.pi) / 0.229)
        assert servo.item("Torque Enable") == 0


def test_opening_sets_status_return_level_2_when_the_servo_answers_reads_only(servo, clock):
    servo.set_item("Status Return Level", 1)
    with DynamixelDrive(_config(servo), clock=clock) as drive:
        assert servo.item("Status Return Level") == 2
        assert drive.command(_sample(0.05))  # writes are confirmed again


def test_status_return_level_decides_which_instructions_are_answered(servo, sdk):
    port, packet = sdk
    servo.set_item("Status Return Level", 1)
    assert packet.write4ByteTxRx(port, 1, 116, 2100)[0] == COMM_RX_TIMEOUT  # no status
    assert servo.item("Goal Position") == 2100  # but executed
    assert packet.read4ByteTxRx(port, 1, 116) == (2100, COMM_SUCCESS, 0)
    servo.set_item("Status Return Level", 0)
    assert packet.read4ByteTxRx(port, 1, 116)[1] == COMM_RX_TIMEOUT
    assert packet.ping(port, 1) == (1020, COMM_SUCCESS, 0)  # PING is always answered


def test_sync_write_and_sync_read_reach_the_servo_by_id(servo, sdk):
    port, packet = sdk
    writer = GroupSyncWrite(port, packet, 116, 4)
    assert writer.addParam(1, list((2300).to_bytes(4, "little")))
    assert writer.addParam(2, list((100).to_bytes(4, "little")))  # another servo's
    assert writer.txPacket() == COMM_SUCCESS
    reader = GroupSyncRead(port, packet, 116, 4)
    assert reader.addParam(1)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert reader.getData(1, 116, 4) == 2300


def test_reboot_clears_a_hardware_error_and_keeps_the_eeprom(servo, sdk):
    port, packet = sdk
    assert packet.write4ByteTxRx(port, 1, 48, 3000) == (COMM_SUCCESS, 0)
    servo.inject_hardware_error(HW_OVERLOAD)
    assert packet.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0x80)  # alert only
    assert servo.item("Torque Enable") == 0  # held off
    assert packet.reboot(port, 1) == (COMM_SUCCESS, 0x80)
    assert packet.read1ByteTxRx(port, 1, 70) == (0, COMM_SUCCESS, 0)
    assert packet.read4ByteTxRx(port, 1, 48) == (3000, COMM_SUCCESS, 0)
    assert packet.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert servo.item("Torque Enable") == 1


def test_idle_samples_before_a_start_leave_the_torque_off(drive, servo):
    assert not drive.command(_sample(0.0, ActuationState.IDLE))
    assert servo.item("Torque Enable") == 0
    assert not drive.torque_on


def test_first_motion_turns_the_torque_on_without_jumping(drive, servo, clock):
    servo.set_item("Present Position", 2100)  # turned by hand while the torque was off
    assert drive.command(_sample(0.01))
    assert servo.item("Torque Enable") == 1
    assert servo.item("Goal Position") == 2048 + round(0.01 / COUNT)
    writes = [p for p in servo.instructions if p.instruction == INST_WRITE]
    goal_writes = [int.from_bytes(p.params[2:], "little") for p in writes if p.params[0] == 116]
    assert goal_writes[-2:] == [2100, 2048 + round(0.01 / COUNT)]  # held first, then moved


@pytest.mark.slow
def test_streamed_sine_is_read_back_within_the_servo_lag(drive, servo, clock):
    amplitude, omega, dt = 0.435, 5.0, 0.01
    gen = ActuationGenerator(ActuationConfig(amplitude, omega, 0.0, 0.0))
    t0 = clock.t
    gen.start(0.0)
    expected = 2048.0  # the lag model integrated over the quantized goals
    goal = 2048
    worst_error, peak, t_first = 0.0, 0.0, 0.0
    for k in range(200):
        clock.t = t0 + k * dt
        expected = goal + (expected - goal) * math.exp(-dt / LAG_S) if k else expected
        sample = gen.sample(k * dt)
        drive.command(sample)
        goal = 2048 + round(sample.base_angle_rad / COUNT)
        reading = drive.read()
        assert reading.present_counts == pytest.approx(expected, abs=1.0)
        if k == 0:
            t_first = reading.t_device_s
        assert reading.t_device_s - t_first == pytest.approx(clock.t - t0, abs=1e-3)
        assert reading.crank_angle_rad == reading.base_angle_rad
        if k * dt >= 0.1:
            worst_error = max(worst_error, abs(reading.base_angle_rad - sample.base_angle_rad))
        peak = max(peak, abs(reading.base_angle_rad))
    # a first-order lag tau behind a goal held for dt: error <= a0 omega (tau + dt)
    assert worst_error <= amplitude * omega * (LAG_S + dt) + COUNT
    assert peak == pytest.approx(amplitude, abs=amplitude * omega * LAG_S)


def test_angle_beyond_the_configured_limits_is_refused_before_sending(servo, clock):
    config = _config(servo, min_angle_rad=-0.5, max_angle_rad=0.5)
    with DynamixelDrive(config, clock=clock) as drive:
        drive.command(_sample(0.1))
        goal = servo.item("Goal Position")
        with pytest.raises(ActuationLimitError, match=r"0\.6 rad is outside .*\[-0\.5, 0\.5\]"):
            drive.command(_sample(0.6))
        assert servo.item("Goal Position") == goal


def test_the_servo_refuses_a_goal_beyond_its_own_position_limits(drive, servo):
    drive.command(_sample(0.0))
    servo.set_item("Max Position Limit", 2100)  # changed behind the drive's back
    with pytest.raises(DeviceReplyError, match="beyond the configured limit") as info:
        drive.command(_sample(0.3))
    assert info.value.reason == "data-limit"
    assert servo.item("Goal Position") == 2048


def test_the_sdk_sees_the_data_limit_error_in_the_status_packet(servo, sdk):
    port, packet = sdk
    result, error = packet.write1ByteTxRx(port, 1, 64, 2)
    assert (result, error) == (COMM_SUCCESS, 0x04)  # beyond the item's range
    result, error = packet.write4ByteTxRx(port, 1, 116, 4095 + 1)
    assert (result, error) == (COMM_SUCCESS, ERR_DATA_LIMIT)  # position mode: the limits
    servo.set_item("Max Position Limit", 3000)
    result, error = packet.write4ByteTxRx(port, 1, 116, 3500)
    assert (result, error) == (COMM_SUCCESS, ERR_DATA_LIMIT)
    result, error = packet.write1ByteTxRx(port, 1, 64, 1)
    assert (result, error) == (COMM_SUCCESS, 0)
    result, error = packet.write4ByteTxRx(port, 1, 48, 4095)  # EEPROM with the torque on
    assert (result, error) == (COMM_SUCCESS, 0x07)


def test_a_base_rate_beyond_the_profile_velocity_is_refused(drive):
    with pytest.raises(ActuationLimitError, match="profile velocity 4 rad/s"):
        drive.command(_sample(0.1, rate=4.5))


@pytest.mark.parametrize("action", ["stop", "emergency_stop", "close"])
def test_stop_emergency_stop_and_close_turn_the_torque_off(drive, servo, action):
    drive.command(_sample(0.2))
    assert servo.item("Torque Enable") == 1
    getattr(drive, action)()
    assert servo.item("Torque Enable") == 0
    assert not drive.torque_on


def test_after_an_emergency_stop_only_an_idle_sample_rearms_the_drive(drive, servo):
    drive.command(_sample(0.2))
    drive.emergency_stop()
    assert not drive.command(_sample(0.25))  # a sample already on its way
    assert servo.item("Torque Enable") == 0
    assert not drive.command(_sample(0.0, ActuationState.IDLE))
    assert drive.command(_sample(0.01))  # a new start
    assert servo.item("Torque Enable") == 1


def test_a_goal_after_torque_off_is_not_followed(drive, servo, clock):
    drive.command(_sample(0.0))
    drive.stop()
    before = servo.position_counts
    result, error = drive._packet.write4ByteTxRx(drive._port, 1, 116, 2500)
    assert (result, error) == (COMM_SUCCESS, 0)
    clock.t += 1.0
    assert servo.position_counts == before


@pytest.mark.slow
def test_a_silent_servo_raises_device_timeout_error(drive, servo, clock):
    servo.silent = True
    with pytest.raises(DeviceTimeoutError, match="did not answer READ Present Position"):
        drive.read()
    clock.t += 1.0  # the link check is due
    with pytest.raises(DeviceTimeoutError):
        drive.heartbeat()


def test_heartbeat_pings_only_when_the_line_was_quiet_for_the_link_check(drive, servo, clock):
    drive.read()
    pings = sum(p.instruction == INST_PING for p in servo.instructions)
    assert drive.heartbeat() is False  # a read just now: the link is known good
    clock.t += 0.6
    assert drive.heartbeat() is True
    assert sum(p.instruction == INST_PING for p in servo.instructions) == pings + 1
    assert drive.heartbeat() is False


def test_corrupted_replies_raise_device_error(drive, servo):
    servo.corrupt_crc = True
    with pytest.raises(DeviceError, match="Incorrect status packet") as info:
        drive.read()
    assert not isinstance(info.value, DeviceTimeoutError)
    servo.corrupt_crc = False
    servo.truncate = True
    with pytest.raises(DeviceError, match="Incorrect status packet"):
        drive.identify()
    servo.truncate = False
    assert drive.read().present_counts == 2048  # the drive recovers once the line is clean


def test_a_hardware_error_is_reported_and_keeps_the_torque_off(drive, servo):
    drive.command(_sample(0.1))
    servo.inject_hardware_error(HW_OVERLOAD)
    assert servo.item("Torque Enable") == 0
    with pytest.raises(DeviceReplyError, match="hardware error \\(overload\\)") as info:
        drive.read()
    assert info.value.reason == "hardware-alert"
    drive.emergency_stop()  # still possible: torque off is confirmed despite the alert
    assert servo.item("Torque Enable") == 0


def test_the_realtime_tick_is_unwrapped_into_a_monotonic_device_time(drive, clock):
    clock.t = 32.760
    first = drive.read().t_device_s
    clock.t = 32.800  # the servo's tick wraps at 32.768 s
    second = drive.read().t_device_s
    assert second - first == pytest.approx(0.040, abs=1e-3)


def test_direction_minus_one_turns_positive_angles_to_lower_counts(servo, clock):
    config = _config(servo, direction=-1)
    assert config.angle_to_counts(0.1) == 2048 - round(0.1 / COUNT)
    assert config.counts_to_angle(config.angle_to_counts(-0.3)) == pytest.approx(-0.3, abs=COUNT)
    with DynamixelDrive(config, clock=clock) as drive:
        drive.command(_sample(0.1))
        assert servo.item("Goal Position") == 2048 - round(0.1 / COUNT)


def test_a_missing_port_is_a_device_error():
    with pytest.raises(DeviceError, match="cannot open the servo port /nonexistent/tty"):
        DynamixelDrive(DynamixelConfig("/nonexistent/tty"))


def test_a_wrong_servo_id_times_out_at_open(servo, clock):
    with pytest.raises(DeviceTimeoutError, match=r"servo 7 .* did not answer PING"):
        DynamixelDrive(_config(servo, servo_id=7), clock=clock)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("port", "", "port must name"),
        ("baudrate", 12345, "baudrate must be one of"),
        ("servo_id", 253, "servo_id must be in"),
        ("zero_position", 4096, "zero_position must be in"),
        ("direction", 0, "direction must be"),
        ("min_angle_rad", 0.1, "must enclose 0"),
        ("max_angle_rad", math.nan, "max_angle_rad must be a finite"),
        ("max_angle_rad", 3.5, "outside the servo's range"),
        ("profile_velocity_rad_s", -1.0, "profile_velocity_rad_s must be in"),
        ("retries", -1, "retries must be"),
    ],
)
def test_config_rejects_bad_values_with_a_clear_message(field, value, message):
    kwargs = {"port": "/dev/ttyUSB0", field: value}
    with pytest.raises(ValueError, match=message):
        DynamixelConfig(**kwargs)


def _settings(port: str, **kwargs) -> DriveSettings:
    return DriveSettings(backend="dynamixel", port=port, baudrate=57600, timeout_s=0.3,
                         **kwargs)


def test_open_drive_dynamixel_opens_without_contact_and_connect_configures(tmp_path):
    link = tmp_path / "servo"
    with FakeDynamixel(link_path=link, initial_position=2000) as servo:
        assert servo.port == str(link) and link.resolve() == Path(servo.pty)
        drive = open_drive(_settings(str(link), zero_position=2000, direction=-1,
                                     max_angle_rad=1.0, min_angle_rad=-0.5))
        try:
            assert servo.instructions == []  # opened, not yet contacted
            identity = drive.connect()
            assert identity.startswith("XM430-W350 (model 1020)") and "id 1" in identity
            assert servo.item("Torque Enable") == 0
            assert (servo.item("Min Position Limit"), servo.item("Max Position Limit")) == (
                2000 - round(1.0 / COUNT), 2000 + round(0.5 / COUNT))
            assert drive.config.timeout_margin_ms == pytest.approx(300.0 - 34.0)
            drive.command(_sample(0.2))
            assert servo.item("Goal Position") == 2000 - round(0.2 / COUNT)
            drive.emergency_stop()
            assert servo.item("Torque Enable") == 0
        finally:
            drive.close()
    assert not link.exists()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"direction": 2}, "direction must be"),
        ({"zero_position": 5000}, "zero_position must be in"),
        ({"baudrate": 250000}, "baudrate must be one of"),
        ({"profile_velocity_rad_s": -0.1}, "profile_velocity_rad_s must be in"),
        ({"max_angle_rad": -0.1}, "must enclose 0"),
    ],
)
def test_drive_settings_a_servo_cannot_use_are_refused_before_opening(kwargs, message):
    settings = _settings("/nonexistent/tty")
    with pytest.raises(ValueError, match=message):  # DriveSettings asks the servo's check
        dataclasses.replace(settings, **kwargs)


def test_the_emulator_logs_each_write_with_the_host_time(drive, servo):
    before = time.monotonic()
    drive.command(_sample(0.1))
    drive.stop()
    torque = [(t, v) for t, name, v in servo.writes if name == "Torque Enable"]
    assert [v for _, v in torque][-2:] == [1, 0]
    assert all(before <= t <= time.monotonic() for t, _ in torque[-2:])


def test_the_emulator_process_answers_the_sdk_logs_writes_dumps_and_ends_on_sigint(tmp_path):
    import robochlam_nodes

    link = tmp_path / "servo"
    package_root = str(Path(robochlam_nodes.__file__).resolve().parents[1])
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join(filter(None, [package_root,
                                                       os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "robochlam_nodes.devices.dynamixel_emulator", "--link", str(link),
         "--position", "2100"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=env)
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline().split()
        assert ready[:3] == ["ready", str(link), "->"] and ready[3].startswith("/dev/pts/")
        before = time.monotonic()
        with DynamixelDrive(DynamixelConfig(str(link), timeout_margin_ms=MARGIN_MS)) as drive:
            assert drive.read().present_counts == 2100
            drive.command(_sample(0.1))
        after = time.monotonic()
        writes = []
        while sum(name == "Torque Enable" for _, _, name in writes) < 3:
            kind, t, value, name = proc.stdout.readline().rstrip("\n").split(" ", 3)
            assert kind == "write"
            writes.append((float(t), int(value), name))
        torque = [v for _, v, name in writes if name == "Torque Enable"]
        assert torque == [0, 1, 0]  # configure, first motion, close
        goals = [v for _, v, name in writes if name == "Goal Position"]
        assert goals == [2100, 2048 + round(0.1 / COUNT)]  # present first: no jump
        assert all(before <= t <= after for t, _, _ in writes)  # one monotonic clock
        proc.send_signal(signal.SIGUSR1)
        kind, _, table = proc.stdout.readline().split(" ", 2)
        assert kind == "state"
        state = json.loads(table)
        assert state["Torque Enable"] == 0 and state["Goal Position"] == goals[-1]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert out.strip().endswith("stopped") and not link.exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
