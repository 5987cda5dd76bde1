"""Comparator node: measured against predicted thrust and tail shape, live.

Wraps :class:`robochlam_nodes.compare.Comparator` (bounded approximate-time pairing by header
stamp, period means over settled whole actuation cycles, the paper's Fig. 5 shape difference).
Subscribes to the measured thrust in batches (thrust/measured_batch; thrust/measured where no
batch comes: ``ros.thrust_input.MeasuredThrust``), thrust/predicted, model/prediction,
actuator/actuation, tail/shape/measured and tail/shape/predicted; publishes comparator/residuals
(robochlam_msgs/Residuals) at ``publish_rate_hz``, stamped with the newest measured sample's
stamp, and /diagnostics with OK/WARN/ERROR against the thresholds.

The inputs do not wake the node per message: they wait in their queues
(:class:`robochlam_nodes.ros.queued.QueuedInputs`) until the publication of residuals takes
them in arrival order (and a ``take_rate_hz`` timer between two, only while
``publish_rate_hz`` is below it: each timer wake costs the executor about 0.2 ms); thrust
messages and batches are read in place (:mod:`robochlam_nodes.ros.cdr`). The core's results
depend on the stamps only, not on how the streams interleave
(tests/unit/compare/test_compare_arrival_order.py).

Time going backwards on a stream (a looping bag) resets every window in the core; the node
counts the resets. Malformed messages (non-finite values, a wrong frame, shapes whose arrays do
not match) are counted per topic and ignored.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.timer import Timer

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import Residuals as ResidualsMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_msgs.msg import ThrustPrediction as ThrustPredictionMsg
from robochlam_nodes.compare.comparator import Comparator, ComparatorConfig, StatusLevel
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import ACTUATION_READER, ActuationFields
from robochlam_nodes.ros.convert import (
    SWIMMER_BODY,
    msg_to_shape,
    residuals_to_msg,
)
from robochlam_nodes.ros.guard import (
    MAX_FORCE_N,
    checked_finite,
    checked_force,
    checked_serialized_thrust,
    checked_stamp,
    checked_stamp_fields,
    clock_seconds,
    guarded,
)
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import STATE, create_publisher
from robochlam_nodes.ros.queued import QueuedInputs, decoded, read_in_place
from robochlam_nodes.ros.thrust_input import MeasuredThrust

_LEVELS = {StatusLevel.OK: diag.OK, StatusLevel.WARN: diag.WARN, StatusLevel.ERROR: diag.ERROR}
# Config fields that only change how the status is judged: changing them keeps the windows.
_THRESHOLDS = (
    "warn_relative_residual",
    "error_relative_residual",
    "warn_shape_difference",
    "error_shape_difference",
    "force_uncertainty_n",
)


@dataclass(frozen=True, slots=True)
class ComparatorParams:
    """Parameters of the comparator node (the core's ComparatorConfig and two of the node)."""

    tolerance_s: float = field(
        default=0.02, metadata=param("largest stamp difference of a pair [s]", 0.0, 10.0)
    )
    buffer_size: int = field(
        default=32768, metadata=param("samples kept per force stream", 16, 10_000_000)
    )
    settle_periods: float = field(
        default=2.0, metadata=param("periods excluded as transients after a start", 0.0, 1000.0)
    )
    max_cycles: int = field(
        default=200, metadata=param("cycle means kept for the period means", 1, 1_000_000)
    )
    max_shapes: int = field(
        default=1000, metadata=param("shape differences kept for the average", 1, 1_000_000)
    )
    warn_relative_residual: float = field(
        default=0.25, metadata=param("|relative mean residual| for WARN [1]", 1e-9, 1e9)
    )
    error_relative_residual: float = field(
        default=0.6, metadata=param("|relative mean residual| for ERROR [1]", 1e-9, 1e9)
    )
    warn_shape_difference: float = field(
        default=0.005, metadata=param("mean shape difference for WARN [1]", 1e-12, 1e9)
    )
    error_shape_difference: float = field(
        default=0.02, metadata=param("mean shape difference for ERROR [1]", 1e-12, 1e9)
    )
    force_uncertainty_n: float = field(
        default=0.0, metadata=param("systematic uncertainty of the measured mean [N]", 0.0, 1e6)
    )
    gap_s: float = field(
        default=0.1,
        metadata=param("a silence of thrust/measured this long is a gap: its cycle and the "
                       "next settle_periods are not averaged [s]", 1e-4, 1e6),
    )
    publish_rate_hz: float = field(
        default=10.0, metadata=param("rate of comparator/residuals [Hz]", 0.1, 1000.0)
    )
    take_rate_hz: float = field(
        default=10.0,
        metadata=param("how often the queued inputs are taken at least [Hz] (at each "
                       "publication, and by a timer of its own while publish_rate_hz is "
                       "below it)", 1.0, 1000.0, read_only=True),
    )
    max_force_n: float = field(
        default=MAX_FORCE_N,
        metadata=param(
            "physical bound of a thrust; beyond it a message is rejected [N]", 1e-6, 1e6
        ),
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.publish_rate_hz) and self.publish_rate_hz > 0.0):
            raise ValueError(f"publish_rate_hz must be > 0 Hz, got {self.publish_rate_hz}")
        self.config()

    def config(self) -> ComparatorConfig:
        """The core configuration (validated there)."""
        names = [f.name for f in dataclasses.fields(ComparatorConfig)]
        return ComparatorConfig(**{name: getattr(self, name) for name in names})


class ComparatorNode(Node):
    """Publishes residuals of measured against predicted thrust and shape."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("comparator", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, ComparatorParams, on_change=self._on_params)
        self.comparator = Comparator(self.params.value.config())
        self.diagnostics = diag.Diagnostics(self, hardware_id="comparator")
        self.diagnostics.set("residuals", diag.WARN, "no measured thrust received")
        self._residuals_pub = create_publisher(self, ResidualsMsg, topics.RESIDUALS.name, STATE)
        # The inputs wait in their queues and are taken in arrival order by a timer and before
        # every publication: no executor wake per 1 kHz sample.
        self._inputs = QueuedInputs(self)
        d = self.diagnostics

        def queued(msg_type: type, topic: str, handler: Callable[[Any], None],
                   qos: QoSProfile) -> None:
            self._inputs.subscribe(msg_type, topic, guarded(d, topic, handler, msg_type), qos)

        queued(WrenchStamped, topics.THRUST_PREDICTED.name,
               self._on_thrust_predicted, STATE)
        queued(ThrustPredictionMsg, topics.PREDICTION.name,
               decoded(ThrustPredictionMsg, self._on_model_prediction), STATE)
        queued(ActuationMsg, topics.ACTUATION.name,
               read_in_place(ACTUATION_READER, self._on_actuation), STATE)
        queued(TailShapeMsg, topics.SHAPE_MEASURED.name,
               decoded(TailShapeMsg, self._on_tail_shape_measured), STATE)
        queued(TailShapeMsg, topics.SHAPE_PREDICTED.name,
               decoded(TailShapeMsg, self._on_tail_shape_predicted), STATE)
        self._last_measured_t: float | None = None
        self.measured = MeasuredThrust(self, self._inputs, d, self._on_thrust_measured,
                                       lambda: self.params.value.max_force_n)
        #: Messages received per input (malformed ones included).
        self.received: Counter[str] = Counter()
        self._prediction: ThrustPredictionMsg | None = None
        self.published = 0
        self._timer = self.create_timer(1.0 / self.params.value.publish_rate_hz, self._on_timer)
        self._take_timer: Timer | None = None
        self._sync_take_timer(self.params.value)

    def _on_params(self, params: ComparatorParams) -> None:
        old = self.comparator.config
        new = params.config()
        structural = [
            f.name
            for f in dataclasses.fields(ComparatorConfig)
            if f.name not in _THRESHOLDS and getattr(old, f.name) != getattr(new, f.name)
        ]
        if structural:
            self.comparator = Comparator(new)  # windows sized or timed differently: start over
            self._last_measured_t = None
        else:
            self.comparator.config = new
        self._timer.timer_period_ns = int(1e9 / params.publish_rate_hz)
        self._sync_take_timer(params)

    def _sync_take_timer(self, params: ComparatorParams) -> None:
        """A take timer of its own only while the publications come less often than takes."""
        needed = params.publish_rate_hz < params.take_rate_hz
        if needed and self._take_timer is None:
            self._take_timer = self.create_timer(1.0 / params.take_rate_hz, self._inputs.take)
        elif not needed and self._take_timer is not None:
            self.destroy_timer(self._take_timer)
            self._take_timer = None

    def _thrust(self, raw: bytes) -> tuple[float, float]:
        """(t [s], force [N]) of a serialized thrust message, if physical and in swimmer_body."""
        return checked_serialized_thrust(raw, clock_seconds(self), self.params.value.max_force_n,
                                         (SWIMMER_BODY, ""))

    # -- inputs ------------------------------------------------------------------------------

    def _on_thrust_measured(self, t_s: np.ndarray, force_n: np.ndarray,
                            _provisional: bool | None) -> None:
        self.received["thrust_measured"] += t_s.size
        self.comparator.on_measured_batch(t_s, force_n)
        self._last_measured_t = float(t_s[-1])

    def _on_thrust_predicted(self, raw: bytes) -> None:
        self.received["thrust_predicted"] += 1
        t, force = self._thrust(raw)
        self.comparator.on_predicted(t, force)

    def _on_model_prediction(self, msg: ThrustPredictionMsg) -> None:
        self.received["model_prediction"] += 1
        checked_finite(
            {
                "mean_force": msg.mean_force,
                "dimensionless_length": msg.dimensionless_length,
                "dimensionless_force": msg.dimensionless_force,
            }
        )
        checked_force(msg.mean_force, self.params.value.max_force_n, "mean force")
        self._prediction = msg

    def _on_actuation(self, msg: ActuationFields) -> None:
        self.received["actuation"] += 1
        checked_finite(
            {
                "phase": msg.phase,
                "angular_frequency": msg.angular_frequency,
                "amplitude": msg.amplitude,
            }
        )
        self.comparator.on_actuation(
            checked_stamp_fields(msg.sec, msg.nanosec, clock_seconds(self)),
            msg.phase,
            msg.angular_frequency,
            msg.amplitude,
            running=msg.state == ActuationMsg.STATE_RUNNING,
        )

    def _on_tail_shape_measured(self, msg: TailShapeMsg) -> None:
        self.received["tail_shape_measured"] += 1
        checked_stamp(msg.header.stamp, clock_seconds(self))
        shape = msg_to_shape(msg)
        self.comparator.on_shape_measured(shape)

    def _on_tail_shape_predicted(self, msg: TailShapeMsg) -> None:
        self.received["tail_shape_predicted"] += 1
        checked_stamp(msg.header.stamp, clock_seconds(self))
        shape = msg_to_shape(msg)
        self.comparator.on_shape_predicted(shape)

    # -- output ------------------------------------------------------------------------------

    def _on_timer(self) -> None:
        self._inputs.take()
        level, reason = self.comparator.status()
        stats = self.comparator.stats
        values: dict[str, object] = {
            "resets": stats.resets,
            "dropped_cycles": stats.dropped_cycles,
            "force_pairs_unmatched": stats.force_pairs_unmatched,
            "force_overflow": stats.force_overflow,
            "shape_pairs_unmatched": stats.shape_pairs_unmatched,
            "shapes_rejected": stats.shapes_rejected,
        }
        if self._prediction is not None:
            values["method"] = self._prediction.method
            values["dimensionless_length"] = f"{self._prediction.dimensionless_length:.3f}"
            if not self._prediction.converged:
                level = max(level, StatusLevel.WARN)
                reason += f"; prediction not converged: {self._prediction.message}"
        self.diagnostics.set("residuals", _LEVELS[level], reason, **values)
        t = self._last_measured_t
        if t is None or t < 0.0:
            return
        record = self.comparator.residuals(t)
        try:
            msg = residuals_to_msg(record)
        except ValueError as error:
            self.diagnostics.count("non_finite_residuals")
            self.diagnostics.set("output", diag.WARN, f"residuals not published: {error}")
            return
        self._residuals_pub.publish(msg)
        self.published += 1

    def destroy_node(self) -> None:
        """Destroy the node of the queued inputs with this one."""
        self._inputs.destroy()
        super().destroy_node()


#: The node class of this module (``robochlam run`` composes it).
NODE = ComparatorNode


def main(args: list[str] | None = None) -> int:
    """Run the comparator node alone."""
    return node_main(ComparatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
