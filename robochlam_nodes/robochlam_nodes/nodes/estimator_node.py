"""Estimator node (analysis role): live fit of the tail's stiffness and the fluid's drag.

Wraps :class:`robochlam_nodes.fit.live.LiveEstimator`: subscribes to actuator/actuation, the
measured thrust in batches (thrust/measured_batch; thrust/measured where no batch comes:
``ros.thrust_input.MeasuredThrust``) and tail/shape/measured; every ``refit_period_s`` it refits
the last ``window_s`` seconds (stamp time) in a worker thread, so the executor never blocks, and
publishes model/estimate (robochlam_msgs/ModelEstimate: A and xi_perp with 1-sigma
uncertainties, the window). /diagnostics: OK while the estimate stays within ``band`` (relative)
of the nominal scene, WARN when it leaves the band (e.g. the oil warming up: lower viscosity,
lower xi_perp), OK with "waiting" while the window cannot determine the parameters yet, ERROR
when the model fails. The model node follows the estimate when its ``follow_estimate`` parameter
is set.

Malformed messages (non-finite values, wrong frames, mismatched shape arrays) are counted on
/diagnostics and ignored; nothing non-finite is published.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rclpy.node import Node

from robochlam_msgs.msg import Actuation as ActuationMsg
from robochlam_msgs.msg import ModelEstimate as ModelEstimateMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.ehd.methods import method_names
from robochlam_nodes.ehd.scene import (
    PAPER_XI_PAR_PA_S,
    Drag,
    Filament,
)
from robochlam_nodes.fit.errors import FitError, UnderdeterminedError
from robochlam_nodes.fit.live import LiveConfig, LiveEstimate, LiveEstimator, band_check
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import ACTUATION_READER, ActuationFields
from robochlam_nodes.ros.convert import msg_to_shape, seconds_to_stamp
from robochlam_nodes.ros.guard import checked_finite, guarded, thrust_bound_n
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import DRAG_RANGE_PA_S, ParameterBinding, TailParams, param
from robochlam_nodes.ros.qos import STATE, create_publisher
from robochlam_nodes.ros.queued import QueuedInputs, decoded, read_in_place
from robochlam_nodes.ros.thrust_input import MeasuredThrust
from robochlam_nodes.ros.worker import LatestWorker


@dataclass(frozen=True, slots=True)
class EstimatorParams(TailParams):
    """The nominal scene, the window and the band of the estimator node."""

    xi_par_pa_s: float = field(
        default=PAPER_XI_PAR_PA_S,
        metadata=param("nominal tangential drag [Pa s]", *DRAG_RANGE_PA_S),
    )
    window_s: float = field(default=60.0, metadata=param("sliding window [s]", 1.0, 1e5))
    refit_period_s: float = field(default=10.0, metadata=param("time between refits [s]",
                                                               0.05, 1e5))
    settle_periods: float = field(
        default=2.0, metadata=param("periods excluded after each condition's start", 0.0, 1000.0)
    )
    band: float = field(
        default=0.1, metadata=param("relative deviation from nominal that raises WARN [1]",
                                    1e-6, 10.0)
    )
    method: str = field(
        default="auto", metadata=param("model method of the fit: " + ", ".join(method_names()))
    )
    tolerance: float = field(default=1e-3, metadata=param("model tolerance of auto [1]",
                                                          1e-6, 0.5))
    take_rate_hz: float = field(
        # Five takes a second fill the queues (depth 50) two fifths at 100 Hz actuation;
        # a refit takes them first anyway.
        default=5.0,
        metadata=param("how often the queued inputs are taken [Hz]", 1.0, 1000.0,
                       read_only=True),
    )

    def __post_init__(self) -> None:
        if self.method not in method_names():
            raise ValueError(f"method must be one of {', '.join(method_names())}, "
                             f"got {self.method!r}")
        self.nominal()
        self.live()

    def nominal(self) -> TailDescription:
        """The nominal tail."""
        return TailDescription(Filament(self.length_m, self.stiffness_n_m2),
                               Drag(self.xi_perp_pa_s, self.xi_par_pa_s), "estimator parameters")

    def live(self) -> LiveConfig:
        """The live-fit configuration."""
        return LiveConfig(self.window_s, self.settle_periods, self.method, self.tolerance)


class EstimatorNode(Node):
    """Publishes model/estimate from a sliding-window refit."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("estimator", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, EstimatorParams, on_change=self._on_params)
        self.core = LiveEstimator(self.params.value.nominal(), self.params.value.live())
        self.diagnostics = diag.Diagnostics(self, hardware_id="estimator")
        self.diagnostics.set("estimate", diag.OK, "waiting for data")
        self._pub = create_publisher(self, ModelEstimateMsg, topics.ESTIMATE.name, STATE)
        # Taken from their queues (in arrival order) by a timer: a wake per 1 kHz sample would
        # cost the node more than the fit.
        self._inputs = QueuedInputs(self)
        self.measured = MeasuredThrust(
            self, self._inputs, self.diagnostics, self._on_thrust,
            lambda: thrust_bound_n(self.params.value.length_m, self.params.value.xi_perp_pa_s))
        self.received: Counter[str] = Counter()
        for msg_type, topic, key, handler, qos in (
            (ActuationMsg, topics.ACTUATION.name, "actuation",
             read_in_place(ACTUATION_READER, self._on_actuation), STATE),
            (TailShapeMsg, topics.SHAPE_MEASURED.name, "tail_shape_measured",
             decoded(TailShapeMsg, self._on_shape), STATE),
        ):
            self._inputs.subscribe(msg_type, topic, guarded(
                self.diagnostics, topic, self._received(key, handler), msg_type), qos)
        self.published = 0
        self.last_message: ModelEstimateMsg | None = None
        self._worker = LatestWorker("estimator")
        self._pending: Future | None = None
        self._stopping = False
        self._timer = self.create_timer(self.params.value.refit_period_s, self._on_timer)
        self.create_timer(1.0 / self.params.value.take_rate_hz, self._inputs.take)

    def _on_params(self, params: EstimatorParams) -> None:
        self.core.nominal = params.nominal()
        self.core.config = params.live()
        self._timer.timer_period_ns = int(1e9 * params.refit_period_s)

    def _received(self, key: str, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """``handler``, counting every message it is given in ``received[key]``."""

        def counted(raw: Any) -> None:
            self.received[key] += 1
            handler(raw)

        return counted

    def _on_thrust(self, t_s: np.ndarray, force_n: np.ndarray,
                   _provisional: bool | None) -> None:
        self.received["thrust_measured"] += t_s.size
        self.core.on_thrust_batch(t_s, force_n)

    def _on_actuation(self, msg: ActuationFields) -> None:
        checked_finite({"phase": msg.phase, "angular_frequency": msg.angular_frequency,
                        "amplitude": msg.amplitude})
        self.core.on_actuation(msg.sec + msg.nanosec * 1e-9, msg.phase,
                               msg.angular_frequency, msg.amplitude,
                               msg.state == ActuationMsg.STATE_RUNNING,
                               msg.harmonic_amplitudes)

    def _on_shape(self, msg: TailShapeMsg) -> None:
        self.core.on_shape(msg_to_shape(msg))

    def _on_timer(self) -> None:
        self._inputs.take()
        pending = self._pending
        if pending is not None:
            if not pending.done():
                return
            self._pending = None
            self._finish(pending)
        data = self.core.data()
        self._pending = self._worker.submit(self.core.fit, data, lambda: self._stopping)

    def _finish(self, pending: Future) -> None:
        try:
            est: LiveEstimate = pending.result()
        except UnderdeterminedError as error:
            self.diagnostics.set("estimate", diag.OK, f"waiting: {error}")
            return
        except (FitError, ValueError) as error:
            self.diagnostics.set("estimate", diag.ERROR, f"fit failed: {error}")
            return
        self._publish(est)

    def _publish(self, est: LiveEstimate) -> None:
        p = self.params.value
        r = est.result
        ok_a, dev_a = band_check(r.stiffness, p.stiffness_n_m2, p.band)
        ok_xi, dev_xi = band_check(r.xi_perp, p.xi_perp_pa_s, p.band)
        values = (r.stiffness.value, r.stiffness.uncertainty, r.xi_perp.value,
                  r.xi_perp.uncertainty, r.xi_par.value, r.offset.value, r.offset.uncertainty,
                  est.window_start_s, est.window_end_s)
        if not all(math.isfinite(v) for v in values):
            self.diagnostics.count("non_finite_estimate")
            return
        msg = ModelEstimateMsg(
            stiffness=r.stiffness.value, stiffness_uncertainty=r.stiffness.uncertainty,
            xi_perp=r.xi_perp.value, xi_perp_uncertainty=r.xi_perp.uncertainty,
            xi_par=r.xi_par.value, gauge_offset=r.offset.value,
            gauge_offset_uncertainty=r.offset.uncertainty, window_start=est.window_start_s,
            window_end=est.window_end_s, conditions=len(r.conditions),
            reduced_chi2=r.chi2 / max(r.dof, 1), stiffness_deviation=dev_a,
            xi_perp_deviation=dev_xi, in_band=ok_a and ok_xi, method=r.method,
        )
        msg.header.stamp = seconds_to_stamp(max(est.window_end_s, 0.0))
        msg.header.frame_id = "tail_base"
        self._pub.publish(msg)
        self.published += 1
        self.last_message = msg
        text = (f"A = {r.stiffness.value:.4g} +- {r.stiffness.uncertainty:.2g} N m^2 "
                f"({dev_a:+.1%}), xi_perp = {r.xi_perp.value:.4g} +- "
                f"{r.xi_perp.uncertainty:.2g} Pa s ({dev_xi:+.1%})")
        if ok_a and ok_xi:
            self.diagnostics.set("estimate", diag.OK, text, method=r.method)
        else:
            left = [name for name, ok in (("stiffness", ok_a), ("xi_perp", ok_xi)) if not ok]
            self.diagnostics.set("estimate", diag.WARN,
                                 f"{' and '.join(left)} left the nominal band of "
                                 f"{p.band:.0%}: {text}", method=r.method)

    def destroy_node(self) -> None:
        """Abandon a running fit, stop the worker thread and destroy the node."""
        self._stopping = True
        self._worker.shutdown(timeout_s=2.0)
        self._inputs.destroy()
        super().destroy_node()


#: The node class of this module (``robochlam run`` composes it).
NODE = EstimatorNode


def main(args: list[str] | None = None) -> int:
    """Run the estimator node alone."""
    return node_main(EstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
