"""Offline analysis of a bag: steady conditions, predictions, residuals, period means, report.

:func:`analyze_bag` reads the bag directly (no DDS), finds the steady actuation conditions
(:mod:`.conditions`), recomputes the model prediction of each with
:func:`robochlam_nodes.ehd.methods.predict`, and compares it with the measured thrust over the
settled whole cycles (:mod:`robochlam_nodes.compare`), the same science the live comparator
runs. :func:`write_report` writes ``summary.json`` and the figures atomically.

The scene: the bag does not carry the tail's parameters (the model node publishes only its
results), so the tail comes from a description file (``--tail FILE``) or defaults to the
paper's tail, which the summary states.

Topics are found by name suffix and type, so a rig with another namespace works:
``actuator/actuation`` (robochlam_msgs/Actuation), ``actuator/joint_states``
(sensor_msgs/JointState, joint ``tail_base``), ``thrust/measured`` (geometry_msgs/WrenchStamped,
required), ``strain_gauge/reading`` (robochlam_msgs/StrainGauge, for the zero uncertainty),
``thrust/predicted`` (the live model's prediction, compared when present) and
``tail/shape/measured`` (robochlam_msgs/TailShape), ``model/prediction``
(robochlam_msgs/ThrustPrediction: its calL is checked against the tail description's). Times are
header stamps (bag time when a stamp is zero).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import struct
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robochlam_nodes.analysis.conditions import (
    Condition,
    conditions_from_actuation,
    conditions_from_base_angle,
)
from robochlam_nodes.analysis.errors import AnalysisError
from robochlam_nodes.analysis.tail import TailDescription, paper_tail
from robochlam_nodes.bags.messages import stamp_seconds
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.compare.cycles import TWO_PI, Cycle, settled_cycles, wrap_times
from robochlam_nodes.compare.errors import CompareError, ShapeError
from robochlam_nodes.compare.means import period_mean, relative_residual
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.records import TailShape
from robochlam_nodes.ros import topics

Progress = Callable[[float, str], None]

T_ACTUATION = (topics.ACTUATION.name, topics.ACTUATION.type_name)
T_JOINTS = (topics.JOINT_STATES.name, topics.JOINT_STATES.type_name)
T_MEASURED = (topics.THRUST_MEASURED.name, topics.THRUST_MEASURED.type_name)
T_GAUGE = (topics.GAUGE_READING.name, topics.GAUGE_READING.type_name)
T_PREDICTED = (topics.THRUST_PREDICTED.name, topics.THRUST_PREDICTED.type_name)
T_SHAPE = (topics.SHAPE_MEASURED.name, topics.SHAPE_MEASURED.type_name)
T_MODEL = (topics.PREDICTION.name, topics.PREDICTION.type_name)
# Relative calL difference between the live model (model/prediction) and the tail description
# above which the summary says that they describe different tails.
CALL_MISMATCH = 0.01
BASE_JOINT = "tail_base"
SHAPE_PHASES_RAD = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
_PROGRESS_EVERY = 5000


@dataclass(frozen=True, slots=True)
class ConditionResult:
    """Measured against predicted thrust (and shape) in one steady condition.

    Forces are thrust along swimmer_body +x [N]; means are over the settled whole cycles.
    ``None`` marks a quantity the bag cannot give (no recorded prediction, no shapes).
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
    """

    bag: str
    method: str
    tail: TailDescription
    conditions: tuple[ConditionResult, ...]
    topics: dict[str, str]
    notes: tuple[str, ...]
    theory_curves: dict[str, dict[str, list[float]]]
    series: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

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
        }


def _stamp(msg: Any, t_ns: int) -> float:
    stamp = msg.header.stamp
    if stamp.sec == 0 and stamp.nanosec == 0:
        return t_ns * 1e-9
    return stamp_seconds(stamp)


@dataclass
class _Data:
    act: list[tuple[float, float, float, float, int]] = field(default_factory=list)
    joints: list[tuple[float, float]] = field(default_factory=list)
    measured: list[tuple[float, float]] = field(default_factory=list)
    gauge_sigma: list[tuple[float, float]] = field(default_factory=list)
    predicted: list[tuple[float, float]] = field(default_factory=list)
    shapes: list[TailShape] = field(default_factory=list)
    model: list[tuple[float, float]] = field(default_factory=list)


def wrench_stamp_and_force_x(raw: bytes) -> tuple[float, float] | None:
    """Header stamp [s] and force.x of a little-endian CDR geometry_msgs/WrenchStamped.

    The thrust topics dominate a bag's message count; reading the two fields in place is several
    times faster than a full decode. Returns None when the layout is not the expected one (big
    endian, short buffer), and the caller decodes normally.
    """
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        return None
    sec, nanosec, n = struct.unpack_from("<iII", raw, 4)
    # frame_id: uint32 length (with the NUL), characters; then float64s aligned to 8 bytes of
    # the payload (which starts after the 4-byte encapsulation header).
    end = 16 + n
    offset = 4 + ((end - 4 + 7) & ~7)
    if offset + 8 > len(raw):
        return None
    (force_x,) = struct.unpack_from("<d", raw, offset)
    return sec + nanosec * 1e-9, force_x


def _read(reader: BagReader, roles: dict[str, str], progress: Progress | None) -> _Data:
    data = _Data()
    by_topic = {topic: role for role, topic in roles.items()}
    counts = reader.topics()
    total = sum(counts[t].count for t in by_topic) or 1
    joint_index: int | None = None
    for k, item in enumerate(reader.iter_raw(list(by_topic))):
        role = by_topic[item.topic]
        if role in ("measured", "predicted"):
            fast = wrench_stamp_and_force_x(item.raw)
            if fast is not None:
                t_s = fast[0] if fast[0] != 0.0 else item.t_ns * 1e-9
                (data.measured if role == "measured" else data.predicted).append((t_s, fast[1]))
                if progress is not None and k % _PROGRESS_EVERY == 0:
                    progress(0.8 * k / total, f"reading {k}/{total} messages")
                continue
        msg = reader.decode(item)
        if role == "actuation":
            data.act.append(
                (_stamp(msg, item.t_ns), msg.amplitude, msg.angular_frequency, msg.phase,
                 int(msg.state))
            )
        elif role == "joint_states":
            if joint_index is None:
                names = list(msg.name)
                joint_index = names.index(BASE_JOINT) if BASE_JOINT in names else 0
            if len(msg.position) > joint_index:
                data.joints.append((_stamp(msg, item.t_ns), float(msg.position[joint_index])))
        elif role == "measured":
            data.measured.append((_stamp(msg, item.t_ns), float(msg.wrench.force.x)))
        elif role == "gauge":
            data.gauge_sigma.append((_stamp(msg, item.t_ns), float(msg.uncertainty)))
        elif role == "predicted":
            data.predicted.append((_stamp(msg, item.t_ns), float(msg.wrench.force.x)))
        elif role == "model":
            data.model.append((_stamp(msg, item.t_ns), float(msg.dimensionless_length)))
        elif role == "shape":
            if msg.valid and len(msg.s) >= 2:
                data.shapes.append(
                    TailShape(_stamp(msg, item.t_ns), np.asarray(msg.s), np.asarray(msg.x),
                              np.asarray(msg.y), True, float(msg.confidence), "",
                              str(msg.source), float(msg.length))
                )
        if progress is not None and k % _PROGRESS_EVERY == 0:
            progress(0.8 * k / total, f"reading {k}/{total} messages")
    return data


# Header stamps may arrive slightly out of order; a larger step back means the bag holds
# several passes over the same time (recorded from a looping replay).
BACKWARDS_JUMP_S = 0.5


def _check_forward(rows: list[tuple], topic: str) -> None:
    t = np.array([r[0] for r in rows], dtype=float)
    if t.size > 1 and np.any(np.diff(t) < -BACKWARDS_JUMP_S):
        k = int(np.argmax(np.diff(t) < -BACKWARDS_JUMP_S))
        raise AnalysisError(
            f"header stamps on {topic} jump back from {t[k]:.3f} s to {t[k + 1]:.3f} s: the bag "
            "holds several passes over the same time (recorded from a looping replay?); "
            "analyze the original bag"
        )


def _sorted_columns(rows: list[tuple], n: int) -> list[np.ndarray]:
    arr = np.array(rows, dtype=float).reshape(-1, n)
    arr = arr[np.argsort(arr[:, 0], kind="stable")]
    return [arr[:, i] for i in range(n)]


def _prediction_shape(pred: Prediction, phase: float, t_s: float, length: float) -> TailShape:
    s, x, y = pred.shape_at(phase)
    return TailShape(t_s, s, x, y, source=pred.method, length_m=length)


def _shape_diff(a: TailShape, b: TailShape, length: float) -> float:
    try:
        return shape_difference(a, b, length_m=length, along="x")
    except ShapeError:
        return shape_difference(a, b, length_m=length, along="s")


def analyze_bag(
    path: str | Path,
    method: str = "auto",
    tail: TailDescription | None = None,
    progress: Progress | None = None,
    settle_periods: float = 2.0,
    tolerance: float = 0.01,
    theory_curves: bool = True,
    nonlinear_curve_points: int = 200,
) -> Summary:
    """Analyse a bag without DDS.

    Args:
        path: Bag directory or storage file.
        method: Model method for the predictions ("auto", "linear", "linear-fd", "nonlinear").
        tail: Tail and fluid; None assumes the paper's tail (and says so in ``notes``).
        progress: Called as ``progress(fraction, message)`` while the bag is read and the
            predictions are computed.
        settle_periods: Periods excluded as transients at the start of each condition.
        tolerance: Relative tolerance passed to the model.
        theory_curves: Compute the linear and nonlinear calF(calL) curves for Fig. 2.
        nonlinear_curve_points: Points of each nonlinear theory curve (periodic-orbit solver,
            a few ms each; >= 2).

    Returns:
        The summary.

    Raises:
        BagError: If the bag is missing, damaged, or lacks the measured thrust.
        AnalysisError: If no steady actuation condition with a whole settled cycle is found.
        ModelError: If the method name is unknown.
    """
    from robochlam_nodes.ehd.methods import METHODS, predict

    if method != "auto" and method not in METHODS:
        raise ModelError(
            f"unknown method {method!r}; registered methods are: auto, {', '.join(METHODS)}"
        )
    if not settle_periods >= 0.0:
        raise ValueError(f"settle_periods must be >= 0, got {settle_periods}")
    notes: list[str] = []
    if tail is None:
        tail = paper_tail()
        notes.append(
            f"no tail description given: the paper's tail is assumed (L = "
            f"{tail.filament.length_m:g} m, A = {tail.filament.stiffness_n_m2:g} N m^2, xi_perp "
            f"= {tail.drag.xi_perp_pa_s:g} Pa s, xi_par = {tail.drag.xi_par_pa_s:g} Pa s); pass "
            "--tail FILE"
        )
    with BagReader(path) as reader:
        roles: dict[str, str] = {}
        measured_topic = reader.find_topic(*T_MEASURED)
        if measured_topic is None:
            raise AnalysisError(
                f"bag {path} has no geometry_msgs/msg/WrenchStamped topic ending in "
                f"'{T_MEASURED[0]}'; it has: {', '.join(reader.topics()) or 'none'}"
            )
        reader.require(measured_topic)
        roles["measured"] = measured_topic
        for role, spec in (
            ("actuation", T_ACTUATION),
            ("joint_states", T_JOINTS),
            ("gauge", T_GAUGE),
            ("predicted", T_PREDICTED),
            ("shape", T_SHAPE),
            ("model", T_MODEL),
        ):
            topic = reader.find_topic(*spec)
            if topic is not None and reader.topics()[topic].count > 0:
                roles[role] = topic
        if "actuation" not in roles and "joint_states" not in roles:
            raise AnalysisError(
                f"bag {path} holds neither robochlam_msgs/msg/Actuation on "
                f"'{T_ACTUATION[0]}' nor sensor_msgs/msg/JointState on '{T_JOINTS[0]}' "
                "with messages: the actuation cannot be known"
            )
        data = _read(reader, roles, progress)

    _check_forward(data.measured, roles["measured"])
    if "actuation" in roles:
        _check_forward(data.act, roles["actuation"])
        t, a, w, p, st = _sorted_columns(data.act, 5)
        conditions = conditions_from_actuation(t, a, w, p, st)
        source_note = f"conditions from the recorded actuation ({roles['actuation']})"
    else:
        _check_forward(data.joints, roles["joint_states"])
        t, ang = _sorted_columns(data.joints, 2)
        conditions = conditions_from_base_angle(t, ang)
        source_note = (
            f"conditions inferred from the base angle of {roles['joint_states']} "
            "(amplitude, frequency and phase fitted)"
        )
    notes.append(source_note)
    tm, fm = _sorted_columns(data.measured, 2)
    tg = sg = None
    if data.gauge_sigma:
        tg, sg = _sorted_columns(data.gauge_sigma, 2)
    tp = fp = None
    if data.predicted:
        tp, fp = _sorted_columns(data.predicted, 2)
    t_model = ell_model = None
    if data.model:
        t_model, ell_model = _sorted_columns(data.model, 2)
    shapes = sorted(data.shapes, key=lambda s: s.t_s)

    results: list[ConditionResult] = []
    series: dict[str, Any] = {"conditions": []}
    cache: dict[tuple[float, float, str], Prediction] = {}

    def get_prediction(cond: Condition, which: str) -> Prediction:
        key = (round(cond.amplitude_rad, 6), round(cond.angular_frequency_rad_s, 6), which)
        if key not in cache:
            scene = tail.scene(cond.amplitude_rad, cond.angular_frequency_rad_s)
            cache[key] = predict(scene, method=which, tolerance=tolerance)
        return cache[key]

    for k, cond in enumerate(conditions):
        if progress is not None:
            progress(0.8 + 0.15 * k / max(len(conditions), 1), f"condition {k + 1}")
        wraps = wrap_times(cond.phase_t_s, cond.phase_rad)
        cycles: list[Cycle] = settled_cycles(wraps, cond.t_start_s, cond.period_s, settle_periods)
        cycles = [c for c in cycles if c.t_start_s >= tm[0] and c.t_end_s <= tm[-1]]
        if not cycles:
            notes.append(
                f"condition at t = {cond.t_start_s:.3f} s (omega = "
                f"{cond.angular_frequency_rad_s:.4g} rad/s, a0 = {cond.amplitude_rad:.4g} rad) "
                f"skipped: no whole cycle after {settle_periods:g} settle periods with thrust data"
            )
            continue
        t0, t1 = cycles[0].t_start_s, cycles[-1].t_end_s
        lo = max(int(np.searchsorted(tm, t0)) - 1, 0)
        hi = min(int(np.searchsorted(tm, t1)) + 1, tm.size)
        t_seg, f_seg = tm[lo:hi], fm[lo:hi]
        sigma0 = 0.0
        if tg is not None and sg is not None:
            sel = (tg >= t0) & (tg <= t1)
            if np.any(sel):
                sigma0 = float(np.median(sg[sel]))
        try:
            measured = period_mean(t_seg, f_seg, cycles, systematic_sigma=sigma0)
        except CompareError as exc:
            notes.append(f"condition at t = {cond.t_start_s:.3f} s skipped: {exc}")
            continue
        try:
            pred = get_prediction(cond, method)
        except ModelError as exc:
            notes.append(f"condition at t = {cond.t_start_s:.3f} s skipped: model failed: {exc}")
            continue
        scene = tail.scene(cond.amplitude_rad, cond.angular_frequency_rad_s)
        recorded_ell = None
        if t_model is not None and ell_model is not None:
            sel = (t_model >= t0) & (t_model <= t1)
            if np.any(sel):
                recorded_ell = float(np.median(ell_model[sel]))
                if abs(recorded_ell / scene.dimensionless_length - 1.0) > CALL_MISMATCH:
                    notes.append(
                        f"condition at t = {cond.t_start_s:.3f} s: the live model used calL = "
                        f"{recorded_ell:.4g} but the tail description gives "
                        f"{scene.dimensionless_length:.4g}; they describe different tails"
                    )
        phase_seg = cond.phase_at(t_seg)
        f_pred = np.interp(phase_seg, pred.phases_rad, pred.force_n, period=TWO_PI)
        predicted = period_mean(t_seg, f_pred, cycles)
        inside = (t_seg >= t0) & (t_seg <= t1)
        rms = float(np.sqrt(np.mean((f_seg[inside] - f_pred[inside]) ** 2)))
        recorded = None
        if tp is not None and fp is not None:
            sel = (tp >= t0 - cond.period_s) & (tp <= t1 + cond.period_s)
            if np.count_nonzero(sel) >= 2:
                try:
                    recorded = period_mean(tp[sel], fp[sel], cycles).mean
                except CompareError as exc:
                    notes.append(f"recorded prediction not compared at t = {t0:.3f} s: {exc}")
        scale = scene.force_scale_n
        length = tail.filament.length_m
        shape_frames = 0
        mean_diff = None
        diffs: dict[str, float] = {}
        snapshots: list[dict[str, Any]] = []
        cond_shapes = [s for s in shapes if t0 <= s.t_s <= t1]
        if cond_shapes:
            theories = {pred.method: pred}
            for other in ("linear", "nonlinear"):
                if other not in theories:
                    try:
                        theories[other] = get_prediction(cond, other)
                    except ModelError as exc:
                        notes.append(f"{other} shapes not compared at t = {t0:.3f} s: {exc}")
            per_method: dict[str, list[float]] = {m: [] for m in theories}
            for shp in cond_shapes:
                phase = float(cond.phase_at(np.array([shp.t_s]))[0])
                for name, theory in theories.items():
                    try:
                        per_method[name].append(
                            _shape_diff(shp, _prediction_shape(theory, phase, shp.t_s, length),
                                        length)
                        )
                    except ShapeError:
                        continue
            shape_frames = len(per_method[pred.method])
            if shape_frames:
                mean_diff = float(np.mean(per_method[pred.method]))
            for name, values in per_method.items():
                if values:
                    diffs[f"E-{name}"] = float(np.mean(values))
            if "linear" in theories and "nonlinear" in theories:
                grid = np.linspace(0.0, TWO_PI, 16, endpoint=False)
                diffs["linear-nonlinear"] = float(np.mean([
                    _shape_diff(_prediction_shape(theories["linear"], ph, 0.0, length),
                                _prediction_shape(theories["nonlinear"], ph, 0.0, length), length)
                    for ph in grid
                ]))
            cond_phases = cond.phase_at(np.array([s.t_s for s in cond_shapes]))
            for target in SHAPE_PHASES_RAD:
                dist = np.abs(np.angle(np.exp(1j * (cond_phases - target))))
                j = int(np.argmin(dist))
                snapshots.append({
                    "phase_rad": target,
                    "measured": cond_shapes[j],
                    "measured_phase_rad": float(cond_phases[j]),
                    "theory": {n: theories[n].shape_at(target) for n in theories},
                })
        results.append(
            ConditionResult(
                index=len(results),
                source=cond.source,
                t_start_s=cond.t_start_s,
                t_end_s=cond.t_end_s,
                amplitude_rad=cond.amplitude_rad,
                angular_frequency_rad_s=cond.angular_frequency_rad_s,
                dimensionless_length=scene.dimensionless_length,
                cycles=measured.cycles,
                measured_mean_force_n=measured.mean,
                measured_mean_force_uncertainty_n=measured.uncertainty,
                predicted_mean_force_n=predicted.mean,
                residual_mean_force_n=measured.mean - predicted.mean,
                relative_mean_residual=relative_residual(measured.mean, predicted.mean),
                measured_dimensionless_force=measured.mean / scale,
                measured_dimensionless_force_uncertainty=measured.uncertainty / scale,
                predicted_dimensionless_force=predicted.mean / scale,
                rms_instantaneous_residual_n=rms,
                method=pred.method,
                prediction_converged=pred.converged,
                prediction_message=pred.message,
                prediction_error_estimate=pred.error_estimate,
                recorded_predicted_mean_force_n=recorded,
                recorded_dimensionless_length=recorded_ell,
                base_angle_fit_rms_rad=cond.fit_rms_rad,
                shape_frames=shape_frames,
                mean_shape_difference=mean_diff,
                shape_differences=diffs,
            )
        )
        series["conditions"].append(
            {"t": t_seg, "measured": f_seg, "predicted": f_pred, "snapshots": snapshots}
        )
    if not results:
        raise AnalysisError(
            f"bag {path}: no steady actuation condition with a whole settled cycle "
            f"({len(conditions)} condition(s) found); " + "; ".join(notes)
        )
    curves = _theory_curves(tail, results, tolerance, nonlinear_curve_points, notes, predict) if (
        theory_curves
    ) else {}
    if progress is not None:
        progress(1.0, "analysis done")
    return Summary(
        bag=str(path),
        method=method,
        tail=tail,
        conditions=tuple(results),
        topics=roles,
        notes=tuple(notes),
        theory_curves=curves,
        series=series,
    )


def _theory_curves(
    tail: TailDescription,
    results: list[ConditionResult],
    tolerance: float,
    nonlinear_points: int,
    notes: list[str],
    predict: Callable[..., Prediction],
) -> dict[str, dict[str, list[float]]]:
    """calF(calL) of the linear theory and, per amplitude, of the nonlinear one (Fig. 2)."""
    if nonlinear_points < 2:
        raise ValueError(f"nonlinear_curve_points must be >= 2, got {nonlinear_points}")
    ells = [r.dimensionless_length for r in results]
    lo, hi = 0.5 * min(ells), max(1.5 * max(ells), 5.0)

    def omega_for(ell: float) -> float:
        return (ell / tail.filament.length_m) ** 4 * tail.filament.stiffness_n_m2 / (
            tail.drag.xi_perp_pa_s
        )

    curves: dict[str, dict[str, list[float]]] = {}
    a_ref = results[0].amplitude_rad
    grid = np.linspace(lo, hi, 40)
    try:
        curves["linear"] = {
            "dimensionless_length": grid.tolist(),
            "dimensionless_force": [
                predict(tail.scene(a_ref, omega_for(ell)), method="linear",
                        tolerance=tolerance).dimensionless_force
                for ell in grid
            ],
        }
    except ModelError as exc:
        notes.append(f"linear theory curve not drawn: {exc}")
    for amp in sorted({round(r.amplitude_rad, 4) for r in results}):
        grid_n = np.linspace(lo, hi, nonlinear_points)
        values = []
        try:
            for ell in grid_n:
                values.append(
                    predict(tail.scene(amp, omega_for(ell)), method="periodic",
                            tolerance=max(tolerance, 0.02)).dimensionless_force
                )
        except ModelError as exc:
            notes.append(f"nonlinear theory curve for a0 = {amp:g} rad not drawn: {exc}")
            continue
        curves[f"nonlinear a0={amp:g}"] = {
            "dimensionless_length": grid_n.tolist(),
            "dimensionless_force": values,
        }
    return curves


def _json_default(value: Any) -> Any:
    if isinstance(value, np.floating | np.integer):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def summary_json(summary: Summary) -> str:
    """The summary as JSON text (one object with a list "conditions")."""
    return json.dumps(summary.to_dict(), indent=2, default=_json_default, allow_nan=False)


def write_report(summary: Summary, out_dir: str | Path) -> list[Path]:
    """Write summary.json and the figures into ``out_dir``, atomically.

    Everything is written into a temporary directory beside ``out_dir`` and moved into place at
    the end, so ``out_dir`` holds either a complete report or its previous content.

    Raises:
        AnalysisError: If ``out_dir`` exists and is not a directory or holds files other than a
            previous report's.
    """
    from robochlam_nodes.analysis.plots import write_figures

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / "summary.json").exists():
        raise AnalysisError(
            f"--out {out} is a non-empty directory without a previous report; not overwriting"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "summary.json").write_text(summary_json(summary) + "\n")
        names = ["summary.json", *write_figures(summary, tmp)]
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / n for n in names]
