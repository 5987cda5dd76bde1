"""The real-rig graph checks of tests/graph/test_real_rig.py on `robochlam rig-sim`: every byte
through the project's firmware in simavr, each check read back from the firmware's own record.

One rig-sim and one `robochlam run --rig` (without --start, the actuator's ramp 1 s) serve the
module's checks in file order; each leaves the motor at rest and the gauge out of a trial.
The motor firmware's record is the harness's shaft log (the duty read from its PWM registers,
the speed from its simulated encoder, on the firmware's clock); the gauge firmware's is its
harness log (a ``pty`` line per start, its conversion count at the end of each). The watchdog
on a killed actuator is tests/firmware/test_rig_sim_graph.py's; an actuator that stalls past the
watchdog and must find the trip itself is tested on the motor fake
(tests/node/test_actuator_node.py).
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from graph.test_real_rig import BEST_EFFORT, _call, _client, _drop_collectors
from sensor_msgs.msg import JointState

from robochlam_msgs.srv import Tare
from robochlam_nodes.devices.rig_sim import (
    CONTROL,
    GAUGE_LINK,
    GAUGE_LOG,
    MOTOR_LINK,
    MOTOR_LOG,
    RIG_FILE,
    RigSimConfig,
    shaft_records,
)
from robochlam_nodes.ros.qos import STATE
from ros_harness import (
    GraphProcess,
    Harness,
    ProcessPool,
    cmdline,
    descendants,
    ros_harness,
    wait_for_output,
)

pytestmark = [pytest.mark.firmware, pytest.mark.graph, pytest.mark.slow,
              pytest.mark.timeout(240)]

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
OMEGA = 1.31  # the actuator's default [rad/s]
RAMP_S = 1.0
ADC = "robochlam/strain_gauge: adc"
ERROR = b"\x02"


@dataclass
class Lab:
    """The shared rig-sim and graph."""

    ros: Harness
    sim: GraphProcess
    run: GraphProcess
    rig: Path

    def shaft(self, current_run: bool = True) -> np.ndarray:
        """The motor firmware's records: t_s, angle_rad, speed_rad_s, duty, counts."""
        return shaft_records(self.rig / MOTOR_LOG, current_run=current_run)

    def wait_shaft(self, condition: Callable[[np.ndarray], bool], timeout_s: float,
                   what: str) -> np.ndarray:
        """Poll the shaft log (spinning the harness) until ``condition(records)`` holds."""
        deadline = time.monotonic() + timeout_s
        while not condition(shaft := self.shaft()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} did not show in the motor firmware's record within "
                                   f"{timeout_s} s\n{self.run.output()[-2000:]}")
            self.ros.spin_for(0.1)
        return shaft

    def control(self, line: str, answer: str) -> None:
        """Write ``line`` to rig-sim's control FIFO and wait for its ``answer``."""
        before = self.sim.output().count(answer)
        with open(self.rig / CONTROL, "w") as fifo:
            fifo.write(line + "\n")
        deadline = time.monotonic() + 30.0
        while self.sim.output().count(answer) <= before:
            if time.monotonic() > deadline:
                raise TimeoutError(f"rig-sim did not answer {line!r}:\n{self.sim.output()}")
            self.ros.spin_for(0.05)

    def turning(self, timeout_s: float = 60.0) -> np.ndarray:
        """actuator/start, then wait for the firmware's crank at omega."""
        assert _call(self.ros, "/robochlam/actuator/start", timeout_s=60).success
        return self.wait_shaft(lambda s: s.size and s[-1, 2] > 0.95 * OMEGA, timeout_s,
                               "the crank at omega")

    def at_rest(self, timeout_s: float = 30.0) -> np.ndarray:
        """Wait for half a second of records at duty 0 and rest."""
        return self.wait_shaft(
            lambda s: s.shape[0] > 100 and np.all(s[-100:, 3] == 0.0)
            and np.all(np.abs(s[-100:, 2]) < 0.02), timeout_s, "the crank at rest")


@pytest.fixture(scope="module")
def lab(firmware_build, tmp_path_factory) -> Iterator[Lab]:
    """rig-sim (the model's own tail, no drift) and `run --rig` on it, until the module ends."""
    tmp = tmp_path_factory.mktemp("rig_sim_real_rig")
    rig = tmp / "rig"
    params = tmp / "params.yaml"
    params.write_text(f"/robochlam/actuator:\n  ros__parameters:\n    ramp_time_s: {RAMP_S}\n")
    pool = ProcessPool(tmp)
    try:
        with ros_harness() as ros:
            sim = pool.start("rig_sim", [*ROBOCHLAM, "rig-sim", "--dir", str(rig),
                                         "--stiffness-factor", "1", "--drift-n-per-s", "0"])
            wait_for_output(sim, "cable pulls:", timeout_s=120)
            run = pool.start("run", [*ROBOCHLAM, "run", "--quiet", "--rig", str(rig / RIG_FILE),
                                     "--params", str(params)])
            _client(ros, "/robochlam/actuator/start", timeout_s=120)
            # The service answers before the actuator has configured (its motor connected):
            # a start then is refused ("unconfigured, not active"). Active, it publishes.
            joints = ros.collect(JointState, "/robochlam/actuator/joint_states", STATE)
            ros.spin_until(lambda: len(joints) >= 20, timeout_s=120, what="the actuator active")
            _drop_collectors(ros)
            yield Lab(ros, sim, run, rig)
            assert run.stop(timeout_s=60) == 0, run.output()[-3000:]
            assert sim.stop(timeout_s=30) == 0, sim.output()
            assert "Traceback" not in run.output() + sim.output()
    finally:
        pool.close()


def _step_to_zero_duty(shaft: np.ndarray, since_s: float) -> tuple[float, float]:
    """(firmware time, speed) of the last record before the first duty-0 one after ``since_s``."""
    later = np.nonzero((shaft[:, 0] > since_s) & (shaft[:, 3] == 0.0))[0]
    assert later.size, "no record at duty 0"
    before = shaft[later[0] - 1]
    return float(before[0]), float(before[2])


def test_the_motor_stays_still_until_start_and_stop_ramps_it_down(lab):
    # Connected and armed, not moved: the firmware has driven nothing since it started.
    shaft = lab.at_rest()
    assert np.all(shaft[:, 3] == 0.0) and np.all(shaft[:, 4] == 0)
    turning = lab.turning()
    t_on = turning[-1, 0]
    # The firmware follows the commanded speed profile: omega within 1 % once settled.
    settled = lab.wait_shaft(lambda s: s[-1, 0] > t_on + 2.0, 30, "two seconds at omega")
    steady = settled[settled[:, 0] > t_on + 0.5]
    assert np.median(steady[:, 2]) == pytest.approx(OMEGA, rel=0.01)
    assert _call(lab.ros, "/robochlam/actuator/stop").success
    shaft = lab.at_rest()
    # Ramped: the PWM reaches 0 only once the commanded speed has come down.
    _, speed = _step_to_zero_duty(shaft, t_on)
    assert speed < 0.3 * OMEGA, speed
    # Driven down, not coasting: the PWM stays on while the crank slows (a coast, as after an
    # emergency stop, has duty 0 throughout). How long it takes in firmware time is not judged:
    # the simulated firmware falls behind real time when the machine is short of CPU (it slips
    # rather than runs fast), and the host's RAMP_S then spans less firmware time (0.43 s once).
    slowing = shaft[(shaft[:, 0] > t_on) & (shaft[:, 2] > 0.05 * OMEGA)
                    & (shaft[:, 2] < 0.9 * OMEGA)]
    assert len(slowing) >= 10, slowing  # one record every 10 ms
    assert np.mean(slowing[:, 3] > 0.0) > 0.8, slowing[:, 3]


def test_an_emergency_stop_sets_the_firmware_duty_to_zero_at_full_speed(lab):
    turning = lab.turning()
    t_on = turning[-1, 0]
    assert _call(lab.ros, "/robochlam/actuator/emergency_stop").success
    shaft = lab.at_rest()
    # No ramp: the record before the PWM's 0 is at omega, and the crank coasts to rest.
    t_cut, speed = _step_to_zero_duty(shaft, t_on)
    assert speed > 0.9 * OMEGA, speed
    assert np.all(shaft[shaft[:, 0] > t_cut, 3] == 0.0)


def test_a_tare_at_rest_reads_the_simulated_bridge_zero(lab):
    lab.at_rest()
    # The crank at rest, the tail still relaxes (its slowest mode: 1.4 s; a lever held at an
    # angle pulls on the gauge, -2.3 mN 1.4 s after a stop at omega): the tare waits until
    # three successive 0.5 s means of the measured thrust are within 5e-6 N (0.5 mV; the noise
    # of a mean is 3e-6 N). One 0.25 s mean was met once where the force crossed zero on its
    # way from thrust to pull, and the tare then read the pull (-3.3 mV).
    thrust = lab.ros.collect(WrenchStamped, "/robochlam/thrust/measured", BEST_EFFORT)

    def relaxed() -> bool:
        if len(thrust) < 1500:
            return False
        force = np.array([m.wrench.force.x for m in thrust[-1500:]])
        return bool(np.all(np.abs(force.reshape(3, 500).mean(axis=1)) < 5e-6))

    lab.ros.spin_until(relaxed, timeout_s=60, what="the tail relaxed")
    _drop_collectors(lab.ros)
    client = lab.ros.node("tarer").create_client(Tare, "/robochlam/strain_gauge/tare")
    start = lab.ros.call(client, Tare.Request(duration=0.5, end_of_trial=False))
    end = lab.ros.call(client, Tare.Request(duration=0.5, end_of_trial=True))
    assert start.success and end.success, (start.message, end.message)
    zero_v = RigSimConfig().gauge_calibration.offset_v  # 2.5 V reference + 1000 x 50 uV
    # The tail at rest pushes nothing: the zero is the bridge offset through the amplifier,
    # within 1 mV (0.01 mN: the mean of ~500 samples of 5 mV noise, 4.9 mV ADC codes).
    for reading in (start, end):
        assert reading.samples >= 400, reading  # 1 kHz over 0.5 s, all through the firmware
        assert reading.zero_voltage == pytest.approx(zero_v, abs=1e-3)
        # The virtual rig's 5e-5 N per sample at 100 V/N, after the firmware's 8-average.
        assert 3.5e-3 < reading.noise_voltage < 7e-3, reading
    assert end.zero_voltage == pytest.approx(start.zero_voltage, abs=1e-3)  # no drift


def _adc_status(diagnostics: list) -> list:
    return [s for a in diagnostics for s in a.status if s.name == ADC]


def test_the_gauge_unplugged_and_plugged_in_again_streams_from_its_new_firmware(lab):
    diagnostics = lab.ros.collect(DiagnosticArray, "/diagnostics")
    lab.control("unplug gauge", "gauge unplugged")
    assert not (lab.rig / GAUGE_LINK).exists()
    # The firmware of the pulled cable stopped (its harness's last line: its conversions).
    log = (lab.rig / GAUGE_LOG).read_text()
    assert log.count("\npty ") == 1 and int(log.split("conversions ")[1].split()[0]) > 0
    lab.ros.spin_until(lambda: any(s.level == ERROR for s in _adc_status(diagnostics)),
                       timeout_s=30, what="the gauge's link loss on /diagnostics")
    lab.control("plug gauge", "gauge plugged in")
    assert (lab.rig / GAUGE_LINK).is_symlink()
    assert (lab.rig / GAUGE_LOG).read_text().count("\npty ") == 2
    diagnostics.clear()

    def values() -> dict[str, str]:
        status = _adc_status(diagnostics)
        return {kv.key: kv.value for kv in status[-1].values} if status else {}

    # The reader reopens the link and the new firmware's count starts again: a restart.
    lab.ros.spin_until(lambda: values().get("link") == "connected"
                       and int(values().get("restarts", 0)) >= 1, timeout_s=30,
                       what=f"the gauge reconnected ({values()})")
    thrust = lab.ros.collect(WrenchStamped, "/robochlam/thrust/measured", BEST_EFFORT)
    lab.ros.spin_until(lambda: len(thrust) >= 200, timeout_s=30, what="thrust again")
    now = lab.ros.nodes[0].get_clock().now().nanoseconds * 1e-9
    _drop_collectors(lab.ros)
    assert all(math.isfinite(m.wrench.force.x) for m in thrust)
    # Stamped on the new firmware's clock mapped afresh: now, not in the past by the old
    # firmware's uptime (seen: every sample after the replug 35 s old, and a tare's window of
    # "now" never filled).
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in thrust])
    assert np.all(np.abs(stamps - now) < 2.0), (stamps.min() - now, stamps.max() - now)
    # At rest: 0 N within five noise sigmas of a sample (5e-5 N).
    assert abs(np.median([m.wrench.force.x for m in thrust])) < 2.5e-4


def test_the_motor_unplugged_while_turning_turns_again_on_its_new_firmware(lab):
    lab.turning()
    lab.control("unplug motor", "motor unplugged")
    assert not (lab.rig / MOTOR_LINK).exists()
    diagnostics = lab.ros.collect(DiagnosticArray, "/diagnostics")
    lab.ros.spin_until(
        lambda: any(s.name == "robochlam/actuator: motor" and s.level == ERROR
                    for a in diagnostics for s in a.status),
        timeout_s=30, what="the actuator's link loss on /diagnostics")
    lab.control("plug motor", "motor plugged in")
    # The new firmware starts at rest (duty 0) and turns once the actuator has reconnected,
    # resumed and re-armed its watchdog.
    fresh = lab.wait_shaft(lambda s: s.shape[0] >= 5, 30, "the new firmware's records")
    assert fresh[0, 0] < 0.1 and fresh[0, 3] == 0.0 and fresh[0, 4] == 0
    lab.wait_shaft(lambda s: s[-1, 2] > 0.95 * OMEGA, 60, "the crank at omega again")
    _drop_collectors(lab.ros)
    assert _call(lab.ros, "/robochlam/actuator/emergency_stop").success
    lab.at_rest()


def test_an_actuator_stalled_past_the_watchdog_keeps_the_motor_stopped_until_a_start(lab):
    from robochlam_nodes.nodes.actuator_node import WATCHDOG_STOPPED

    lab.turning()
    actuator = [p for p in descendants(lab.run.popen.pid) if "actuator_node" in cmdline(p)]
    assert len(actuator) == 1
    diagnostics = lab.ros.collect(DiagnosticArray, "/diagnostics")
    # A stall of at least 1 s, twice the watchdog's 0.5 s, and until the firmware's watchdog has
    # cut the PWM: simavr keeps real time only on a machine with a core to spare, and on a
    # loaded one 1 s of wall time can be less than the watchdog's 0.5 s of the firmware's.
    os.kill(actuator[0], signal.SIGSTOP)
    try:
        stalled = time.monotonic()
        lab.ros.spin_for(1.0)
        lab.wait_shaft(lambda s: s[-1, 3] == 0.0, 30, "the firmware's watchdog cutting the PWM")
    finally:
        os.kill(actuator[0], signal.SIGCONT)
    assert time.monotonic() - stalled >= 1.0
    lab.ros.spin_until(
        lambda: any(s.name == "robochlam/actuator: motor" and s.level == ERROR
                    and s.message == WATCHDOG_STOPPED for a in diagnostics for s in a.status),
        timeout_s=30, what="the trip on /diagnostics")
    # The firmware: its watchdog cut the PWM, and the resumed actuator has not driven it since.
    shaft = lab.wait_shaft(lambda s: s.shape[0] > 400 and np.all(s[-400:, 3] == 0.0), 30,
                           "two seconds at duty 0 after the stall")
    assert np.all(np.abs(shaft[-100:, 2]) < 0.02)
    _drop_collectors(lab.ros)
    lab.turning()  # a person's start drives it again
    assert _call(lab.ros, "/robochlam/actuator/emergency_stop").success
    lab.at_rest()


def test_a_two_point_sweep_runs_on_the_firmware(lab, tmp_path):
    lab.at_rest()
    t0 = lab.shaft()[-1, 0]
    omegas = (2.0, 3.0)
    out = tmp_path / "sweep"
    amplitude = RigSimConfig().yoke.amplitude_rad
    pool = ProcessPool(tmp_path)
    try:
        sweep = pool.start("sweep", [
            *ROBOCHLAM, "sweep", "--rig", str(lab.rig / RIG_FILE),
            "--omegas", ",".join(f"{w:g}" for w in omegas), "--amplitude", f"{amplitude:.6f}",
            "--cycles", "1", "--settle-periods", "1", "--ramp-periods", "1", "--tare-s", "0.5",
            "--out", str(out), "--no-figures"])
        deadline = time.monotonic() + 150
        while sweep.running():
            assert time.monotonic() < deadline, f"the sweep did not end\n{sweep.output()}"
            lab.ros.spin_for(0.5)
        assert sweep.popen.returncode == 0, sweep.output()[-3000:]
    finally:
        pool.close()
    rows = json.loads((out / "summary.json").read_text())["points"]
    assert [r["angular_frequency_rad_s"] for r in rows] == list(omegas)
    for r in rows:
        measurement = r["measurement"]
        assert measurement["samples"] > 0.9 * 1000 * 2 * math.pi / r["angular_frequency_rad_s"]
        for tare in (measurement["start_tare"], measurement["end_tare"]):
            assert tare["samples"] >= 400, tare  # 0.5 s at 1 kHz through the gauge firmware
        assert 0.0 < r["measured_mean_force_n"] < 1e-2 and math.isfinite(r["relative_residual"])
    # A Scotch yoke stops its lever at whatever angle the crank reaches, and the tail held there
    # pulls on the gauge for several relaxation times (-32 % of the thrust after 3); its speed
    # ramps leave a transient as long. With a rest of 3 relaxation times and one settling period
    # the means came out +16 % and +18 % (the end zeros 2.533 and 2.522 V against 2.550 V at
    # rest); the sweep now rests 7 and settles 4 relaxation times on a yoke drive
    # (sweep.plan.settled_for), and predicts with the yoke's harmonics: -0.06 % and +0.36 %
    # measured, end zeros within 1 mV of the start ones. The 5 % band is asserted.
    for r in rows:
        assert abs(r["relative_residual"]) < 0.05, r
        measurement = r["measurement"]
        assert measurement["end_tare"]["zero_v"] == pytest.approx(
            measurement["start_tare"]["zero_v"], abs=3e-3), measurement
        assert len(measurement["harmonic_amplitudes_rad"]) >= 3  # the yoke's, as reported
    # The motor firmware turned the crank at each point's omega, in order, then stopped.
    shaft = lab.at_rest()
    moved = shaft[shaft[:, 0] > t0]
    plateaus = []
    for omega in omegas:
        at = moved[np.abs(moved[:, 2] - omega) < 0.02 * omega, 0]
        assert at.size and at[-1] - at[0] > 2 * math.pi / omega, omega  # a period or more
        plateaus.append(np.median(at))
    assert plateaus == sorted(plateaus)
