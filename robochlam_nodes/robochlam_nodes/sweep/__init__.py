"""The paper's experiment as one run: a frequency sweep with tare, settle and average.

* :mod:`.plan`: the points (omegas or a calL range, converted with the tail) and the timings.
* :mod:`.protocol`: the per-point protocol over a backend interface (tare, ramp, settle,
  average whole periods, ramp down, end tare; drift-corrected mean force).
* :mod:`.virtual`: the in-process virtual rig on a simulated clock (no DDS), recording a bag.
* :mod:`.state`: the resume state written after each point.
* :mod:`.report`: predictions, summary.json, the calF maximum, the figures.
* :mod:`.runner`: :func:`run_sweep`, the folder layout, segments and resume.

All of it is ROS-free but :mod:`.live`, the live-rig backend (the same protocol over ROS, a
running graph), which only the ``--rig`` sweep imports.
"""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
    from robochlam_nodes.sweep.errors import (
        BackendError,
        SweepError,
        SweepInterrupted,
        SweepPlanError,
        SweepStateError,
    )
    from robochlam_nodes.sweep.plan import (
        SweepPlan,
        SweepPoint,
        SweepSettings,
        parse_length_range,
        parse_omegas,
    )
    from robochlam_nodes.sweep.protocol import (
        PointMeasurement,
        Progress,
        SweepBackend,
        measure_point,
    )
    from robochlam_nodes.sweep.report import build_summary, parabola_vertex, theory_maximum
    from robochlam_nodes.sweep.runner import SweepResult, run_sweep
    from robochlam_nodes.sweep.state import SweepState, load_state, save_state
    from robochlam_nodes.sweep.virtual import VirtualBackendConfig, VirtualSweepBackend

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "BackendError": "robochlam_nodes.sweep.errors",
    "PointMeasurement": "robochlam_nodes.sweep.protocol",
    "Progress": "robochlam_nodes.sweep.protocol",
    "SweepBackend": "robochlam_nodes.sweep.protocol",
    "SweepError": "robochlam_nodes.sweep.errors",
    "SweepInterrupted": "robochlam_nodes.sweep.errors",
    "SweepPlan": "robochlam_nodes.sweep.plan",
    "SweepPlanError": "robochlam_nodes.sweep.errors",
    "SweepPoint": "robochlam_nodes.sweep.plan",
    "SweepResult": "robochlam_nodes.sweep.runner",
    "SweepSettings": "robochlam_nodes.sweep.plan",
    "SweepState": "robochlam_nodes.sweep.state",
    "SweepStateError": "robochlam_nodes.sweep.errors",
    "VirtualBackendConfig": "robochlam_nodes.sweep.virtual",
    "VirtualSweepBackend": "robochlam_nodes.sweep.virtual",
    "build_summary": "robochlam_nodes.sweep.report",
    "load_state": "robochlam_nodes.sweep.state",
    "measure_point": "robochlam_nodes.sweep.protocol",
    "parabola_vertex": "robochlam_nodes.sweep.report",
    "parse_length_range": "robochlam_nodes.sweep.plan",
    "parse_omegas": "robochlam_nodes.sweep.plan",
    "run_sweep": "robochlam_nodes.sweep.runner",
    "save_state": "robochlam_nodes.sweep.state",
    "theory_maximum": "robochlam_nodes.sweep.report",
}

__all__ = [
    "BackendError",
    "PointMeasurement",
    "Progress",
    "SweepBackend",
    "SweepError",
    "SweepInterrupted",
    "SweepPlan",
    "SweepPlanError",
    "SweepPoint",
    "SweepResult",
    "SweepSettings",
    "SweepState",
    "SweepStateError",
    "VirtualBackendConfig",
    "VirtualSweepBackend",
    "build_summary",
    "load_state",
    "measure_point",
    "parabola_vertex",
    "parse_length_range",
    "parse_omegas",
    "run_sweep",
    "save_state",
    "theory_maximum",
]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
