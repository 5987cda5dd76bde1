"""Virtual rig node: the simulated tank, tail, strain gauge and camera (the default rig).

Driven by the actuator's commanded base angle (actuator/joint_states), it integrates the tail
with the project's nonlinear model (``robochlam_nodes.rig.virtual.VirtualRig``) on a "true" scene
that differs from the model node's nominal one (``stiffness_factor``, ``drag_factor``), and plays
the rig's devices:

- the strain-gauge ADC: samples (bridge voltage through the cantilever gain, with seeded noise
  and a slow thermal drift) are printed in the ADC line protocol on a pseudo-terminal, which the
  strain-gauge node reads with its serial backend exactly as it reads the real device; each
  sample is written when its acquisition time comes, as a converter prints it: the simulation
  runs ``lead_s`` ahead of the newest command (extrapolated, `lead_target`), so a sample is
  ready before it is due, and the device's transmit thread writes the due samples at most every
  ``adc_write_interval_s`` (2 ms: two samples a write at 1 kHz; ``devices.adc.DueQueue``);
- the camera: 720x480 mono8 frames at ``frame_rate_hz`` on camera/image_raw and
  camera/camera_info (the virtual camera's true K and P: a distortion-free pinhole looking
  straight down, ``vision.calibration.virtual_intrinsics``), each showing the newest simulated
  shape that is not ahead of the clock, stamped with its time; the tail calibration is written to
  ``<device dir>/tail_calibration.yaml`` (docs/formats.md) and published latched on
  camera/tail_calibration (robochlam_msgs/TailCalibration); /tf_static gets
  swimmer_body -> tail_base -> camera.

Real time (``rig.realtime.RealTimeLag``): on a starved CPU the simulation can fall behind ROS
time. /diagnostics (task ``real_time``) says how far, WARN past ``lag_warn_s`` and ERROR past
``lag_error_s``; once it is ``lag_drop_s`` behind it drops simulated time: it jumps to the newest
command (the tail restarts at rest there), the gauge samples of the span are never produced (the
strain gauge sees a counted sequence gap, its stamps catch up with the clock) and the jump is
counted with its length. Commands older than ``lag_drop_s`` are not simulated, and an
integration that falls that far behind stops at once, so no callback runs for long (the node
stops within its bound).

Deterministic for a seed: the noise depends on the sample and frame numbers, not on timing.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage

from robochlam_msgs.msg import TailCalibration as TailCalibrationMsg
from robochlam_nodes.devices.adc import PtyAdcDevice
from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.scene import (
    PAPER_LENGTH_M,
    PAPER_STIFFNESS_N_M2,
    PAPER_XI_PAR_PA_S,
    PAPER_XI_PERP_PA_S,
    Actuation,
    Drag,
    Filament,
    Scene,
)
from robochlam_nodes.nodes import NAMESPACE, virtual_device_dir
from robochlam_nodes.rig.adc_serial import format_adc_sample
from robochlam_nodes.rig.realtime import LagBounds, RealTimeLag
from robochlam_nodes.rig.virtual import GaugeBlock, VirtualRig, VirtualRigConfig
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import JOINT_STATE_READER, pack_image
from robochlam_nodes.ros.convert import (
    calibration_to_msg,
    intrinsics_to_camera_info,
    rig_frames,
    seconds_to_stamp,
)
from robochlam_nodes.ros.guard import RejectedMessage, guarded
from robochlam_nodes.ros.memory import retain_freed_memory
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import (
    DRAG_RANGE_PA_S,
    LENGTH_RANGE_M,
    STIFFNESS_RANGE_N_M2,
    ParameterBinding,
    param,
)
from robochlam_nodes.ros.qos import create_publisher
from robochlam_nodes.vision.calibration import save_calibration, virtual_intrinsics

ADC_LINK = "adc"
#: The simulated tail's integration step [s]: a 100 Hz command that would advance it less than
#: ``STEP_SLACK`` of a step short of it only updates the commanded path, which the next one
#: integrates (one step per two commands). Against 5 ms steps the mean thrust differs by 7e-4
#: and the instantaneous by 2e-3 of its swing at omega = 5.24 rad/s (2e-5 and 2e-4 at 1.31;
#: 1e-4 and 6e-4, 4e-6 and 5e-5 with 10 ms steps), below the gauge's noise of a sample
#: (5e-5 N against a swing of 2-4 mN), for 60 % of the CPU of 10 ms steps.
MAX_COMMAND_STEP_S = 0.02
#: A span within this fraction of ``MAX_COMMAND_STEP_S`` of one step is one step (15-25 ms):
#: the commands' timer jitter (a span of 19.9 or 20.1 ms) would otherwise make two steps of
#: 10-15 ms of about every second span, twice the integration of one step per two commands.
#: A 25 ms step against 5 ms ones at omega = 1.31 rad/s: the instantaneous thrust within 8e-5
#: of its swing (5e-5 for 20 ms steps; the same 2.6e-2 for both at omega = 5.24).
STEP_SLACK = 0.25
CALIBRATION_FILE = "tail_calibration.yaml"


@dataclass(frozen=True, slots=True)
class VirtualRigParams:
    """The nominal scene, how the true tail differs from it, and the simulated devices."""

    length_m: float = field(
        default=PAPER_LENGTH_M,
        metadata=param("tail length [m]", *LENGTH_RANGE_M, read_only=True),
    )
    stiffness_n_m2: float = field(
        default=PAPER_STIFFNESS_N_M2,
        metadata=param("nominal bending stiffness [N m^2]", *STIFFNESS_RANGE_N_M2,
                       read_only=True),
    )
    xi_perp_pa_s: float = field(
        default=PAPER_XI_PERP_PA_S,
        metadata=param("nominal xi_perp [Pa s]", *DRAG_RANGE_PA_S, read_only=True),
    )
    xi_par_pa_s: float = field(
        default=PAPER_XI_PAR_PA_S,
        metadata=param("nominal xi_par [Pa s]", *DRAG_RANGE_PA_S, read_only=True),
    )
    stiffness_factor: float = field(
        default=1.03, metadata=param("true / nominal stiffness [1]", 0.1, 10.0, read_only=True)
    )
    drag_factor: float = field(
        default=1.0, metadata=param("true / nominal drag [1]", 0.1, 10.0, read_only=True)
    )
    n_points: int = field(
        default=25, metadata=param("collocation nodes of the tail", 8, 65, read_only=True)
    )
    seed: int = field(default=0, metadata=param("seed of all noise", 0, 2**31 - 1, read_only=True))
    gauge_gain_v_per_n: float = field(
        default=2.0, metadata=param("cantilever + amplifier gain [V/N]", -1e6, 1e6, read_only=True)
    )
    gauge_noise_v: float = field(
        default=1e-4, metadata=param("sensor noise [V]", 0.0, 1.0, read_only=True)
    )
    drift_rate_v_per_s: float = field(
        default=2e-6, metadata=param("thermal drift [V/s]", -1.0, 1.0, read_only=True)
    )
    frame_rate_hz: float = field(
        default=30.0, metadata=param("camera frame rate [Hz]", 0.0, 120.0, read_only=True)
    )
    gauge_sample_rate_hz: float = field(
        default=1000.0,
        metadata=param("strain-gauge ADC sample rate [Hz]", 1.0, 20000.0, read_only=True),
    )
    adc_write_interval_s: float = field(
        default=0.002,
        metadata=param(
            "shortest time between two writes of the simulated ADC [s]: the samples due go out "
            "together, as a USB converter sends them in frames (0.002: two 1 kHz samples per "
            "write, half the wake-ups of the rig and the gauge for 0.5 ms of median latency)",
            0.0, 0.05, read_only=True,
        ),
    )
    lead_s: float = field(
        default=0.025,
        metadata=param(
            "how far the simulation runs ahead of the newest base-angle command (extrapolated), "
            "so that each ADC sample is ready before its acquisition time [s]; 0: samples are "
            "computed when their command arrives and written late, at once", 0.0, 0.5,
            read_only=True,
        ),
    )
    lag_warn_s: float = field(
        default=0.25,
        metadata=param("the simulation this far behind real time is a WARN [s]", 1e-3, 3600.0),
    )
    lag_error_s: float = field(
        default=1.0,
        metadata=param("the simulation this far behind real time is an ERROR [s] (>= "
                       "lag_warn_s)", 1e-3, 3600.0),
    )
    lag_drop_s: float = field(
        default=2.0,
        metadata=param("the simulation this far behind real time drops simulated time: it "
                       "jumps to the newest command, the span is a gap in the gauge samples "
                       "(counted, reported) [s]", 1e-3, 3600.0),
    )

    def lag_bounds(self) -> LagBounds:
        """The real-time bounds (validates them)."""
        return LagBounds(warn_s=self.lag_warn_s, error_s=self.lag_error_s,
                         drop_s=self.lag_drop_s)

    def config(self) -> VirtualRigConfig:
        """The VirtualRig configuration (validates every field)."""
        nominal = Scene(
            Filament(self.length_m, self.stiffness_n_m2),
            Drag(self.xi_perp_pa_s, self.xi_par_pa_s),
            Actuation(0.435, 1.0),
        )
        return VirtualRigConfig.from_scene(
            nominal,
            stiffness_factor=self.stiffness_factor,
            drag_factor=self.drag_factor,
            n_points=self.n_points,
            seed=self.seed,
            gauge_gain_v_per_n=self.gauge_gain_v_per_n,
            gauge_noise_v=self.gauge_noise_v,
            drift_rate_v_per_s=self.drift_rate_v_per_s,
            frame_rate_hz=self.frame_rate_hz if self.frame_rate_hz > 0 else 30.0,
            gauge_sample_rate_hz=self.gauge_sample_rate_hz,
            max_step_s=MAX_COMMAND_STEP_S * (1.0 + STEP_SLACK),
        )

    def __post_init__(self) -> None:
        self.config()
        self.lag_bounds()


def hermite_steps(
    start: tuple[float, float, float], end: tuple[float, float, float], max_step_s: float
) -> list[tuple[float, float]]:
    """Base angles between two commands (t, angle, rate), on equal steps of at most ``max_step_s``.

    Cubic Hermite interpolation of the commanded angle from its values and rates at both ends:
    when the executor delivers commands late or in bursts, the simulated motor still follows a
    smooth path instead of the chords between samples. Returns (t, angle) for each step end.
    """
    t0, a0, r0 = start
    t1, a1, r1 = end
    h = t1 - t0
    if h <= 0.0:
        return [(t1, a1)]
    n = max(1, math.ceil(h / max_step_s - 1e-9))
    out = []
    for k in range(1, n + 1):
        u = k / n
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        out.append((t0 + u * h, h00 * a0 + h10 * h * r0 + h01 * a1 + h11 * h * r1))
    return out


def path_steps(
    last: tuple[float, float, float], target: tuple[float, float, float]
) -> list[tuple[float, float]]:
    """The steps (t, angle) advancing the simulated tail from ``last`` to ``target``.

    Equal steps of at most 1.25 ``MAX_COMMAND_STEP_S`` (``STEP_SLACK``: one step of 15-25 ms
    for the span of two 100 Hz commands, whatever their jitter); none (an empty list) while the
    span is shorter than 0.75 of a step: the target of the next command is integrated instead,
    from ``last``.
    """
    span = target[0] - last[0]
    if span < MAX_COMMAND_STEP_S * (1.0 - STEP_SLACK):
        return []
    return hermite_steps(last, target, MAX_COMMAND_STEP_S * (1.0 + STEP_SLACK))


def lead_target(
    previous: tuple[float, float, float], command: tuple[float, float, float], lead_s: float
) -> tuple[float, float, float]:
    """The commanded (t, angle, rate) extrapolated ``lead_s`` past ``command`` [s, rad, rad/s].

    Second order in time: the angular acceleration is the change of rate from the ``previous``
    command to this one (zero when they share a time). With ``lead_s`` 0 it is ``command``.
    """
    t0, _, r0 = previous
    t1, a1, r1 = command
    acc = (r1 - r0) / (t1 - t0) if t1 > t0 else 0.0
    return (t1 + lead_s, a1 + r1 * lead_s + 0.5 * acc * lead_s**2, r1 + acc * lead_s)


class VirtualRigNode(Node):
    """Simulates the rig under the commanded base angle and plays its devices."""

    def __init__(self, device_dir: Path | None = None, **kwargs) -> None:
        super().__init__("virtual_rig", namespace=NAMESPACE, **kwargs)
        # This node's OpenCV work is small per call (patch remaps, one frame's render): OpenCV's
        # thread pool costs more CPU than it saves on 2 cores (tracking 5.3 -> 3.7 ms per frame).
        cv2.setNumThreads(1)
        # Each frame allocates and frees frame-sized buffers (the render, the image message).
        retain_freed_memory()
        self.params = ParameterBinding(self, VirtualRigParams, on_change=self._on_params)
        p = self.params.value
        self.device_dir = device_dir or virtual_device_dir(self.get_namespace())
        #: How far the simulation lags ROS time; when it drops simulated time.
        self.lag = RealTimeLag(p.lag_bounds())
        self.diagnostics = diag.Diagnostics(self, hardware_id="virtual_rig",
                                            refresh=self._refresh_diagnostics)
        self.diagnostics.set("simulation", diag.WARN, "waiting for actuator/joint_states")
        self.rig: VirtualRig | None = None
        # The newest command and the end of the simulated path (lead_s ahead of it).
        self._command: tuple[float, float, float] | None = None
        self._last: tuple[float, float, float] | None = None
        # Simulated centrelines (t, x_m, y_m), oldest first, for frames that are not ahead of
        # the clock.
        self._shapes: collections.deque[tuple[float, np.ndarray, np.ndarray]]
        self._shapes = collections.deque()
        # A transmit buffer of ~10 s at 1 kHz: a burst after a CPU stall reaches the reader,
        # the pty (a few kB) does not overrun. The samples go out at their ROS-time stamps.
        self.adc = PtyAdcDevice(self.device_dir / ADC_LINK, tx_buffer_bytes=1 << 18,
                                min_write_interval_s=p.adc_write_interval_s, clock=self._now_s)
        self.adc.connect()
        self._image_pub = create_publisher(
            self, Image, topics.IMAGE_RAW.name, topics.IMAGE_RAW.qos()
        )
        self._info_pub = create_publisher(
            self, CameraInfo, topics.CAMERA_INFO.name, topics.CAMERA_INFO.qos()
        )
        calibration_pub = create_publisher(
            self, TailCalibrationMsg, topics.TAIL_CALIBRATION.name, topics.TAIL_CALIBRATION.qos()
        )
        tf_pub = create_publisher(self, TFMessage, topics.TF_STATIC.name, topics.TF_STATIC.qos())
        self._config = p.config()
        self._calibration_path = self.device_dir / CALIBRATION_FILE
        calibration = self._config.calibration
        assert calibration is not None  # VirtualRigConfig always sets one
        save_calibration(calibration, self._calibration_path)
        height, width = self._config.render.height_px, self._config.render.width_px
        self.intrinsics = virtual_intrinsics(calibration, width, height)
        if p.frame_rate_hz > 0:  # 0: a real camera publishes these
            now = self.get_clock().now().to_msg()
            calibration_pub.publish(calibration_to_msg(calibration, now, "camera"))
            tf_pub.publish(rig_frames(calibration, self.intrinsics, now, "camera"))
        self._frame = 0
        # One CameraInfo for every frame (only its stamp changes).
        self._info = intrinsics_to_camera_info(self.intrinsics, seconds_to_stamp(0.0), "camera")
        self.samples_written = 0
        # Raw: the stamp, position and velocity are read in place (no message built, 100 Hz).
        self.create_subscription(
            JointState, topics.JOINT_STATES.name,
            guarded(self.diagnostics, topics.JOINT_STATES.name, self._on_joint_states, JointState),
            topics.JOINT_STATES.qos(), raw=True)
        #: Monotonic time [s] of the last frame rendered.
        self._last_frame_mono = time.monotonic()
        self._frame_period_s = 1.0 / p.frame_rate_hz if p.frame_rate_hz > 0 else 0.0
        if p.frame_rate_hz > 0:
            self.create_timer(self._frame_period_s, self._on_frame_timer)

    def _now_s(self) -> float:
        """ROS time now [s] (the time base of the commands and of the samples)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_params(self, p: VirtualRigParams) -> None:
        self.lag.bounds = p.lag_bounds()

    def _on_joint_states(self, raw: bytes) -> None:
        try:
            self._follow(raw)
        finally:
            # On a loaded machine the integration can keep the executor's thread busy from
            # one command to the next, and the EventsExecutor then runs the frame timer late
            # (18.6 instead of 25 frames a second beside ten busy loops): a frame more than
            # half a period late is rendered here.
            if (self._frame_period_s > 0.0
                    and time.monotonic() - self._last_frame_mono >= 1.5 * self._frame_period_s):
                self._on_frame_timer()

    def _follow(self, raw: bytes) -> None:
        """Integrate the tail along the command of a serialized joint state (``lead_s`` ahead)."""
        try:
            sec, nanosec, (position, velocity) = JOINT_STATE_READER.read(raw)
        except ValueError as error:
            raise RejectedMessage(f"undecodable JointState: {error}", "undecodable") from None
        if (
            position is None
            or velocity is None
            or not (math.isfinite(position) and math.isfinite(velocity))
        ):
            raise RejectedMessage("joint state without a finite position and velocity",
                                  "joint_state_not_finite")
        t = sec + nanosec * 1e-9
        command = (t, position, velocity)
        now = self._now_s()
        if self.lag.stale(t, now):
            # Simulating a command this old would only push the simulation further behind: it
            # falls in the span the next fresh command jumps over (and costs nothing here, so a
            # backlog of commands drains at once).
            return
        if self.rig is None or self._command is None or self._last is None or t < self._command[0]:
            # First command, or time went backwards (a replayed /clock): restart at rest.
            self.rig = VirtualRig(self._config, t0_s=t, base_angle_rad=command[1])
            self._restart_at(command)
            self.diagnostics.count("restarts")
            return
        if self.lag.must_drop(self.rig.time_s, now):
            start = self.rig.time_s
            self.rig.skip_to(t, command[1])
            self.lag.dropped(start, t, now)
            self._restart_at(command)
        target = lead_target(self._command, command, self.params.value.lead_s)
        self._command = command
        steps = path_steps(self._last, target)
        if not steps:
            return  # integrated with the next command (the path is still lead_s - 10 ms ahead)
        try:
            for t_k, angle_k in steps:
                self._emit(self.rig.advance(t_k, angle_k))
                self._record_shape()
                if self.lag.must_drop(t_k, self._now_s()):
                    # Fell behind during this command: the next fresh one jumps (the callback
                    # ends here, so neither the frames nor a stop wait for the rest).
                    self._last = (t_k, angle_k, command[2])
                    break
            else:
                self._last = target
        except ConvergenceError as error:
            self.diagnostics.set("simulation", diag.ERROR, f"tail integration failed: {error}")
            self.rig = None

    def _restart_at(self, command: tuple[float, float, float]) -> None:
        """The simulated path starts again at ``command`` (t, angle, rate)."""
        self._command = self._last = command
        self._shapes.clear()
        self._record_shape()

    def _refresh_diagnostics(self) -> None:
        """The simulation's state, and how far it is behind ROS time (once per publish)."""
        if self.rig is not None:
            self.diagnostics.set(
                "simulation",
                diag.OK,
                "running",
                thrust_mn=f"{self.rig.thrust_n * 1e3:.4f}",
                adc_samples=self.samples_written,
                adc_dropped_bytes=self.adc.dropped_bytes,
            )
        status = self.lag.status(None if self.rig is None else self.rig.time_s, self._now_s())
        self.diagnostics.set(
            "real_time",
            status.level,
            status.message,
            behind_s=f"{status.behind_s:.3f}",
            worst_behind_s=f"{status.worst_behind_s:.3f}",
            jumps=status.jumps,
            dropped_s=f"{status.dropped_s:.3f}",
            last_jump_s=f"{status.last_jump_s:.3f}",
            stale_commands=status.stale_commands,
        )

    def _emit(self, block: GaugeBlock) -> None:
        """Queue the block's samples on the ADC, each due at its acquisition time."""
        seq = (block.index % 2**32).tolist()
        t_us = np.rint(block.t_s * 1e6).astype(np.int64).tolist()
        microvolts = np.rint(block.voltage_v * 1e6).astype(np.int64).tolist()
        frames = list(map(format_adc_sample, seq, t_us, microvolts))
        if frames:
            self.adc.emit_at(block.t_s.tolist(), frames)
            self.samples_written += len(frames)

    def _record_shape(self) -> None:
        """Keep the rig's centreline now for the frames; drop those no frame can show."""
        if self.rig is None or self.params.value.frame_rate_hz <= 0:
            return
        _, x, y = self.rig.shape()
        self._shapes.append((self.rig.time_s, x, y))
        self._past_shape(self._now_s())

    def _past_shape(self, now_s: float) -> tuple[float, np.ndarray, np.ndarray]:
        """The newest recorded centreline not ahead of ``now_s`` (else the oldest one)."""
        shapes = self._shapes
        while len(shapes) > 1 and shapes[1][0] <= now_s:
            shapes.popleft()
        return shapes[0]

    def _on_frame_timer(self) -> None:
        if self.rig is None or not self._shapes:
            return
        self._last_frame_mono = time.monotonic()
        t, x, y = self._past_shape(self._now_s())
        frame = self.rig.render_frame(self._frame, centreline=(x, y))
        self._frame += 1
        # Packed bytes: a third of the CPU of building the rclpy message and serializing it.
        self._image_pub.publish(pack_image(frame, t, frame_id="camera"))
        self._info.header.stamp = seconds_to_stamp(t)
        self._info_pub.publish(self._info)

    def destroy_node(self) -> None:
        """Close the ADC pseudo-terminal, then destroy the node."""
        self.adc.disconnect()
        super().destroy_node()


#: The node class of this module (``robochlam run`` composes it).
NODE = VirtualRigNode


def main(args: list[str] | None = None) -> int:
    """Run the virtual rig node alone."""
    return node_main(VirtualRigNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
