"""Motor controller protocol: the pyserial client against the fake device on a pty."""

from __future__ import annotations

import itertools
import math
import os

import pytest
from manual_clock import ManualClock

from robochlam_nodes.devices.motor import FakeMotorController
from robochlam_nodes.rig.actuation import ActuationConfig, ActuationGenerator, ScotchYokeLever
from robochlam_nodes.rig.errors import (
    DeviceError,
    DeviceReplyError,
    DeviceTimeoutError,
    WatchdogTrippedError,
)
from robochlam_nodes.rig.lineproto import FrameError, checksum, frame, unframe
from robochlam_nodes.rig.motor_serial import (
    MotorController,
    MotorDrive,
    MotorLinkError,
    WatchdogState,
    watchdog_ms,
)

pytestmark = pytest.mark.timeout(20)


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def device(clock):
    with FakeMotorController(clock=clock, max_speed_rad_s=10.0) as dev:
        yield dev


@pytest.fixture
def client(device):
    with MotorController(device.port, timeout_s=1.0) as c:
        yield c


def test_frame_round_trip_and_checksum_rejection():
    assert frame("STOP") == b"STOP*%02X\n" % checksum(b"STOP")
    assert unframe(frame("SPEED 1.5")) == "SPEED 1.5"
    assert unframe(b"STOP\n") == "STOP"
    with pytest.raises(FrameError, match="mismatch"):
        unframe(b"STOP*00\n")
    with pytest.raises(FrameError, match="no \\*HH"):
        unframe(b"STOP\n", require_checksum=True)


def test_identify_names_the_device(client):
    assert client.identify() == "robochlam-fake-motor 2"


def test_set_speed_then_angle_advances_with_device_time(client, device, clock):
    client.set_speed(2.0)
    assert client.read_speed() == pytest.approx(2.0)
    first = client.read_angle()
    clock.t += 0.5
    second = client.read_angle()
    assert second.t_us - first.t_us == 500_000
    step = 2 * math.pi / 4096
    assert second.crank_angle_rad - first.crank_angle_rad == pytest.approx(1.0, abs=step)
    client.stop()
    clock.t += 1.0
    third = client.read_angle()
    assert third.counts == client.read_angle().counts
    assert third.crank_angle_rad == pytest.approx(second.crank_angle_rad, abs=2 * math.pi / 4096)


def test_error_replies_raise_with_the_device_reason(client):
    with pytest.raises(DeviceReplyError, match="limit") as info:
        client.set_speed(50.0)
    assert info.value.reason.startswith("limit")
    with pytest.raises(DeviceReplyError, match="unknown-command"):
        client.transact("JUMP")
    with pytest.raises(DeviceReplyError, match="bad-argument"):
        client.transact("SPEED fast")
    # the device still answers after errors
    client.set_speed(1.0)


def test_silent_device_times_out(device):
    with MotorController(device.port, timeout_s=0.2) as c:
        device.silent = True
        with pytest.raises(DeviceTimeoutError, match="did not answer"):
            c.read_angle()
        device.silent = False
        assert c.identify().startswith("robochlam-fake-motor")


def test_close_is_clean_and_further_use_raises(device):
    c = MotorController(device.port, timeout_s=0.5)
    c.identify()
    c.close()
    c.close()
    assert not c.is_open
    with pytest.raises(DeviceError, match="closed"):
        c.read_angle()


def test_fake_stop_closes_its_descriptors(clock):
    before = set(os.listdir("/proc/self/fd"))
    dev = FakeMotorController(clock=clock)
    dev.start()
    with MotorController(dev.port, timeout_s=0.5) as c:
        c.identify()
    dev.stop()
    dev.stop()
    assert set(os.listdir("/proc/self/fd")) <= before | set()


def test_missing_port_is_a_device_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open motor controller"):
        MotorController(str(tmp_path / "no-such-tty"))


def test_client_works_on_a_pyserial_url_loopback():
    # loop:// echoes the command back: a valid frame but not a reply the client expects
    with MotorController("loop://", timeout_s=0.2) as c, pytest.raises(DeviceError):
        c.identify()


def test_documented_frame_example_is_correct():
    assert frame("STOP") == b"STOP*18\n"  # docs/serial_protocols.md
    assert frame("1234,1234000,-5120") == b"1234,1234000,-5120*1B\n"


def test_motor_drive_follows_the_generator_and_reads_the_lever_angle(client, device, clock):
    gen = ActuationGenerator(ActuationConfig(0.435, 1.5, 0.0, 0.0))
    yoke = ScotchYokeLever.for_amplitude(0.435, 0.04)
    # One clock for the device and the drive, and no watchdog: the 0.7 s step below is a
    # silence the test makes, not a stall (with the drive on the wall clock, a loaded machine
    # pausing the test half a second would be one).
    client.set_watchdog(0.0)
    drive = MotorDrive(client, yoke, watchdog_s=0.0, clock=clock)
    drive.set_zero()
    assert drive.command(gen.sample(0.0))  # IDLE: STOP
    gen.start(0.0)
    assert drive.command(gen.sample(0.0))
    assert not drive.command(gen.sample(0.5))  # same speed: nothing sent
    assert device.commands[-1] == "SPEED 1.500000"
    clock.t += 0.7
    reading = drive.read()
    assert reading.crank_angle_rad == pytest.approx(1.05, abs=2 * math.pi / 4096)
    assert reading.base_angle_rad == pytest.approx(math.atan(math.tan(0.435) * math.sin(1.05)),
                                                   abs=1e-3)
    gen.stop(1.0, ramp_time_s=0.0)
    assert drive.command(gen.sample(1.0))
    assert device.commands[-1] == "STOP"


def test_watchdog_is_on_at_power_up_and_settable(client):
    assert client.read_watchdog() == WatchdogState(500, False)
    client.set_watchdog(0.25)
    assert client.read_watchdog() == WatchdogState(250, False)
    client.set_watchdog(0.0)
    assert client.read_watchdog().timeout_ms == 0
    client.heartbeat()


@pytest.mark.parametrize("text", ["49", "60001", "-5", "1.5", "soon"])
def test_watchdog_refuses_timeouts_outside_the_spec(client, text):
    with pytest.raises(DeviceReplyError, match="bad-argument"):
        client.transact(f"WATCHDOG {text}")
    assert client.read_watchdog().timeout_ms == 500


@pytest.mark.parametrize("seconds", [0.01, 61.0, float("nan")])
def test_host_refuses_watchdog_timeouts_it_cannot_send(seconds):
    with pytest.raises(ValueError, match="watchdog timeout"):
        watchdog_ms(seconds)


def test_silence_longer_than_the_watchdog_stops_the_motor_and_speed_clears_tripped(
    client, device, clock
):
    client.set_speed(2.0)
    clock.t += 0.49
    assert not device.check_watchdog()
    client.heartbeat()  # feeds: the silence starts again
    clock.t += 0.49
    assert not device.check_watchdog()
    assert device.speed_rad_s == 2.0
    clock.t += 0.02  # 0.51 s since the heartbeat
    assert device.check_watchdog()
    assert device.trips == [clock.t]
    assert client.read_speed() == 0.0
    assert client.read_watchdog() == WatchdogState(500, True)
    client.set_speed(1.0)
    assert client.read_watchdog() == WatchdogState(500, False)


def test_bad_frames_and_unknown_commands_do_not_feed_the_watchdog(client, device, clock):
    client.set_speed(2.0)
    clock.t += 0.3
    with pytest.raises(DeviceReplyError, match="unknown-command"):
        client.transact("JUMP")
    device_line = b"SPEED 3*00\n"  # checksum mismatch
    with MotorController(device.port, timeout_s=0.5) as raw:
        raw._serial.write(device_line)
        assert raw._serial.read_until(b"\n").startswith(b"ERR bad-frame")
    clock.t += 0.25  # 0.55 s since SPEED
    assert device.check_watchdog()
    assert device.speed_rad_s == 0.0


def test_watchdog_zero_never_trips(client, device, clock):
    client.set_watchdog(0.0)
    client.set_speed(2.0)
    clock.t += 100.0
    assert not device.check_watchdog()
    assert device.speed_rad_s == 2.0


def test_drive_sets_its_watchdog_on_connect_and_heartbeats_when_quiet(device):
    controller = MotorController(device.port, timeout_s=1.0)
    drive = MotorDrive(controller, ScotchYokeLever.for_amplitude(0.435, 0.04), watchdog_s=0.3)
    assert drive.connect() == "robochlam-fake-motor 2"
    assert device.watchdog_timeout_ms == 300
    assert not drive.heartbeat()  # WATCHDOG was just sent
    controller.last_command_s -= 0.2
    assert drive.heartbeat()
    assert device.commands[-1] == "HB"
    drive.close()
    assert device.commands[-1] == "STOP"
    assert not controller.is_open


def test_a_new_speed_after_a_stall_past_the_watchdog_does_not_restart_the_tripped_motor(
        client, device, clock):
    """A host stalled mid-ramp: its next sample's speed differs, but the motor stays stopped."""
    gen = ActuationGenerator(ActuationConfig(0.435, 1.5, 0.0, 2.0))  # a 2 s ramp
    drive = MotorDrive(client, ScotchYokeLever.for_amplitude(0.435, 0.04))
    drive.set_zero()
    gen.start(0.0)
    assert drive.command(gen.sample(0.5))  # ramping: a quarter of the speed
    speed = device.speed_rad_s
    clock.t += 1.0
    client.last_command_s -= 1.0  # the host's side of the same silence (its monotonic clock)
    assert device.check_watchdog()  # the controller stopped the motor
    with pytest.raises(WatchdogTrippedError, match="stopped the motor"):
        drive.command(gen.sample(1.5))  # three quarters of the speed: a new SPEED is due
    assert device.commands[-1] == "WATCHDOG?"  # asked, and no SPEED sent
    assert device.speed_rad_s == 0.0 and speed > 0.0
    assert client.read_watchdog().tripped  # the trip stays for the node to report
    # A heartbeat first (the resumed host's overdue timer) resets the controller's silence,
    # not its trip: the next new speed still asks, and is not sent.
    drive3 = MotorDrive(client, ScotchYokeLever.for_amplitude(0.435, 0.04))
    assert drive3.command(gen.sample(0.5))  # SPEED clears the trip: the motor turns again
    clock.t += 1.0
    client.last_command_s -= 1.0
    assert device.check_watchdog() and device.speed_rad_s == 0.0
    assert drive3.heartbeat() and device.commands[-1] == "HB"
    with pytest.raises(WatchdogTrippedError, match="stopped the motor"):
        drive3.command(gen.sample(1.5))
    assert device.commands[-1] == "WATCHDOG?" and device.speed_rad_s == 0.0
    # Without a trip (the watchdog off), the new speed goes out as before.
    client.set_watchdog(0.0)
    drive2 = MotorDrive(client, ScotchYokeLever.for_amplitude(0.435, 0.04), watchdog_s=0.0)
    assert drive2.command(gen.sample(1.5))
    assert device.commands[-1].startswith("SPEED")


def test_drive_refuses_a_controller_without_the_watchdog(clock):
    with FakeMotorController(clock=clock, name="old-firmware") as device, MotorController(
        device.port, timeout_s=1.0
    ) as controller:
        drive = MotorDrive(controller, ScotchYokeLever.for_amplitude(0.435, 0.04))
        device._reply_version = 1
        with pytest.raises(DeviceError, match=r"protocol '1'.*version 2"):
            drive.connect()


def test_drive_reconnects_after_unplug_and_sends_the_speed_again(tmp_path):
    times = ManualClock()
    gen = ActuationGenerator(ActuationConfig(0.435, 1.5, 0.0, 0.0))
    gen.start(0.0)
    with FakeMotorController(link_path=tmp_path / "motor") as device:
        controller = MotorController(device.port, timeout_s=0.5)
        drive = MotorDrive(controller, ScotchYokeLever.for_amplitude(0.435, 0.04),
                           clock=times)
        drive.connect()
        assert drive.command(gen.sample(0.1))
        device.disconnect()
        with pytest.raises(MotorLinkError):
            drive.read()
        assert not drive.connected
        with pytest.raises(MotorLinkError, match="disconnected; next reconnect"):
            drive.read()  # within the backoff: no attempt
        times.t += 0.06
        with pytest.raises(MotorLinkError, match="reconnecting: cannot open"):
            drive.read()  # still unplugged
        device.connect()
        times.t += 0.2
        drive.read()
        assert drive.connected and drive.reconnects == 1
        assert device.commands[-3:-1] == ["ID?", "WATCHDOG 500"]  # no new zero
        assert drive.command(gen.sample(0.2))  # the speed is sent again
        assert device.commands[-2:] == ["WATCHDOG?", "SPEED 1.500000"]  # asked first
        drive.close()


def test_a_link_lost_past_the_watchdog_on_a_powered_controller_keeps_the_motor_stopped(
        tmp_path):
    """The controller kept its power (a cable glitch, not a replug): its watchdog stopped the
    motor during the loss, and the reconnected drive does not restart it by itself."""
    times = ManualClock()
    gen = ActuationGenerator(ActuationConfig(0.435, 1.5, 0.0, 0.0))
    gen.start(0.0)
    with FakeMotorController(link_path=tmp_path / "motor", clock=times) as device:
        controller = MotorController(device.port, timeout_s=0.5)
        drive = MotorDrive(controller, ScotchYokeLever.for_amplitude(0.435, 0.04),
                           clock=times)
        drive.connect()
        assert drive.command(gen.sample(0.1)) and device.speed_rad_s == 1.5
        device.disconnect()
        with pytest.raises(MotorLinkError):
            drive.read()
        times.t += 2.0  # four watchdog timeouts without a frame
        assert device.check_watchdog() and device.speed_rad_s == 0.0
        device.connect()
        drive.read()  # reconnects (the lever angle: no speed is sent by a read)
        assert drive.connected and drive.reconnects == 1
        with pytest.raises(WatchdogTrippedError, match="stopped the motor"):
            drive.command(gen.sample(2.2))
        assert device.commands[-1] == "WATCHDOG?" and device.speed_rad_s == 0.0
        assert not any(c.startswith("SPEED") for c in device.commands[-3:])
        drive.close()


def test_stop_ramps_the_speed_down_then_sends_stop(client, device):
    gen = ActuationGenerator(ActuationConfig(0.435, 2.0, 0.0, 0.0))
    drive = MotorDrive(client, ScotchYokeLever.for_amplitude(0.435, 0.04))
    gen.start(0.0)
    drive.command(gen.sample(0.0))
    gen.stop(1.0, ramp_time_s=1.0)
    for k in range(0, 12):
        drive.command(gen.sample(1.0 + 0.1 * k))
    speeds = [float(c.split()[1]) for c in device.commands if c.startswith("SPEED ")]
    assert speeds[0] == 2.0
    assert all(b < a for a, b in itertools.pairwise(speeds))
    assert 0.0 < speeds[-1] < 0.2
    assert device.commands[-1] == "STOP"


def test_a_stop_sampled_finely_still_ends_with_stop(client, device):
    # At the actuator's 100 Hz and more, the ramp's last speeds differ by less than the speed
    # tolerance: the last one sent was within it of 0, and the STOP was left out (seen on
    # rig-sim: the firmware kept turning at the last small SPEED, duty 0.03, for 30 s).
    gen = ActuationGenerator(ActuationConfig(0.435, 1.31, 0.0, 0.0))
    drive = MotorDrive(client, ScotchYokeLever.for_amplitude(0.435, 0.04))
    gen.start(0.0)
    drive.command(gen.sample(0.0))
    gen.stop(1.0, ramp_time_s=1.0)
    for k in range(1200):
        drive.command(gen.sample(1.0 + 1e-3 * k))
    speeds = [float(c.split()[1]) for c in device.commands if c.startswith("SPEED ")]
    assert 0.0 < speeds[-1] <= 1e-3  # within the tolerance of 0
    assert device.commands[-1] == "STOP"
    assert not drive.command(gen.sample(2.5))  # and once only


def test_start_ramps_the_speed_up_with_the_amplitude_ramp():
    gen = ActuationGenerator(ActuationConfig(0.435, 2.0, 0.0, 1.0))
    gen.start(0.0)
    speeds = [MotorDrive.speed_for(gen.sample(0.1 * k)) for k in range(12)]
    assert speeds[0] == 0.0 and speeds[-1] == 2.0
    assert all(b >= a for a, b in itertools.pairwise(speeds))


def test_a_terminal_gone_during_the_flush_is_a_link_error_not_a_crash():
    import termios

    class GoneTerminal:
        is_open = True
        timeout = 0.5

        def reset_input_buffer(self) -> None:
            raise termios.error(5, "Input/output error")  # tcflush on an unplugged adapter

        def close(self) -> None:
            self.is_open = False

    controller = MotorController("/dev/ttyGONE", open_port=lambda *_a, **_k: GoneTerminal())
    with pytest.raises(MotorLinkError, match="Input/output error"):
        controller.transact("ID?")
