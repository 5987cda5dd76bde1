"""When a time-stepped run has reached its periodic state (``nonlinear``, ``sbt``).

A run from rest or from the linear solution is stepped period by period; it is periodic once the
mean force of a period changes by no more than a relative tolerance from the period before, after
a minimum number of periods. A run that is not periodic after its maximum is a
:class:`~robochlam_nodes.ehd.errors.ConvergenceError`, never a result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robochlam_nodes.ehd.errors import ConvergenceError


@dataclass(slots=True)
class PeriodicState:
    """The test of periodicity, fed one period's mean force [N] at a time.

    Attributes:
        what: The run's name in the error message ("nonlinear run", "SBT run").
        tolerance: Relative change of the mean force per period that counts as periodic.
        min_periods: Periods always run.
        max_periods: Periods after which a run still changing is an error.
        change: Relative change of the mean force over the last period (inf before two).
    """

    what: str
    tolerance: float
    min_periods: int
    max_periods: int
    change: float = math.inf
    _previous: float = field(default=math.nan, repr=False)

    def reached(self, period: int, mean: float) -> bool:
        """Whether the run is periodic after ``period`` (1-based) whose mean force is ``mean``.

        Raises:
            ConvergenceError: Still not periodic after ``max_periods``.
        """
        if period > 1:
            self.change = abs(mean - self._previous) / max(abs(mean), 1e-300)
            if period >= self.min_periods and self.change <= self.tolerance:
                return True
        if period >= self.max_periods:
            raise ConvergenceError(
                f"{self.what} not periodic after {period} periods (mean force still changes "
                f"by {self.change:.2e} per period)"
            )
        self._previous = mean
        return False
