"""Strain-gauge node: bridge voltage -> propulsive force, with tare and thermal-drift correction.

Reads a gauge source (``backend`` of ``rig.gauge_source.GAUGES``; ``serial``, the default, is
the ADC stream ``rig.adc_serial.AdcStreamReader``: a real microcontroller, or the virtual rig's
pseudo-terminal by default) and converts each sample with
the calibration F = gain (V - zero) (``rig.strain_gauge.StrainGaugeConverter``). Publishes every
sample on strain_gauge/reading (robochlam_msgs/StrainGauge) and thrust/measured (WrenchStamped,
swimmer_body, force.x [N]) with sensor-data QoS (``reliable: true`` for recording without loss),
and the same samples in batches on thrust/measured_batch (robochlam_msgs/ThrustBatch, reliable,
``batch_rate_hz``): the graph's own consumers take one message per batch instead of one per
sample.

The paper's drift correction: call strain_gauge/tare (no load) at the start of a trial and again
with ``end_of_trial: true`` at its end. Live values use the start zero and are flagged
provisional; at the end the zero is interpolated linearly in time between the two readings and
the corrected series is published once on strain_gauge/corrected_trial. Uncertainties come from
the no-load noise, as the paper's error bars.

Device time is mapped to ROS time by the smallest observed (receive - device) offset, so the
stamps carry the device's sample spacing without the serial latency jitter. A real device's
clock that freezes, runs slow or fast is ERROR on /diagnostics (task ``clock``, with how long
and how far the stamps are behind: robochlam_nodes.rig.device_clock). Link loss, garbage lines
and sequence gaps are reported on /diagnostics (lost samples with the time they span, task
``samples``, until diagnostics_hold_s after the last loss); the reader reconnects by itself.

A lifecycle node (``robochlam_nodes.ros.lifecycle``): configure loads the calibration,
activate starts the reader thread (which opens the port and keeps reconnecting, and publishes
each sample as soon as it has read it: no timer between the ADC and thrust/measured),
deactivate stops the reader, cleanup drops it.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.timer import Timer

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import CorrectedTrial as CorrectedTrialMsg
from robochlam_msgs.msg import StrainGauge, ThrustBatch
from robochlam_msgs.srv import Tare
from robochlam_nodes.nodes import NAMESPACE, virtual_device_dir
from robochlam_nodes.paths import config_file
from robochlam_nodes.rig.device_clock import ClockFault, DeviceClockCheck, DeviceTimeMap
from robochlam_nodes.rig.errors import GaugeCalibrationError, RigError
from robochlam_nodes.rig.gauge_records import VIRTUAL, LinkState
from robochlam_nodes.rig.gauge_source import (
    GaugeSettings,
    GaugeSource,
    check_gauge_backend,
    open_gauge,
)
from robochlam_nodes.rig.strain_gauge import (
    CorrectedTrial as CorrectedTrialRecord,
)
from robochlam_nodes.rig.strain_gauge import (
    GaugeReading,
    NoLoadAccumulator,
    NoLoadReading,
    StrainGaugeConverter,
    load_gauge_calibration,
)
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import (
    ACTUATION_READER,
    ActuationFields,
    pack_thrust_batch,
    strain_gauge_packer,
    thrust_wrench_packer,
)
from robochlam_nodes.ros.convert import seconds_to_stamp
from robochlam_nodes.ros.guard import guarded
from robochlam_nodes.ros.lifecycle import FAILURE, SUCCESS, ManagedNode
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import SENSOR, SENSOR_RELIABLE, STATE, create_publisher
from robochlam_nodes.ros.queued import read_in_place
from robochlam_nodes.ros.service_thread import BlockingService

#: Shortest and longest no-load window of a tare [s] (the request's and the parameter's).
TARE_MIN_S = 0.01
TARE_MAX_S = 600.0
#: Actuator states in which the tail moves (robochlam_msgs/Actuation): no no-load zero then.
_MOVING = {
    ActuationMsg.STATE_RAMPING: "ramping", ActuationMsg.STATE_RUNNING: "running",
    ActuationMsg.STATE_STOPPING: "stopping",
}
#: Longest wait [s] of a tare for an actuator last seen moving to be seen idle: a caller that
#: saw the actuator become idle may ask before this node has heard it (100 Hz state; a gauge
#: process busy with its 1 kHz stream on a loaded machine heard it over a second late, and a
#: sweep's end tare was refused as "the tail moves (actuator stopping)").
TARE_IDLE_WAIT_S = 2.0


@dataclass(frozen=True, slots=True)
class StrainGaugeParams:
    """Parameters of the strain-gauge node."""

    gauge: GaugeSettings = field(default_factory=GaugeSettings)
    reliable: bool = field(
        default=False, metadata=param("reliable QoS (for recording)", read_only=True)
    )
    tare_duration_s: float = field(
        default=1.0, metadata=param("default no-load window [s]", TARE_MIN_S, TARE_MAX_S)
    )
    drain_rate_hz: float = field(
        default=20.0,
        metadata=param("a polled source's samples are published this often [Hz] (a source "
                       "that notifies its samples has them published at once)", 1.0, 1000.0,
                       read_only=True),
    )
    batch_rate_hz: float = field(
        default=50.0,
        metadata=param("rate of thrust/measured_batch [Hz]: a batch holds the samples read "
                       "since the last one", 1.0, 1000.0, read_only=True),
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

    def __post_init__(self) -> None:
        check_gauge_backend(self.gauge.backend)

    def gauge_settings(self, namespace: str = NAMESPACE) -> GaugeSettings:
        """What the gauge backend opens (the virtual rig's ADC for virtual or an empty port).

        The virtual rig's ADC is the pty of the graph ``namespace``, read by the serial backend.
        """
        if self.gauge.backend == VIRTUAL:
            return replace(self.gauge, backend="serial", port=self.port_path(namespace))
        if not self.gauge.port:
            return replace(self.gauge, port=self.port_path(namespace))
        return self.gauge

    def port_path(self, namespace: str = NAMESPACE) -> str:
        """The port to open (the virtual rig's of the graph ``namespace`` by default)."""
        return self.gauge.port or str(virtual_device_dir(namespace) / "adc")

    def calibration_path(self) -> Path:
        """The calibration file to load."""
        return (
            Path(self.gauge.calibration_file)
            if self.gauge.calibration_file
            else config_file("gauge_calibration_virtual.yaml")
        )


#: Time [s] a tare waits beyond its window for the samples to arrive.
TARE_GRACE_S = 10.0
_READING = strain_gauge_packer()
_THRUST = thrust_wrench_packer()


def _publisher_if_read(publisher: Publisher) -> Callable[[bytes], None] | None:
    """``publisher.publish`` while a subscription is matched, else None."""
    return publisher.publish if publisher.get_subscription_count() > 0 else None


#: Rate [Hz] of the drain timer beside a source that notifies its samples (a backstop).
BACKSTOP_RATE_HZ = 2.0

#: How often the sample topics' subscriptions are counted again [s] (not at every read of the
#: port, 500 times a second): a reader matched in between gets the samples from the next count.
READERS_REFRESH_S = 0.1


def reading_to_msg(reading: GaugeReading, stamp_s: float) -> StrainGauge:
    """One converted sample as robochlam_msgs/StrainGauge."""
    msg = StrainGauge(
        voltage=reading.voltage_v,
        zero_voltage=reading.zero_voltage_v,
        drift=reading.drift_v,
        force=reading.force_n,
        uncertainty=reading.uncertainty_n,
        provisional=reading.provisional,
        trial=reading.trial,
    )
    msg.header.stamp = seconds_to_stamp(stamp_s)
    msg.header.frame_id = "swimmer_body"
    return msg


def trial_to_msg(trial: CorrectedTrialRecord) -> CorrectedTrialMsg:
    """A drift-corrected trial as robochlam_msgs/CorrectedTrial."""
    msg = CorrectedTrialMsg(
        trial=trial.trial,
        start_time=trial.start.t_s,
        start_zero_voltage=trial.start.zero_v,
        end_time=trial.end.t_s,
        end_zero_voltage=trial.end.zero_v,
        noise_voltage=0.5 * (trial.start.noise_v + trial.end.noise_v),
        gain_n_per_v=trial.gain_n_per_v,
        t=trial.t_s.tolist(),
        force=trial.force_n.tolist(),
        uncertainty=trial.uncertainty_n.tolist(),
    )
    msg.header.stamp = seconds_to_stamp(trial.end.t_s)
    msg.header.frame_id = "swimmer_body"
    return msg


class StrainGaugeNode(ManagedNode):
    """Publishes the measured thrust of the strain gauge."""

    def __init__(self, **kwargs) -> None:
        super().__init__("strain_gauge", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, StrainGaugeParams)
        p = self.params.value
        self.diagnostics = diag.Diagnostics(self, hardware_id=p.port_path(self.get_namespace()))
        # The calibration is checked at once: a bad file fails the node with its reason.
        self.converter = StrainGaugeConverter(load_gauge_calibration(p.calibration_path()))
        qos: QoSProfile = SENSOR_RELIABLE if p.reliable else SENSOR
        self._reading_pub = create_publisher(self, StrainGauge, topics.GAUGE_READING.name, qos)
        self._thrust_pub = create_publisher(self, WrenchStamped, topics.THRUST_MEASURED.name, qos)
        self._batch_pub = create_publisher(
            self, ThrustBatch, topics.THRUST_BATCH.name, topics.THRUST_BATCH.qos()
        )
        # Samples of the next batch: stamps [s], forces [N]; when the first was read [s].
        self._batch_t: list[float] = []
        self._batch_force: list[float] = []
        self._batch_started = 0.0
        self._batch_flags = (True, 0)  # the newest sample's (provisional, trial)
        self._batch_period = 1.0 / p.batch_rate_hz
        self._trial_pub = create_publisher(
            self, CorrectedTrialMsg, topics.CORRECTED_TRIAL.name, STATE
        )
        # The tare waits for the samples the reader's thread delivers: its service runs on a thread
        # of its own, so this node spins on the cheapest executor (no coroutine callbacks).
        self._tare_server = BlockingService(self, Tare, topics.TARE.name, self._on_tare)
        self._tare_lock = threading.Lock()  # requests are served concurrently
        # The actuator's last state: a no-load tare while the tail moves would zero the load.
        self._actuator_state: int | None = None
        self._actuator_idle = threading.Event()
        self.create_subscription(
            ActuationMsg, topics.ACTUATION.name,
            guarded(self.diagnostics, topics.ACTUATION.name,
                    read_in_place(ACTUATION_READER, self._on_actuation), ActuationMsg),
            topics.ACTUATION.qos(), raw=True)
        self._time_map = DeviceTimeMap()  # device time -> ROS time of the samples
        self._publish_lock = threading.Lock()
        #: (reading, thrust publish or None, batch read?) and when they were counted [s].
        self._readers: tuple[Callable[[bytes], None] | None, Callable[[bytes], None] | None,
                             bool] = (None, None, False)
        self._readers_counted_at = -math.inf
        self._non_finite = 0  # non-finite samples not yet counted on /diagnostics
        # The device clock against the host's (frozen, slow, fast), judged on the reader's
        # thread per batch and reported by the status timer (the executor's thread).
        self._clock_check = DeviceClockCheck()
        self._clock_fault: ClockFault | None = None
        self._clock_ended: ClockFault | None = None
        self._period_s = 0.0  # the device's sample period, from consecutive device times [s]
        self._missing = 0  # missing_samples already reported
        self._tare: tuple[NoLoadAccumulator, bool, Callable[[NoLoadReading | str], None]] | None
        self._tare = None
        self.samples = 0  # samples converted (and published to the topics that have readers)
        self.last_trial: CorrectedTrialRecord | None = None
        self.reader: GaugeSource | None = None
        self._timers: list[Timer] = []
        if p.activate_at_start:
            self.bring_up(p.retry_s)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the gauge calibration again (it may have changed since the last cleanup)."""
        p = self.params.value
        try:
            calibration = load_gauge_calibration(p.calibration_path())
        except GaugeCalibrationError as error:
            self.diagnostics.set("adc", diag.ERROR, str(error))
            return FAILURE
        if not self.converter.in_trial:
            self.converter = StrainGaugeConverter(calibration)
        try:
            self.reader = open_gauge(p.gauge_settings(self.get_namespace()))
        except (RigError, ValueError) as error:
            self.diagnostics.set("adc", diag.ERROR, str(error))
            return FAILURE
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the reader (it opens the port, and reopens it after an unplug) and publishing."""
        assert self.reader is not None
        # Samples are published by the reader's thread as they arrive: no timer tick between
        # a sample and its message.
        notifies = bool(self.reader.set_listener(self._publish_ready))
        self._clock_check.reset()
        self.reader.start()
        p = self.params.value
        # A notifying source's samples need no timer: it only flushes a batch left waiting by
        # a source that went quiet (each timer wake costs the executor about 0.2 ms).
        drain_hz = min(p.drain_rate_hz, BACKSTOP_RATE_HZ) if notifies else p.drain_rate_hz
        self._timers = [
            self.create_timer(1.0 / drain_hz, self._publish_ready),
            self.create_timer(1.0, self._on_status_timer),
        ]
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the reader thread (bounded) and publishing."""
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        if self.reader is not None:
            self.reader.set_listener(None)
            self.reader.stop()
            # a stopped reader does not start again: a fresh one for the next activate
            p = self.params.value
            self.reader = open_gauge(p.gauge_settings(self.get_namespace()))
        self.diagnostics.set("adc", diag.OK, "inactive")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop the reader."""
        self.reader = None
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the reader."""
        if self.reader is not None:
            self.reader.stop()
        return SUCCESS

    def _publish_ready(self) -> None:
        """Convert and publish the samples that arrived (on the reader's thread).

        Device time is mapped to ROS time by the smallest (receive - device) offset seen so
        far (``rig.device_clock.DeviceTimeMap``), the receive time being the clock read before
        the drain; a batch's offset comes from its newest sample (the smallest of the batch), so
        every sample of the batch keeps its device spacing, and no stamp goes back. A device
        clock that goes back (a restarted device) starts the offset afresh.
        """
        reader = self.reader
        if reader is None:
            return
        with self._publish_lock:
            now = self.get_clock().now().nanoseconds * 1e-9
            # A topic nobody reads is neither packed nor published (strain_gauge/reading has no
            # reader in the default graph); a reader matched now gets the samples within
            # READERS_REFRESH_S.
            mono = time.monotonic()
            if not mono - self._readers_counted_at < READERS_REFRESH_S:
                self._readers = (_publisher_if_read(self._reading_pub),
                                 _publisher_if_read(self._thrust_pub),
                                 self._batch_pub.get_subscription_count() > 0)
                self._readers_counted_at = mono
            publish_reading, publish_thrust, batch = self._readers
            samples = reader.drain()
            batch_t, batch_force = self._batch_t, self._batch_force
            if batch and not batch_t:
                self._batch_started = now
            if samples:
                self._time_map.batch(now, samples[-1].t_s)
            device_t = math.nan
            for sample in samples:
                if sample.t_s > device_t:
                    self._period_s = sample.t_s - device_t  # within a batch: the period
                device_t = sample.t_s
                t = self._time_map.stamp(device_t)
                voltage = sample.voltage_v
                if not math.isfinite(voltage):
                    self._non_finite += 1  # reported by the status timer (the executor's thread)
                    continue
                if self._tare is not None:
                    self._feed_tare(t, voltage)
                r = self.converter.process(t, voltage)
                # Packed bytes: a third of the CPU of building and serializing the two messages.
                if publish_reading is not None:
                    publish_reading(_READING.pack(
                        t, r.voltage_v, r.zero_voltage_v, r.drift_v, r.force_n, r.uncertainty_n,
                        r.provisional, r.trial))
                if publish_thrust is not None:
                    publish_thrust(_THRUST.pack(t, r.force_n, 0.0, 0.0, 0.0, 0.0, 0.0))
                if batch:
                    batch_t.append(t)
                    batch_force.append(r.force_n)
                    self._batch_flags = (r.provisional, r.trial)
                self.samples += 1
            # The virtual rig's simulated ADC may run behind real time by design (a loaded
            # machine; the monitor shows how far): only a real device's clock is judged.
            if math.isfinite(device_t) and self.params.value.gauge.port:
                fault = self._clock_check.update(now, device_t)
                if fault is not None and fault.ended:
                    self._clock_fault, self._clock_ended = None, fault
                elif fault is not None:
                    self._clock_fault = fault
            if batch_t and now - self._batch_started >= self._batch_period:
                self._publish_batch()

    def _publish_batch(self) -> None:
        """Publish the samples collected since the last batch (with the publish lock held)."""
        self._batch_pub.publish(pack_thrust_batch(
            np.array(self._batch_t), np.array(self._batch_force), *self._batch_flags))
        self._batch_t.clear()
        self._batch_force.clear()

    def _feed_tare(self, t: float, voltage: float) -> None:
        assert self._tare is not None
        window, end_of_trial, done = self._tare
        if not window.add(t, voltage):
            return
        self._tare = None
        try:
            reading = window.result()
            if end_of_trial:
                trial = self.converter.end_trial(reading)
                self.last_trial = trial
                self._trial_pub.publish(trial_to_msg(trial))
            else:
                if self.converter.in_trial:
                    raise RigError(
                        f"trial {self.converter.trial} is open: end it (end_of_trial) first"
                    )
                self.converter.begin_trial(reading)
        except (RigError, ValueError) as error:
            done(str(error))
            return
        done(reading)

    def _on_actuation(self, msg: ActuationFields) -> None:
        self._actuator_state = int(msg.state)
        if self._actuator_state in _MOVING:
            self._actuator_idle.clear()
        else:
            self._actuator_idle.set()

    def tare_refusal(self, duration: float, end_of_trial: bool) -> str | None:
        """Why a tare of ``duration`` [s] cannot be taken now (None: it can).

        A tare the node cannot honour is refused at once: a window that is not finite or out
        of [TARE_MIN_S, TARE_MAX_S] (0 means ``tare_duration_s``), a gauge not streaming, a
        tare already running, a tail that moves (the actuator's last state on
        actuator/actuation is ramping, running or stopping), an end-of-trial tare with no
        trial open or a start-of-trial tare with one open.
        """
        if not math.isfinite(duration):
            return f"duration {duration} s is not a number of seconds"
        if duration != 0.0 and not TARE_MIN_S <= duration <= TARE_MAX_S:
            return (f"duration {duration:g} s is outside {TARE_MIN_S:g}..{TARE_MAX_S:g} s "
                    "(0: the node's tare_duration_s)")
        if self._tare is not None:
            return "a tare is already in progress: wait for its reply"
        if self.lifecycle_state != "active" or self.reader is None:
            return f"the gauge is {self.lifecycle_state}, not streaming: no samples to tare"
        moving = _MOVING.get(self._actuator_state)  # type: ignore[arg-type]
        if moving is not None:
            return (f"the tail moves (actuator {moving}): a no-load tare needs the actuator "
                    "idle (actuator/stop, then wait for the ramp down)")
        if end_of_trial and not self.converter.in_trial:
            return "no trial is open: take the start-of-trial tare (end_of_trial false) first"
        if not end_of_trial and self.converter.in_trial:
            return f"trial {self.converter.trial} is open: end it (end_of_trial true) first"
        return None

    def _on_tare(self, request: Tare.Request, response: Tare.Response) -> Tare.Response:
        """Collect the no-load window from the drained samples (on a service thread)."""
        finished = threading.Event()
        outcome: list[NoLoadReading | str] = []

        def done(result: NoLoadReading | str) -> None:
            outcome.append(result)
            finished.set()

        requested = float(request.duration)
        if self._actuator_state in _MOVING:
            self._tare_server.wait(self._actuator_idle, TARE_IDLE_WAIT_S)
        with self._tare_lock:
            refusal = self.tare_refusal(requested, request.end_of_trial)
            if refusal is not None:
                response.success, response.message = False, f"tare refused: {refusal}"
                return response
            duration = requested if requested > 0 else self.params.value.tare_duration_s
            now = self.get_clock().now().nanoseconds * 1e-9
            self._tare = (NoLoadAccumulator(now, duration), request.end_of_trial, done)
        # Samples come at the device's rate: a window that does not fill in its duration plus
        # a grace is a stalled gauge, not a slow one.
        if not self._tare_server.wait(finished, duration + TARE_GRACE_S):
            self._tare = None
            response.success = False
            response.message = f"no-load window of {duration:g} s not filled: no gauge samples"
            return response
        result = outcome[0]
        if isinstance(result, str):
            response.success, response.message = False, result
            return response
        response.success = True
        response.zero_voltage = result.zero_v
        response.noise_voltage = result.noise_v
        response.samples = result.samples
        kind = "end of trial" if request.end_of_trial else "start of trial"
        response.message = f"{kind} {self.converter.trial}: zero {result.zero_v:.6f} V"
        return response

    def _on_status_timer(self) -> None:
        if self.reader is None:
            return
        status = self.reader.status()
        if self._non_finite:
            count, self._non_finite = self._non_finite, 0
            self.diagnostics.count("non_finite_samples", count)
        level = {0: diag.OK, 1: diag.WARN}.get(status.level, diag.ERROR)
        stats = status.stats
        self.diagnostics.set(
            "adc",
            level,
            status.message,
            link=status.state.value,
            reconnects=status.reconnects,
            published=self.samples,
            in_trial=self.converter.in_trial,
            trial=self.converter.trial,
            **dataclasses.asdict(stats),
        )
        if status.state == LinkState.STOPPED:
            self.diagnostics.set("adc", diag.ERROR, "reader stopped")
        self._report_gaps(stats.missing_samples)
        # Published from here too: while active, the status timer is the one this node is
        # sure to keep (its diagnostics timer was seen dropped from the node after bring-up).
        self.diagnostics.publish()

    def _report_gaps(self, missing: int) -> None:
        """Samples lost since the last status (with the time they span) and device clock faults."""
        lost, self._missing = missing - self._missing, missing
        if lost > 0:
            span = f" ({lost * self._period_s:.2f} s of data)" if self._period_s > 0 else ""
            self.diagnostics.report("samples", diag.WARN,
                                    f"{lost} samples lost{span}, {missing} in all",
                                    fine="no sample lost", missing_samples=missing)
        fault, self._clock_fault = self._clock_fault, None
        ended, self._clock_ended = self._clock_ended, None
        if fault is not None:
            self.diagnostics.set("clock", diag.ERROR,
                                 f"{fault.describe()}, for {fault.length_s:.1f} s",
                                 fault_s=f"{fault.length_s:.2f}")
        elif ended is not None:
            self.diagnostics.report("clock", diag.WARN,
                                    f"device clock fault for {ended.length_s:.1f} s, ended "
                                    f"{diag.utc_text(time.time())}",
                                    fine="the device clock keeps the host's time",
                                    fault_s=f"{ended.length_s:.2f}")

    def destroy_node(self) -> None:
        """Stop the tare service's and the reader's threads (bounded), then destroy the node."""
        self._tare_server.close()
        if self.reader is not None:
            self.reader.stop()
        super().destroy_node()


#: The node class of this module (``robochlam run`` composes it).
NODE = StrainGaugeNode


def main(args: list[str] | None = None) -> int:
    """Run the strain-gauge node alone."""
    return node_main(StrainGaugeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
