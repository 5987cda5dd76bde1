"""The data a fit uses, per steady condition: period-mean thrust and the shape's first harmonic.

Conditions and settled cycles are found exactly as ``robochlam analyze`` finds them
(:mod:`robochlam_nodes.analysis.conditions`, :func:`robochlam_nodes.compare.cycles.settled_cycles`
after ``settle_periods``), from the recorded actuation or, without it, from the base angle of
actuator/joint_states.

Thrust: the period mean over the settled whole cycles, as ``robochlam analyze`` and
``robochlam sweep`` take it (:func:`robochlam_nodes.analysis.trials.condition_thrust`): on the
samples of the gauge node's drift-corrected trial where one covers the cycles (1-sigma: the
samples' measured noise and the zero's error of that trial's tares), else on thrust/measured
with the samples' measured noise only. Such provisional thrust rests on the start zero: its
error and the drift since it, as the gauge's readings carry them (``zero_sigma_n``,
:func:`with_zeros`), are not in the thrust's uncertainty but a nuisance of the fit common to the
conditions (with the bag's rests, the fit's offset and drift measure the zero instead). The
noise is measured per condition, so one settled cycle is enough.

Shapes (tail/shape/measured, or camera/image_raw tracked with the project's tracker and a tail
calibration): at arc-length stations ``s_k = f_k L`` (f = 0.2 ... 0.95) the lateral deflection
y (``tail_base``) of every valid frame of the settled cycles is fitted by least squares with
``c + Re[H e^{i phase}] + Re[H3 e^{3 i phase}]`` (phase = actuation phase at the frame stamp).
``H`` (complex, [m]) carries the amplitude ``|H|`` and phase ``arg H`` of the bending wave along
s; its standard errors come from the fit's residual scatter. The model's ``H`` is the same
first harmonic of the predicted shapes (:func:`prediction_harmonics`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robochlam_nodes.analysis.conditions import (
    Condition,
    conditions_from_base_angle,
)
from robochlam_nodes.analysis.trials import RecordedTrial, condition_thrust
from robochlam_nodes.compare.cycles import settled_cycles
from robochlam_nodes.compare.errors import CompareError
from robochlam_nodes.compare.means import covered_cycles
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Actuation
from robochlam_nodes.fit.errors import FitError, UnderdeterminedError
from robochlam_nodes.records import TailShape

if TYPE_CHECKING:
    from robochlam_nodes.bags.reader import BagReader

Progress = Callable[[float, str], None]

STATIONS = (0.2, 0.35, 0.5, 0.65, 0.8, 0.95)
"""Arc-length stations of the shape harmonics, as fractions of the tail length."""

MIN_FRAMES = 8
"""Valid frames a condition needs for its shape harmonics (5 coefficients per station)."""


@dataclass(frozen=True, slots=True)
class ShapeHarmonics:
    """First harmonic of the lateral deflection at arc-length stations.

    Attributes:
        s_m: Stations [m].
        value_m: Complex first harmonic H [m] (y = Re[H e^{i phase}] + ...).
        sigma_re_m: 1-sigma of Re H [m].
        sigma_im_m: 1-sigma of Im H [m].
        frames: Frames used.
    """

    s_m: np.ndarray
    value_m: np.ndarray
    sigma_re_m: np.ndarray
    sigma_im_m: np.ndarray
    frames: int


@dataclass(frozen=True, slots=True)
class ConditionData:
    """What one steady condition contributes to the fit.

    Attributes:
        amplitude_rad: a0 [rad].
        angular_frequency_rad_s: omega [rad/s].
        t_start_s: First settled cycle's start [s].
        t_end_s: Last settled cycle's end [s].
        cycles: Settled whole cycles.
        thrust_mean_n: Period-mean measured thrust [N] (gauge offset included).
        thrust_sigma_n: Its 1-sigma uncertainty [N].
        shapes: Shape harmonics, or None without (valid) shapes.
        thrust_source: The samples of the mean: "corrected trial N" or "provisional".
        model_sigma_n: The fit model's own systematic error of this thrust [N] (the method's
            resolution, and RFT's when the wire is known), included in ``thrust_sigma_n`` by
            the fit; 0 before.
        zero_sigma_n: 1-sigma of the gauge zero under provisional thrust at the condition's
            mid-time [N] (the start zero's error and the drift since it, from the gauge's
            readings: :func:`robochlam_nodes.analysis.no_load.provisional_zero`); not in
            ``thrust_sigma_n``: the fit carries it as a nuisance common to the conditions.
            0 when the zero is measured (a corrected trial: in ``thrust_sigma_n``) or unknown.
        zero: Which zero the thrust rests on, with its uncertainty (one line; "" unknown).
        harmonic_amplitudes_rad: The actuation's reported harmonics (a Scotch yoke's), empty
            for a sinusoid.
    """

    amplitude_rad: float
    angular_frequency_rad_s: float
    t_start_s: float
    t_end_s: float
    cycles: int
    thrust_mean_n: float
    thrust_sigma_n: float
    shapes: ShapeHarmonics | None
    thrust_source: str = "provisional"
    model_sigma_n: float = 0.0
    zero_sigma_n: float = 0.0
    zero: str = ""
    harmonic_amplitudes_rad: tuple[float, ...] = ()

    def actuation(self) -> Actuation:
        """The condition's base angle for the model (its harmonics included)."""
        return Actuation.reported(self.amplitude_rad, self.angular_frequency_rad_s,
                                  self.harmonic_amplitudes_rad)


@dataclass(frozen=True, slots=True)
class RestDatum:
    """A rest of the bag (the tail still): a no-load reading of the gauge.

    Attributes:
        t_s: Mid-time of the rest [s].
        mean_n: Mean force over it [N] (the gauge's zero then).
        sigma_n: Its 1-sigma uncertainty [N] (the samples' noise / sqrt(samples)).
    """

    t_s: float
    mean_n: float
    sigma_n: float


@dataclass(frozen=True, slots=True)
class FitData:
    """Everything a fit reads from a bag.

    Attributes:
        conditions: One entry per steady condition with settled cycles.
        notes: What was found, skipped and why.
        shape_source: Where shapes came from ("tail/shape/measured", "camera/image_raw
            (tracked)" or "none").
        frames_total: Shape frames (or images) inside the settled cycles.
        frames_valid: Of those, valid ones (tracked, inside the frame).
        rests: No-load readings from the bag's rests, when its thrust is not drift-corrected
            (the fit's gauge offset and drift are then fitted to them too).
    """

    conditions: tuple[ConditionData, ...]
    notes: tuple[str, ...]
    shape_source: str
    frames_total: int
    frames_valid: int
    rests: tuple[RestDatum, ...] = ()


def shape_harmonics(
    phases_rad: np.ndarray,
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    length_m: float,
    stations: Sequence[float] = STATIONS,
) -> ShapeHarmonics | None:
    """Least-squares first harmonic of y at the stations (module docstring).

    Args:
        phases_rad: Actuation phase of every frame [rad].
        frames: Per frame (s_m, y_m): arc length and lateral deflection samples.
        length_m: Tail length L [m].
        stations: Station fractions of L.

    Returns:
        The harmonics at the stations every frame reaches, or None with fewer than
        :data:`MIN_FRAMES` frames reaching the first station.
    """
    s_k = np.asarray(stations, dtype=float) * length_m
    rows = np.full((len(frames), s_k.size), np.nan)
    for j, (s, y) in enumerate(frames):
        s = np.asarray(s, dtype=float)
        reach = s_k <= s[-1] + 1e-9
        rows[j, reach] = np.interp(s_k[reach], s, np.asarray(y, dtype=float))
    ph = np.asarray(phases_rad, dtype=float)
    design = np.column_stack(
        [np.ones_like(ph), np.cos(ph), np.sin(ph), np.cos(3 * ph), np.sin(3 * ph)]
    )
    keep_s, values, sig_re, sig_im = [], [], [], []
    used = 0
    for k in range(s_k.size):
        ok = np.isfinite(rows[:, k])
        if np.count_nonzero(ok) < MIN_FRAMES:
            continue
        x = design[ok]
        coef, *_ = np.linalg.lstsq(x, rows[ok, k], rcond=None)
        resid = rows[ok, k] - x @ coef
        dof = max(int(np.count_nonzero(ok)) - x.shape[1], 1)
        var = float(resid @ resid) / dof
        cov = var * np.linalg.inv(x.T @ x)
        # y = ... + a cos + b sin = Re[(a - i b) e^{i phase}]
        values.append(complex(coef[1], -coef[2]))
        sig_re.append(math.sqrt(max(cov[1, 1], 0.0)))
        sig_im.append(math.sqrt(max(cov[2, 2], 0.0)))
        keep_s.append(s_k[k])
        used = max(used, int(np.count_nonzero(ok)))
    if not keep_s:
        return None
    return ShapeHarmonics(
        np.array(keep_s), np.array(values), np.array(sig_re), np.array(sig_im), used
    )


def prediction_harmonics(pred: Prediction, s_m: np.ndarray) -> np.ndarray:
    """First harmonic H(s) [m] of a prediction's lateral deflection at ``s_m`` (complex).

    ``H = (2 / M) sum_j y(phase_j) e^{-i phase_j}`` over the prediction's uniform phases.
    """
    ph = pred.phases_rad
    h = (2.0 / ph.size) * (np.exp(-1j * ph) @ pred.y_m)
    s = pred.s_m
    return np.interp(s_m, s, h.real) + 1j * np.interp(s_m, s, h.imag)


def _track_images(
    reader: BagReader, topic: str, calibration: Any, progress: Progress | None
) -> list[TailShape]:
    """Valid tracked shapes of every image (invalid frames counted as shapes with valid=False)."""
    from robochlam_nodes.bags.messages import stamp_seconds
    from robochlam_nodes.vision.images import frame_from_image
    from robochlam_nodes.vision.tracker import TailTracker

    tracker = TailTracker(calibration)
    total = reader.topics()[topic].count or 1
    out: list[TailShape] = []
    for k, item in enumerate(reader.messages([topic])):
        result = tracker.track(frame_from_image(item.msg), stamp_seconds(item.msg.header.stamp))
        out.append(result.shape)
        if progress is not None and k % 50 == 0:
            progress(0.5 * k / total, f"tracking image {k}/{total}")
    return out


def collect_conditions(
    conditions: Sequence[Condition],
    tm: np.ndarray,
    fm: np.ndarray,
    shapes: Sequence[TailShape],
    length_m: float,
    settle_periods: float,
    notes: list[str],
    all_frames: Sequence[float] | None = None,
    trials: Sequence[RecordedTrial] = (),
) -> tuple[list[ConditionData], int, int]:
    """Per condition: settled cycles, period-mean thrust and shape harmonics.

    Args:
        conditions: Steady conditions (:mod:`robochlam_nodes.analysis.conditions`).
        tm: Thrust stamps [s], increasing; ``fm`` the thrust [N].
        fm: Measured thrust [N].
        shapes: Valid shape frames, by stamp.
        length_m: Tail length [m].
        settle_periods: Periods excluded after each condition's start.
        notes: Appended with what was skipped and why.
        all_frames: Stamps of every frame, valid or not (for the valid fraction).
        trials: The bag's corrected trials (their samples replace thrust/measured where they
            cover a condition).

    Returns:
        (condition data, frames in the settled cycles, valid frames among them).
    """
    frames = list(all_frames) if all_frames is not None else [s.t_s for s in shapes]
    frames_total = frames_valid = 0
    out: list[ConditionData] = []
    if tm.size < 2:
        return out, 0, 0
    for cond in conditions:
        wraps = cond.wrap_times()
        cycles = settled_cycles(wraps, cond.t_start_s, cond.period_s, settle_periods)
        # A cycle's ends may lie a sample interval outside the thrust samples (an extrapolated
        # wrap); interval_mean still asks 90 % of the cycle covered.
        edge = 0.01 * cond.period_s
        cycles = [c for c in cycles if c.t_start_s >= tm[0] - edge and c.t_end_s <= tm[-1] + edge]
        label = (f"condition at t = {cond.t_start_s:.3f} s (omega = "
                 f"{cond.angular_frequency_rad_s:.4g} rad/s, a0 = {cond.amplitude_rad:.4g} rad)")
        covered = covered_cycles(tm, cycles, settle_periods)
        if len(covered) < len(cycles):
            notes.append(f"{label}: {len(cycles) - len(covered)} cycles left out for gaps in the "
                         "thrust data")
        cycles = covered
        if not cycles:
            notes.append(f"{label} skipped: no whole cycle after {settle_periods:g} settle periods")
            continue
        t0, t1 = cycles[0].t_start_s, cycles[-1].t_end_s
        try:
            mean, _, _, source = condition_thrust(trials, tm, fm, cycles)
        except CompareError as exc:
            notes.append(f"{label} skipped: {exc}")
            continue
        sigma = mean.uncertainty
        if not sigma > 0.0:
            notes.append(f"{label} skipped: its thrust samples are too few to measure their "
                         "noise (record at a higher rate or longer)")
            continue
        if mean.scatter_exceeds_noise:
            notes.append(f"{label}: its cycle means scatter beyond the samples' noise (p = "
                         f"{mean.scatter_p_value:.2g}): their standard error is its uncertainty")
        frames_total += sum(1 for t in frames if t0 <= t <= t1)
        inside = [s for s in shapes if t0 <= s.t_s <= t1]
        frames_valid += len(inside)
        harm = None
        if len(inside) >= MIN_FRAMES:
            phases = cond.phase_at(np.array([s.t_s for s in inside]))
            harm = shape_harmonics(phases, [(s.s_m, s.y_m) for s in inside], length_m)
        elif frames:
            notes.append(f"{label}: {len(inside)} valid shape frames (< {MIN_FRAMES}), thrust only")
        out.append(
            ConditionData(
                amplitude_rad=cond.amplitude_rad,
                angular_frequency_rad_s=cond.angular_frequency_rad_s,
                harmonic_amplitudes_rad=cond.harmonic_amplitudes_rad,
                t_start_s=t0,
                t_end_s=t1,
                cycles=len(cycles),
                thrust_mean_n=mean.mean,
                thrust_sigma_n=sigma,
                shapes=harm,
                thrust_source=source,
            )
        )
    return out, frames_total, frames_valid


def read_bag(
    path: str | Path,
    length_m: float,
    calibration: Any = None,
    settle_periods: float = 2.0,
    progress: Progress | None = None,
) -> FitData:
    """Read the steady conditions, their thrust and their shape harmonics from a bag.

    Args:
        path: Bag directory or file.
        length_m: Tail length L [m] (sets the stations).
        calibration: A :class:`~robochlam_nodes.vision.calibration.TailCalibration`; needed
            only when the shapes must be tracked from camera/image_raw.
        settle_periods: Periods excluded as transients at the start of each condition.
        progress: ``progress(fraction, message)``.

    Returns:
        The fit data.

    Raises:
        BagError: If the bag cannot be read.
        FitError: Without thrust or actuation topics, or without any usable condition.
        UnderdeterminedError: When images are present but no calibration is given.
    """
    # Imported here: reading bags loads rosbags and the offline analysis (~8 MB), which the
    # live estimator (this module's FitData and collect_conditions) never needs.
    from robochlam_nodes.analysis.analyze import (
        T_ACTUATION,
        T_CORRECTED,
        T_GAUGE,
        T_IMAGE,
        T_JOINTS,
        T_MEASURED,
        T_SHAPE,
        TopicChoice,
        _check_forward,
        _sorted_columns,
        gauge_columns,
        read_streams,
        recorded_conditions,
    )
    from robochlam_nodes.analysis.trials import read_trials
    from robochlam_nodes.bags.integrity import require_intact
    from robochlam_nodes.bags.reader import BagReader

    notes: list[str] = []
    integrity = require_intact(path)
    if integrity is not None and not integrity.verifiable:
        notes += integrity.notes
    with BagReader(path) as reader:
        roles: dict[str, str] = {}
        for role, spec in (
            ("measured", T_MEASURED),
            ("actuation", T_ACTUATION),
            ("joint_states", T_JOINTS),
            ("gauge", T_GAUGE),
            ("shape", T_SHAPE),
        ):
            topic = reader.find_topic(*spec)
            if topic is not None and reader.topics()[topic].count > 0:
                roles[role] = topic
        if "measured" not in roles:
            raise FitError(
                f"bag {path} has no {T_MEASURED[1]} topic ending in '{T_MEASURED[0]}' with "
                "messages: the thrust cannot be fitted"
            )
        if "actuation" not in roles and "joint_states" not in roles:
            raise FitError(
                f"bag {path} holds neither {T_ACTUATION[0]} nor {T_JOINTS[0]}: the actuation "
                "cannot be known"
            )
        image_topic = reader.find_topic(*T_IMAGE)
        data = read_streams(reader, roles, TopicChoice(), progress)
        corrected = reader.find_topic(*T_CORRECTED)
        trials = read_trials(reader, corrected, notes) if corrected is not None else []
        shapes = sorted(data.shapes, key=lambda s: s.t_s)
        tracked: list[TailShape] = []
        shape_source = "tail/shape/measured" if shapes else "none"
        if not shapes and image_topic is not None and reader.topics()[image_topic].count > 0:
            if calibration is None:
                raise UnderdeterminedError(
                    f"bag {path} has camera images ({image_topic}) but no tail/shape/measured: "
                    "pass --calibration FILE to track them (without shapes stiffness and drag "
                    "cannot be separated)"
                )
            tracked = _track_images(reader, image_topic, calibration, progress)
            shapes = sorted((s for s in tracked if s.valid), key=lambda s: s.t_s)
            shape_source = "camera/image_raw (tracked)"
    _check_forward(data.measured, roles["measured"])
    if "actuation" in roles:
        conditions: list[Condition] = recorded_conditions(data)
        notes.append(f"conditions from the recorded actuation ({roles['actuation']})")
    else:
        t, ang = _sorted_columns(data.joints, 2)
        conditions = conditions_from_base_angle(t, ang)
        notes.append(f"conditions fitted to the base angle of {roles['joint_states']}")
    tm, fm = _sorted_columns(data.measured, 2)
    out, frames_total, frames_valid = collect_conditions(
        conditions, tm, fm, shapes, length_m, settle_periods, notes,
        all_frames=[s.t_s for s in (tracked or shapes)], trials=trials,
    )
    out = with_zeros(out, gauge_columns(data))
    sources = sorted({c.thrust_source for c in out})
    notes.append("thrust from " + ", ".join(sources))
    rests: list[RestDatum] = []
    if "provisional" in sources:
        from robochlam_nodes.analysis.no_load import find_rests

        joints = _sorted_columns(data.joints, 2) if data.joints else (None, None)
        rests = [RestDatum(0.5 * (r.t_start_s + r.t_end_s), r.reading.zero_v, r.reading.sem_v)
                 for r in find_rests(conditions, tm, fm, *joints)]
        notes.append(f"{len(rests)} rest(s) of the bag as no-load readings of the gauge's offset "
                     "and drift" if rests else "no rest (still tail) in the bag: the gauge's "
                     "drift cannot be measured; a constant offset is fitted")
    if not out:
        raise FitError(f"bag {path}: no steady condition with settled whole cycles; " +
                       "; ".join(notes))
    return FitData(tuple(out), tuple(notes), shape_source, frames_total, frames_valid,
                   tuple(rests))


def with_zeros(conditions: Sequence[ConditionData], gauge: Any) -> list[ConditionData]:
    """The conditions with the zero their thrust rests on (``zero``, ``zero_sigma_n``).

    Args:
        conditions: Conditions of :func:`collect_conditions`.
        gauge: The bag's gauge readings (``analysis.analyze.GaugeColumns``: stamps, per-sample
            uncertainty, trial) or None without strain_gauge/reading.
    """
    from robochlam_nodes.analysis.no_load import provisional_zero

    out = []
    for cond in conditions:
        if cond.thrust_source != "provisional":
            out.append(dataclasses.replace(
                cond, zero=f"{cond.thrust_source}: its start and end tares, the drift between "
                "them interpolated (in the thrust's uncertainty)"))
            continue
        zero = provisional_zero(gauge, cond.t_start_s, cond.t_end_s)
        out.append(dataclasses.replace(cond, zero_sigma_n=zero.sigma_n, zero=zero.basis))
    return out


def check_determined(data: FitData, fit_offset: bool = True) -> None:
    """Raise when the data cannot determine stiffness, drag and gauge offset together.

    Raises:
        UnderdeterminedError: With one condition only (the gauge offset and the thrust scale
            are then one number), without any shape harmonics (thrust alone fixes only
            sqrt(A xi_perp), not A / xi_perp), or when most frames are invalid (tail out of
            frame or not tracked).
    """
    if not data.conditions:
        raise UnderdeterminedError("no steady condition with settled whole cycles")
    if fit_offset and len(data.conditions) < 2:
        raise UnderdeterminedError(
            f"one condition only ({len(data.conditions)} steady condition with settled cycles): "
            "the gauge offset cannot be told from the thrust scale; record at least two "
            "frequencies"
        )
    with_shapes = [c for c in data.conditions if c.shapes is not None]
    if data.frames_total > 0 and data.frames_valid < 0.5 * data.frames_total:
        raise UnderdeterminedError(
            f"the tail is out of frame or not tracked: only {data.frames_valid} of "
            f"{data.frames_total} frames in the settled cycles are valid ({data.shape_source})"
        )
    if not with_shapes:
        if data.shape_source == "none":
            raise UnderdeterminedError(
                "no shapes: the bag has neither tail/shape/measured nor camera/image_raw, and "
                "thrust alone determines only sqrt(A xi_perp), not A and xi_perp separately"
            )
        raise UnderdeterminedError(
            f"no condition has enough valid shape frames (>= {MIN_FRAMES}) from "
            f"{data.shape_source}: stiffness and drag cannot be separated"
        )


__all__ = [
    "STATIONS",
    "ConditionData",
    "FitData",
    "RestDatum",
    "ShapeHarmonics",
    "check_determined",
    "collect_conditions",
    "prediction_harmonics",
    "read_bag",
    "shape_harmonics",
    "with_zeros",
]
