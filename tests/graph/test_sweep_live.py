"""`robochlam sweep --rig graph` drives the virtual-rig graph of `robochlam run` over ROS."""

import json
import math
import sys

import pytest

from robochlam_nodes.analysis.analyze import analyze_bag
from robochlam_nodes.bags.reader import BagReader

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]


@pytest.mark.graph
def test_live_sweep_of_two_points_against_the_running_virtual_rig(procs, tmp_path):
    run = procs.start("run", [*ROBOCHLAM, "run", "--single-process", "--quiet"])
    out = tmp_path / "sweep"
    sweep = procs.start("sweep", [
        *ROBOCHLAM, "sweep", "--rig", "graph", "--omegas", "5,4.5", "--cycles", "1",
        "--settle-periods", "1", "--ramp-periods", "1", "--tare-s", "0.5", "--out", str(out),
        "--no-figures",
    ])
    # Real time: graph start-up, then ~7 s per point.
    code = sweep.popen.wait(timeout=120)
    assert code == 0, sweep.output() + run.output()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == {"name": "live", "rig": "graph"}
    rows = summary["points"]
    assert [r["angular_frequency_rad_s"] for r in rows] == [5.0, 4.5]
    for r in rows:
        # The graph's true tail is 3 % stiffer than the nominal one; the gauge noise is 1e-4 V.
        assert abs(r["relative_residual"]) < 0.08
        # Recovered from the corrected trial (no gain in the message): |gain| = 0.5 N/V times
        # sqrt(noise^2 / m + sigma_zero^2), noise 1e-4 V over ~500-sample tares: ~2e-6 N.
        assert 5e-7 < r["measured_mean_force_uncertainty_n"] < 1e-5
        assert r["measurement"]["samples"] > 500  # 1 kHz over one period of ~1.3 s
    with BagReader(out / "bags" / "segment_000") as reader:
        topics = reader.topics()
        assert topics["/robochlam/strain_gauge/corrected_trial"].count == 2
        assert topics["/robochlam/thrust/measured"].count > 1000
        assert topics["/robochlam/actuator/actuation"].count > 100
    # The analysis of the sweep's bag measures each point on the recorded corrected trial with
    # the sweep's implementation: one answer, within the combined uncertainty.
    analysis = analyze_bag(out / "bags" / "segment_000", settle_periods=1.0, theory_curves=False)
    assert len(analysis.conditions) == len(rows)
    for r, cond in zip(rows, analysis.conditions, strict=True):
        assert cond.thrust_source.startswith("corrected trial")
        assert cond.cycles == 1
        combined = math.hypot(r["measured_mean_force_uncertainty_n"],
                              cond.measured_mean_force_uncertainty_n)
        assert abs(cond.measured_mean_force_n - r["measured_mean_force_n"]) < combined
    assert sweep.stop() == 0
    assert run.stop() == 0, run.output()
