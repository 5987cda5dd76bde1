"""Figures of the analysis report (matplotlib's object API, no pyplot state, no display).

* ``force_time.png``: measured and predicted thrust against time, settled cycles of each
  condition;
* ``mean_force_vs_L.png``: calF against calL, measurements with one-sigma error bars and the
  linear and nonlinear theory curves (the paper's Fig. 2);
* ``tail_shapes.png``: measured tail shapes at four phases against the theories (Fig. 3), when
  the bag has shapes;
* ``shape_differences.png``: time-averaged Fig. 5 differences per condition, when it has shapes.

A damaged bag analysed with ``--allow-damaged`` gets its losses printed in red under every
figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from robochlam_nodes.analysis.records import Summary

_MAX_PLOT_POINTS = 20000


def _thin(t: np.ndarray, *ys: np.ndarray) -> tuple[np.ndarray, ...]:
    step = max(1, t.size // _MAX_PLOT_POINTS)
    return (t[::step], *(y[::step] for y in ys))


def damage_text(summary: Summary) -> str | None:
    """The losses of a damaged bag, for a figure's footer (None for an intact bag)."""
    integrity = summary.integrity
    if not integrity or integrity.get("ok", True):
        return None
    lost = integrity.get("lost_messages") or {}
    text = "DAMAGED BAG: " + "; ".join(integrity.get("problems") or [])
    if lost:
        text += " | lost: " + ", ".join(f"{n} on {t}" for t, n in sorted(lost.items()))
    return text


def _save(fig: Figure, summary: Summary, path: Path) -> None:
    if (text := damage_text(summary)) is not None:
        fig.text(0.01, 0.005, text[:300], fontsize=6, color="tab:red", wrap=True, va="bottom")
    fig.savefig(path, dpi=110)


def force_time(summary: Summary, path: Path) -> None:
    """Measured vs predicted thrust over time."""
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.add_subplot()
    segments = summary.series
    # Epoch stamps (1.8e9 s) would push the axis into an offset: time from the first sample.
    t0 = min((float(seg.t[0]) for seg in segments if len(seg.t)), default=0.0)
    for k, seg in enumerate(segments):
        t, m, p = _thin(seg.t, seg.measured, seg.predicted)
        ax.plot(t - t0, m, color="tab:blue", lw=0.8, label="measured" if k == 0 else None)
        ax.plot(t - t0, p, "--", color="k", lw=1.0, label="predicted" if k == 0 else None)
    ax.set_xlabel(f"time [s] from t = {t0:.3f} s")
    ax.set_ylabel("thrust [N] (swimmer_body +x)")
    ax.set_title(f"thrust, settled cycles ({summary.conditions[0].method})")
    ax.legend(loc="upper right")
    _save(fig, summary, path)


def mean_force_vs_length(summary: Summary, path: Path) -> None:
    """CalF against calL with error bars and theory curves (paper Fig. 2)."""
    fig = Figure(figsize=(6, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for name, curve in summary.theory_curves.items():
        style = "-" if name == "linear" else "--"
        ax.plot(curve["dimensionless_length"], curve["dimensionless_force"], style, label=name)
    ells = [c.dimensionless_length for c in summary.conditions]
    ax.errorbar(
        ells,
        [c.measured_dimensionless_force for c in summary.conditions],
        yerr=[c.measured_dimensionless_force_uncertainty for c in summary.conditions],
        fmt="o", color="k", capsize=3, label="measured",
    )
    ax.plot(ells, [c.predicted_dimensionless_force for c in summary.conditions], "x",
            color="tab:red", label="predicted (per condition)")
    ax.set_xlabel(r"dimensionless length $\mathcal{L}$")
    ax.set_ylabel(r"dimensionless mean force $\mathcal{F}$")
    ax.legend()
    _save(fig, summary, path)


def tail_shapes(summary: Summary, path: Path) -> bool:
    """Measured shapes at four phases vs theory (Fig. 3); False when the bag has no shapes."""
    rows = [
        (c, seg) for c, seg in zip(summary.conditions, summary.series, strict=True)
        if seg.snapshots
    ]
    if not rows:
        return False
    fig = Figure(figsize=(11, 2.6 * len(rows) + 0.8), layout="constrained")
    axes = fig.subplots(len(rows), 4, squeeze=False, sharex=True, sharey=True)
    for r, (cond, seg) in enumerate(rows):
        for j, snap in enumerate(seg.snapshots):
            ax = axes[r][j]
            shape = snap.measured
            ax.plot(shape.x_m, shape.y_m, "k.", ms=3, label="measured")
            for name, (_, x, y) in snap.theory.items():
                ax.plot(x, y, "-" if name == "linear" else "--", label=name)
            ax.set_title(
                rf"$\mathcal{{L}}$ = {cond.dimensionless_length:.2f}, "
                f"phase {snap.phase_rad:.2f} rad",
                fontsize=9,
            )
            ax.grid(alpha=0.3)
    # Lateral motion is a small fraction of the length: y is magnified (not equal aspect).
    fig.supylabel("y [m] (magnified)", fontsize=9)
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.supxlabel("x [m] (tail_base)", fontsize=9)
    _save(fig, summary, path)
    return True


def shape_differences(summary: Summary, path: Path) -> bool:
    """Time-averaged Fig. 5 differences per condition; False when there are none."""
    conds = [c for c in summary.conditions if c.shape_differences]
    if not conds:
        return False
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    keys = sorted({k for c in conds for k in c.shape_differences})
    for key in keys:
        pts = [(c.dimensionless_length, c.shape_differences[key]) for c in conds
               if key in c.shape_differences]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=key)
    ax.set_xlabel(r"dimensionless length $\mathcal{L}$")
    ax.set_ylabel(r"$\|\Delta y\|_2 / (L N)$, time-averaged")
    ax.legend()
    _save(fig, summary, path)
    return True


def write_figures(summary: Summary, out_dir: Path) -> list[str]:
    """Write every figure that the summary supports into ``out_dir``; returns the file names."""
    names = ["force_time.png", "mean_force_vs_L.png"]
    force_time(summary, out_dir / names[0])
    mean_force_vs_length(summary, out_dir / names[1])
    if tail_shapes(summary, out_dir / "tail_shapes.png"):
        names.append("tail_shapes.png")
    if shape_differences(summary, out_dir / "shape_differences.png"):
        names.append("shape_differences.png")
    return names
