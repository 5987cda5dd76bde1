"""Live-rig backend of ``robochlam sweep --rig``: drives a running robochlam graph over ROS.

The graph (``robochlam run`` on the virtual rig, or ``robochlam run --rig CONFIG`` on the real
one) must be up. This client implements :class:`robochlam_nodes.sweep.protocol.SweepBackend`
with the graph's own endpoints:

- actuator/stop (std_srvs/Trigger) and actuator/set_actuation (robochlam_msgs/SetActuation,
  ``start: true``) move the actuator; actuator/actuation tells when it is RUNNING and IDLE;
- strain_gauge/tare (robochlam_msgs/Tare) takes the start and end no-load readings; the end
  tare makes the strain-gauge node publish strain_gauge/corrected_trial, whose drift-corrected
  samples give the point's mean thrust;
- thrust/measured (provisional) feeds the running mean;
- every standard topic of the graph is recorded raw (no deserialization) to the sweep's bag.

Times are the graph's header stamps (ROS time). The corrected-trial message carries the
calibration gain, so the trial's voltages and the mean's uncertainty follow the strain-gauge
node's own formulas (``rig.strain_gauge``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from robochlam_msgs.srv import SetActuation, Tare
from robochlam_nodes.bags.writer import BagRecorder
from robochlam_nodes.rig.actuation import ActuationState
from robochlam_nodes.rig.strain_gauge import CorrectedTrial as CorrectedTrialRecord
from robochlam_nodes.rig.strain_gauge import NoLoadReading
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.convert import stamp_to_seconds
from robochlam_nodes.ros.dds import apply_dds_mode
from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE as NAMESPACE
from robochlam_nodes.sweep.errors import BackendError
from robochlam_nodes.sweep.protocol import SampleSink, trial_window_mean

#: Topics recorded from the graph: (relative name, type, type name in the bag, QoS).
RECORDED = tuple(
    (t.name, t.msg_type(), t.type_name, t.qos())
    for t in (
        topics.ACTUATION,
        topics.JOINT_STATES,
        topics.GAUGE_READING,
        topics.THRUST_MEASURED,
        topics.CORRECTED_TRIAL,
        topics.SHAPE_MEASURED,
    )
)
#: Longest wait for the graph to answer or to reach a state [s] beyond the expected time.
GRACE_S = 20.0


class LiveSweepBackend:
    """A SweepBackend over a running graph (module docstring).

    Args:
        recorder: Open bag recorder for the graph's topics, or None.
        dds: DDS mode of the robochlam command ("loopback" or "system").
        connect_timeout_s: Longest wait for the graph's services [s].
        namespace: The graph's namespace (``robochlam run --namespace``).
    """

    def __init__(self, recorder: BagRecorder | None = None, dds: str = "loopback",
                 connect_timeout_s: float = 30.0, namespace: str = NAMESPACE) -> None:
        apply_dds_mode(dds)
        self._context = Context()
        # The sweep's own SIGINT/SIGTERM handler (a StopFlag) ends the sweep between two steps,
        # keeping the finished points; rclpy must not install its handlers over it.
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._namespace = namespace
        self.node = Node("sweep_client", namespace=namespace, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._recorder = recorder
        self._state: tuple[float, int] | None = None  # (stamp, state) of the last actuation
        self._last: tuple[float, float, int] | None = None  # its (amplitude, omega, state)
        self._harmonics: tuple[float, ...] = ()  # of the last RUNNING actuation
        self._samples: list[tuple[float, float]] = []
        self._trials: list[Any] = []
        self._start_reading: tuple[NoLoadReading, int] | None = None
        self._trial: CorrectedTrialRecord | None = None
        for rel, msg_type, type_name, qos in RECORDED:
            topic = f"{namespace}/{rel}"
            if recorder is not None:
                recorder.add_topic(topic, type_name)
            self.node.create_subscription(msg_type, topic, self._handler(rel, msg_type, topic),
                                          qos, raw=True)
        self._stop = self.node.create_client(Trigger, topics.STOP.name)
        self._set = self.node.create_client(SetActuation, topics.SET_ACTUATION.name)
        self._tare = self.node.create_client(Tare, topics.TARE.name)
        deadline = time.monotonic() + connect_timeout_s
        for client, name in ((self._stop, topics.STOP.name), (self._set, topics.SET_ACTUATION.name),
                             (self._tare, topics.TARE.name)):
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    self.close()
                    raise BackendError(
                        f"no {self._namespace}/{name} service within {connect_timeout_s:g} s: "
                        "is the graph running ('robochlam run' or 'robochlam run --rig CONFIG')?"
                    )
                self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self._executor.shutdown()
        self.node.destroy_node()
        if self._context.ok():
            rclpy.shutdown(context=self._context)

    # -- callbacks ---------------------------------------------------------------------------

    def _handler(self, rel: str, msg_type: type, topic: str) -> Callable[[bytes], None]:
        def on_message(raw: bytes) -> None:
            if self._recorder is not None:
                self._recorder.write(topic, self.node.get_clock().now().nanoseconds, raw)
            if rel == topics.ACTUATION.name:
                msg = deserialize_message(raw, msg_type)
                self._state = (stamp_to_seconds(msg.header.stamp), int(msg.state))
                self._last = (float(msg.amplitude), float(msg.angular_frequency), int(msg.state))
                if msg.state == ActuationState.RUNNING:
                    self._harmonics = tuple(float(v) for v in msg.harmonic_amplitudes)
            elif rel == topics.THRUST_MEASURED.name:
                msg = deserialize_message(raw, msg_type)
                self._samples.append((stamp_to_seconds(msg.header.stamp), msg.wrench.force.x))
            elif rel == topics.CORRECTED_TRIAL.name:
                self._trials.append(deserialize_message(raw, msg_type))

        return on_message

    def _spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str,
                    on_samples: SampleSink | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise BackendError(f"{what} did not happen within {timeout_s:.0f} s")
            self._executor.spin_once(timeout_sec=0.02)
            self._flush(on_samples)
        self._flush(on_samples)

    def _flush(self, on_samples: SampleSink | None) -> None:
        if self._samples:
            t, f = (np.array(c, dtype=float) for c in zip(*self._samples, strict=True))
            self._samples.clear()
            if on_samples is not None:
                on_samples(t, f)

    def _call(self, client: Any, request: Any, timeout_s: float, what: str) -> Any:
        future = client.call_async(request)
        self._spin_until(future.done, timeout_s, what)
        response = future.result()
        if not response.success:
            raise BackendError(f"{what} failed: {response.message}")
        return response

    def _wait_state(self, states: tuple[int, ...], timeout_s: float, what: str,
                    after_s: float, on_samples: SampleSink | None = None) -> float:
        def reached() -> bool:
            return (self._state is not None and self._state[0] >= after_s
                    and self._state[1] in states)

        self._spin_until(reached, timeout_s, what, on_samples)
        assert self._state is not None
        return self._state[0]

    def drives_a_yoke(self, timeout_s: float = GRACE_S) -> bool:
        """Whether the graph's actuator turns the tail through a Scotch yoke (its parameters).

        ``exact_yoke``, or a motor port whose drive backend is a yoke (``rig.drive``): such a
        drive stops its lever at any angle (``sweep.plan.settled_for``).
        """
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient

        from robochlam_nodes.rig.drive import DRIVES, drives_a_yoke

        # Its service clients live as long as the node (Jazzy's client has no destroy).
        client = AsyncParameterClient(self.node, f"{self._namespace}/actuator")
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise BackendError(f"no parameter services of {self._namespace}/actuator within "
                               f"{timeout_s:g} s")
        future = client.get_parameters(["exact_yoke", "motor_port", "motor_backend"])
        self._spin_until(future.done, timeout_s, "the actuator's parameters")
        exact, port, backend = (parameter_value_to_python(v) for v in future.result().values)
        return bool(exact) or bool(port and backend in DRIVES and drives_a_yoke(backend))

    # -- SweepBackend ------------------------------------------------------------------------

    def now_s(self) -> float:
        """ROS time of the client [s]."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def idle(self, ramp_time_s: float = 1.0, rest_s: float = 0.0) -> None:
        """Bring the actuator to rest (it autostarts with the graph), then let the tail rest.

        The stop ramp is the actuator's configured one, so a running actuator first gets its
        current actuation again with the short ramp (``ramp_time_s``), then the stop. The tail
        then rests ``rest_s`` [s] (the sweep's rest): since when an idle actuator's tail has
        been still is not known, and the first tare must not read a relaxing tail's pull.
        """
        self._spin_until(lambda: self._last is not None, GRACE_S, topics.ACTUATION.name)
        assert self._last is not None
        amplitude, omega, state = self._last
        if state != int(ActuationState.IDLE):
            self._stop_now(amplitude, omega, ramp_time_s)
        t_rest = self.now_s() + max(rest_s, 0.0)
        self._spin_until(lambda: self.now_s() >= t_rest, rest_s + GRACE_S, "the rest")

    def _stop_now(self, amplitude: float, omega: float, ramp_time_s: float) -> None:
        self._call(self._set, SetActuation.Request(
            amplitude=amplitude, angular_frequency=omega, ramp_time=ramp_time_s, start=False),
            GRACE_S, topics.SET_ACTUATION.name)
        t0 = self.now_s()
        self._call(self._stop, Trigger.Request(), GRACE_S, topics.STOP.name)
        self._wait_state((int(ActuationState.IDLE),), 2 * ramp_time_s + GRACE_S,
                         "the actuator becoming idle", t0)

    def tare(self, duration_s: float, end_of_trial: bool) -> NoLoadReading:
        """Call strain_gauge/tare; the end tare also waits for the corrected trial."""
        before = len(self._trials)
        t_request = self.now_s()
        response = self._call(self._tare, Tare.Request(duration=duration_s,
                                                       end_of_trial=end_of_trial),
                              duration_s + GRACE_S, topics.TARE.name)
        # The node's window starts when the request arrives: its mid-time is about this.
        reading = NoLoadReading(t_request + 0.5 * duration_s, response.zero_voltage,
                                response.noise_voltage, int(response.samples))
        if not end_of_trial:
            self._start_reading = (reading, int(response.samples))
            return reading
        self._spin_until(lambda: len(self._trials) > before, GRACE_S,
                         "strain_gauge/corrected_trial after the end tare")
        self._trial = self._record(self._trials[-1], reading)
        return reading

    def _record(self, msg: Any, end: NoLoadReading) -> CorrectedTrialRecord:
        if self._start_reading is None:
            raise BackendError("the end tare has no start tare")
        start_in, _ = self._start_reading
        start = NoLoadReading(msg.start_time, msg.start_zero_voltage, start_in.noise_v,
                              start_in.samples)
        end = NoLoadReading(msg.end_time, msg.end_zero_voltage, end.noise_v, end.samples)
        t = np.asarray(msg.t, dtype=float)
        force = np.asarray(msg.force, dtype=float)
        sigma = np.asarray(msg.uncertainty, dtype=float)
        if t.size == 0:
            raise BackendError("the corrected trial holds no sample")
        gain = float(msg.gain_n_per_v)
        if not (math.isfinite(gain) and gain != 0.0):
            raise BackendError(f"the corrected trial carries no calibration gain ({gain})")
        zero = start.zero_v + (end.zero_v - start.zero_v) * (t - start.t_s) / (end.t_s - start.t_s)
        return CorrectedTrialRecord(
            trial=int(msg.trial), t_s=t, voltage_v=zero + force / gain, zero_v=zero,
            drift_v=zero - start.zero_v, force_n=force, uncertainty_n=sigma, start=start,
            end=end, gain_n_per_v=gain,
        )

    def start(self, amplitude_rad: float, angular_frequency_rad_s: float,
              ramp_time_s: float) -> float:
        """Set and start the actuation; returns the stamp of its first RUNNING sample."""
        t0 = self.now_s()
        self._call(self._set, SetActuation.Request(
            amplitude=amplitude_rad, angular_frequency=angular_frequency_rad_s,
            ramp_time=ramp_time_s, start=True), GRACE_S, topics.SET_ACTUATION.name)
        return self._wait_state((int(ActuationState.RUNNING),), ramp_time_s + GRACE_S,
                                "the actuator reaching RUNNING", t0)

    def run_until(self, t_s: float, on_samples: SampleSink | None = None,
                  record_shapes: bool = False) -> None:
        """Spin (recording, collecting thrust samples) until the clock reaches ``t_s``."""
        self._spin_until(lambda: self.now_s() >= t_s, max(t_s - self.now_s(), 0.0) + GRACE_S,
                         f"the clock reaching {t_s:.3f} s", on_samples)

    def harmonic_amplitudes(self) -> tuple[float, ...]:
        """The harmonic amplitudes of the last RUNNING actuation message [rad]."""
        return self._harmonics

    def stop(self, ramp_time_s: float) -> float:
        """Ramp the actuator down; returns the stamp at which it reports IDLE."""
        t0 = self.now_s()
        self._call(self._stop, Trigger.Request(), GRACE_S, topics.STOP.name)
        return self._wait_state((int(ActuationState.IDLE),), ramp_time_s + GRACE_S,
                                "the actuator becoming idle", t0)

    def trial_mean(self, t_from_s: float, t_to_s: float, cycles: int
                   ) -> tuple[float, float, int]:
        """Drift-corrected mean thrust over a window of the last corrected trial."""
        if self._trial is None:
            raise BackendError("no corrected trial has been received yet")
        return trial_window_mean(self._trial, t_from_s, t_to_s, cycles)
