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

Another lab's bag: :class:`TopicChoice` names the thrust, angle and image topics, the joint and
the sensor axis that carries the thrust; where the bag holds rest segments, the paper's no-load
correction is applied offline (:mod:`.no_load`); with a tail calibration (a file, or the bag's
``camera/tail_calibration`` topic) the camera frames are tracked (:mod:`.images`). ROS 1
``.bag`` files are read through rosbags. Before reading, the bag's integrity is checked
(:mod:`robochlam_nodes.bags.integrity`): a damaged bag is an error, or, with ``allow_damaged``,
is analysed from a salvaged copy with every loss in ``Summary.integrity``.

The pipeline is a sequence of named steps with NamedTuples between them: ``_make_topics`` ->
``read_streams`` -> ``_make_columns`` -> ``_make_conditions`` -> ``_make_rests`` ->
``_analyze_condition`` (per condition: ``_make_window``, ``_measured_mean``, ``_predicted_mean``,
``_recorded_checks``, ``_shape_comparison``) -> theory curves -> :class:`Summary`.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from robochlam_nodes.analysis.conditions import (
    Condition,
    conditions_from_actuation,
    conditions_from_base_angle,
)
from robochlam_nodes.analysis.errors import AnalysisError
from robochlam_nodes.analysis.images import tracked_shapes
from robochlam_nodes.analysis.jsonio import dumps
from robochlam_nodes.analysis.no_load import Rest, correct_condition, find_rests, provisional_zero
from robochlam_nodes.analysis.records import (
    ConditionResult,
    ConditionSeries,
    ShapeSnapshot,
    Summary,
)
from robochlam_nodes.analysis.tail import TailDescription, paper_tail
from robochlam_nodes.analysis.trials import (
    RecordedTrial,
    condition_thrust,
    covering_trial,
    read_trials,
)
from robochlam_nodes.bags.integrity import BagIntegrity, damaged_error, readable_bag
from robochlam_nodes.bags.messages import stamp_seconds
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.compare.cycles import TWO_PI, Cycle, settled_cycles
from robochlam_nodes.compare.errors import CompareError, ShapeError
from robochlam_nodes.compare.means import (
    PeriodMean,
    covered_cycles,
    period_mean,
    relative_residual,
)
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.records import TailShape
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import WRENCH_STAMPED_READER
from robochlam_nodes.vision.calibration import TailCalibration

__all__ = ["ConditionResult", "Summary", "TopicChoice", "analyze_bag", "summary_json",
           "write_report"]

Progress = Callable[[float, str], None]

T_ACTUATION = (topics.ACTUATION.name, topics.ACTUATION.type_name)
T_JOINTS = (topics.JOINT_STATES.name, topics.JOINT_STATES.type_name)
T_MEASURED = (topics.THRUST_MEASURED.name, topics.THRUST_MEASURED.type_name)
T_GAUGE = (topics.GAUGE_READING.name, topics.GAUGE_READING.type_name)
T_PREDICTED = (topics.THRUST_PREDICTED.name, topics.THRUST_PREDICTED.type_name)
T_SHAPE = (topics.SHAPE_MEASURED.name, topics.SHAPE_MEASURED.type_name)
T_MODEL = (topics.PREDICTION.name, topics.PREDICTION.type_name)
T_CORRECTED = (topics.CORRECTED_TRIAL.name, topics.CORRECTED_TRIAL.type_name)
T_IMAGE = (topics.IMAGE_RAW.name, topics.IMAGE_RAW.type_name)
# Either robochlam_msgs/TailCalibration or the std_msgs/String YAML of older bags.
T_CALIBRATION = (topics.TAIL_CALIBRATION.name, None)
# Relative calL difference between the live model (model/prediction) and the tail description
# above which the summary says that they describe different tails.
CALL_MISMATCH = 0.01
BASE_JOINT = "tail_base"
SHAPE_PHASES_RAD = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
AXES = {"x": (0, 1.0), "-x": (0, -1.0), "y": (1, 1.0), "-y": (1, -1.0), "z": (2, 1.0),
        "-z": (2, -1.0)}
_PROGRESS_EVERY = 5000
# Header stamps may arrive slightly out of order; a larger step back means the bag holds
# several passes over the same time (recorded from a looping replay).
BACKWARDS_JUMP_S = 0.5


@dataclass(frozen=True, slots=True)
class TopicChoice:
    """Which topics, joint and sensor axis to read (None: found by name suffix and type).

    Attributes:
        thrust: geometry_msgs/WrenchStamped topic of the measured thrust.
        angle: sensor_msgs/JointState topic of the base angle.
        joint: Joint of the base angle in that topic (default tail_base, else the first).
        image: sensor_msgs/Image topic of the camera.
        thrust_axis: Sensor axis (and sign) along swimmer_body +x: x, -x, y, -y, z, -z.
    """

    thrust: str | None = None
    angle: str | None = None
    joint: str | None = None
    image: str | None = None
    thrust_axis: str = "x"

    def __post_init__(self) -> None:
        if self.thrust_axis not in AXES:
            raise ValueError(
                f"thrust_axis must be one of {', '.join(AXES)}, got {self.thrust_axis!r}"
            )


def _stamp(msg: Any, t_ns: int) -> float:
    stamp = msg.header.stamp
    if stamp.sec == 0 and stamp.nanosec == 0:
        return t_ns * 1e-9
    return stamp_seconds(stamp)


@dataclass
class _Data:
    act: list[tuple[float, float, float, float, int]] = field(default_factory=list)
    act_harmonics: list[tuple[float, ...]] = field(default_factory=list)  # one per act row
    joints: list[tuple[float, float]] = field(default_factory=list)
    measured: list[tuple[float, float]] = field(default_factory=list)
    gauge_sigma: list[tuple[float, float, int]] = field(default_factory=list)
    predicted: list[tuple[float, float]] = field(default_factory=list)
    shapes: list[TailShape] = field(default_factory=list)
    model: list[tuple[float, float]] = field(default_factory=list)
    read: Counter[str] = field(default_factory=Counter)


def wrench_stamp_and_force_x(raw: bytes) -> tuple[float, float] | None:
    """Header stamp [s] and force.x of a little-endian CDR geometry_msgs/WrenchStamped.

    The thrust topics dominate a bag's message count; reading the two fields in place is several
    times faster than a full decode. Returns None when the layout is not the expected one (big
    endian, short buffer), and the caller decodes normally.
    """
    fast = wrench_stamp_and_force(raw)
    return None if fast is None else (fast[0], fast[1][0])


def wrench_stamp_and_force(raw: bytes) -> tuple[float, tuple[float, float, float]] | None:
    """Header stamp [s] and (force.x, .y, .z) [N] of a little-endian CDR WrenchStamped."""
    fields = WRENCH_STAMPED_READER.unpack(raw)
    if fields is None:
        return None
    sec, nanosec, (fx, fy, fz, *_torque) = fields
    return sec + nanosec * 1e-9, (fx, fy, fz)


# -- step 1: topics --------------------------------------------------------------------------


def _explicit_topic(reader: BagReader, topic: str, msgtype: str, flag: str) -> str:
    topics = reader.topics()
    if topic not in topics:
        raise AnalysisError(
            f"bag {reader.path} has no topic {topic!r} ({flag}); it has: "
            + ", ".join(f"{t.name} ({t.msgtype})" for t in topics.values())
        )
    if topics[topic].msgtype != msgtype:
        raise AnalysisError(
            f"{flag} {topic} is {topics[topic].msgtype} in bag {reader.path}, not {msgtype}"
        )
    return topic


def _make_topics(reader: BagReader, choice: TopicChoice, want_images: bool) -> dict[str, str]:
    """Topic of each role: the explicit choices, else found by suffix and type."""
    listing = ", ".join(f"{t.name} ({t.msgtype})" for t in reader.topics().values()) or "none"
    roles: dict[str, str] = {}
    if choice.thrust is not None:
        roles["measured"] = _explicit_topic(reader, choice.thrust, T_MEASURED[1], "--thrust-topic")
    elif (found := reader.find_topic(*T_MEASURED)) is not None:
        roles["measured"] = found
    else:
        raise AnalysisError(
            f"bag {reader.path} has no geometry_msgs/msg/WrenchStamped topic ending in "
            f"'{T_MEASURED[0]}' (name it with --thrust-topic); it has: {listing}"
        )
    reader.require(roles["measured"])
    if choice.angle is not None:
        roles["joint_states"] = _explicit_topic(reader, choice.angle, T_JOINTS[1], "--angle-topic")
    if choice.image is not None and want_images:
        roles["image"] = _explicit_topic(reader, choice.image, T_IMAGE[1], "--image-topic")
    specs = [("actuation", T_ACTUATION), ("joint_states", T_JOINTS), ("gauge", T_GAUGE),
             ("predicted", T_PREDICTED), ("shape", T_SHAPE), ("model", T_MODEL),
             ("corrected", T_CORRECTED)]
    if want_images:
        specs.append(("image", T_IMAGE))
    for role, spec in specs:
        if role in roles:
            continue
        topic = reader.find_topic(*spec)
        if topic is not None and reader.topics()[topic].count > 0:
            roles[role] = topic
    if "actuation" not in roles and "joint_states" not in roles:
        raise AnalysisError(
            f"bag {reader.path} holds neither robochlam_msgs/msg/Actuation on "
            f"'{T_ACTUATION[0]}' nor sensor_msgs/msg/JointState on '{T_JOINTS[0]}' "
            f"with messages: the actuation cannot be known (name the angle topic with "
            f"--angle-topic); it has: {listing}"
        )
    return roles


# -- step 2: reading -------------------------------------------------------------------------


class _JointPicker:
    """Index of the base joint in JointState messages (chosen on the first message)."""

    def __init__(self, joint: str | None, topic: str) -> None:
        self.joint, self.topic = joint, topic
        self.index: int | None = None

    def __call__(self, names: list[str]) -> int:
        if self.index is None:
            if self.joint is not None:
                if self.joint not in names:
                    raise AnalysisError(
                        f"--joint {self.joint!r} is not in {self.topic}; its joints are: "
                        f"{', '.join(names) or 'none'}"
                    )
                self.index = names.index(self.joint)
            else:
                self.index = names.index(BASE_JOINT) if BASE_JOINT in names else 0
        return int(self.index)


def read_streams(
    reader: BagReader, roles: dict[str, str], choice: TopicChoice, progress: Progress | None
) -> _Data:
    """Read the streams of the roles (topic per role) once, in bag order (also used by fit)."""
    data = _Data()
    wanted = {r: t for r, t in roles.items() if r not in ("image", "corrected")}
    by_topic = {topic: role for role, topic in wanted.items()}
    counts = reader.topics()
    total = sum(counts[t].count for t in by_topic) or 1
    axis, sign = AXES[choice.thrust_axis]
    joint = _JointPicker(choice.joint, roles.get("joint_states", ""))
    for k, item in enumerate(reader.iter_raw(list(by_topic))):
        data.read[item.topic] += 1
        if progress is not None and k % _PROGRESS_EVERY == 0:
            progress(0.6 * k / total, f"reading {k}/{total} messages")
        role = by_topic[item.topic]
        if role in ("measured", "predicted"):
            fast = wrench_stamp_and_force(item.raw)
            if fast is not None:
                t_s = fast[0] if fast[0] != 0.0 else item.t_ns * 1e-9
                value = sign * fast[1][axis] if role == "measured" else fast[1][0]
                (data.measured if role == "measured" else data.predicted).append((t_s, value))
                continue
        _decode_into(data, role, reader.decode(item), item.t_ns, joint, axis, sign)
    return data


def _decode_into(data: _Data, role: str, msg: Any, t_ns: int, joint: _JointPicker, axis: int,
                 sign: float) -> None:
    if role == "actuation":
        data.act.append((_stamp(msg, t_ns), msg.amplitude, msg.angular_frequency, msg.phase,
                         int(msg.state)))
        data.act_harmonics.append(tuple(msg.harmonic_amplitudes))
    elif role == "joint_states":
        index = joint(list(msg.name))
        if len(msg.position) > index:
            data.joints.append((_stamp(msg, t_ns), float(msg.position[index])))
    elif role == "measured":
        force = msg.wrench.force
        data.measured.append((_stamp(msg, t_ns), sign * float((force.x, force.y, force.z)[axis])))
    elif role == "gauge":
        data.gauge_sigma.append((_stamp(msg, t_ns), float(msg.uncertainty), int(msg.trial)))
    elif role == "predicted":
        data.predicted.append((_stamp(msg, t_ns), float(msg.wrench.force.x)))
    elif role == "model":
        data.model.append((_stamp(msg, t_ns), float(msg.dimensionless_length)))
    elif role == "shape" and msg.valid and len(msg.s) >= 2:
        data.shapes.append(
            TailShape(_stamp(msg, t_ns), np.asarray(msg.s), np.asarray(msg.x), np.asarray(msg.y),
                      True, float(msg.confidence), "", str(msg.source), float(msg.length))
        )


def _check_counts(data: _Data, roles: dict[str, str], integrity: BagIntegrity,
                  allow_damaged: bool, notes: list[str]) -> None:
    """Messages read per topic must equal what the storage holds (catches a damaged index)."""
    expected = integrity.found
    if not expected:
        return
    short = {t: (data.read[t], expected[t]) for t in data.read if t in expected
             and data.read[t] != expected[t]}
    if not short:
        return
    text = "; ".join(f"{t}: read {a} of {b} messages" for t, (a, b) in sorted(short.items()))
    if not allow_damaged:
        raise damaged_error(BagIntegrity(integrity.path, integrity.files, (text,),
                                         integrity.expected, integrity.found))
    notes.append(f"DAMAGED BAG: {text}")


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


# -- step 3: columns and conditions ----------------------------------------------------------


class Pair(NamedTuple):
    """A sorted time series: times [s] and values."""

    t: np.ndarray
    v: np.ndarray


class GaugeColumns(NamedTuple):
    """strain_gauge/reading, sorted: stamps [s], per-sample uncertainty [N], trial counter."""

    t: np.ndarray
    uncertainty: np.ndarray
    trial: np.ndarray


class _Columns(NamedTuple):
    measured: Pair
    gauge_sigma: GaugeColumns | None
    predicted: Pair | None
    model: Pair | None
    joints: Pair | None
    shapes: list[TailShape]


def _pair(rows: list[tuple[float, float]]) -> Pair | None:
    return Pair(*_sorted_columns(rows, 2)) if rows else None


def _make_columns(data: _Data, roles: dict[str, str], shapes: list[TailShape]) -> _Columns:
    _check_forward(data.measured, roles["measured"])
    measured = _pair(data.measured)
    assert measured is not None
    joints = None
    if data.joints:
        _check_forward(data.joints, roles["joint_states"])
        joints = _pair(data.joints)
    # Shapes tracked from the frames replace the recorded ones (the same frames, tracked again).
    return _Columns(measured, gauge_columns(data), _pair(data.predicted), _pair(data.model),
                    joints, sorted(shapes or data.shapes, key=lambda s: s.t_s))


def gauge_columns(data: _Data) -> GaugeColumns | None:
    """The gauge readings' stamps, uncertainties and trials, by stamp (None without)."""
    return GaugeColumns(*_sorted_columns(data.gauge_sigma, 3)) if data.gauge_sigma else None


def recorded_conditions(data: _Data) -> list[Condition]:
    """The steady conditions of the recorded actuation, each with its reported harmonics."""
    rows = np.array(data.act, dtype=float).reshape(-1, 5)
    order = np.argsort(rows[:, 0], kind="stable")  # _sorted_columns' order, kept for the harmonics
    t, a, w, p, st = rows[order].T
    harmonics = [data.act_harmonics[i] for i in order]
    return conditions_from_actuation(t, a, w, p, st, harmonics=harmonics)


def _make_conditions(data: _Data, roles: dict[str, str], cols: _Columns
                     ) -> tuple[list[Condition], str]:
    if "actuation" in roles and data.act:
        _check_forward(data.act, roles["actuation"])
        return (recorded_conditions(data),
                f"conditions from the recorded actuation ({roles['actuation']})")
    if cols.joints is None:
        raise AnalysisError(f"{roles.get('joint_states')} holds no position of the base joint")
    return (conditions_from_base_angle(cols.joints.t, cols.joints.v),
            f"conditions inferred from the base angle of {roles['joint_states']} (amplitude, "
            "frequency and phase fitted)")


def _make_rests(conditions: list[Condition], cols: _Columns, roles: dict[str, str], tare: bool,
                notes: list[str]) -> list[Rest]:
    if not tare:
        notes.append("no-load correction off (--no-tare): the measured force is used as recorded")
        return []
    if "corrected" in roles:
        notes.append(f"the bag holds the gauge node's corrected trials ({roles['corrected']}): "
                     "conditions they cover are measured on their drift-corrected samples; no "
                     "offline no-load correction")
        return []
    joints = cols.joints
    rests = find_rests(conditions, cols.measured.t, cols.measured.v,
                       None if joints is None else joints.t, None if joints is None else joints.v)
    if rests:
        notes.append(
            f"no-load correction from {len(rests)} rest segment(s) of the bag: "
            + ", ".join(f"[{r.t_start_s:.2f}, {r.t_end_s:.2f}] s: {r.reading.zero_v:.4g} +- "
                        f"{r.reading.sem_v:.2g} N" for r in rests)
        )
    else:
        notes.append("no rest segment (still base angle) found: no no-load correction")
    return rests


# -- step 4: one condition -------------------------------------------------------------------


@dataclass
class _Context:
    tail: TailDescription
    method: str
    tolerance: float
    settle_periods: float
    cols: _Columns
    rests: list[Rest]
    notes: list[str]
    predict: Callable[..., Prediction]
    trials: list[RecordedTrial] = field(default_factory=list)
    cache: dict[tuple[float, float, tuple[float, ...], str], Prediction] = field(
        default_factory=dict)

    def prediction(self, cond: Condition, which: str) -> Prediction:
        key = (round(cond.amplitude_rad, 6), round(cond.angular_frequency_rad_s, 6),
               tuple(round(h, 9) for h in cond.harmonic_amplitudes_rad), which)
        if key not in self.cache:
            scene = self.tail.scene_under(cond.actuation())
            self.cache[key] = self.predict(scene, method=which, tolerance=self.tolerance)
        return self.cache[key]


class _Window(NamedTuple):
    cycles: list[Cycle]
    t0: float
    t1: float
    t: np.ndarray
    f: np.ndarray


def _make_window(ctx: _Context, cond: Condition) -> _Window | None:
    tm, fm = ctx.cols.measured
    wraps = cond.wrap_times()
    cycles = settled_cycles(wraps, cond.t_start_s, cond.period_s, ctx.settle_periods)
    # A cycle's ends may lie a sample interval outside the thrust samples (an extrapolated
    # wrap); interval_mean still asks 90 % of the cycle covered.
    edge = 0.01 * cond.period_s
    cycles = [c for c in cycles if c.t_start_s >= tm[0] - edge and c.t_end_s <= tm[-1] + edge]
    covered = covered_cycles(tm, cycles, ctx.settle_periods)
    if len(covered) < len(cycles):
        ctx.notes.append(
            f"condition at t = {cond.t_start_s:.3f} s: {len(cycles) - len(covered)} cycles left "
            "out for gaps in the thrust data"
        )
    cycles = covered
    if not cycles:
        ctx.notes.append(
            f"condition at t = {cond.t_start_s:.3f} s (omega = "
            f"{cond.angular_frequency_rad_s:.4g} rad/s, a0 = {cond.amplitude_rad:.4g} rad) "
            f"skipped: no whole cycle after {ctx.settle_periods:g} settle periods with thrust data"
        )
        return None
    t0, t1 = cycles[0].t_start_s, cycles[-1].t_end_s
    lo = max(int(np.searchsorted(tm, t0)) - 1, 0)
    hi = min(int(np.searchsorted(tm, t1)) + 1, tm.size)
    return _Window(cycles, t0, t1, tm[lo:hi], fm[lo:hi])


class _Measured(NamedTuple):
    mean: PeriodMean
    t: np.ndarray
    force: np.ndarray
    no_load: dict[str, Any] | None
    source: str
    zero: str


def _measured_mean(ctx: _Context, cond: Condition, win: _Window) -> _Measured | None:
    """The period mean over the settled cycles.

    On a corrected trial's samples where one covers them (the sweep's implementation), else on
    thrust/measured (with the rests' correction where the bag has rests).
    """
    label = f"condition at t = {cond.t_start_s:.3f} s"
    trial = covering_trial(ctx.trials, win.t0, win.t1)
    try:
        if trial is not None:
            if not trial.gain_n_per_v:
                ctx.notes.append(f"{label}: corrected trial {trial.trial} carries no gain: the "
                                 "zero's uncertainty is unknown and left out")
            mean, t, force, source = condition_thrust(ctx.trials, win.t, win.f, win.cycles)
            zero = (f"{source}: its start and end tares, the drift between them interpolated: "
                    f"+-{mean.systematic:.2g} N")
            return _Measured(mean, t, force, None, source, zero)
        if ctx.trials:
            ctx.notes.append(f"{label}: no corrected trial covers its settled cycles: measured "
                             "on thrust/measured")
        # Provisional samples (start zero only): the drift since that zero is not corrected;
        # its allowance, carried by the gauge's readings, is the systematic part.
        gauge = ctx.cols.gauge_sigma
        provisional = provisional_zero(gauge, win.t0, win.t1)
        sigma0, zero = provisional.sigma_n, provisional.basis
        force, no_load, source = win.f, None, "provisional"
        if ctx.rests:
            correction = correct_condition(cond, ctx.rests, win.t, win.f)
            if correction is None:
                ctx.notes.append(f"{label}: no rest before or after it: no no-load correction")
            else:
                force, no_load, source = correction.force_n, correction.info, "rests"
                sigma0 = correction.zero_sigma_n
                rests = len(correction.info["rests"])
                zero = (f"{rests} rest(s) of the bag" + (", the drift between them interpolated"
                        if correction.info["interpolated"] else ", drift not measured")
                        + f": +-{sigma0:.2g} N")
        return _Measured(period_mean(win.t, force, win.cycles, systematic_sigma=sigma0,
                                     sample_noise=True), win.t, force, no_load, source, zero)
    except CompareError as exc:
        ctx.notes.append(f"{label} skipped: {exc}")
        return None


def _recorded_checks(ctx: _Context, cond: Condition, win: _Window, ell: float
                     ) -> tuple[float | None, float | None]:
    """The live model's calL and the recorded prediction's period mean, where the bag has them."""
    recorded_ell = None
    if ctx.cols.model is not None:
        t_model, ell_model = ctx.cols.model
        sel = (t_model >= win.t0) & (t_model <= win.t1)
        if np.any(sel):
            recorded_ell = float(np.median(ell_model[sel]))
            if abs(recorded_ell / ell - 1.0) > CALL_MISMATCH:
                ctx.notes.append(
                    f"condition at t = {cond.t_start_s:.3f} s: the live model used calL = "
                    f"{recorded_ell:.4g} but the tail description gives {ell:.4g}; they "
                    "describe different tails"
                )
    recorded = None
    if ctx.cols.predicted is not None:
        tp, fp = ctx.cols.predicted
        sel = (tp >= win.t0 - cond.period_s) & (tp <= win.t1 + cond.period_s)
        if np.count_nonzero(sel) >= 2:
            try:
                recorded = period_mean(tp[sel], fp[sel], win.cycles).mean
            except CompareError as exc:
                ctx.notes.append(f"recorded prediction not compared at t = {win.t0:.3f} s: {exc}")
    return recorded_ell, recorded


def _prediction_shape(pred: Prediction, phase: float, t_s: float, length: float) -> TailShape:
    s, x, y = pred.shape_at(phase)
    return TailShape(t_s, s, x, y, source=pred.method, length_m=length)


def _shape_diff(a: TailShape, b: TailShape, length: float) -> float:
    try:
        return shape_difference(a, b, length_m=length, along="x")
    except ShapeError:
        return shape_difference(a, b, length_m=length, along="s")


class _Shapes(NamedTuple):
    frames: int
    mean_difference: float | None
    differences: dict[str, float]
    snapshots: tuple[ShapeSnapshot, ...]


def _shape_comparison(ctx: _Context, cond: Condition, win: _Window, pred: Prediction) -> _Shapes:
    """The Fig. 5 differences of the measured shapes against each theory, and Fig. 3 snapshots."""
    cond_shapes = [s for s in ctx.cols.shapes if win.t0 <= s.t_s <= win.t1]
    if not cond_shapes:
        return _Shapes(0, None, {}, ())
    length = ctx.tail.filament.length_m
    theories = {pred.method: pred}
    for other in ("linear", "nonlinear"):
        if other not in theories:
            try:
                theories[other] = ctx.prediction(cond, other)
            except ModelError as exc:
                ctx.notes.append(f"{other} shapes not compared at t = {win.t0:.3f} s: {exc}")
    phases = cond.phase_at(np.array([s.t_s for s in cond_shapes]))
    per_method: dict[str, list[float]] = {m: [] for m in theories}
    for shp, phase in zip(cond_shapes, phases, strict=True):
        for name, theory in theories.items():
            try:
                per_method[name].append(
                    _shape_diff(shp, _prediction_shape(theory, float(phase), shp.t_s, length),
                                length))
            except ShapeError:
                continue
    diffs = {f"E-{name}": float(np.mean(v)) for name, v in per_method.items() if v}
    if "linear" in theories and "nonlinear" in theories:
        grid = np.linspace(0.0, TWO_PI, 16, endpoint=False)
        diffs["linear-nonlinear"] = float(np.mean([
            _shape_diff(_prediction_shape(theories["linear"], ph, 0.0, length),
                        _prediction_shape(theories["nonlinear"], ph, 0.0, length), length)
            for ph in grid
        ]))
    snapshots = []
    for target in SHAPE_PHASES_RAD:
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (phases - target))))))
        snapshots.append(ShapeSnapshot(target, cond_shapes[j], float(phases[j]),
                                       {n: theories[n].shape_at(target) for n in theories}))
    frames = len(per_method[pred.method])
    mean = float(np.mean(per_method[pred.method])) if frames else None
    return _Shapes(frames, mean, diffs, tuple(snapshots))


def _analyze_condition(ctx: _Context, index: int, cond: Condition
                       ) -> tuple[ConditionResult, ConditionSeries] | None:
    win = _make_window(ctx, cond)
    if win is None:
        return None
    measured = _measured_mean(ctx, cond, win)
    if measured is None:
        return None
    try:
        pred = ctx.prediction(cond, ctx.method)
    except ModelError as exc:
        ctx.notes.append(f"condition at t = {cond.t_start_s:.3f} s skipped: model failed: {exc}")
        return None
    scene = ctx.tail.scene_under(cond.actuation())
    f_pred = np.interp(cond.phase_at(measured.t), pred.phases_rad, pred.force_n, period=TWO_PI)
    predicted = period_mean(measured.t, f_pred, win.cycles)
    inside = (measured.t >= win.t0) & (measured.t <= win.t1)
    rms = float(np.sqrt(np.mean((measured.force[inside] - f_pred[inside]) ** 2)))
    recorded_ell, recorded = _recorded_checks(ctx, cond, win, scene.dimensionless_length)
    shapes = _shape_comparison(ctx, cond, win, pred)
    scale = scene.force_scale_n
    m = measured.mean
    result = ConditionResult(
        index=index, source=cond.source, t_start_s=cond.t_start_s, t_end_s=cond.t_end_s,
        amplitude_rad=cond.amplitude_rad, angular_frequency_rad_s=cond.angular_frequency_rad_s,
        dimensionless_length=scene.dimensionless_length, cycles=m.cycles,
        measured_mean_force_n=m.mean, measured_mean_force_uncertainty_n=m.uncertainty,
        predicted_mean_force_n=predicted.mean, residual_mean_force_n=m.mean - predicted.mean,
        relative_mean_residual=relative_residual(m.mean, predicted.mean),
        measured_dimensionless_force=m.mean / scale,
        measured_dimensionless_force_uncertainty=m.uncertainty / scale,
        predicted_dimensionless_force=predicted.mean / scale, rms_instantaneous_residual_n=rms,
        method=pred.method, prediction_converged=pred.converged,
        prediction_message=pred.message, prediction_error_estimate=pred.error_estimate,
        recorded_predicted_mean_force_n=recorded, recorded_dimensionless_length=recorded_ell,
        base_angle_fit_rms_rad=cond.fit_rms_rad, shape_frames=shapes.frames,
        mean_shape_difference=shapes.mean_difference, shape_differences=shapes.differences,
        no_load=measured.no_load, thrust_source=measured.source,
        measured_mean_force_statistical_n=m.statistical,
        measured_mean_force_systematic_n=m.systematic,
        cycle_scatter_exceeds_noise=m.scatter_exceeds_noise,
        zero=measured.zero,
    )
    if m.scatter_exceeds_noise:
        ctx.notes.append(
            f"condition at t = {cond.t_start_s:.3f} s: its {m.cycles} cycle means scatter beyond "
            f"the samples' noise (p = {m.scatter_p_value:.2g}: not steady, or noise correlated "
            "over a cycle); their standard error is the statistical uncertainty")
    return result, ConditionSeries(measured.t, measured.force, f_pred, shapes.snapshots)


# -- the pipeline ----------------------------------------------------------------------------


def _paper_tail_note(tail: TailDescription) -> str:
    return (
        f"no tail description given: the paper's tail is assumed (L = "
        f"{tail.filament.length_m:g} m, A = {tail.filament.stiffness_n_m2:g} N m^2, xi_perp "
        f"= {tail.drag.xi_perp_pa_s:g} Pa s, xi_par = {tail.drag.xi_par_pa_s:g} Pa s); pass "
        "--tail FILE"
    )


def analyze_bag(
    path: str | Path,
    method: str = "auto",
    tail: TailDescription | None = None,
    progress: Progress | None = None,
    settle_periods: float = 2.0,
    tolerance: float = 0.01,
    theory_curves: bool = True,
    nonlinear_curve_points: int = 200,
    *,
    topics: TopicChoice | None = None,
    tare: bool = True,
    calibration: TailCalibration | None = None,
    every: int = 1,
    allow_damaged: bool = False,
) -> Summary:
    """Analyse a bag without DDS.

    Args:
        path: Bag directory, storage file, or ROS 1 ``.bag``.
        method: Model method for the predictions ("auto", "linear", "linear-fd", "nonlinear").
        tail: Tail and fluid; None assumes the paper's tail (and says so in ``notes``).
        progress: Called as ``progress(fraction, message)`` while the bag is read, its frames
            tracked and the predictions computed.
        settle_periods: Periods excluded as transients at the start of each condition.
        tolerance: Relative tolerance passed to the model.
        theory_curves: Compute the linear and nonlinear calF(calL) curves for Fig. 2.
        nonlinear_curve_points: Points of each nonlinear theory curve (periodic-orbit solver
            with continuation, about a millisecond each; >= 2).
        topics: Topic names, joint and thrust axis of another lab's bag.
        tare: Apply the no-load correction from the bag's rest segments.
        calibration: Tail calibration for tracking the camera frames (None: the bag's
            camera/tail_calibration topic if it has one, else no tracking).
        every: Track one camera frame in ``every``.
        allow_damaged: Analyse a salvaged copy of a damaged bag, reporting the losses.

    Returns:
        The summary.

    Raises:
        BagError: If the bag is missing, damaged (BagDamagedError), not closed, or lacks the
            measured thrust.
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
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    choice = topics or TopicChoice()
    notes: list[str] = []
    if tail is None:
        tail = paper_tail()
        notes.append(_paper_tail_note(tail))
    with readable_bag(path, allow_damaged) as (read_path, integrity), BagReader(read_path) as rd:
        if integrity.salvaged:
            notes.append(f"DAMAGED BAG analysed from a salvaged copy: {integrity.describe()}")
        if not integrity.verifiable and not rd.is_ros1:
            notes += integrity.notes
        roles = _make_topics(rd, choice, want_images=True)
        data = read_streams(rd, roles, choice, progress)
        if not rd.is_ros1:
            _check_counts(data, roles, integrity, allow_damaged, notes)
        shapes = tracked_shapes(rd, roles, calibration, every, progress, notes)
        trials = read_trials(rd, roles["corrected"], notes) if "corrected" in roles else []
    cols = _make_columns(data, roles, shapes)
    conditions, source_note = _make_conditions(data, roles, cols)
    notes.append(source_note)
    rests = _make_rests(conditions, cols, roles, tare, notes)
    ctx = _Context(tail, method, tolerance, settle_periods, cols, rests, notes, predict, trials)
    results: list[ConditionResult] = []
    series: list[ConditionSeries] = []
    for k, cond in enumerate(conditions):
        if progress is not None:
            progress(0.8 + 0.15 * k / max(len(conditions), 1), f"condition {k + 1}")
        done = _analyze_condition(ctx, len(results), cond)
        if done is not None:
            results.append(done[0])
            series.append(done[1])
    if not results:
        raise AnalysisError(
            f"bag {path}: no steady actuation condition with a whole settled cycle "
            f"({len(conditions)} condition(s) found); " + "; ".join(notes)
        )
    curves = _theory_curves(tail, results, tolerance, nonlinear_curve_points, notes) if (
        theory_curves) else {}
    if progress is not None:
        progress(1.0, "analysis done")
    return Summary(
        bag=str(path), method=method, tail=tail, conditions=tuple(results), topics=roles,
        notes=tuple(notes), theory_curves=curves, series=tuple(series),
        integrity=integrity.to_dict(),
        rests=tuple({"t_start_s": r.t_start_s, "t_end_s": r.t_end_s,
                     "mean_force_n": r.reading.zero_v, "uncertainty_n": r.reading.sem_v}
                    for r in rests),
    )


def _theory_curves(tail: TailDescription, results: list[ConditionResult], tolerance: float,
                   nonlinear_points: int, notes: list[str]) -> dict[str, dict[str, list[float]]]:
    """calF(calL) of the linear theory and, per amplitude, of the nonlinear one (Fig. 2)."""
    from robochlam_nodes.analysis.theory import theory_curves

    return theory_curves(tail, [r.amplitude_rad for r in results],
                         [r.dimensionless_length for r in results], tolerance, nonlinear_points,
                         notes)


def summary_json(summary: Summary) -> str:
    """The summary as JSON text (one object with a list "conditions")."""
    return dumps(summary.to_dict())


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
