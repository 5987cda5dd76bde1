"""Interrupted sweeps keep their finished points; resume measures the rest, once each."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_interrupt import interrupt_when

from robochlam_nodes.analysis.tail import paper_tail
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.sweep.errors import SweepInterrupted, SweepStateError
from robochlam_nodes.sweep.plan import SweepPlan, SweepSettings
from robochlam_nodes.sweep.runner import run_sweep
from robochlam_nodes.sweep.state import STATE_FILE, load_state

from .conftest import OMEGAS, SHORT

REPO = Path(__file__).resolve().parents[3]


def _interrupt_after_first_point(plan, folder):
    finished = []
    stages = []

    def stop():
        # Inside point 2, once it settles: the abandoned point leaves data in the bag.
        return bool(finished) and "settle" in stages

    def progress(p):
        if p.point.index == 1:
            stages.append(p.stage)

    with pytest.raises(SweepInterrupted, match="point 2/3"):
        run_sweep(plan, folder, on_point=finished.append, stop=stop, progress=progress,
                  figures=False)
    return finished


@pytest.mark.slow
def test_resume_after_an_interruption_measures_each_point_once(short_plan, tmp_path):
    folder = tmp_path / "sweep"
    finished = _interrupt_after_first_point(short_plan, folder)
    state = load_state(folder)
    assert [m.point.index for m in state.points] == [0]
    assert state.segments == ["bags/segment_000"]
    assert state.clock_s > finished[0].t_end_s  # the abandoned point's time is kept
    result = run_sweep(short_plan, folder, resume=True)
    assert result.skipped == (0,)
    assert [m.point.index for m in result.measured] == [1, 2]
    rows = result.summary["points"]
    assert [r["index"] for r in rows] == [0, 1, 2]
    assert result.summary["segments"] == ["bags/segment_000", "bags/segment_001"]
    # The resumed segment's clock continues after the interrupted one's.
    assert result.measured[0].t_start_s > state.clock_s
    assert rows[0]["measured_mean_force_n"] == pytest.approx(finished[0].mean_force_n)
    # Each segment bag is complete; the first holds the finished point and the abandoned one.
    for rel, trials in (("bags/segment_000", 1), ("bags/segment_001", 2)):
        with BagReader(folder / rel) as reader:
            counts = reader.topics()
            assert counts["/robochlam/strain_gauge/corrected_trial"].count == trials
    assert {"mean_force_vs_L.png", "tail_shapes.png"} <= set(result.summary["figures"])
    assert all(r.get("analyzed_cycles") == 2 for r in rows)


@pytest.mark.slow
def test_resume_of_a_finished_sweep_measures_nothing(short_plan, tmp_path):
    plan = SweepPlan.from_omegas(paper_tail(), SHORT, OMEGAS[2:])
    folder = tmp_path / "done"
    run_sweep(plan, folder, figures=False)
    again = run_sweep(plan, folder, resume=True, figures=False)
    assert again.measured == () and again.skipped == (0,)
    assert len(again.summary["points"]) == 1


def test_resume_with_another_plan_is_refused(short_plan, tmp_path):
    folder = tmp_path / "sweep"
    _interrupt_after_first_point(short_plan, folder)
    other = SweepPlan.from_omegas(paper_tail(), SweepSettings(cycles=5), OMEGAS)
    with pytest.raises(SweepStateError, match="another plan"):
        run_sweep(other, folder, resume=True, figures=False)


def test_resume_on_another_backend_is_refused(short_plan, tmp_path):
    folder = tmp_path / "sweep"
    _interrupt_after_first_point(short_plan, folder)

    def factory(recorder, t0):
        raise AssertionError("the backend must not be built")

    with pytest.raises(SweepStateError, match="virtual backend"):
        run_sweep(short_plan, folder, resume=True, backend_factory=factory,
                  backend_info={"name": "live"}, figures=False)


def test_a_new_sweep_refuses_a_used_folder_and_resume_needs_a_state(short_plan, tmp_path):
    folder = tmp_path / "used"
    folder.mkdir()
    (folder / STATE_FILE).write_text("{}")
    with pytest.raises(SweepStateError, match="--resume"):
        run_sweep(short_plan, folder, figures=False)
    with pytest.raises(SweepStateError, match="not a version-1 sweep state"):
        run_sweep(short_plan, folder, resume=True, figures=False)
    with pytest.raises(SweepStateError, match="nothing to resume"):
        run_sweep(short_plan, tmp_path / "empty", resume=True, figures=False)


@pytest.mark.slow
def test_sigint_to_the_command_keeps_the_finished_points(tmp_path):
    folder = tmp_path / "cli"
    args = [sys.executable, "-m", "robochlam_nodes.cli.main", "sweep", "--omegas",
            "5.24,5.0,4.8,4.6", "--out", str(folder), "--cycles", "2", "--tare-s", "0.5",
            "--no-figures"]
    env = dict(os.environ, PYTHONPATH=str(REPO / "robochlam_nodes") + os.pathsep
               + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    state_file = folder / STATE_FILE
    err = interrupt_when(
        proc,
        lambda: state_file.exists() and bool(json.loads(state_file.read_text())["points"]),
        60.0, poll_s=0.05,
    )
    state = load_state(folder)
    if proc.returncode == 0:
        pytest.fail(f"the sweep finished before the interrupt arrived: {err}")
    assert proc.returncode == 130, err
    assert "--resume" in err
    done = [m.point.index for m in state.points]
    assert done and done == list(range(len(done))) and len(done) < 4
    with BagReader(folder / "bags/segment_000") as reader:
        assert reader.topics()["/robochlam/thrust/measured"].count > 0
