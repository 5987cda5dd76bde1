"""A three-point sweep on the simulated virtual rig, end to end: bag, summary, figures."""

import json
import math

import numpy as np
import pytest

from robochlam_nodes.analysis.analyze import analyze_bag
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Actuation
from robochlam_nodes.sweep.report import parabola_vertex
from robochlam_nodes.sweep.runner import run_sweep
from robochlam_nodes.sweep.virtual import TOPICS, VirtualBackendConfig


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    from robochlam_nodes.analysis.tail import paper_tail
    from robochlam_nodes.sweep.plan import SweepPlan

    from .conftest import OMEGAS, SHORT

    folder = tmp_path_factory.mktemp("sweep") / "run"
    plan = SweepPlan.from_omegas(paper_tail(), SHORT, OMEGAS)
    progress = []
    result = run_sweep(plan, folder, progress=progress.append)
    return plan, folder, result, progress


@pytest.mark.slow
def test_measured_mean_force_matches_the_true_tail_within_one_percent(swept):
    plan, _, result, _ = swept
    cfg = VirtualBackendConfig()
    rig = cfg.rig_config(plan.tail)
    for row in result.summary["points"]:
        true = predict(rig.true_scene(Actuation(plan.settings.amplitude_rad,
                                                row["angular_frequency_rad_s"])),
                       method="nonlinear", tolerance=0.002)
        # Noise-limited: sigma ~ 3e-6 N on ~1e-3 N, plus ~1e-3 from the simulated resolution.
        assert row["measured_mean_force_n"] == pytest.approx(true.mean_force_n, rel=0.01)
        assert row["measured_mean_force_uncertainty_n"] > 0.0
        assert abs(row["measured_mean_force_n"] - true.mean_force_n) < (
            5 * row["measured_mean_force_uncertainty_n"] + 3e-3 * true.mean_force_n)


@pytest.mark.slow
def test_summary_rows_are_consistent_with_the_nominal_model(swept):
    plan, _, result, _ = swept
    rows = result.summary["points"]
    assert [r["index"] for r in rows] == [0, 1, 2]
    for r in rows:
        scene = plan.tail.scene(plan.settings.amplitude_rad, r["angular_frequency_rad_s"])
        assert r["dimensionless_length"] == pytest.approx(scene.dimensionless_length)
        scale = scene.force_scale_n
        assert r["measured_dimensionless_force"] == pytest.approx(
            r["measured_mean_force_n"] / scale)
        assert r["nonlinear_dimensionless_force"] == pytest.approx(
            r["nonlinear_mean_force_n"] / scale)
        assert r["residual_mean_force_n"] == pytest.approx(
            r["measured_mean_force_n"] - r["predicted_mean_force_n"])
        # The true tail is 3 % stiffer than the nominal one: a few percent, not zero.
        assert 1e-3 < abs(r["relative_residual"]) < 0.05
        assert all(math.isfinite(v) for v in r.values() if isinstance(v, float))


def test_drift_correction_moves_the_mean_by_the_injected_drift(swept):
    _, _, result, _ = swept
    cfg = VirtualBackendConfig()
    gain = 1.0 / cfg.gauge_gain_v_per_n
    for r in result.summary["points"]:
        m = r["measurement"]
        # The provisional value keeps the start zero: it is off by the drift accumulated from
        # the start tare to the middle of the averaged window.
        mid = 0.5 * (m["t_average_start_s"] + m["t_average_end_s"])
        expected = gain * cfg.drift_rate_v_per_s * (mid - m["start_tare"]["t_s"])
        shift = r["provisional_mean_force_n"] - r["measured_mean_force_n"]
        assert shift == pytest.approx(expected, rel=0.1, abs=4 * r[
            "measured_mean_force_uncertainty_n"])
        # The zeros differ by the drift between the tares, within 4 sigma of their noise.
        sem = math.hypot(*(m[k]["noise_v"] / math.sqrt(m[k]["samples"])
                           for k in ("start_tare", "end_tare")))
        assert r["drift_v"] == pytest.approx(
            cfg.drift_rate_v_per_s * (m["end_tare"]["t_s"] - m["start_tare"]["t_s"]),
            abs=4 * sem)


def test_figures_and_summary_are_written(swept):
    _, folder, result, _ = swept
    names = {"force_time.png", "mean_force_vs_L.png", "tail_shapes.png",
             "shape_differences.png"}
    assert names <= set(result.summary["figures"])
    for name in names:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    on_disk = json.loads((folder / "summary.json").read_text())
    assert on_disk["points"][1]["measured_mean_force_n"] == pytest.approx(
        result.summary["points"][1]["measured_mean_force_n"])
    for r in on_disk["points"]:
        assert r["analyzed_cycles"] == 2
        assert r["shape_frames"] > 0
        # the analysis of the bag reproduces the sweep's mean (one implementation)
        assert r["analyzed_thrust_source"].startswith("corrected trial")
        assert abs(r["analysis_difference_sigma"]) < 1e-3
    assert on_disk["maximum"]["linear_theory"]["dimensionless_length"] == pytest.approx(
        2.158, abs=0.01)


def test_bag_holds_the_standard_topics_and_analyze_finds_every_point(swept):
    plan, folder, result, _ = swept
    bag = folder / result.summary["segments"][0]
    with BagReader(bag) as reader:
        topics = reader.topics()
        for topic, msgtype in TOPICS.values():
            assert topics[topic].msgtype == msgtype
            assert topics[topic].count > 0
        assert topics[TOPICS["corrected_trial"][0]].count == 3
    summary = analyze_bag(bag, tail=plan.tail, theory_curves=False, settle_periods=1.75)
    omegas = [c.angular_frequency_rad_s for c in summary.conditions]
    assert omegas == pytest.approx([p.angular_frequency_rad_s for p in plan.points])


def test_progress_reports_every_stage_and_the_running_mean(swept):
    _, _, result, progress = swept
    stages = {p.stage for p in progress}
    assert {"tare", "ramp", "settle", "average", "ramp down", "end tare", "done"} <= stages
    done = [p for p in progress if p.stage == "done"]
    assert [p.points_done for p in done] == [0, 1, 2]
    assert [p.running_mean_force_n for p in done] == pytest.approx(
        [r["measured_mean_force_n"] for r in result.summary["points"]])
    for index in range(3):
        assert any(p.stage == "average" and p.running_mean_force_n is not None
                   and p.point.index == index for p in progress)


def test_parabola_vertex_finds_the_maximum_and_refuses_an_unbracketed_one():
    x = np.array([1.5, 2.0, 2.5, 3.0])
    y = -(x - 2.1) ** 2 + 0.3
    assert parabola_vertex(x, y) == pytest.approx((2.1, 0.3))
    assert parabola_vertex(x, x) is None
    assert parabola_vertex(x[:2], y[:2]) is None
