"""Model node: predicts thrust and tail shape for the actuation the rig is running.

Subscribes to actuator/actuation (taken from its queue ``take_rate_hz`` times a second, so that
a second publisher's messages are told apart and dropped: robochlam_nodes.ros.guard). For each
steady actuation (amplitude, angular frequency, and the base angle's waveform: the message's
harmonic amplitudes, in sine phase, so a Scotch-yoke drive is predicted with its odd harmonics)
it computes one periodic-steady-state Prediction with ``robochlam_nodes.ehd.methods.predict``
(``method``, ``tolerance``), then publishes for every actuation message:

- thrust/predicted (WrenchStamped, swimmer_body, force.x [N]): the instantaneous thrust at the
  message's phase, stamped with the message's stamp. While the amplitude ramps, the force is
  scaled by (effective / target amplitude)^2, the quasi-steady small-slope scaling;
- model/prediction (ThrustPrediction) and tail/shape/predicted (TailShape) at
  ``prediction_rate_hz``.

With ``follow_estimate`` (off by default) the scene's A, xi_perp and xi_par are those of the last
model/estimate (the estimator node's live fit) instead of the nominal parameters.

The linear closed form is computed at once (microseconds); a slower method chosen by ``auto`` or
named in ``method`` runs in a worker thread, so the executor is never blocked, and replaces the
linear prediction when it is ready. A method that fails, runs past ``time_budget_s`` or returns
a result that is not credible (``ehd.methods``: error estimate above 50 %, force forms apart)
falls back to linear: the linear prediction is published and /diagnostics WARNs with the reason;
nothing non-finite is published. A scene the model cannot solve at all (a parameter or an
actuation outside the solvable range, e.g. calL < 0.1) keeps the last good prediction flowing
and says so with a WARN.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import Future
from dataclasses import dataclass, field

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import ModelEstimate as ModelEstimateMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_msgs.msg import ThrustPrediction as ThrustPredictionMsg
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.methods import DEFAULT_TIME_BUDGET_S, method_names, predict
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import (
    PAPER_XI_PAR_PA_S,
    Actuation,
    Drag,
    Filament,
    Scene,
)
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.records import TailShape
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import ACTUATION_READER, ActuationFields, thrust_wrench_packer
from robochlam_nodes.ros.convert import (
    prediction_to_msg,
    shape_to_msg,
)
from robochlam_nodes.ros.guard import (
    RejectedMessage,
    checked_finite,
    checked_stamp_fields,
    clock_seconds,
    guarded,
)
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import DRAG_RANGE_PA_S, ParameterBinding, TailParams, param
from robochlam_nodes.ros.qos import STATE, create_publisher
from robochlam_nodes.ros.queued import QueuedInputs, read_in_place
from robochlam_nodes.ros.worker import LatestWorker

#: Packs thrust/predicted (swimmer_body): ``pack(t_s, force_x, 0, 0, 0, 0, 0)``.
_THRUST = thrust_wrench_packer()

@dataclass(frozen=True, slots=True)
class ModelParams(TailParams):
    """The nominal scene and the method of the model node."""

    xi_par_pa_s: float = field(
        default=PAPER_XI_PAR_PA_S,
        metadata=param("tangential drag coefficient [Pa s]", *DRAG_RANGE_PA_S),
    )
    method: str = field(
        default="auto", metadata=param("model method: " + ", ".join(method_names()))
    )
    tolerance: float = field(
        default=0.01, metadata=param("relative error accepted by auto [1]", 1e-5, 0.5)
    )
    time_budget_s: float = field(
        default=DEFAULT_TIME_BUDGET_S,
        metadata=param("wall time a method may take before it falls back [s]", 0.1, 3600.0),
    )
    prediction_rate_hz: float = field(
        default=10.0, metadata=param("rate of model/prediction and shapes [Hz]", 0.1, 200.0)
    )
    take_rate_hz: float = field(
        default=50.0,
        metadata=param("how often the queued actuation messages are taken [Hz]", 1.0, 1000.0,
                       read_only=True),
    )
    follow_estimate: bool = field(
        default=False, metadata=param("use A and xi of model/estimate instead of the nominal")
    )

    def __post_init__(self) -> None:
        if self.method not in method_names():
            choices = ", ".join(method_names())
            raise ValueError(f"method must be one of {choices}, got {self.method!r}")
        self.scene(Actuation(0.435, 1.0))  # validates the filament and the drag

    def scene(self, actuation: Actuation) -> Scene:
        """The nominal scene under ``actuation``."""
        return Scene(
            Filament(self.length_m, self.stiffness_n_m2),
            Drag(self.xi_perp_pa_s, self.xi_par_pa_s),
            actuation,
        )


class ModelNode(Node):
    """Publishes predicted thrust, prediction records and predicted shapes."""

    def __init__(self, **kwargs) -> None:
        super().__init__("model", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, ModelParams, on_change=lambda _p: self._invalidate())
        self.diagnostics = diag.Diagnostics(self, hardware_id="model")
        self.diagnostics.set("prediction", diag.WARN, "waiting for actuator/actuation")
        self._thrust_pub = create_publisher(
            self, WrenchStamped, topics.THRUST_PREDICTED.name, STATE
        )
        self._prediction_pub = create_publisher(
            self, ThrustPredictionMsg, topics.PREDICTION.name, STATE
        )
        self._shape_pub = create_publisher(self, TailShapeMsg, topics.SHAPE_PREDICTED.name, STATE)
        # Actuation waits in its queue until a take: the take gives each message's info, which
        # tells a second publisher's messages apart (an executor's callback gets none in Jazzy).
        self._inputs = QueuedInputs(self)
        self._inputs.subscribe(
            ActuationMsg, topics.ACTUATION.name,
            guarded(self.diagnostics, topics.ACTUATION.name,
                    read_in_place(ACTUATION_READER, self._on_actuation), ActuationMsg),
            STATE,
        )
        self.create_timer(1.0 / self.params.value.take_rate_hz, self._inputs.take)
        # (A [N m^2], xi_perp, xi_par [Pa s]) of the last model/estimate (follow_estimate).
        self._estimate: tuple[float, float, float] | None = None
        self.create_subscription(
            ModelEstimateMsg,
            topics.ESTIMATE.name,
            guarded(self.diagnostics, topics.ESTIMATE.name, self._on_estimate, ModelEstimateMsg),
            STATE,
        )
        self._worker = LatestWorker("model")
        self._pending: Future | None = None
        self._pending_key: tuple[object, ...] | None = None
        self._key: tuple[object, ...] | None = None
        self.prediction: Prediction | None = None
        self._actuation: Actuation | None = None
        self._waveforms: dict[float, Actuation] = {}
        self._last_record_t = -math.inf

    def _invalidate(self) -> None:
        self._key = None

    def _on_estimate(self, msg: ModelEstimateMsg) -> None:
        values = (msg.stiffness, msg.xi_perp, msg.xi_par)
        if not all(math.isfinite(v) and v > 0.0 for v in values):
            raise RejectedMessage(f"estimate is not finite and > 0 ({values})",
                                  "estimate_not_positive")
        self._estimate = (msg.stiffness, msg.xi_perp, msg.xi_par)

    def _on_actuation(self, msg: ActuationFields) -> None:
        checked_finite(
            {
                "amplitude": msg.amplitude,
                "effective_amplitude": msg.effective_amplitude,
                "angular_frequency": msg.angular_frequency,
                "phase": msg.phase,
            }
        )
        t = checked_stamp_fields(msg.sec, msg.nanosec, clock_seconds(self))
        if msg.amplitude <= 0.0 or msg.angular_frequency <= 0.0 or msg.effective_amplitude <= 0.0:
            self._publish_thrust(t, 0.0)  # idle: the tail at rest pushes nothing
            return
        self._refresh(msg.amplitude, msg.angular_frequency, self._waveform(msg))
        self._adopt_finished()
        if self.prediction is None:
            return
        scale = (msg.effective_amplitude / msg.amplitude) ** 2
        force = scale * self.prediction.force_at(msg.phase)
        self._publish_thrust(t, force)
        if t - self._last_record_t >= 1.0 / self.params.value.prediction_rate_hz or (
            t < self._last_record_t
        ):
            self._last_record_t = t
            self._publish_records(t, msg.phase, force)

    def _waveform(self, msg: ActuationFields) -> Actuation:
        """The base angle the message reports (``Actuation.reported``), at its target amplitude.

        Taken once per target amplitude and again whenever the actuation is steady (effective
        == target amplitude), so a ramp does not re-solve the scene at every message.
        """
        cached = self._waveforms.get(msg.amplitude)
        if cached is not None and msg.effective_amplitude != msg.amplitude:
            return cached
        try:
            actuation = Actuation.reported(msg.amplitude, msg.angular_frequency,
                                           msg.harmonic_amplitudes, msg.effective_amplitude)
        except ValueError as error:
            raise RejectedMessage(f"harmonic amplitudes: {error}", "harmonics_invalid") from None
        if len(self._waveforms) > 64:
            self._waveforms.clear()
        self._waveforms[msg.amplitude] = actuation
        return actuation

    def _refresh(self, amplitude: float, omega: float, waveform: Actuation) -> None:
        p = self.params.value
        est = self._estimate if p.follow_estimate else None
        key = (amplitude, omega, waveform, p, est)
        if key == self._key:
            return
        self._key = key
        try:
            actuation = dataclasses.replace(waveform, angular_frequency_rad_s=omega)
            scene = p.scene(actuation)
            if est is not None:
                scene = Scene(Filament(p.length_m, est[0]),
                              Drag(est[1], est[2], allow_xi_par_ge_xi_perp=True), actuation)
            linear = predict(scene, method="linear", tolerance=p.tolerance)
        except (ModelError, ValueError) as error:
            self._unsolvable(error, amplitude, omega)
            return
        self._actuation = actuation
        self.prediction = linear
        self._report(linear)
        if p.method != "linear":
            self._pending = self._worker.submit(
                predict, scene, method=p.method, tolerance=p.tolerance,
                time_budget_s=p.time_budget_s,
            )
            self._pending_key = key

    def _unsolvable(self, error: Exception, amplitude: float, omega: float) -> None:
        """A scene the model cannot solve: the last good prediction keeps flowing, with a WARN."""
        p = self.params.value
        what = (f"cannot solve a0 = {amplitude:g} rad, omega = {omega:g} rad/s with L = "
                f"{p.length_m:g} m, A = {p.stiffness_n_m2:g} N m^2, xi_perp = "
                f"{p.xi_perp_pa_s:g} Pa s: {error}")
        self._pending = None
        if self.prediction is None or self._actuation is None:
            self.diagnostics.set("prediction", diag.ERROR, f"no prediction: {what}")
            self.get_logger().error(f"no prediction: {what}")
            return
        kept = self._actuation
        message = (f"{what}; keeping the last good prediction ({self.prediction.method}, a0 = "
                   f"{kept.amplitude_rad:g} rad, omega = {kept.angular_frequency_rad_s:g} rad/s)")
        self.diagnostics.set("prediction", diag.WARN, message)
        self.get_logger().warning(message)

    def _adopt_finished(self) -> None:
        pending = self._pending
        if pending is None or not pending.done():
            return
        self._pending = None
        if pending.cancelled() or self._pending_key != self._key:
            return
        try:
            result = pending.result()
        except (ModelError, ValueError) as error:
            self.diagnostics.set("prediction", diag.WARN, f"{self.params.value.method}: {error}")
            return
        self.prediction = result
        self._report(result)

    def _report(self, prediction: Prediction) -> None:
        level = diag.OK if prediction.converged else diag.WARN
        self.diagnostics.set(
            "prediction",
            level,
            f"{prediction.method}: <F> = {prediction.mean_force_n * 1e3:.4f} mN"
            + ("" if prediction.converged else f" (fallback: {prediction.message})"),
            method=prediction.method,
            dimensionless_length=f"{prediction.dimensionless_length:.3f}",
            compute_time_s=f"{prediction.compute_time_s:.2e}",
            error_estimate=f"{prediction.error_estimate:.2e}",
        )

    def _publish_thrust(self, t: float, force: float) -> None:
        if not math.isfinite(force):
            self.diagnostics.count("non_finite_prediction")
            return
        # Packed bytes (100 Hz): a fraction of building and serializing the message.
        self._thrust_pub.publish(_THRUST.pack(t, force, 0.0, 0.0, 0.0, 0.0, 0.0))

    def _publish_records(self, t: float, phase: float, force: float) -> None:
        assert self.prediction is not None and self._actuation is not None
        self._prediction_pub.publish(
            prediction_to_msg(self.prediction, t, self._actuation, phase, force)
        )
        s, x, y = self.prediction.shape_at(phase)
        shape = TailShape(
            t_s=t,
            s_m=s,
            x_m=x,
            y_m=y,
            source=self.prediction.method,
            length_m=self.params.value.length_m,
        )
        self._shape_pub.publish(shape_to_msg(shape))

    def destroy_node(self) -> None:
        """Stop the worker (a running computation is abandoned after 1 s) and destroy the node."""
        self._worker.shutdown(timeout_s=1.0)
        self._inputs.destroy()
        super().destroy_node()


#: The node class of this module (``robochlam run`` composes it).
NODE = ModelNode


def main(args: list[str] | None = None) -> int:
    """Run the model node alone."""
    return node_main(ModelNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
