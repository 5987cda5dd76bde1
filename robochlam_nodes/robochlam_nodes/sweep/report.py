"""The sweep's result: predictions per point, summary.json, the calF maximum and the figures.

Predictions are for the nominal tail description (no free parameter, as in the paper's Fig. 2):
the closed-form small-slope theory (``linear``), the nonlinear eqs. 5-6 (``nonlinear``) and the
method asked for (``auto`` by default), whose mean force gives the residual.

Figures: each run segment's bag is read back by :func:`robochlam_nodes.analysis.analyze_bag`
(which finds the actuation conditions, the settled cycles and the recorded tail shapes), with
the sweep's settle time; its condition results are matched to the sweep's points by their
RUNNING start before :func:`robochlam_nodes.analysis.plots.write_figures` draws the paper's
Fig. 2 (calF vs calL with theory curves and error bars), Fig. 3 (shapes at four phases) and
Fig. 5 (shape differences) equivalents, plus the force-time plot.

One answer: the sweep's mean of a point and the analysis' of its condition are the same
implementation (:func:`robochlam_nodes.rig.strain_gauge.trial_period_mean` over the corrected
trial's samples and the same whole cycles), so ``robochlam analyze`` of the bag reproduces the
summary. The analysis' value is kept per point (``analyzed_mean_force_n``, its uncertainty, its
cycles and ``analyzed_thrust_source``), with ``analysis_difference_sigma`` = (analysed - sweep)
/ the sweep's uncertainty; a note says why where they differ (other samples, other cycles).

The calF maximum: the vertex of the parabola through the largest measured calF and its two
neighbours in calL (only when the largest is not at an end of the sweep), and the maxima of the
linear and nonlinear theory curves (bounded scalar search).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from robochlam_nodes.analysis.analyze import analyze_bag
from robochlam_nodes.analysis.jsonio import write_json
from robochlam_nodes.analysis.records import ConditionResult, ConditionSeries, Summary
from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.analysis.theory import theory_curves as _shared_theory_curves
from robochlam_nodes.compare.means import relative_residual
from robochlam_nodes.ehd import linear
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Actuation, omega_for_dimensionless_length
from robochlam_nodes.sweep.errors import SweepError
from robochlam_nodes.sweep.plan import SweepPlan
from robochlam_nodes.sweep.protocol import PointMeasurement

SUMMARY_FILE = "summary.json"
#: The paper's location of the maximum of calF (Fig. 2), for comparison.
PAPER_CALL_MAX = 2.1
Progress = Callable[[float, str], None]


@dataclasses.dataclass(frozen=True, slots=True)
class PointPredictions:
    """The model's mean thrust for one point [N] (nominal tail)."""

    linear: Prediction
    nonlinear: Prediction
    chosen: Prediction


def predict_point(
    plan: SweepPlan, omega: float, harmonics: Sequence[float] = ()
) -> PointPredictions:
    """Linear, nonlinear and the plan's method for one angular frequency [rad/s].

    ``harmonics``: the actuation's reported harmonic amplitudes (a Scotch yoke's), if any.
    """
    s = plan.settings
    scene = plan.tail.scene_under(Actuation.reported(s.amplitude_rad, omega, harmonics))
    lin = predict(scene, method="linear", tolerance=s.tolerance)
    nonlin = predict(scene, method="nonlinear", tolerance=s.tolerance)
    if s.method == "linear":
        chosen = lin
    elif s.method == "nonlinear":
        chosen = nonlin
    else:
        chosen = predict(scene, method=s.method, tolerance=s.tolerance)
    return PointPredictions(lin, nonlin, chosen)


def parabola_vertex(x: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """Vertex (x, y) of the parabola through the largest y and its two neighbours in x.

    Returns None with fewer than three points, when the largest is at an end, or when the three
    points do not make a downward parabola.
    """
    order = np.argsort(x)
    xs, ys = np.asarray(x, dtype=float)[order], np.asarray(y, dtype=float)[order]
    if xs.size < 3:
        return None
    k = int(np.argmax(ys))
    if k == 0 or k == xs.size - 1:
        return None
    coef = np.polyfit(xs[k - 1:k + 2], ys[k - 1:k + 2], 2)
    if not coef[0] < 0.0:
        return None
    xv = -coef[1] / (2.0 * coef[0])
    return float(xv), float(np.polyval(coef, xv))


def theory_maximum(plan: SweepPlan, method: str, bounds: tuple[float, float] = (1.2, 3.5)
                   ) -> tuple[float, float]:
    """The calL and calF of the maximum of a theory curve (the plan's tail and amplitude)."""
    if method == "linear":
        res = minimize_scalar(lambda e: -float(linear.universal_force(e)), bounds=bounds,
                              method="bounded", options={"xatol": 1e-4})
    else:
        tail, s = plan.tail, plan.settings

        def neg(ell: float) -> float:
            omega = omega_for_dimensionless_length(ell, tail.filament, tail.drag)
            return -predict(tail.scene(s.amplitude_rad, omega), method=method,
                            tolerance=s.tolerance).dimensionless_force

        res = minimize_scalar(neg, bounds=bounds, method="bounded", options={"xatol": 2e-3})
    return float(res.x), float(-res.fun)


def theory_curves(
    tail: TailDescription, amplitude_rad: float, ells: list[float], tolerance: float,
    nonlinear_points: int = 200,
) -> dict[str, dict[str, list[float]]]:
    """calF(calL) of the linear theory (universal) and of the nonlinear one at a0 (Fig. 2)."""
    return _shared_theory_curves(tail, [amplitude_rad], ells, tolerance, nonlinear_points)


def _analyzed(plan: SweepPlan, folder: Path, segments: list[str],
              points: list[PointMeasurement], notes: list[str]
              ) -> dict[int, tuple[ConditionResult, ConditionSeries]]:
    """Per point index: the analysis condition of its bag and its plotted series."""
    s = plan.settings
    out: dict[int, tuple[ConditionResult, ConditionSeries]] = {}
    for seg_index, rel in enumerate(segments):
        mine = [m for m in points if m.segment == seg_index]
        if not mine:
            continue
        bag = folder / rel
        summary = analyze_bag(bag, method=s.method, tail=plan.tail,
                              settle_periods=s.settle_periods, tolerance=s.tolerance,
                              theory_curves=False)
        for cond, series in zip(summary.conditions, summary.series, strict=True):
            match = [m for m in mine
                     if abs(cond.t_start_s - m.t_running_s) < 0.25 * m.point.period_s]
            if not match:
                continue  # a point abandoned by an interruption
            m = match[0]
            if not cond.thrust_source.startswith("corrected trial"):
                notes.append(f"point {m.point.index}: the analysis of {rel} found no corrected "
                             f"trial over it and averaged {cond.thrust_source} samples (drift "
                             "not corrected the same way): its mean differs from the sweep's")
            elif cond.cycles != m.cycles:
                notes.append(f"point {m.point.index}: the analysis of {rel} averaged "
                             f"{cond.cycles} cycle(s), the sweep {m.cycles} (the recorded phase "
                             "shows other whole cycles): the means differ by that")
            out[m.point.index] = (cond, series)
        missing = [m.point.index for m in mine if m.point.index not in out]
        if missing:
            notes.append(f"{rel}: the analysis found no condition for point(s) {missing}")
    return out


def build_summary(
    plan: SweepPlan,
    folder: str | Path,
    segments: list[str],
    points: list[PointMeasurement],
    backend: dict[str, Any],
    wall_time_s: float | None = None,
    figures: bool = True,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Predict, compare, locate the calF maximum, write summary.json and the figures.

    Args:
        plan: The plan.
        folder: The sweep folder (bags under it; summary.json and PNGs are written into it).
        segments: Bag directories of the run segments, relative to ``folder``.
        points: Every finished point (each index once).
        backend: Description of the backend (JSON-ready), copied into the summary.
        wall_time_s: Wall time of the measuring runs [s], if known.
        figures: Also analyse the bags and draw the figures.
        progress: Optional ``progress(fraction, message)``.

    Returns:
        The summary (as written to summary.json).

    Raises:
        SweepError: If ``points`` is empty.
    """
    folder = Path(folder)
    if not points:
        raise SweepError("no finished point to report")
    s = plan.settings
    points = sorted(points, key=lambda m: m.point.index)
    notes: list[str] = []
    rows: list[dict[str, Any]] = []
    for k, m in enumerate(points):
        if progress is not None:
            progress(k / len(points), f"predicting point {m.point.index + 1}")
        omega = m.point.angular_frequency_rad_s
        scene = plan.tail.scene_under(m.actuation(s.amplitude_rad))
        pred = predict_point(plan, omega, m.harmonic_amplitudes_rad)
        scale = scene.force_scale_n
        residual = m.mean_force_n - pred.chosen.mean_force_n
        rel = relative_residual(m.mean_force_n, pred.chosen.mean_force_n)
        rows.append({
            "index": m.point.index,
            "angular_frequency_rad_s": omega,
            "amplitude_rad": s.amplitude_rad,
            "dimensionless_length": scene.dimensionless_length,
            "cycles": m.cycles,
            "measured_mean_force_n": m.mean_force_n,
            "measured_mean_force_uncertainty_n": m.mean_force_uncertainty_n,
            "provisional_mean_force_n": m.provisional_mean_force_n,
            "linear_mean_force_n": pred.linear.mean_force_n,
            "nonlinear_mean_force_n": pred.nonlinear.mean_force_n,
            "predicted_method": pred.chosen.method,
            "predicted_mean_force_n": pred.chosen.mean_force_n,
            "predicted_error_estimate": pred.chosen.error_estimate,
            "residual_mean_force_n": residual,
            "relative_residual": rel,
            "measured_dimensionless_force": m.mean_force_n / scale,
            "measured_dimensionless_force_uncertainty": m.mean_force_uncertainty_n / scale,
            "linear_dimensionless_force": pred.linear.dimensionless_force,
            "nonlinear_dimensionless_force": pred.nonlinear.dimensionless_force,
            "predicted_dimensionless_force": pred.chosen.dimensionless_force,
            "residual_dimensionless_force": residual / scale,
            "drift_v": m.drift_v,
            "measurement": m.to_dict(),
        })
    ells = np.array([r["dimensionless_length"] for r in rows])
    cal_f = np.array([r["measured_dimensionless_force"] for r in rows])
    vertex = parabola_vertex(ells, cal_f)
    if vertex is None:
        notes.append("the largest measured calF is at an end of the sweep (or fewer than three "
                     "points): its maximum is not bracketed")
    maximum: dict[str, Any] = {
        "paper_dimensionless_length": PAPER_CALL_MAX,
        "measured_parabola": None if vertex is None else {
            "dimensionless_length": vertex[0], "dimensionless_force": vertex[1]},
        "largest_measured": {"index": int(rows[int(np.argmax(cal_f))]["index"]),
                             "dimensionless_length": float(ells[int(np.argmax(cal_f))]),
                             "dimensionless_force": float(np.max(cal_f))},
    }
    for name in ("linear", "nonlinear"):
        ell_max, f_max = theory_maximum(plan, name)
        maximum[f"{name}_theory"] = {"dimensionless_length": ell_max, "dimensionless_force": f_max}
    summary: dict[str, Any] = {
        "plan": plan.to_dict(),
        "backend": backend,
        "segments": list(segments),
        "points": rows,
        "maximum": maximum,
        "wall_time_s": wall_time_s,
        "figures": [],
        "notes": notes,
    }
    if figures:
        if progress is not None:
            progress(0.8, "analysing the bags, drawing the figures")
        summary["figures"] = _figures(plan, folder, segments, points, rows, notes)
    for r in rows:
        for key in ("analyzed_mean_force_n", "analyzed_mean_force_uncertainty_n",
                    "analyzed_thrust_source", "analysis_difference_sigma"):
            r.setdefault(key, None)
    _write_json(folder / SUMMARY_FILE, summary)
    if progress is not None:
        progress(1.0, "report written")
    return summary


def _figures(plan: SweepPlan, folder: Path, segments: list[str], points: list[PointMeasurement],
             rows: list[dict[str, Any]], notes: list[str]) -> list[str]:
    from robochlam_nodes.analysis.plots import write_figures

    analyzed = _analyzed(plan, folder, segments, points, notes)
    conditions: list[ConditionResult] = []
    series: list[ConditionSeries] = []
    for row in rows:
        if row["index"] not in analyzed:
            continue
        cond, seg = analyzed[row["index"]]
        row["analyzed_mean_force_n"] = cond.measured_mean_force_n
        row["analyzed_mean_force_uncertainty_n"] = cond.measured_mean_force_uncertainty_n
        row["analyzed_thrust_source"] = cond.thrust_source
        row["analysis_difference_sigma"] = (
            (cond.measured_mean_force_n - row["measured_mean_force_n"])
            / row["measured_mean_force_uncertainty_n"])
        row["analyzed_cycles"] = cond.cycles
        row["shape_frames"] = cond.shape_frames
        row["shape_differences"] = dict(cond.shape_differences)
        conditions.append(dataclasses.replace(
            cond,
            index=len(conditions),
            measured_mean_force_n=row["measured_mean_force_n"],
            measured_mean_force_uncertainty_n=row["measured_mean_force_uncertainty_n"],
            residual_mean_force_n=row["measured_mean_force_n"] - cond.predicted_mean_force_n,
            relative_mean_residual=relative_residual(row["measured_mean_force_n"],
                                                     cond.predicted_mean_force_n),
            measured_dimensionless_force=row["measured_dimensionless_force"],
            measured_dimensionless_force_uncertainty=row[
                "measured_dimensionless_force_uncertainty"],
        ))
        series.append(seg)
    if not conditions:
        notes.append("no figure drawn: the analysis matched no point")
        return []
    summary = Summary(
        bag=", ".join(segments), method=plan.settings.method, tail=plan.tail,
        conditions=tuple(conditions), topics={}, notes=tuple(notes),
        theory_curves=theory_curves(plan.tail, plan.settings.amplitude_rad,
                                    [r["dimensionless_length"] for r in rows],
                                    plan.settings.tolerance),
        series=tuple(series),
    )
    return write_figures(summary, folder)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    write_json(path, data, indent=2)


def load_summary(folder: str | Path) -> dict[str, Any]:
    """Read a sweep folder's summary.json."""
    path = Path(folder) / SUMMARY_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepError(f"cannot read {path}: {exc}") from None



def summary_text(summary: dict[str, Any]) -> str:
    """A few human-readable lines of a summary (one per point, then the maximum)."""
    lines = []
    for r in summary["points"]:
        lines.append(
            f"point {r['index']}: omega {r['angular_frequency_rad_s']:.4g} rad/s, calL "
            f"{r['dimensionless_length']:.3f}: <F> {r['measured_mean_force_n']:.4e} +- "
            f"{r['measured_mean_force_uncertainty_n']:.1e} N, calF "
            f"{r['measured_dimensionless_force']:.4f} (linear {r['linear_dimensionless_force']:.4f}"
            f", nonlinear {r['nonlinear_dimensionless_force']:.4f}), residual "
            f"{r['relative_residual']:+.1%} vs {r['predicted_method']}"
        )
    mx = summary["maximum"]
    par = mx["measured_parabola"]
    lines.append(
        "calF maximum: measured "
        + ("not bracketed" if par is None else f"calL {par['dimensionless_length']:.3f}")
        + f", nonlinear theory calL {mx['nonlinear_theory']['dimensionless_length']:.3f}, "
        f"linear theory calL {mx['linear_theory']['dimensionless_length']:.3f} (paper: "
        f"{mx['paper_dimensionless_length']})"
    )
    lines.extend(f"note: {n}" for n in summary["notes"])
    return "\n".join(lines)
