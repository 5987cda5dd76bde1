"""The motor firmware in simavr, commanded by the project's MotorController through the pty.

The harness closes the loop through a first-order DC motor (a different no-load speed and
time constant from the firmware's feed-forward, plus Coulomb friction) and a 4096-count
encoder, and prints the simulated shaft ("shaft t_us angle speed duty counts") every 10 ms of
simulated time: the test compares what the controller reports with that shaft.
"""

from __future__ import annotations

import math
import signal
import threading

import numpy as np
import pytest
import serial

from robochlam_nodes.rig.errors import DeviceReplyError, DeviceTimeoutError
from robochlam_nodes.rig.lineproto import frame
from robochlam_nodes.rig.motor_serial import MotorController

pytestmark = pytest.mark.firmware

COUNTS_PER_REV = 4096
# simavr runs at or below real time: the replies come within a few ms of simulated time
TIMEOUT_S = 2.0


def _shaft(sim) -> np.ndarray:
    """Columns t_us, angle_rad, speed_rad_s, duty, counts."""
    return np.array(sim.records("shaft"))


def _wait_sim_time(sim, t_us: float, timeout_s: float = 60.0) -> None:
    sim.wait_until(lambda: len(s := sim.records("shaft")) > 0 and s[-1][0] >= t_us,
                   timeout_s, f"simulated time {t_us * 1e-6:.3f} s")


def test_controller_holds_the_commanded_speed_and_reports_the_simulated_shaft(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.identify() == "robochlam-motor 2"
        assert motor.transact("WATCHDOG 0") == "OK"  # this test holds silences
        with pytest.raises(DeviceReplyError) as refused:
            motor.set_speed(12.0)
        assert refused.value.reason == "limit 10.000000"
        motor.set_speed(3.0)
        t_start = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_start + 1.0e6)  # ramp and settle
        readings = []
        for _ in range(8):
            readings.append(motor.read_angle())
            _wait_sim_time(motor_sim, readings[-1].t_us + 0.1e6)
        assert motor.read_speed() == pytest.approx(3.0)

        shaft = _shaft(motor_sim)
        for reading in readings:  # the counts are the simulated encoder's at the read time
            angle = np.interp(reading.t_us, shaft[:, 0], shaft[:, 1])
            assert reading.counts == pytest.approx(angle * COUNTS_PER_REV / (2 * math.pi), abs=3)
        first, last = readings[0], readings[-1]
        speed = (last.crank_angle_rad - first.crank_angle_rad) / ((last.t_us - first.t_us) * 1e-6)
        assert speed == pytest.approx(3.0, rel=0.01)
        settled = shaft[(shaft[:, 0] > first.t_us) & (shaft[:, 0] < last.t_us)]
        assert np.all(np.abs(settled[:, 2] - 3.0) < 0.1)  # the PI loop holds it

        motor.stop()
        t_stop = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_stop + 0.5e6)
        at_rest = motor.read_angle()
        _wait_sim_time(motor_sim, at_rest.t_us + 0.2e6)
        assert motor.read_angle().counts == at_rest.counts
        assert motor.read_speed() == 0.0


def test_protocol_errors_are_refused_with_their_reason(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        for command, reason in [("SPEED nan", "bad-argument nan"),
                                ("SPEED fast", "bad-argument fast"),
                                ("WATCHDOG 20", "bad-argument 20"),
                                ("WATCHDOG 1.5", "bad-argument 1.5"),
                                ("JUMP", "unknown-command JUMP")]:
            with pytest.raises(DeviceReplyError) as refused:
                motor.transact(command)
            assert refused.value.reason == reason
        assert motor.transact("WATCHDOG 60000") == "OK"
        assert motor.transact("WATCHDOG?").split()[:2] == ["WATCHDOG", "60000"]
    with serial.Serial(motor_sim.port, 115200, timeout=TIMEOUT_S) as port:
        port.write(b"STOP*00\n")  # a wrong checksum
        assert port.read_until(b"\n") == frame("ERR bad-frame checksum mismatch")
        port.write(b"HB\r\n")  # typed by a person: no checksum, a carriage return
        assert port.read_until(b"\n") == frame("OK")
        port.write(b"\n")
        assert port.read_until(b"\n") == frame("ERR empty")
        port.write(b"ID?\x01\n")
        assert port.read_until(b"\n") == frame("ERR bad-frame line holds non-printable bytes")


def test_negative_speed_turns_the_crank_backwards(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.transact("WATCHDOG 0") == "OK"
        motor.set_speed(-2.0)
        start = motor.read_angle()
        _wait_sim_time(motor_sim, start.t_us + 1.0e6)
        first = motor.read_angle()
        _wait_sim_time(motor_sim, first.t_us + 0.5e6)
        last = motor.read_angle()
        speed = (last.crank_angle_rad - first.crank_angle_rad) / ((last.t_us - first.t_us) * 1e-6)
        assert speed == pytest.approx(-2.0, rel=0.01)
        _wait_sim_time(motor_sim, last.t_us + 20e3)  # the trace covers the read
        angle = np.interp(last.t_us, *_shaft(motor_sim)[:, :2].T)
        assert last.counts == pytest.approx(angle * COUNTS_PER_REV / (2 * math.pi), abs=3)
        motor.stop()


def test_watchdog_stops_the_motor_when_the_host_falls_silent(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.transact("WATCHDOG 300") == "OK"
        motor.set_speed(3.0)
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 0"
        # talking often enough (ANGLE? polling feeds it): the motor keeps turning
        t0 = motor.read_angle().t_us
        last = t0
        while last < t0 + 1.0e6:
            last = motor.read_angle().t_us
            _wait_sim_time(motor_sim, last + 50e3)
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 0"
        last = motor.read_angle().t_us  # the last frame before the silence
        _wait_sim_time(motor_sim, last + 1.0e6)
        shaft = _shaft(motor_sim)
        after = shaft[shaft[:, 0] > last]
        assert np.all(after[after[:, 0] < last + 290e3][:, 2] > 2.8)  # turning until the timeout
        slowed = after[after[:, 2] < 2.8][0, 0]
        assert last + 300e3 <= slowed <= last + 330e3  # stopped at once after 300 ms
        assert np.all(np.abs(after[after[:, 0] > last + 700e3][:, 2]) < 0.02)  # at rest
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 1"
        assert motor.read_speed() == 0.0
        motor.set_speed(2.0)  # a new SPEED clears the trip
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 0"
        motor.stop()


def _up_to_speed_fed(motor, motor_sim) -> float:
    """Watchdog 300 ms, 3 rad/s, 0.8 s of ANGLE? polling (feeding it); the last read's t_us."""
    assert motor.transact("WATCHDOG 300") == "OK"
    motor.set_speed(3.0)
    t0 = last = motor.read_angle().t_us
    while last < t0 + 0.8e6:
        last = motor.read_angle().t_us
        _wait_sim_time(motor_sim, last + 50e3)
    return motor.read_angle().t_us


def test_lines_with_a_bad_checksum_do_not_feed_the_watchdog(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        last = _up_to_speed_fed(motor, motor_sim)  # the last valid frame
    with serial.Serial(motor_sim.port, 115200, timeout=TIMEOUT_S) as port:
        t = last
        while t < last + 600e3:  # a bad frame every 50 ms of simulated time
            port.write(b"HB*00\n")
            assert port.read_until(b"\n") == frame("ERR bad-frame checksum mismatch")
            t = motor_sim.records("shaft")[-1][0]
            _wait_sim_time(motor_sim, t + 50e3)
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 1"
    shaft = _shaft(motor_sim)
    slowed = shaft[(shaft[:, 0] > last) & (shaft[:, 2] < 2.8)][0, 0]
    assert last + 300e3 <= slowed <= last + 330e3


def _duty_after(motor_sim, t_us: float) -> np.ndarray:
    """The bridge duty the harness read from the firmware's PWM registers after ``t_us``."""
    shaft = _shaft(motor_sim)
    return shaft[shaft[:, 0] > t_us][:, 3]


def test_watchdog_stop_leaves_the_bridge_undriven_while_the_crank_coasts(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        last = _up_to_speed_fed(motor, motor_sim)  # the last frame before the silence
        _wait_sim_time(motor_sim, last + 2.5e6)
        assert motor.transact("WATCHDOG?") == "WATCHDOG 300 1"
        duty = _duty_after(motor_sim, last + 310e3)  # from the trip on
        assert np.all(duty == 0.0), f"duty after the trip: {sorted(set(duty))}"
        shaft = _shaft(motor_sim)
        coasting = shaft[shaft[:, 0] > last + 310e3]
        assert coasting[-1, 4] > coasting[0, 4]  # the crank coasted on after the trip
        assert np.all(np.abs(coasting[coasting[:, 0] > last + 1.0e6][:, 2]) < 0.02)  # at rest
        motor.set_speed(2.0)  # a new SPEED drives it again
        t_restart = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_restart + 0.5e6)
        assert np.any(_duty_after(motor_sim, t_restart) > 0.0)
        motor.stop()


def test_stop_leaves_the_bridge_undriven_until_a_new_speed(sim_devices):
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.transact("WATCHDOG 0") == "OK"
        for speed in (3.0, -3.0):  # both directions coast past the stop
            motor.set_speed(speed)
            t_start = motor.read_angle().t_us
            _wait_sim_time(motor_sim, t_start + 0.8e6)
            motor.stop()
            t_stop = motor.read_angle().t_us
            _wait_sim_time(motor_sim, t_stop + 2.0e6)
            duty = _duty_after(motor_sim, t_stop + 20e3)  # the next 200 Hz control step on
            assert np.all(duty == 0.0), f"duty after STOP at {speed}: {sorted(set(duty))}"
            assert motor.read_speed() == 0.0
        motor.set_speed(0.0)  # a zero speed after the stop keeps the bridge off as well
        t_zero = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_zero + 0.5e6)
        assert np.all(_duty_after(motor_sim, t_zero) == 0.0)


def test_a_ramp_down_to_speed_zero_ends_with_the_bridge_undriven(sim_devices):
    # The actuator's ramped stop sends decreasing speeds, then SPEED 0. The PI loop used to hold
    # the reference angle after it: the crank stopped on its friction a few counts behind, and
    # a duty of 0.026-0.031 stayed on (seen on rig-sim for 30 s, the crank creeping a count).
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=TIMEOUT_S) as motor:
        assert motor.transact("WATCHDOG 0") == "OK"
        motor.set_speed(1.3)
        t_start = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_start + 1.0e6)
        for speed in (0.9, 0.5, 0.2, 0.0):
            motor.set_speed(speed)
            _wait_sim_time(motor_sim, motor.read_angle().t_us + 0.1e6)
        t_zero = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_zero + 2.0e6)
        duty = _duty_after(motor_sim, t_zero + 0.1e6)  # the ramp (40 ms at most) is over
        assert np.all(duty == 0.0), f"duty after SPEED 0: {sorted(set(duty))}"
        at_rest = motor.read_angle()
        _wait_sim_time(motor_sim, at_rest.t_us + 0.5e6)
        assert motor.read_angle().counts == at_rest.counts  # no creeping
        motor.set_speed(1.3)  # a new speed drives it again
        t_again = motor.read_angle().t_us
        _wait_sim_time(motor_sim, t_again + 0.5e6)
        assert np.any(_duty_after(motor_sim, t_again) > 0.0)
        motor.stop()


def test_a_reply_that_comes_after_its_timeout_is_not_taken_for_the_next_commands(sim_devices):
    # A controller that stalls (here the simulator, stopped; on a rig a busy USB hub) answers
    # ANGLE? after the host gave up: that reply must not answer the next command.
    motor_sim = sim_devices("motor")
    with MotorController(motor_sim.port, timeout_s=1.0) as motor:
        assert motor.transact("WATCHDOG 0") == "OK"
        motor_sim.popen.send_signal(signal.SIGSTOP)
        try:
            with pytest.raises(DeviceTimeoutError):
                motor.read_angle()
            resume = threading.Timer(0.3, motor_sim.popen.send_signal, (signal.SIGCONT,))
            resume.start()  # while HB waits: the late ANGLE reply arrives first, then HB's OK
            motor.heartbeat()
            resume.join()
        finally:
            motor_sim.popen.send_signal(signal.SIGCONT)
        assert motor.stale_replies == 1
        assert motor.identify() == "robochlam-motor 2"  # in step again
