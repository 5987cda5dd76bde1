"""Tail-shape difference of the paper's Fig. 5.

"The l2 norm of the vertical-distance vector between two tails divided by the tail length and
the number of points along the tail": both centrelines are resampled at the same N abscissae
x (tail_base x, along the undeflected tail) spanning the x range they share, and

    d = || y_a(x_i) - y_b(x_i) ||_2 / (L N).

Sampling at the same x is what "vertical distance" means for tails plotted y against x. It needs
each tail single-valued in x (x increasing along s), true for the paper's amplitudes; for a tail
that folds back, ``along="s"`` compares points at the same arc length instead (the difference
of the position vectors' y component at the same s). The time average over frames is the
arithmetic mean of the per-frame values.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from robochlam_nodes.compare.errors import ShapeError
from robochlam_nodes.records import TailShape

# The shared range must cover at least this fraction of the tail length.
MIN_OVERLAP = 0.5


def shape_difference(
    a: TailShape,
    b: TailShape,
    length_m: float | None = None,
    n_points: int | None = None,
    along: Literal["x", "s"] = "x",
) -> float:
    """Fig. 5 difference ||y_a - y_b||_2 / (L N) of two tails at the same x (or s).

    Args:
        a: One tail (e.g. measured), tail_base.
        b: The other (e.g. predicted).
        length_m: Tail length L [m]; None uses ``b.length_m`` (else ``a.length_m``).
        n_points: Number of common sample points N (>= 2); None uses the smaller point count.
        along: "x" (same horizontal position, the paper's vertical distance) or "s".

    Returns:
        The dimensionless difference (>= 0).

    Raises:
        ShapeError: If a shape is invalid or too short, not increasing in x (for ``along="x"``),
            or the shared range is below half the tail length.
    """
    for name, shape in (("a", a), ("b", b)):
        if not shape.valid:
            raise ShapeError(f"shape {name} is invalid: {shape.reason or 'no reason given'}")
        if shape.s_m.size < 2:
            raise ShapeError(f"shape {name} has {shape.s_m.size} points; need >= 2")
    length = length_m if length_m is not None else (b.length_m or a.length_m)
    if not (math.isfinite(length) and length > 0.0):
        raise ShapeError(f"tail length must be > 0 m, got {length}")
    n = n_points if n_points is not None else min(a.s_m.size, b.s_m.size)
    if n < 2:
        raise ShapeError(f"n_points must be >= 2, got {n}")
    if along == "x":
        ua, ub = a.x_m, b.x_m
        for name, u in (("a", ua), ("b", ub)):
            if np.any(np.diff(u) <= 0.0):
                raise ShapeError(
                    f"shape {name} is not single-valued in x (x does not increase along s); "
                    "compare along='s'"
                )
    elif along == "s":
        ua, ub = a.s_m, b.s_m
    else:
        raise ValueError(f"along must be 'x' or 's', got {along!r}")
    lo = max(ua[0], ub[0])
    hi = min(ua[-1], ub[-1])
    if hi - lo < MIN_OVERLAP * length:
        raise ShapeError(
            f"the shapes share {max(hi - lo, 0.0):.3g} m along {along}, less than "
            f"{MIN_OVERLAP:.0%} of the tail length {length:.3g} m"
        )
    grid = np.linspace(lo, hi, n)
    dy = np.interp(grid, ua, a.y_m) - np.interp(grid, ub, b.y_m)
    return float(np.linalg.norm(dy) / (length * n))
