"""The theory curves of Fig. 2: calF(calL) of the linear theory and of the nonlinear one per a0.

One function for the bag analysis and the sweep report.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.ehd import linear
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import omega_for_dimensionless_length

LINEAR_POINTS = 60


def theory_curves(
    tail: TailDescription,
    amplitudes_rad: Iterable[float],
    ells: Iterable[float],
    tolerance: float,
    nonlinear_points: int = 200,
    notes: list[str] | None = None,
) -> dict[str, dict[str, list[float]]]:
    """calF(calL) of the linear theory (universal) and of the nonlinear one at each amplitude.

    Args:
        tail: Tail and fluid.
        amplitudes_rad: Actuation amplitudes a0 [rad] (one nonlinear curve each, rounded to
            1e-4 rad).
        ells: The calL values measured; the grid spans [0.5 min, max(1.5 max, 5)].
        tolerance: Kept for the callers' signature: the nonlinear curves come from the
            periodic-orbit solver at its default resolution (about 1e-4 relative error), which
            is tighter than any tolerance a figure needs.
        nonlinear_points: Points of each nonlinear curve (>= 2): one periodic orbit each, by
            continuation along the grid (about a millisecond a point).
        notes: Receives a sentence for each curve that could not be computed.

    Returns:
        ``{"linear": {...}, "nonlinear a0=<a0>": {...}}``, each with "dimensionless_length"
        and "dimensionless_force" lists.

    Raises:
        ValueError: If ``nonlinear_points`` < 2 or ``ells`` is empty.
    """
    from robochlam_nodes.ehd.periodic import dimensionless_force_curve

    if nonlinear_points < 2:
        raise ValueError(f"nonlinear_curve_points must be >= 2, got {nonlinear_points}")
    ell_list = [float(e) for e in ells]
    if not ell_list:
        raise ValueError("theory curves need at least one calL")
    lo, hi = max(0.5 * min(ell_list), 0.1), max(1.5 * max(ell_list), 5.0)
    grid = np.linspace(lo, hi, LINEAR_POINTS)
    curves = {
        "linear": {
            "dimensionless_length": grid.tolist(),
            "dimensionless_force": np.asarray(linear.universal_force(grid)).tolist(),
        }
    }
    grid_n = np.linspace(lo, hi, nonlinear_points)
    omega_any = omega_for_dimensionless_length(float(grid_n[0]), tail.filament, tail.drag)
    for amp in sorted({round(float(a), 4) for a in amplitudes_rad}):
        try:
            # calF depends on (a0, calL, xi_par / xi_perp) only: one scene supplies a0 and the
            # drag ratio, and the orbit is continued along the grid.
            values = dimensionless_force_curve(tail.scene(amp, omega_any), grid_n.tolist()).tolist()
        except ModelError as exc:
            if notes is not None:
                notes.append(f"nonlinear theory curve for a0 = {amp:g} rad not drawn: {exc}")
            continue
        curves[f"nonlinear a0={amp:g}"] = {
            "dimensionless_length": grid_n.tolist(),
            "dimensionless_force": values,
        }
    return curves
