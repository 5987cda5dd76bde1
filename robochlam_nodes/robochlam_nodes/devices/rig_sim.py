"""The lab's devices in software: both firmwares in simavr, coupled through the tail's physics.

``robochlam rig-sim`` runs this. The motor controller and the strain-gauge ADC are the
project's own firmware (firmware/motor, firmware/gauge) in their simavr harnesses
(firmware/sim), each UART on a pseudo-terminal behind a stable symlink, so ``robochlam run
--rig`` talks to them byte for byte as to two Unos on USB. The loop is closed here:

* the motor harness integrates the DC motor on the firmware's PWM and direction pins, drives
  the encoder pins and prints the shaft (``shaft t_us angle speed duty counts``) every
  ``step_ms`` of simulated time;
* :class:`TailCoupling` turns each shaft angle theta into the lever (tail base) angle of the
  Scotch yoke, psi = atan(r sin(theta) / l), steps the virtual rig's tail (the nonlinear model,
  :class:`~robochlam_nodes.rig.virtual.VirtualRig`, 25 collocation nodes, one step per shaft
  record) and returns the bridge voltage v_b = offset + S F + drift(t) [uV];
* the gauge harness takes that voltage on standard input (``--bridge-stdin``), adds the sensor
  noise to each ADC conversion (``--noise-uv``), amplifies it (``--gain``, ``--ref-mv``) onto A0,
  which the gauge firmware samples at 1 kHz.

Scale: a 0.1 N load cell at 2 mV/V and 5 V excitation (S = 0.1 V/N) and an amplifier gain of
1000 give 100 V/N at A0, so the paper tail's thrust (-2.5..5.6 mN at a0 = 0.435 rad,
omega = 1.31 rad/s) swings A0 by -0.25..+0.56 V around the 2.5 V reference: 10-bit codes of
0.05 mN. The noise and drift are the virtual rig's in force units (5e-5 N per 1 kHz sample,
1e-6 N/s), the true tail the virtual rig's (3 % stiffer than the model's by default).

Camera: a video file rendered with the virtual rig's renderer before the devices start, one
actuation period of the tail (after two periods of settling) at the configured angular
frequency through the Scotch yoke, looped by the file camera. It is not coupled live: it shows
the tail at the commanded actuation, not at the motor's actual angle.

Time: each harness paces its AVR to at most real time, so both firmware clocks run at the wall
clock's rate while the machine keeps up; the coupling follows the motor's simulated time and
hands the gauge the latest voltage (held until the next, ``step_ms`` later).
"""

from __future__ import annotations

import math
import re
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
import yaml

from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.rig.actuation import ScotchYokeLever
from robochlam_nodes.rig.strain_gauge import GaugeCalibration, save_gauge_calibration
from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig
from robochlam_nodes.vision.calibration import save_camera_intrinsics, virtual_intrinsics

GAUGE_BAUD = 500_000
MOTOR_BAUD = 115_200
OVERSAMPLE = 8  # conversions per gauge sample (firmware/gauge)
ADC_FULL_SCALE_V = 5.0

#: Files rig-sim writes into its folder.
RIG_FILE, MOTOR_LINK, GAUGE_LINK = "rig.yaml", "motor", "gauge"
VIDEO, GAUGE_CAL, TAIL_CAL, CAMERA_INFO = ("tail.avi", "gauge_calibration.yaml",
                                           "tail_calibration.yaml", "camera_info.yaml")
MOTOR_LOG, GAUGE_LOG = "motor.log", "gauge.log"
#: The FIFO of ``robochlam rig-sim`` that takes ``unplug motor``, ``plug gauge``, ... lines.
CONTROL = "control"
#: The actuator's reply timeout [s]. An Uno answers within 2 ms; a simulated one on a machine
#: short of CPU can be descheduled for longer than the rig example's 0.5 s (seen under a load
#: average of 20 on 2 cores), and a reply after the timeout is a lost command.
REPLY_TIMEOUT_S = 2.0


@dataclass(frozen=True, slots=True)
class RigSimConfig:
    """Parameters of the simulated lab (SI unless the name says otherwise).

    Attributes:
        angular_frequency_rad_s: omega of the rendered video [rad/s], > 0 (the actuator's
            default, 1.31).
        crank_radius_m: Scotch-yoke crank radius r [m], > 0.
        lever_length_m: Lever pivot to follower line l [m], > 0 (a0 = atan(r / l)).
        counts_per_rev: Encoder counts per crank turn (x4), >= 1.
        bridge_v_per_n: Load-cell sensitivity S [V/N], > 0.
        amplifier_gain: Instrumentation amplifier gain, > 0.
        reference_mv: Amplifier output at zero bridge voltage [mV], in (0, 5000).
        bridge_offset_uv: Bridge voltage at no load [uV], finite.
        noise_n: Sensor noise per 1 kHz sample [N], >= 0 (spread over the 8 conversions).
        drift_n_per_s: Linear thermal drift [N/s], finite.
        stiffness_factor: True tail stiffness / the model's nominal one, > 0.
        step_ms: Coupling step [ms]: the motor's shaft record and the tail step, in [1, 20].
        fps: Video frame rate [Hz], > 0.
        seed: Seed of the sensor noise and the video's camera noise.
    """

    angular_frequency_rad_s: float = 1.31
    crank_radius_m: float = 0.0093
    lever_length_m: float = 0.02005
    counts_per_rev: int = 4096
    bridge_v_per_n: float = 0.1
    amplifier_gain: float = 1000.0
    reference_mv: float = 2500.0
    bridge_offset_uv: float = 50.0
    noise_n: float = 5e-5
    drift_n_per_s: float = 1e-6
    stiffness_factor: float = 1.03
    step_ms: float = 5.0
    fps: float = 30.0
    seed: int = 0
    yoke: ScotchYokeLever = field(init=False)

    def __post_init__(self) -> None:
        positive = ("angular_frequency_rad_s", "bridge_v_per_n", "amplifier_gain",
                    "stiffness_factor", "fps")
        for name in positive:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("bridge_offset_uv", "drift_n_per_s"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not (math.isfinite(self.noise_n) and self.noise_n >= 0.0):
            raise ValueError(f"noise_n must be finite and >= 0 N, got {self.noise_n}")
        if not 0.0 < self.reference_mv < 1000.0 * ADC_FULL_SCALE_V:
            raise ValueError(f"reference_mv must be in (0, 5000) mV, got {self.reference_mv}")
        if not 1.0 <= self.step_ms <= 20.0:
            raise ValueError(f"step_ms must be in [1, 20] ms, got {self.step_ms}")
        if int(self.counts_per_rev) != self.counts_per_rev or self.counts_per_rev < 1:
            raise ValueError(f"counts_per_rev must be an integer >= 1, got {self.counts_per_rev}")
        object.__setattr__(self, "yoke",
                           ScotchYokeLever(self.crank_radius_m, self.lever_length_m))

    @property
    def volts_per_newton(self) -> float:
        """Sensitivity at the ADC input (A0) [V/N]."""
        return self.bridge_v_per_n * self.amplifier_gain

    @property
    def gauge_calibration(self) -> GaugeCalibration:
        """The calibration a perfect calibration of the simulated gauge finds (F = g (V - V0))."""
        zero_v = 1e-3 * self.reference_mv + self.amplifier_gain * self.bridge_offset_uv * 1e-6
        return GaugeCalibration(1.0 / self.volts_per_newton, zero_v)

    @property
    def conversion_noise_uv(self) -> float:
        """Bridge noise per ADC conversion [uV]: ``noise_n`` after the firmware's 8-average."""
        return self.noise_n * self.bridge_v_per_n * 1e6 * math.sqrt(OVERSAMPLE)

    def virtual_rig(self) -> VirtualRigConfig:
        """The virtual rig whose tail, drift and renderer the coupling uses.

        Its gauge has no noise: the gauge harness adds it to each conversion.
        """
        nominal = paper_scene(self.angular_frequency_rad_s, self.yoke.amplitude_rad)
        return VirtualRigConfig.from_scene(
            nominal, stiffness_factor=self.stiffness_factor,
            gauge_sample_rate_hz=1000.0 / self.step_ms, gauge_gain_v_per_n=self.bridge_v_per_n,
            gauge_offset_v=self.bridge_offset_uv * 1e-6, gauge_noise_v=0.0,
            drift_rate_v_per_s=self.drift_n_per_s * self.bridge_v_per_n,
            max_step_s=self.step_ms * 1e-3, frame_rate_hz=self.fps, seed=self.seed)


class TailCoupling:
    """Motor shaft -> Scotch yoke -> tail -> bridge voltage, one shaft record at a time.

    Args:
        config: The simulated lab.
    """

    def __init__(self, config: RigSimConfig) -> None:
        self._cfg = config
        self._rig_config = config.virtual_rig()
        self._rig: VirtualRig | None = None
        self._bridge_uv = config.bridge_offset_uv
        self.steps = 0
        self.resets = 0  # tail integrations that failed and restarted the tail at rest

    @property
    def rig(self) -> VirtualRig | None:
        """The virtual rig (None before the first record)."""
        return self._rig

    def bridge_uv(self, t_s: float, crank_angle_rad: float) -> float:
        """The bridge voltage [uV] at the motor's simulated time ``t_s`` [s] and shaft angle.

        The first record starts the tail straight at that base angle; a record not later than
        the last one returns the last voltage.
        """
        psi = float(self._cfg.yoke.angle(crank_angle_rad))
        if self._rig is None:
            self._rig = VirtualRig(self._rig_config, t0_s=t_s, base_angle_rad=psi)
        elif t_s > self._rig.time_s:
            try:
                self._rig.advance(t_s, psi)
            except ConvergenceError:
                self._rig.skip_to(t_s, psi)
                self.resets += 1
            self.steps += 1
        rig = self._rig
        volts = (self._rig_config.gauge_offset_v + self._cfg.bridge_v_per_n * rig.thrust_n
                 + float(rig.drift_v(rig.time_s)))
        self._bridge_uv = volts * 1e6
        return self._bridge_uv


def render_tail_video(config: RigSimConfig, path: Path, settle_periods: int = 2) -> int:
    """Render one actuation period of the tail through the yoke into a looping MJPG video.

    The tail settles for ``settle_periods`` periods first; frame k of n = round(T fps) shows
    the tail at t = t_settle + k T / n, so the loop is seamless and the tail's frequency in the
    video is omega T fps / n (within 1 / (2 n) of omega).

    Returns:
        The number of frames written.
    """
    import cv2

    rig_config = config.virtual_rig()
    rig = VirtualRig(rig_config)
    omega = config.angular_frequency_rad_s
    period = 2.0 * math.pi / omega
    t = 0.0
    t_settle = settle_periods * period
    while t < t_settle:
        t = min(t + config.step_ms * 1e-3, t_settle)
        rig.advance(t, float(config.yoke.angle(omega * t)))
    n = max(2, round(period * config.fps))
    render = rig_config.render
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), config.fps,
                             (render.width_px, render.height_px))
    if not writer.isOpened():
        raise OSError(f"cannot write the video {path} (OpenCV MJPG writer)")
    try:
        for k in range(n):
            t_k = t_settle + k * period / n
            if t_k > rig.time_s:
                rig.advance(t_k, float(config.yoke.angle(omega * t_k)))
            writer.write(cv2.cvtColor(rig.render_frame(k), cv2.COLOR_GRAY2BGR))
    finally:
        writer.release()
    return n


def write_rig_files(config: RigSimConfig, directory: Path) -> Path:
    """Write the rig file, the calibrations and the camera video into ``directory``.

    The rig file's ports are the harnesses' symlinks in the same folder (``motor``, ``gauge``),
    its other paths relative to it.

    Returns:
        The rig file's path.
    """
    directory.mkdir(parents=True, exist_ok=True)
    rig_config = config.virtual_rig()
    calibration = rig_config.calibration
    assert calibration is not None
    rig = VirtualRig(rig_config)
    rig.write_calibration(directory / TAIL_CAL)
    render = rig_config.render
    save_camera_intrinsics(virtual_intrinsics(calibration, render.width_px, render.height_px),
                           directory / CAMERA_INFO)
    save_gauge_calibration(config.gauge_calibration, directory / GAUGE_CAL)
    render_tail_video(config, directory / VIDEO)
    rig_file = {
        "actuator": {"backend": "serial", "port": str(directory / MOTOR_LINK),
                     "baudrate": MOTOR_BAUD, "timeout_s": REPLY_TIMEOUT_S, "watchdog_s": 0.5,
                     "counts_per_rev": int(config.counts_per_rev),
                     "crank_radius_m": config.crank_radius_m,
                     "lever_length_m": config.lever_length_m},
        "strain_gauge": {"backend": "serial", "port": str(directory / GAUGE_LINK),
                         "baudrate": GAUGE_BAUD, "calibration_file": GAUGE_CAL},
        "camera": {"backend": "file", "source": VIDEO, "loop": True, "realtime": True,
                   "fps": config.fps, "mono": True, "calibration_file": TAIL_CAL,
                   "camera_info_file": CAMERA_INFO},
    }
    path = directory / RIG_FILE
    header = ("# Written by `robochlam rig-sim`: the motor and gauge firmware in simavr behind\n"
              "# the symlinks below, a pre-rendered video of the tail (docs/rig.md).\n")
    path.write_text(header + yaml.safe_dump(rig_file, sort_keys=False), encoding="utf-8")
    return path


def firmware_commands(config: RigSimConfig, build: Path, directory: Path
                      ) -> dict[str, list[str]]:
    """The two harness command lines (``motor``, ``gauge``) for the firmware in ``build``."""
    motor = [str(build / "sim" / "motor_sim"), str(build / "motor" / "motor.elf"),
             "--link", str(directory / MOTOR_LINK), "--trace-ms", f"{config.step_ms:g}",
             "--counts-per-rev", str(int(config.counts_per_rev))]
    gauge = [str(build / "sim" / "gauge_sim"), str(build / "gauge" / "gauge.elf"),
             "--link", str(directory / GAUGE_LINK), "--bridge-stdin",
             "--offset-uv", f"{config.bridge_offset_uv:.6g}",
             "--gain", f"{config.amplifier_gain:.9g}", "--ref-mv", f"{config.reference_mv:.9g}",
             "--noise-uv", f"{config.conversion_noise_uv:.9g}", "--seed", str(int(config.seed))]
    return {"motor": motor, "gauge": gauge}


def parse_shaft(line: str) -> tuple[float, float, float, float, int] | None:
    """``shaft t_us angle speed duty counts`` -> (t_s, angle_rad, speed_rad_s, duty, counts)."""
    parts = line.split()
    if len(parts) != 6 or parts[0] != "shaft":
        return None
    try:
        t_us, angle, speed, duty = (float(x) for x in parts[1:5])
        counts = int(parts[5])
    except ValueError:
        return None
    if not all(math.isfinite(x) for x in (t_us, angle, speed, duty)):
        return None
    return t_us * 1e-6, angle, speed, duty, counts


@dataclass
class CouplingStats:
    """What the coupling thread did (read after :meth:`RigSim.stop`).

    Attributes:
        records: Shaft records read from the motor harness.
        sent: Bridge voltages written to the gauge harness.
        first_wall_s, last_wall_s: Monotonic times of the first and last record [s].
        first_sim_s, last_sim_s: The motor's simulated times of those records [s].
    """

    records: int = 0
    sent: int = 0
    first_wall_s: float = math.nan
    last_wall_s: float = math.nan
    first_sim_s: float = math.nan
    last_sim_s: float = math.nan

    @property
    def realtime_factor(self) -> float:
        """Simulated / wall time between the first and the last record (1: real time)."""
        wall = self.last_wall_s - self.first_wall_s
        return (self.last_sim_s - self.first_sim_s) / wall if wall > 0 else math.nan


class RigSim:
    """Both harnesses and the coupling thread between them.

    Args:
        config: The simulated lab.
        build: The firmware build folder (``firmware/build``: ELFs and harnesses).
        directory: Where the links, logs and rig files are.
    """

    def __init__(self, config: RigSimConfig, build: Path, directory: Path) -> None:
        self._cfg = config
        self._build = build
        self._dir = directory
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[IO[bytes]] = []
        self._thread: threading.Thread | None = None
        self.coupling = TailCoupling(config)
        self.stats = CouplingStats()
        self.ports: dict[str, str] = {}
        self.unplugged: set[str] = set()  # devices whose cable is pulled (:meth:`unplug`)
        self._lock = threading.Lock()  # the gauge's process and the unplugged set
        self._motor_t0_s = 0.0  # the coupling's time at the motor firmware's (re)start [s]

    def start(self, timeout_s: float = 30.0) -> dict[str, str]:
        """Start both harnesses and the coupling; returns the pty behind each link.

        Raises:
            RuntimeError: A harness exited or printed no pty within ``timeout_s``.
        """
        self._logs.append(open(self._dir / GAUGE_LOG, "wb"))  # closed by stop()
        self._logs.append(open(self._dir / MOTOR_LOG, "wb"))
        try:
            self._start_gauge(timeout_s)
            self._start_motor()
        except RuntimeError:
            self.stop()
            raise
        return dict(self.ports)

    def _start_gauge(self, timeout_s: float) -> None:
        gauge_log = self._logs[0]
        gauge_log.flush()
        before = (self._dir / GAUGE_LOG).stat().st_size
        proc = subprocess.Popen(
            firmware_commands(self._cfg, self._build, self._dir)["gauge"], stdin=subprocess.PIPE,
            stdout=gauge_log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while True:
            with open(self._dir / GAUGE_LOG, "rb") as log:
                log.seek(before)
                text = log.read().decode(errors="replace")
            found = re.search(r"^pty (\S+)\n", text, re.M)
            if found:
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                raise RuntimeError(f"the gauge harness did not start: {text.strip()}")
            time.sleep(0.02)
        with self._lock:
            self._procs["gauge"] = proc
            self.ports["gauge"] = found.group(1)

    def _start_motor(self) -> None:
        motor_log = self._logs[1]
        proc = subprocess.Popen(
            firmware_commands(self._cfg, self._build, self._dir)["motor"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True)
        self._procs["motor"] = proc
        motor_out = proc.stdout
        assert motor_out is not None
        banner: list[str] = []  # simavr's own lines ("Loaded ... .text"), then "pty <path>"
        while len(banner) < 20 and not (banner and banner[-1].startswith("pty ")):
            line = motor_out.readline().decode(errors="replace")
            if not line:
                break
            banner.append(line)
            motor_log.write(line.encode())
        motor_log.flush()
        if not (banner and banner[-1].startswith("pty ")):
            raise RuntimeError(f"the motor harness did not start: {''.join(banner).strip()}")
        self.ports["motor"] = banner[-1].split()[1]
        self._thread = threading.Thread(target=self._couple, args=(motor_out, motor_log),
                                        name="rig-sim coupling", daemon=True)
        self._thread.start()

    def unplug(self, name: str, timeout_s: float = 10.0) -> None:
        """Pull one device's cable: its harness stops, its pty closes and its link goes.

        An Uno on USB loses its power with the cable: the firmware's state goes with it. The
        tail keeps its shape (the gauge, unplugged, reads nothing; the motor, unplugged,
        leaves the crank where it stopped).

        Args:
            name: ``motor`` or ``gauge``.
            timeout_s: Wait for the harness's exit before a SIGKILL [s].

        Raises:
            ValueError: An unknown device, or one already unplugged.
        """
        self._check_device(name, plugged=True)
        proc = self._procs[name]
        with self._lock:
            self.unplugged.add(name)
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
        if name == "motor" and self._thread is not None:
            self._thread.join(timeout=timeout_s)  # it ends at the harness's end of output
        elif name == "gauge" and proc.stdin is not None:
            try:
                proc.stdin.close()
            except BrokenPipeError:
                pass
        self.ports.pop(name, None)

    def plug(self, name: str, timeout_s: float = 30.0) -> str:
        """Plug an unplugged device in again: its firmware starts afresh on a new pty.

        The link in the folder points at the new pty. The motor firmware's clock restarts at 0
        (its log shows a new ``pty`` line, then shaft records from t = 0); the coupling carries
        the tail on from where it was.

        Args:
            name: ``motor`` or ``gauge``.
            timeout_s: Wait for the gauge harness's pty [s].

        Returns:
            The new pty.

        Raises:
            ValueError: An unknown device, or one that is plugged in.
            RuntimeError: The harness did not start.
        """
        self._check_device(name, plugged=False)
        if name == "motor":
            # the time unplugged passes for the tail too (the crank at rest meanwhile)
            stats = self.stats
            self._motor_t0_s = (stats.last_sim_s + time.monotonic() - stats.last_wall_s
                                if stats.records else 0.0)
            self._start_motor()
        else:
            self._start_gauge(timeout_s)
        with self._lock:
            self.unplugged.discard(name)
        return self.ports[name]

    def _check_device(self, name: str, plugged: bool) -> None:
        if name not in ("motor", "gauge"):
            raise ValueError(f"unknown device {name!r}: motor or gauge")
        if plugged and name in self.unplugged:
            raise ValueError(f"the {name} is unplugged already")
        if not plugged and name not in self.unplugged:
            raise ValueError(f"the {name} is plugged in")

    def _couple(self, motor_out: IO[bytes], motor_log: IO[bytes]) -> None:
        stats = self.stats
        t0 = self._motor_t0_s  # the firmware's clock restarts at 0 after a replug
        for raw in motor_out:
            motor_log.write(raw)
            record = parse_shaft(raw.decode(errors="replace"))
            if record is None:
                motor_log.flush()
                continue
            t_s = t0 + record[0]
            now = time.monotonic()
            if stats.records == 0:
                stats.first_wall_s, stats.first_sim_s = now, t_s
            stats.records += 1
            stats.last_wall_s, stats.last_sim_s = now, t_s
            uv = self.coupling.bridge_uv(t_s, record[1])
            with self._lock:
                gauge = None if "gauge" in self.unplugged else self._procs.get("gauge")
            if gauge is not None and gauge.stdin is not None:
                try:
                    gauge.stdin.write(f"{uv:.4f}\n".encode())
                    gauge.stdin.flush()
                    stats.sent += 1
                except (BrokenPipeError, ValueError):  # the gauge harness is gone or stopping
                    pass
            if stats.records % 20 == 0:
                motor_log.flush()
        motor_log.flush()

    def exited(self) -> str | None:
        """The name of a harness that has exited by itself, or None."""
        for name, proc in self._procs.items():
            if name not in self.unplugged and proc.poll() is not None:
                return name
        return None

    def stop(self, timeout_s: float = 10.0) -> dict[str, int | None]:
        """SIGTERM both harnesses (SIGKILL after ``timeout_s``), join the coupling, close logs.

        Returns:
            Each harness's exit code (None if it had to be killed).
        """
        codes: dict[str, int | None] = {}
        for proc in self._procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name, proc in self._procs.items():
            try:
                codes[name] = proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout_s)
                codes[name] = None
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
        gauge = self._procs.get("gauge")
        if gauge is not None and gauge.stdin is not None:
            try:
                gauge.stdin.close()
            except BrokenPipeError:
                pass
        for log in self._logs:
            log.close()
        self._logs.clear()
        return codes


def missing_tools(build: Path) -> list[str]:
    """The harness and firmware files of ``build`` that do not exist."""
    need = [build / "sim" / "motor_sim", build / "sim" / "gauge_sim",
            build / "motor" / "motor.elf", build / "gauge" / "gauge.elf"]
    return [str(p) for p in need if not p.is_file()]


def build_firmware(firmware: Path, timeout_s: float = 600.0) -> None:
    """``make -C firmware all`` (quick when up to date).

    Raises:
        RuntimeError: make is missing or the build failed (its output, and where the toolchain
            comes from).
    """
    if shutil.which("make") is None:
        raise RuntimeError("rig-sim builds the firmware with make, which is not installed")
    done = subprocess.run(["make", "-C", str(firmware), "all"], capture_output=True, text=True,
                          timeout=timeout_s, check=False)
    if done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-8:])
        raise RuntimeError(f"the firmware build failed (firmware/setup.sh installs the AVR "
                           f"toolchain and simavr):\n{tail}")


def shaft_records(log: Path, current_run: bool = False) -> np.ndarray:
    """The shaft records of a rig-sim motor log: columns t_s, angle_rad, speed, duty, counts.

    Args:
        log: The motor log (``motor.log``).
        current_run: Only the records of the firmware's latest start (after the log's last
            ``pty`` line: a replug starts the firmware and its clock afresh).
    """
    text = log.read_text(errors="replace")
    text = text[: text.rfind("\n") + 1]  # the last line may still be being written
    if current_run:
        text = text[max(text.rfind("\npty "), 0):]
    rows = [r for r in (parse_shaft(line) for line in text.splitlines()) if r is not None]
    return np.array(rows, dtype=float).reshape(-1, 5)
