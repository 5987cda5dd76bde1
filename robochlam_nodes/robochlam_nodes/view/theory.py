"""Theory curves of the live Fig. 2: calF(calL), served as JSON to the page.

The curves are the sweep report's (:func:`robochlam_nodes.sweep.report.theory_curves`): the
universal linear curve and the nonlinear one at the running amplitude a0, for one tail
description (the paper's tail unless one is given). Computed once per a0 (rounded to 1e-3 rad)
and cached; the nonlinear curve takes of the order of a second.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from robochlam_nodes.analysis.tail import TailDescription, paper_tail
from robochlam_nodes.sweep.report import theory_curves

#: calL span of the curves (the sweep report widens it to [0.8 min, max(1.2 max, 3.5)]).
LENGTH_SPAN = (1.0, 4.0)


@dataclass
class TheoryCache:
    """calF-calL theory curves per amplitude, computed on first request.

    Attributes:
        tail: Tail description of the nonlinear curve (linear is universal).
        tolerance: Relative tolerance of the nonlinear predictions.
        nonlinear_points: Points of the nonlinear curve.
    """

    tail: TailDescription = field(default_factory=paper_tail)
    tolerance: float = 0.02
    nonlinear_points: int = 12
    _cache: dict[float, dict[str, Any]] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def curves(self, amplitude_rad: float) -> dict[str, Any]:
        """The curves for amplitude a0 [rad], as JSON-ready data.

        Returns:
            ``{"amplitude": a0, "tail": {...}, "curves": {name: {"dimensionless_length": [...],
            "dimensionless_force": [...]}}}``.
        """
        key = round(float(amplitude_rad), 3)
        with self._lock:
            if key not in self._cache:
                self._cache[key] = {
                    "amplitude": key,
                    "tail": self.tail.to_dict(),
                    "curves": theory_curves(self.tail, key, list(LENGTH_SPAN), self.tolerance,
                                            self.nonlinear_points),
                }
            return self._cache[key]
