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
