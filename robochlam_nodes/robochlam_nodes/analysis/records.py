"""Records of an analysis (a leaf module: the analysis, its figures and the sweep report use them).

Forces are thrust along swimmer_body +x [N]; times are header stamps [s].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.records import TailShape


class ShapeSnapshot(NamedTuple):
    """A measured shape near a target phase and the theories' shapes at that phase (Fig. 3).

    Attributes:
        phase_rad: Target actuation phase [rad].
        measured: The measured shape closest to it.
        measured_phase_rad: Its actual phase [rad].
        theory: Per method, (s, x, y) [m] in tail_base.
    """

    phase_rad: float
    measured: TailShape
    measured_phase_rad: float
    theory: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]


class ConditionSeries(NamedTuple):
    """The time series of one condition as plotted: times [s], measured and predicted [N]."""

    t: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    snapshots: tuple[ShapeSnapshot, ...] = ()


@dataclass(frozen=True, slots=True)
class ConditionResult:
    """Measured against predicted thrust (and shape) in one steady condition.

    Forces are thrust along swimmer_body +x [N]; means are over the settled whole cycles.
    ``None`` marks a quantity the bag cannot give (no recorded prediction, no shapes).
    ``no_load`` describes the offline no-load correction applied (rests used, offset [N],
    drift [N/s] and the zero's uncertainty [N], which enters the measured mean's), or is None.
    ``measured_mean_force_statistical_n`` and ``measured_mean_force_systematic_n`` are the two
    parts of the measured mean's uncertainty (:mod:`robochlam_nodes.compare.means`), and
    ``cycle_scatter_exceeds_noise`` whether its cycle means scatter beyond the samples' noise.
    ``thrust_source`` says which samples the measured mean is over: "corrected trial N" (the
    gauge node's drift-corrected trial), "rests" (thrust/measured with the offline no-load
    correction) or "provisional" (thrust/measured as recorded: start zero only, drift not
    corrected). ``zero`` says which zero the measured mean rests on and its uncertainty
    (e.g. "start tare only (trial 1, no end tare), drift not measured: +-3.2e-05 N").
    """

    index: int
    source: str
    t_start_s: float
    t_end_s: float
    amplitude_rad: float
    angular_frequency_rad_s: float
    dimensionless_length: float
    cycles: int
    measured_mean_force_n: float
    measured_mean_force_uncertainty_n: float
    predicted_mean_force_n: float
    residual_mean_force_n: float
    relative_mean_residual: float | None
    measured_dimensionless_force: float
    measured_dimensionless_force_uncertainty: float
    predicted_dimensionless_force: float
    rms_instantaneous_residual_n: float
    method: str
    prediction_converged: bool
    prediction_message: str
    prediction_error_estimate: float
    recorded_predicted_mean_force_n: float | None
    recorded_dimensionless_length: float | None
    base_angle_fit_rms_rad: float
    shape_frames: int
    mean_shape_difference: float | None
    shape_differences: dict[str, float] = field(default_factory=dict)
    no_load: dict[str, Any] | None = None
    thrust_source: str = "provisional"
    measured_mean_force_statistical_n: float | None = None
    measured_mean_force_systematic_n: float | None = None
    cycle_scatter_exceeds_noise: bool = False
    zero: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True, slots=True)
class Summary:
    """Result of :func:`analyze_bag`.

    Attributes:
        bag: Path of the bag analysed.
        method: Model method asked for.
        tail: The tail description used (its ``is_default`` says the paper tail was assumed).
        conditions: One result per steady condition, in time order.
        topics: Topics used, by role.
        notes: Everything the reader of the report must know (assumptions, skipped items).
        theory_curves: calL grid and calF per method (and amplitude) for the Fig. 2 plot.
        series: Per condition, the plotted time series and shape snapshots.
        integrity: The bag's integrity check (:class:`~robochlam_nodes.bags.integrity.
            BagIntegrity` as a dict): losses of a damaged bag analysed with allow_damaged.
        rests: The rest segments found (start, end [s], mean force [N], its uncertainty).
    """

    bag: str
    method: str
    tail: TailDescription
    conditions: tuple[ConditionResult, ...]
    topics: dict[str, str]
    notes: tuple[str, ...]
    theory_curves: dict[str, dict[str, list[float]]]
    series: tuple[ConditionSeries, ...] = field(default=(), repr=False, compare=False)
    integrity: dict[str, Any] | None = None
    rests: tuple[dict[str, float], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the plotted time series are left out)."""
        return {
            "bag": self.bag,
            "method": self.method,
            "tail": self.tail.to_dict(),
            "conditions": [c.to_dict() for c in self.conditions],
            "topics": dict(self.topics),
            "notes": list(self.notes),
            "theory_curves": self.theory_curves,
            "integrity": self.integrity,
            "rests": list(self.rests),
        }
