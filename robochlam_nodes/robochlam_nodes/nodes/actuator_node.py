"""Actuator node: commands the tail's base angle psi(0, t) = a(t) sin(phase(t)).

The science is ``robochlam_nodes.rig.actuation.ActuationGenerator``: the phase integrates the
angular frequency (no jump when it changes) and the amplitude ramps, from rest at start (about two
periods by default, as the paper's settling time) and smoothly on every change. The frequency is
given directly or as a target dimensionless length calL (converted with the scene parameters).

Publishes at ``publish_rate_hz``:
- actuator/joint_states (sensor_msgs/JointState, joint ``tail_base``: position = base angle [rad],
  velocity [rad/s]);
- actuator/actuation (robochlam_msgs/Actuation: amplitude, frequency, phase, state, harmonics).

Services: actuator/start and actuator/stop (std_srvs/Trigger; stop ramps down),
actuator/emergency_stop (std_srvs/Trigger: the motor's speed 0 at once, the actuation IDLE),
actuator/set_actuation (robochlam_msgs/SetActuation). A rejected command (beyond a limit, not
finite) answers with the reason and changes nothing.

A lifecycle node (``robochlam_nodes.ros.lifecycle``): configure opens the motor's drive
(``motor_port`` set; backend ``motor_backend`` of ``rig.drive.DRIVES``), identifies it and sets
its watchdog (``watchdog_s``); activate starts publishing (and heartbeats the watchdog);
deactivate, cleanup and shutdown stop the motor. A missing motor is ERROR on /diagnostics and
the configure is retried every ``retry_s``; a motor unplugged later reconnects by itself.

Safety: with a real motor the actuation never starts by itself: only actuator/start (or
``start_motor: true``, which ``robochlam run --start`` sets) moves it; an actuator restarted
after its process exited (``restarted: true``, set by ``robochlam run``'s supervisor) never
starts the motor by itself, and says "stopped after a restart: call actuator/start" (WARN on
/diagnostics) until started. Without a motor (the virtual rig) ``autostart`` starts the demo
at once.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

from builtin_interfaces.msg import Time
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.srv import SetActuation
from robochlam_nodes.ehd.scene import (
    Drag,
    Filament,
    omega_for_dimensionless_length,
)
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationLimits,
    ActuationSample,
    ActuationState,
)
from robochlam_nodes.rig.drive import (
    Drive,
    DriveSettings,
    drives_a_yoke,
    open_drive,
)
from robochlam_nodes.rig.errors import (
    ActuationLimitError,
    DeviceError,
    RigError,
    WatchdogTrippedError,
)
from robochlam_nodes.rig.following import FollowingCheck
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import JointStatePacker, actuation_packer
from robochlam_nodes.ros.lifecycle import FAILURE, SUCCESS, ManagedNode, RetryLog
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, TailParams, param
from robochlam_nodes.ros.qos import create_publisher

JOINT = "tail_base"
#: What a restarted actuator with a motor says until it is started again.
AWAITING_START = "stopped after a restart: call actuator/start"
#: The motor status after the controller's watchdog stopped the motor (until a start).
WATCHDOG_STOPPED = "the motor's watchdog stopped it: call actuator/start"


@dataclass(frozen=True, slots=True)
class ActuatorParams(TailParams):
    """Parameters of the actuator node (validated as a whole; see ``actuation_config``)."""

    amplitude_rad: float = field(
        default=0.435, metadata=param("base-angle amplitude a0 [rad]", 0.0, 1.5)
    )
    angular_frequency_rad_s: float = field(
        default=1.31, metadata=param("angular frequency omega [rad/s]", 1e-3, 20.0)
    )
    target_dimensionless_length: float = field(
        default=0.0,
        metadata=param("if > 0: omega giving this calL for the scene below [1]", 0.0, 20.0),
    )
    phase_rad: float = field(default=0.0, metadata=param("phase at start [rad]", -7.0, 7.0))
    ramp_time_s: float = field(
        default=-1.0, metadata=param("ramp duration [s]; < 0: two periods", -1.0, 120.0)
    )
    publish_rate_hz: float = field(
        default=100.0, metadata=param("rate of joint_states and actuation [Hz]", 1.0, 1000.0)
    )
    autostart: bool = field(
        default=True,
        metadata=param("without a motor: start the actuation once active", read_only=True),
    )
    start_motor: bool = field(
        default=False,
        metadata=param("with a motor: start the actuation once active (run --start)",
                       read_only=True),
    )
    restarted: bool = field(
        default=False,
        metadata=param("started again after its process exited (robochlam run sets it): a "
                       "motor stays stopped until actuator/start, whatever start_motor says",
                       read_only=True),
    )
    activate_at_start: bool = field(
        default=True,
        metadata=param("configure and activate by itself (else: lifecycle services)",
                       read_only=True),
    )
    retry_s: float = field(
        default=1.0,
        metadata=param("retry period of a failed configure [s]", 0.05, 60.0, read_only=True),
    )
    exact_yoke: bool = field(
        default=False,
        metadata=param("exact Scotch-yoke + lever law instead of a0 sin (always with a yoke "
                       "drive)", read_only=True),
    )
    max_amplitude_rad: float = field(
        default=1.0, metadata=param("limit on a0 [rad]", 0.01, 1.5, read_only=True)
    )
    max_angular_frequency_rad_s: float = field(
        default=6.0, metadata=param("limit on omega [rad/s]", 0.01, 50.0, read_only=True)
    )
    max_base_rate_rad_s: float = field(
        default=5.0, metadata=param("limit on a0 omega [rad/s]", 0.01, 100.0, read_only=True)
    )

    drive: DriveSettings = field(default_factory=DriveSettings)

    def __post_init__(self) -> None:
        self.limits().check(self.actuation_config())

    @property
    def starts_by_itself(self) -> bool:
        """True when the actuation starts once active (never for a motor unless asked)."""
        if self.drive.has_motor:
            return self.start_motor and not self.restarted
        return self.autostart

    def omega(self) -> float:
        """The commanded angular frequency [rad/s]."""
        if self.target_dimensionless_length > 0.0:
            filament = Filament(self.length_m, self.stiffness_n_m2)
            # calL depends on xi_perp only; xi_par is a placeholder of the Drag record.
            drag = Drag(self.xi_perp_pa_s, 0.5 * self.xi_perp_pa_s)
            return omega_for_dimensionless_length(self.target_dimensionless_length, filament, drag)
        return self.angular_frequency_rad_s

    def actuation_config(self) -> ActuationConfig:
        """The target actuation these parameters ask for."""
        ramp = None if self.ramp_time_s < 0 else self.ramp_time_s
        return ActuationConfig(self.amplitude_rad, self.omega(), self.phase_rad, ramp)

    def limits(self) -> ActuationLimits:
        """The actuator limits (a servo's angle limits and profile velocity tighten them)."""
        amplitude, rate = self.max_amplitude_rad, self.max_base_rate_rad_s
        drive = self.drive
        if drive.has_motor and drive.backend == "dynamixel":
            amplitude = min(amplitude, -drive.min_angle_rad, drive.max_angle_rad)
            if drive.profile_velocity_rad_s > 0:
                rate = min(rate, drive.profile_velocity_rad_s)
        return ActuationLimits(amplitude, self.max_angular_frequency_rad_s, rate)


def sample_to_msgs(sample: ActuationSample, stamp: Time) -> tuple[JointState, ActuationMsg]:
    """The JointState and Actuation messages of one actuation sample.

    The node publishes the same messages packed (``ros.cdr``); tests compare the two.
    """
    joint = JointState(
        name=[JOINT], position=[sample.base_angle_rad], velocity=[sample.base_rate_rad_s]
    )
    joint.header.stamp = stamp
    msg = ActuationMsg(
        amplitude=sample.amplitude_rad,
        effective_amplitude=sample.effective_amplitude_rad,
        angular_frequency=sample.angular_frequency_rad_s,
        phase=sample.phase_rad,
        base_angle=sample.base_angle_rad,
        base_angular_rate=sample.base_rate_rad_s,
        state=int(sample.state),
        cycle=sample.cycle,
        harmonic_amplitudes=list(sample.harmonic_amplitudes_rad),
    )
    msg.header.stamp = stamp
    msg.header.frame_id = JOINT
    return joint, msg


class ActuatorNode(ManagedNode):
    """Publishes the commanded base angle of the tail and serves start/stop/set."""

    def __init__(self, **kwargs) -> None:
        super().__init__("actuator", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, ActuatorParams, on_change=self._on_params)
        p = self.params.value
        self._shown: ActuationSample | None = None  # the last sample, for /diagnostics
        self._following = FollowingCheck()  # commanded against encoder angle: a stall
        self.diagnostics = diag.Diagnostics(self, hardware_id=p.drive.port or "actuator",
                                            refresh=self._refresh_diagnostics)
        self.diagnostics.set("actuation", diag.WARN, "unconfigured")
        # A yoke drive realises atan(tan(a) sin(phase)) whatever the parameter says.
        self.generator = ActuationGenerator(
            p.actuation_config(), p.limits(),
            exact_yoke=p.exact_yoke or (p.drive.has_motor and drives_a_yoke(p.drive.backend)),
        )
        # Both messages are packed as bytes (the tick then costs a third of the CPU it took to
        # build and serialize them in rclpy); /diagnostics formats the last sample once per
        # publish (_refresh_diagnostics), not once per tick.
        self._joint_packer = JointStatePacker(JOINT)
        self._actuation_packer = actuation_packer(self.generator.n_harmonics, JOINT)
        self._joint_pub = create_publisher(
            self, JointState, topics.JOINT_STATES.name, topics.JOINT_STATES.qos()
        )
        self._actuation_pub = create_publisher(
            self, ActuationMsg, topics.ACTUATION.name, topics.ACTUATION.qos()
        )
        self.create_service(Trigger, topics.START.name, self._on_start)
        self.create_service(Trigger, topics.STOP.name, self._on_stop)
        self.create_service(Trigger, topics.EMERGENCY_STOP.name, self._on_emergency_stop)
        self.create_service(SetActuation, topics.SET_ACTUATION.name, self._on_set_actuation)
        self._last_t = -math.inf
        self.drive: Drive | None = None
        self._timer: Timer | None = None
        self._heartbeat_timer: Timer | None = None
        self._retry_log = RetryLog()
        self.awaiting_start = False  # a restarted actuator's motor waits for actuator/start
        self.watchdog_stopped = False  # the controller's watchdog stopped it: until a start
        if p.activate_at_start:
            self.bring_up(p.retry_s)

    # --- lifecycle -------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open, identify and arm (watchdog) the motor's drive, if any."""
        p = self.params.value
        if not p.drive.has_motor:
            self.diagnostics.set("motor", diag.OK, "no motor (virtual rig)")
            return SUCCESS
        try:
            drive = open_drive(p.drive)
        except (DeviceError, ValueError) as error:
            return self._configure_failed(str(error))
        try:
            identity = drive.connect()
        except DeviceError as error:
            drive.close()
            return self._configure_failed(str(error))
        self.drive = drive
        self.diagnostics.set("motor", diag.OK, f"connected: {identity}",
                             watchdog_s=p.drive.watchdog_s)
        if (line := self._retry_log.succeeded()) is not None:
            self.get_logger().info(f"motor: connected {line}")
        self.get_logger().info(
            f"motor {identity} on {p.drive.port}, watchdog {p.drive.watchdog_s} s")
        amplitude = getattr(drive, "mechanism_amplitude_rad", None)
        if amplitude is not None and abs(amplitude - p.amplitude_rad) > 1e-3:
            self.get_logger().warning(
                f"the mechanism sets the amplitude: {amplitude:.4f} rad, "
                f"not amplitude_rad = {p.amplitude_rad:.4f}"
            )
        return SUCCESS

    def _configure_failed(self, reason: str) -> TransitionCallbackReturn:
        retry = self.params.value.retry_s
        self.diagnostics.set("motor", diag.ERROR, f"{reason}; retrying every {retry:g} s")
        self.diagnostics.count("motor_connect_failures")
        if (line := self._retry_log.failed(reason)) is not None:
            self.get_logger().error(f"motor: {line}")
        return FAILURE

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start publishing (and the motor, if it may start by itself)."""
        p = self.params.value
        self._timer = self.create_timer(1.0 / p.publish_rate_hz, self._on_timer)
        if self.drive is not None and p.drive.watchdog_s > 0:
            self._heartbeat_timer = self.create_timer(p.drive.watchdog_s / 4.0, self._on_heartbeat)
        if p.starts_by_itself:
            self.generator.start(self._now())
        # After a restart the motor waits for the operator, and says so until started.
        self.awaiting_start = bool(self.drive is not None and p.restarted
                                   and self.generator.state_at(self._now())
                                   == ActuationState.IDLE)
        if self.awaiting_start:
            self.get_logger().warning(f"motor {AWAITING_START}")
        self.diagnostics.set("actuation", *self._actuation_status("active"))
        return SUCCESS

    def _actuation_status(self, text: str) -> tuple[int, str]:
        """Level and message of the actuation task (WARN while a restart awaits a start)."""
        if self.awaiting_start:
            return diag.WARN, f"{AWAITING_START} ({text})"
        return diag.OK, text

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the actuation and the motor; stop publishing."""
        self._halt("deactivated")
        for timer in (self._timer, self._heartbeat_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._heartbeat_timer = None
        self._shown = None
        self.diagnostics.set("actuation", diag.OK, "inactive")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the drive."""
        self._close_drive()
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop and release the motor."""
        self._halt("shutdown")
        self._close_drive()
        return SUCCESS

    def _halt(self, why: str) -> None:
        t = self._now()
        if self.generator.state_at(t) != ActuationState.IDLE:
            self.generator.stop(t, ramp_time_s=0.0)
        if self.drive is not None:
            try:
                self.drive.emergency_stop()
            except DeviceError as error:
                self.get_logger().error(f"could not stop the motor ({why}): {error}")

    def _close_drive(self) -> None:
        drive, self.drive = self.drive, None
        if drive is not None:
            try:
                drive.close()
            except DeviceError as error:
                self.get_logger().error(f"could not stop the motor: {error}")

    def destroy_node(self) -> None:
        """Stop the motor (if any) and destroy the node."""
        self._halt("shutdown")
        self._close_drive()
        super().destroy_node()

    # --- running ---------------------------------------------------------------------------

    def _now(self) -> float:
        # Commands must not precede the last one: a clock that jumps back (a looping /clock)
        # is held at the last time.
        t = self.get_clock().now().nanoseconds * 1e-9
        self._last_t = max(getattr(self, "_last_t", -math.inf), t)
        return self._last_t

    def _on_params(self, p: ActuatorParams) -> None:
        if self._timer is not None:
            self._timer.timer_period_ns = int(1e9 / p.publish_rate_hz)
        config = p.actuation_config()
        self.generator.set(
            config.amplitude_rad, config.angular_frequency_rad_s, config.ramp_time_s, self._now()
        )

    def _on_timer(self) -> None:
        t = self._now()
        sample = self.generator.sample(t)
        if self.drive is not None:
            sample = self._drive(sample)
        # Stamped with the time the angle was computed for (not a later clock read).
        self._joint_pub.publish(
            self._joint_packer.pack(t, sample.base_angle_rad, sample.base_rate_rad_s)
        )
        harmonics = sample.harmonic_amplitudes_rad
        self._actuation_pub.publish(self._actuation_packer.pack(
            t, sample.amplitude_rad, sample.effective_amplitude_rad,
            sample.angular_frequency_rad_s, sample.phase_rad, sample.base_angle_rad,
            sample.base_rate_rad_s, int(sample.state), sample.cycle, len(harmonics), *harmonics,
        ))
        self._shown = sample

    def _refresh_diagnostics(self) -> None:
        """The actuation task from the last published sample (at each /diagnostics publish)."""
        sample, self._shown = self._shown, None
        if sample is None:
            return
        self.diagnostics.set(
            "actuation",
            *self._actuation_status(ActuationState(sample.state).name.lower()),
            amplitude_rad=f"{sample.effective_amplitude_rad:.4f}",
            angular_frequency_rad_s=f"{sample.angular_frequency_rad_s:.4f}",
            cycle=sample.cycle,
        )

    def _on_heartbeat(self) -> None:
        if self.drive is None:
            return
        try:
            self.drive.heartbeat()
        except DeviceError as error:
            self.diagnostics.count("motor_errors")
            self.diagnostics.set("motor", diag.ERROR, f"motor controller: {error}")

    def _drive(self, sample: ActuationSample) -> ActuationSample:
        """Command the motor and publish the base angle its encoder reads back."""
        assert self.drive is not None
        try:
            self.drive.command(sample)
            reading = self.drive.read()
        except WatchdogTrippedError as error:
            # The host stalled past the watchdog: the motor stays stopped for a person's start.
            self.diagnostics.count("watchdog_trips")
            self._halt(str(error))
            self.watchdog_stopped = True
            self.diagnostics.set("motor", diag.ERROR, WATCHDOG_STOPPED)
            self.get_logger().error(f"{WATCHDOG_STOPPED} ({error})")
            return sample
        except DeviceError as error:
            self.diagnostics.count("motor_errors")
            self.diagnostics.set("motor", diag.ERROR, f"motor controller: {error}")
            return sample
        except ActuationLimitError as error:  # the drive refused the sample: stop at once
            self.diagnostics.count("motor_errors")
            self.diagnostics.set("motor", diag.ERROR, f"stopped: {error}")
            self._halt(f"refused sample: {error}")
            return sample
        self.diagnostics.set("motor", *((diag.ERROR, WATCHDOG_STOPPED) if self.watchdog_stopped
                                        else (diag.OK, "encoder read")),
                             t_device_s=f"{reading.t_device_s:.3f}")
        self._check_following(sample, reading.base_angle_rad)
        return dataclasses.replace(sample, base_angle_rad=reading.base_angle_rad)

    def _check_following(self, sample: ActuationSample, read_rad: float) -> None:
        """Report a motor that does not follow its command (task ``following``), with its length."""
        stall = self._following.update(sample.t_s, sample.base_angle_rad, read_rad,
                                       sample.state == ActuationState.RUNNING)
        if stall is None:
            return
        seen = (f"the encoder moved {stall.read_range_rad:.3f} rad while "
                f"{stall.commanded_range_rad:.3f} rad was commanded over "
                f"{self._following.config.window_s:g} s")
        if stall.ended:
            self.diagnostics.report("following", diag.WARN,
                                    f"the motor stalled for {stall.length_s:.1f} s, ended "
                                    f"{diag.utc_text(time.time())}",
                                    fine="the motor follows its command",
                                    stall_s=f"{stall.length_s:.2f}")
        else:
            self.diagnostics.set("following", diag.ERROR,
                                 f"the motor does not follow: stalled for {stall.length_s:.1f} "
                                 f"s ({seen})", stall_s=f"{stall.length_s:.2f}")

    def _on_emergency_stop(
        self, _request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        t = self._now()
        if self.generator.state_at(t) != ActuationState.IDLE:
            self.generator.stop(t, ramp_time_s=0.0)
        response.success, response.message = True, "stopped at once"
        if self.drive is not None:
            try:
                self.drive.emergency_stop()
            except DeviceError as error:
                response.success = False
                response.message = f"the motor did not confirm the stop: {error}"
        self.diagnostics.count("emergency_stops")
        self.get_logger().warning(f"emergency stop: {response.message}")
        return response

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.lifecycle_state != "active":
            response.success = False
            response.message = f"the actuator is {self.lifecycle_state}, not active"
            return response
        self._rearm_drive()
        self.generator.start(self._now())
        self.awaiting_start = self.watchdog_stopped = False
        response.success, response.message = True, "started"
        return response

    def _rearm_drive(self) -> None:
        """Show the drive the idle actuation before a start.

        A drive that ignores moving samples after an emergency stop until an idle one (the
        servo's) is armed again by the operator's start, even within one publish period.
        """
        t = self._now()
        if self.drive is not None and self.generator.state_at(t) == ActuationState.IDLE:
            self._drive(self.generator.sample(t))

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.generator.stop(self._now())
        response.success, response.message = True, "stopping (ramping down)"
        return response

    def _on_set_actuation(
        self, request: SetActuation.Request, response: SetActuation.Response
    ) -> SetActuation.Response:
        ramp = request.ramp_time if request.ramp_time > 0 else None
        try:
            config = self.generator.set(
                request.amplitude, request.angular_frequency, ramp, self._now()
            )
            if request.start and self.generator.state_at(self._now()) == ActuationState.IDLE:
                if self.lifecycle_state != "active":
                    raise RigError(f"the actuator is {self.lifecycle_state}, not active")
                self._rearm_drive()
                self.generator.start(self._now())
                self.awaiting_start = self.watchdog_stopped = False
        except (ValueError, RigError) as error:
            response.success, response.message = False, str(error)
            return response
        response.success = True
        response.message = (
            f"a0 = {config.amplitude_rad:.4f} rad, omega = {config.angular_frequency_rad_s:.4f}"
            f" rad/s, ramp {config.ramp_duration_s:.3f} s"
        )
        return response


#: The node class of this module (``robochlam run`` composes it).
NODE = ActuatorNode


def main(args: list[str] | None = None) -> int:
    """Run the actuator node alone."""
    return node_main(ActuatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
