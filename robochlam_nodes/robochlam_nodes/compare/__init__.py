"""Comparator science: synchronisation, cycles, period means, residuals and shape differences.

ROS-free (numpy only); the comparator node wraps :class:`Comparator`.
"""

from robochlam_nodes.compare.comparator import (
    Comparator,
    ComparatorConfig,
    ComparatorStats,
    ResidualRecord,
    StatusLevel,
)
from robochlam_nodes.compare.cycles import Cycle, CycleTracker, settled_cycles, wrap_times
from robochlam_nodes.compare.errors import CompareError, ShapeError
from robochlam_nodes.compare.means import (
    PeriodMean,
    combine_cycle_means,
    cycle_means,
    interval_mean,
    period_mean,
    relative_residual,
)
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.compare.sync import ApproximateTimeSynchronizer, Pair, SyncStats

__all__ = [
    "ApproximateTimeSynchronizer",
    "Comparator",
    "ComparatorConfig",
    "ComparatorStats",
    "CompareError",
    "Cycle",
    "CycleTracker",
    "Pair",
    "PeriodMean",
    "ResidualRecord",
    "ShapeError",
    "StatusLevel",
    "SyncStats",
    "combine_cycle_means",
    "cycle_means",
    "interval_mean",
    "period_mean",
    "relative_residual",
    "settled_cycles",
    "shape_difference",
    "wrap_times",
]
