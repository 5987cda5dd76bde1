"""Comparator science: synchronisation, cycles, period means, residuals and shape differences.

ROS-free (numpy only); the comparator node wraps :class:`Comparator`.
"""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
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

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "ApproximateTimeSynchronizer": "robochlam_nodes.compare.sync",
    "Comparator": "robochlam_nodes.compare.comparator",
    "ComparatorConfig": "robochlam_nodes.compare.comparator",
    "ComparatorStats": "robochlam_nodes.compare.comparator",
    "CompareError": "robochlam_nodes.compare.errors",
    "Cycle": "robochlam_nodes.compare.cycles",
    "CycleTracker": "robochlam_nodes.compare.cycles",
    "Pair": "robochlam_nodes.compare.sync",
    "PeriodMean": "robochlam_nodes.compare.means",
    "ResidualRecord": "robochlam_nodes.compare.comparator",
    "ShapeError": "robochlam_nodes.compare.errors",
    "StatusLevel": "robochlam_nodes.compare.comparator",
    "SyncStats": "robochlam_nodes.compare.sync",
    "combine_cycle_means": "robochlam_nodes.compare.means",
    "cycle_means": "robochlam_nodes.compare.means",
    "interval_mean": "robochlam_nodes.compare.means",
    "period_mean": "robochlam_nodes.compare.means",
    "relative_residual": "robochlam_nodes.compare.means",
    "settled_cycles": "robochlam_nodes.compare.cycles",
    "shape_difference": "robochlam_nodes.compare.shape",
    "wrap_times": "robochlam_nodes.compare.cycles",
}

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


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
