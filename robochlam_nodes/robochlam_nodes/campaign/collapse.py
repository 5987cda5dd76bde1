r"""The collapse of Fig. 2: every condition's calF against calL, the theories, chi^2, the peak.

Each condition is nondimensionalized with its own data set's nominal tail (no free parameter,
as in the paper): calL = L (omega xi_perp / A)^(1/4) and calF = <F> / (a0^2 l_w^2 (xi_perp -
xi_par) omega), l_w = (A / (omega xi_perp))^(1/4) (eq. 8,
:attr:`robochlam_nodes.ehd.scene.Scene.force_scale_n`);
:func:`robochlam_nodes.analysis.analyze.analyze_bag` computes both.

Theories at each condition's calL: the linear one (universal, eqs. 7-8,
:func:`robochlam_nodes.ehd.linear.universal_force`) and the nonlinear one at the condition's
a0 and the data set's drag ratio (:func:`robochlam_nodes.ehd.periodic.dimensionless_force_curve`,
periodic orbits, about 1e-4 relative error). The quality of the collapse:
``chi^2 = sum ((calF_measured - calF_theory) / sigma)^2`` over a data set's conditions (sigma
the measured 1-sigma, the no-load uncertainty included), per data set and overall, with the
number of conditions as degrees of freedom (nothing is fitted) and the probability of a larger
chi^2 (scipy.stats.chi2.sf).

The peak, per amplitude (each a0 has its own nonlinear calF curve): the maximum of a weighted
cubic fitted to the pooled (calL, calF) of that amplitude's data sets within
:data:`PEAK_HALF_WIDTH` of the largest calF and then of that first maximum, with its 1-sigma
from the fit's covariance (first-order propagation, scaled up by the scatter when chi^2/dof >
1); a cubic because the curve is not symmetric about its maximum (a quadratic over the same
window is biased by +0.1). Checked on the theory itself: on the nonlinear curve sampled like
the paper campaign it finds the maximum within 0.03 (tests/unit/campaign/test_collapse.py).
The theories' maxima by bounded scalar search (linear) and on a 0.01 grid (nonlinear).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robochlam_nodes.campaign.spec import DataSet

#: Half-width in calL of the window of the pooled quadratic whose vertex is the measured peak.
PEAK_HALF_WIDTH = 0.6
#: The paper's location of the calF maximum (Fig. 2).
PAPER_PEAK = 2.1
THEORIES = ("linear", "nonlinear")


#: Relative step in calL of the theories' central-difference slope dcalF / dcalL.
SLOPE_STEP = 0.005


def theory_values(dataset: DataSet, rows: Sequence[dict[str, Any]]) -> None:
    """Add each theory's calF and its slope dcalF / dcalL at the row's calL to each row.

    Keys ``linear_dimensionless_force``, ``nonlinear_dimensionless_force`` and their
    ``..._slope`` (central difference over +-:data:`SLOPE_STEP` relative in calL; the slope
    propagates the nondimensionalization's uncertainty into chi^2, :func:`chi2_table`).
    """
    from robochlam_nodes.ehd import linear
    from robochlam_nodes.ehd.periodic import dimensionless_force_curve

    by_amp: dict[float, list[dict[str, Any]]] = {}
    for row in rows:
        ell = row["dimensionless_length"]
        row["linear_dimensionless_force"] = float(linear.universal_force(ell))
        lo, hi = (float(linear.universal_force(ell * (1 + k * SLOPE_STEP))) for k in (-1, 1))
        row["linear_dimensionless_force_slope"] = (hi - lo) / (2 * SLOPE_STEP * ell)
        by_amp.setdefault(round(row["amplitude_rad"], 4), []).append(row)
    for amp, group in by_amp.items():
        group.sort(key=lambda r: r["dimensionless_length"])
        scene = dataset.tail.scene(amp, 1.0)
        ells = [r["dimensionless_length"] * (1 + k * SLOPE_STEP) for r in group
                for k in (-1, 0, 1)]
        values = dimensionless_force_curve(scene, ells).reshape(len(group), 3)
        for row, (lo, mid, hi) in zip(group, values, strict=True):
            row["nonlinear_dimensionless_force"] = float(mid)
            row["nonlinear_dimensionless_force_slope"] = float(
                (hi - lo) / (2 * SLOPE_STEP * row["dimensionless_length"]))


def _sensitivities(rows: Sequence[dict[str, Any]], theory: str) -> tuple[np.ndarray, np.ndarray]:
    """d(calF_measured - calF_theory(calL)) / d ln A and / d ln xi of the nominal tail.

    calF_measured ~ A^(-1/2) xi^(-1/2) and calL ~ A^(-1/4) xi^(1/4) (xi a common factor of
    xi_perp and xi_par, module docstring).
    """
    f = np.array([r["measured_dimensionless_force"] for r in rows])
    lever = np.array([r[f"{theory}_dimensionless_force_slope"] * r["dimensionless_length"]
                      for r in rows]) / 4.0
    return -0.5 * f + lever, -0.5 * f - lever


def _chi2_stats(value: float, noise: float, dof: int) -> dict[str, Any]:
    from scipy.stats import chi2 as chi2_dist

    return {"chi2": value, "noise_chi2": noise, "dof": dof,
            "chi2_per_dof": value / dof if dof else None,
            "p_value": float(chi2_dist.sf(value, dof)) if dof else None}


def _dataset_chi2(dataset: DataSet, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per theory: chi^2 with the data set's nondimensionalization systematic (docstring)."""
    out: dict[str, Any] = {"conditions": len(rows), "nondimensionalization": {
        "stiffness_rel_uncertainty": dataset.stiffness_rel_uncertainty,
        "drag_rel_uncertainty": dataset.drag_rel_uncertainty}}
    sigma = np.array([r["measured_dimensionless_force_uncertainty"] for r in rows])
    for theory in THEORIES:
        if not rows:
            out[theory] = _chi2_stats(0.0, 0.0, 0)
            continue
        resid = np.array([r["measured_dimensionless_force"] - r[f"{theory}_dimensionless_force"]
                          for r in rows])
        g_a, g_x = _sensitivities(rows, theory)
        cov = (np.diag(sigma**2) + dataset.stiffness_rel_uncertainty**2 * np.outer(g_a, g_a)
               + dataset.drag_rel_uncertainty**2 * np.outer(g_x, g_x))
        value = float(resid @ np.linalg.solve(cov, resid))
        out[theory] = _chi2_stats(value, float(np.sum((resid / sigma) ** 2)), len(rows))
    return out


def chi2_table(rows: Sequence[dict[str, Any]], datasets: Sequence[DataSet]) -> dict[str, Any]:
    """chi^2 of the data against each theory, per data set and overall (module docstring).

    ``chi2`` is ``r^T C^-1 r``: ``C`` the measured noise (diagonal) plus, per data set, the
    nondimensionalization's systematic, fully correlated over its conditions; ``noise_chi2``
    the noise alone. Data sets are independent, so the overall chi^2 is their sum.
    """
    per = {ds.name: _dataset_chi2(ds, [r for r in rows if r["dataset"] == ds.name])
           for ds in datasets}
    overall: dict[str, Any] = {"conditions": sum(p["conditions"] for p in per.values())}
    for theory in THEORIES:
        overall[theory] = _chi2_stats(sum(p[theory]["chi2"] for p in per.values()),
                                      sum(p[theory]["noise_chi2"] for p in per.values()),
                                      sum(p[theory]["dof"] for p in per.values()))
    return {"per_dataset": per, "overall": overall}


def truth_chi2(rows: Sequence[dict[str, Any]], datasets: Sequence[DataSet]
               ) -> dict[str, Any] | None:
    """Noise-only chi^2 against the nonlinear theory with each data set's *true* tail.

    Every condition nondimensionalized again with the data set's ``truth`` (A, xi_perp,
    xi_par) and compared with the nonlinear theory at its true calL: the check that the
    collapse is consistent with the noise alone once the tail is known. None when no data set
    has a complete truth.
    """
    from robochlam_nodes.analysis.tail import TailDescription
    from robochlam_nodes.ehd.periodic import dimensionless_force_curve
    from robochlam_nodes.ehd.scene import Drag, Filament

    per: dict[str, Any] = {}
    for ds in datasets:
        sel = [r for r in rows if r["dataset"] == ds.name]
        if not sel or set(ds.truth) != {"stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s"}:
            continue
        true = TailDescription(Filament(ds.tail.filament.length_m, ds.truth["stiffness_n_m2"]),
                               Drag(ds.truth["xi_perp_pa_s"], ds.truth["xi_par_pa_s"]), "truth")
        z: list[float] = []
        for amp in sorted({round(r["amplitude_rad"], 4) for r in sel}):
            group = [r for r in sel if round(r["amplitude_rad"], 4) == amp]
            scenes = sorted(((true.scene(r["amplitude_rad"], r["angular_frequency_rad_s"]), r)
                             for r in group), key=lambda p: p[0].dimensionless_length)
            theory = dimensionless_force_curve(true.scene(amp, 1.0),
                                               [sc.dimensionless_length for sc, _ in scenes])
            z.extend((sc.dimensionless_force(r["measured_mean_force_n"]) - th)
                     / sc.dimensionless_force(r["measured_mean_force_uncertainty_n"])
                     for (sc, r), th in zip(scenes, theory, strict=True))
        value = float(np.sum(np.square(z)))
        per[ds.name] = _chi2_stats(value, value, len(z))
    if not per:
        return None
    total = sum(p["chi2"] for p in per.values())
    return {"theory": "nonlinear", "per_dataset": per,
            "overall": _chi2_stats(total, total, sum(p["dof"] for p in per.values()))}


def _cubic_maximum(x: np.ndarray, y: np.ndarray, s: np.ndarray
                   ) -> tuple[float, float, float] | None:
    """(calL, its 1-sigma, calF) of the maximum of the weighted cubic through (x, y +- s)."""
    design = np.column_stack((x**3, x**2, x, np.ones_like(x))) / s[:, None]
    coef, *_ = np.linalg.lstsq(design, y / s, rcond=None)
    slope, curve = np.polyder(coef), np.polyder(coef, 2)
    roots = [float(r.real) for r in np.roots(slope) if abs(r.imag) < 1e-12
             and np.polyval(curve, r.real) < 0.0 and x.min() <= r.real <= x.max()]
    if not roots:
        return None
    top = roots[0]
    cov = np.linalg.inv(design.T @ design)
    residual = y / s - design @ coef
    cov *= max(float(residual @ residual) / max(x.size - 4, 1), 1.0)  # scatter counts too
    # The maximum solves p'(x) = 0: dx/dcoef = -dp'/dcoef / p''(x).
    grad = -np.array([3 * top * top, 2 * top, 1.0, 0.0]) / float(np.polyval(curve, top))
    return top, math.sqrt(float(grad @ cov @ grad)), float(np.polyval(coef, top))


def measured_peak(rows: Sequence[dict[str, Any]], half_width: float = PEAK_HALF_WIDTH,
                  column: str = "measured_dimensionless_force") -> dict[str, Any] | None:
    """The pooled peak of calF of these rows (module docstring); None if not bracketed.

    The window is centred on the largest calF, then once more on the first maximum found.
    """
    x = np.array([r["dimensionless_length"] for r in rows])
    y = np.array([r[column] for r in rows])
    s = np.array([r["measured_dimensionless_force_uncertainty"] for r in rows])
    if x.size < 5:
        return None
    centre, found, sel = float(x[int(np.argmax(y))]), None, np.zeros(x.size, bool)
    for _ in range(2):
        sel = np.abs(x - centre) <= half_width
        if np.count_nonzero(sel) < 5:
            return None
        found = _cubic_maximum(x[sel], y[sel], s[sel])
        if found is None:
            return None
        centre = found[0]
    assert found is not None
    return {"dimensionless_length": found[0], "uncertainty": found[1],
            "dimensionless_force": found[2], "points": int(np.count_nonzero(sel)),
            "window": [centre - half_width, centre + half_width], "paper": PAPER_PEAK}


def peaks_by_amplitude(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any] | None]:
    """:func:`measured_peak` of the pooled data sets of each amplitude (one calF curve each)."""
    amplitudes = sorted({round(r["amplitude_rad"], 4) for r in rows})
    return {f"a0={a:g}": measured_peak([r for r in rows if round(r["amplitude_rad"], 4) == a])
            for a in amplitudes}


def theory_peaks(datasets: Sequence[DataSet], amplitudes: Sequence[float]) -> dict[str, float]:
    """The calL of the maximum of the linear theory and of the nonlinear one per amplitude."""
    from scipy.optimize import minimize_scalar

    from robochlam_nodes.ehd import linear
    from robochlam_nodes.ehd.periodic import dimensionless_force_curve

    res = minimize_scalar(lambda e: -float(linear.universal_force(e)), bounds=(1.2, 3.5),
                          method="bounded", options={"xatol": 1e-4})
    out = {"linear": float(res.x)}
    grid = np.linspace(1.2, 3.5, 231)
    for amp in sorted({round(a, 4) for a in amplitudes}):
        values = dimensionless_force_curve(datasets[0].tail.scene(amp, 1.0), grid.tolist())
        out[f"nonlinear a0={amp:g}"] = float(grid[int(np.argmax(values))])
    return out


def write_figure(rows: Sequence[dict[str, Any]], datasets: Sequence[DataSet],
                 chi2: dict[str, Any], peaks: dict[str, dict[str, Any] | None], path: Path
                 ) -> Path:
    """Fig. 2: calF vs calL of every data set (own marker, 1-sigma bars), both theories."""
    from matplotlib.figure import Figure

    from robochlam_nodes.analysis.theory import theory_curves

    fig = Figure(figsize=(7.5, 5.5), layout="constrained")
    ax = fig.add_subplot()
    amplitudes = sorted({round(r["amplitude_rad"], 4) for r in rows})
    ells = [r["dimensionless_length"] for r in rows]
    curves = theory_curves(datasets[0].tail, amplitudes, ells, 1e-3, 120)
    for name, curve in curves.items():
        ax.plot(curve["dimensionless_length"], curve["dimensionless_force"],
                "-" if name == "linear" else "--", color="k" if name == "linear" else None,
                lw=1.2, label=f"{name} theory")
    markers = "o^sDv<>pP*Xh"
    for k, ds in enumerate(datasets):
        sel = [r for r in rows if r["dataset"] == ds.name]
        if not sel:
            continue
        c = chi2["per_dataset"][ds.name]["nonlinear"]
        ax.errorbar([r["dimensionless_length"] for r in sel],
                    [r["measured_dimensionless_force"] for r in sel],
                    yerr=[r["measured_dimensionless_force_uncertainty"] for r in sel],
                    fmt=markers[k % len(markers)], ms=5, capsize=2, mfc="none",
                    label=f"{ds.name} ($\\chi^2$/n {c['chi2_per_dof']:.2g})")
    overall = chi2["overall"]
    text = (f"overall $\\chi^2$/n: nonlinear {overall['nonlinear']['chi2_per_dof']:.3g}, linear "
            f"{overall['linear']['chi2_per_dof']:.3g} (n = {overall['conditions']}, no free "
            "parameter)")
    found = {k: v for k, v in peaks.items() if v is not None}
    if found:
        text += "\npeak at $\\mathcal{L}$ = " + ", ".join(
            f"{v['dimensionless_length']:.2f} $\\pm$ {v['uncertainty']:.2f} ({k})"
            for k, v in found.items()) + f" (paper {PAPER_PEAK})"
    ax.set_title(text, fontsize=9)
    ax.set_xlabel(r"dimensionless length $\mathcal{L} = L (\omega \xi_\perp / A)^{1/4}$")
    ax.set_ylabel(r"dimensionless mean force $\mathcal{F}$ (with $\xi_\perp - \xi_\parallel$)")
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=120)
    return path


SHAPE_SERIES = (("shape_E_linear", "E-L", "o"), ("shape_E_nonlinear", "E-N", "s"),
                ("shape_linear_nonlinear", "L-N", "^"))


def write_shape_figure(rows: Sequence[dict[str, Any]], datasets: Sequence[DataSet], path: Path
                       ) -> Path | None:
    """Fig. 5 per data set: the mean shape differences E-L, E-N, L-N against calL.

    Returns None (nothing drawn) when no condition has shape differences.
    """
    from matplotlib.figure import Figure

    with_shapes = [ds for ds in datasets if any(
        r["dataset"] == ds.name and r["shape_E_linear"] is not None for r in rows)]
    if not with_shapes:
        return None
    cols = min(3, len(with_shapes))
    nrows = math.ceil(len(with_shapes) / cols)
    fig = Figure(figsize=(3.6 * cols, 2.9 * nrows), layout="constrained")
    axes = fig.subplots(nrows, cols, squeeze=False, sharey=True)
    for ax, ds in zip(axes.flat, with_shapes, strict=False):
        sel = sorted((r for r in rows if r["dataset"] == ds.name), key=lambda r: r[
            "dimensionless_length"])
        for key, label, marker in SHAPE_SERIES:
            pts = [(r["dimensionless_length"], r[key]) for r in sel if r[key] is not None]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker=marker, ms=4, label=label)
        ax.set_title(ds.name, fontsize=9)
        ax.set_xlabel(r"$\mathcal{L}$")
    for ax in axes[:, 0]:
        ax.set_ylabel("shape difference / L")
    for ax in list(axes.flat)[len(with_shapes):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    return path
