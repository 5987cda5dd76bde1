"""Run a sweep into a folder: one bag per run segment, resume state, summary and figures.

Folder layout::

    DIR/sweep_state.json         plan fingerprint, segments, finished points (after each point)
    DIR/bags/segment_000/        rosbag2 (mcap) of the first run; segment_001/ after a resume...
    DIR/summary.json             per point: omega, calL, measured mean force +- sigma, linear and
                                 nonlinear predictions, calF measured/predicted, residual
    DIR/*.png                    force_time, mean_force_vs_L (Fig. 2), tail_shapes (Fig. 3),
                                 shape_differences (Fig. 5)

One bag per run segment: an uninterrupted sweep writes one bag; an interrupted one closes its
bag cleanly (it may end with the abandoned point, which the report ignores) and ``resume``
opens the next segment with the simulated clock continuing where the last one stopped, so
stamps increase across the segments. Each segment bag opens on its own with rosbags and
``robochlam analyze``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from robochlam_nodes.bags.writer import BagRecorder
from robochlam_nodes.sweep.errors import SweepInterrupted, SweepStateError
from robochlam_nodes.sweep.plan import SweepPlan
from robochlam_nodes.sweep.protocol import (
    PointMeasurement,
    ProgressHook,
    StopRequest,
    SweepBackend,
    measure_point,
)
from robochlam_nodes.sweep.report import build_summary
from robochlam_nodes.sweep.state import STATE_FILE, SweepState, load_state, save_state
from robochlam_nodes.sweep.virtual import VirtualBackendConfig, VirtualSweepBackend

#: Builds the backend of a run segment from its open recorder and the clock to start at [s].
BackendFactory = Callable[[BagRecorder, float], SweepBackend]
BAGS_DIR = "bags"
#: Simulated pause between two run segments [s] (keeps their stamps apart).
SEGMENT_GAP_S = 1.0


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        folder: The sweep folder.
        measured: Points measured by this call (in order).
        skipped: Indices already finished by earlier runs (resume).
        summary: The summary written to summary.json.
        wall_time_s: Wall time of this call's measuring loop [s].
    """

    folder: Path
    measured: tuple[PointMeasurement, ...]
    skipped: tuple[int, ...]
    summary: dict[str, Any]
    wall_time_s: float


def _prepare(plan: SweepPlan, folder: Path, resume: bool, backend: str) -> SweepState:
    if resume:
        state = load_state(folder)
        if state.fingerprint != plan.fingerprint():
            raise SweepStateError(
                f"{folder} holds a sweep of another plan (fingerprint {state.fingerprint}, this "
                f"one {plan.fingerprint()}): resume it with the same --tail, points, amplitude, "
                "cycles, settle, tare and method, or choose a new --out"
            )
        if state.backend != backend:
            raise SweepStateError(
                f"{folder} holds a sweep measured on the {state.backend} backend; resume it on "
                f"the same one (this run would use the {backend} backend)"
            )
        return state
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        hint = " pass --resume to continue it, or" if (folder / STATE_FILE).exists() else ""
        raise SweepStateError(
            f"--out {folder} exists and is not an empty directory:{hint} choose a new --out"
        )
    folder.mkdir(parents=True, exist_ok=True)
    state = SweepState.new(plan, backend)
    save_state(state, folder)
    return state


def run_sweep(
    plan: SweepPlan,
    folder: str | Path,
    *,
    resume: bool = False,
    backend_config: VirtualBackendConfig | None = None,
    backend_factory: BackendFactory | None = None,
    backend_info: dict[str, Any] | None = None,
    progress: ProgressHook | None = None,
    stop: StopRequest | None = None,
    on_point: Callable[[PointMeasurement], None] | None = None,
    figures: bool = True,
) -> SweepResult:
    """Measure every unfinished point of ``plan`` (virtual rig by default), then report.

    Args:
        plan: The sweep.
        folder: The sweep folder (created; must be new or empty unless ``resume``).
        resume: Continue the sweep in ``folder`` (same plan), skipping finished points.
        backend_config: Virtual rig and resolution (default :class:`VirtualBackendConfig`).
        backend_factory: Another backend (e.g. the live rig over ROS) instead of the virtual
            rig; it records into the recorder it is given. A backend with a ``close()`` method
            is closed at the end of the segment.
        backend_info: JSON-ready description of ``backend_factory``'s backend for the summary.
        progress: Hook called while points run (a progress bar).
        stop: Stop request checked during every point (a StopFlag for SIGINT/SIGTERM).
        on_point: Called after each finished point, once it is saved in the state file.
        figures: Analyse the bags and draw the figures at the end.

    Returns:
        The result.

    Raises:
        SweepInterrupted: When ``stop()`` turned true; finished points stay in the state file.
        SweepStateError: For a folder that cannot be started or resumed.
    """
    folder = Path(folder)
    config = backend_config if backend_config is not None else VirtualBackendConfig()
    if backend_factory is None:
        info = {"name": "virtual", **{f.name: getattr(config, f.name) for f in fields(config)}}
    else:
        info = dict(backend_info or {"name": "custom"})
    state = _prepare(plan, folder, resume, str(info.get("name", "custom")))
    done = state.done()
    todo = [p for p in plan.points if p.index not in done]
    measured: list[PointMeasurement] = []
    started = time.perf_counter()
    if todo:
        segment = len(state.segments)
        rel = f"{BAGS_DIR}/segment_{segment:03d}"
        while (folder / rel).exists():  # a segment whose state was never saved (killed)
            segment += 1
            rel = f"{BAGS_DIR}/segment_{segment:03d}"
        state.segments.append(rel)
        save_state(state, folder)
        t0 = state.clock_s + (SEGMENT_GAP_S if state.points or segment else 0.0)
        backend: SweepBackend | None = None
        try:
            with BagRecorder(folder / rel) as recorder:
                if backend_factory is None:
                    backend = VirtualSweepBackend(plan.tail, config, t0_s=t0, recorder=recorder)
                else:
                    backend = backend_factory(recorder, t0)
                try:
                    for point in todo:
                        m = measure_point(backend, plan.settings, point, segment=segment,
                                          points_total=len(plan.points),
                                          points_done=len(state.points), progress=progress,
                                          stop=stop)
                        state.add(m)
                        save_state(state, folder)
                        measured.append(m)
                        if on_point is not None:
                            on_point(m)
                finally:
                    close = getattr(backend, "close", None)
                    if callable(close):
                        close()
        except SweepInterrupted:
            if backend is not None:
                state.clock_s = max(state.clock_s, backend.now_s())
            save_state(state, folder)
            raise
    wall = time.perf_counter() - started
    summary = build_summary(plan, folder, state.segments, state.points, info,
                            wall_time_s=wall if not resume else None, figures=figures)
    return SweepResult(folder, tuple(measured), tuple(sorted(done)), summary, wall)
