"""Offline analysis of synthetic bags written by the project's recorder from a known model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robochlam_nodes.analysis.analyze import analyze_bag, summary_json, write_report
from robochlam_nodes.analysis.errors import AnalysisError
from robochlam_nodes.analysis.tail import TailDescription, load_tail_description
from robochlam_nodes.bags.errors import BagNotFoundError, EmptyTopicError
from robochlam_nodes.bags.writer import BagRecorder
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Drag, Filament, paper_scene
from unit.analysis.analysis_synthetic import Segment, write_bag

SEGMENTS = [Segment(1.31, 0.435, 6.0), Segment(5.24, 0.435, 8.0)]
SEED = 20061211


@pytest.fixture(scope="module")
def full_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("full") / "bag"
    preds = write_bag(path, paper_scene(), SEGMENTS, np.random.default_rng(SEED),
                      with_shapes=True, with_predicted=True, with_model=True)
    return path, preds


@pytest.fixture(scope="module")
def full_summary(full_bag):
    return analyze_bag(full_bag[0], method="linear", nonlinear_curve_points=3)


@pytest.mark.slow
def test_predicted_and_measured_means_are_recovered_per_condition(full_bag, full_summary):
    _, preds = full_bag
    conds = full_summary.conditions
    assert [c.angular_frequency_rad_s for c in conds] == [1.31, 5.24]
    # 6 periods - 2 settle, wraps at 1..5 periods -> 3 whole cycles; 8 periods -> 5
    assert [c.cycles for c in conds] == [3, 5]
    for cond, seg in zip(conds, SEGMENTS, strict=True):
        truth = preds[(seg.omega, seg.amplitude)].mean_force_n
        assert cond.method == "linear" and cond.source == "actuation"
        # the prediction averaged over the same whole cycles is the model's period mean
        assert cond.predicted_mean_force_n == pytest.approx(truth, rel=1e-3)
        # thrust = model + 2e-5 N white noise: the measured mean agrees within 4 sigma
        assert abs(cond.measured_mean_force_n - truth) <= 4 * cond.measured_mean_force_uncertainty_n
        assert cond.relative_mean_residual == pytest.approx(0.0, abs=1e-3)
        assert cond.rms_instantaneous_residual_n == pytest.approx(2e-5, rel=0.2)
        assert cond.recorded_predicted_mean_force_n == pytest.approx(truth, rel=2e-3)
        scene = paper_scene(seg.omega, seg.amplitude)
        assert cond.dimensionless_length == pytest.approx(scene.dimensionless_length)
        assert cond.measured_dimensionless_force == pytest.approx(
            cond.measured_mean_force_n / scene.force_scale_n)
    assert [round(c.dimensionless_length, 2) for c in conds] == [2.20, 3.11]


def test_paper_tail_default_is_stated(full_summary):
    assert full_summary.tail.is_default
    assert any("paper's tail is assumed" in n for n in full_summary.notes)


def test_shapes_are_compared_with_linear_and_nonlinear_theory(full_summary):
    for cond in full_summary.conditions:
        assert cond.shape_frames > 10
        assert set(cond.shape_differences) == {"E-linear", "E-nonlinear", "linear-nonlinear"}
        # measured = linear shapes (101 points) + 0.2 mm white noise in y:
        # ||dy||_2 / (L N) = sigma / (L sqrt(N)) = 2e-4 / (0.2 * sqrt(101)) ~ 1.0e-4, down to
        # sqrt(2/3) of that when resampling onto the common x grid interpolates between points
        expected = 2e-4 / (0.2 * math.sqrt(101))
        assert 0.7 * expected < cond.shape_differences["E-linear"] < 1.15 * expected
        assert cond.mean_shape_difference == cond.shape_differences["E-linear"]
        assert cond.shape_differences["linear-nonlinear"] > 0.0


def test_theory_curves_span_the_conditions(full_summary):
    curves = full_summary.theory_curves
    assert set(curves) == {"linear", "nonlinear a0=0.435"}
    ells = curves["linear"]["dimensionless_length"]
    assert min(ells) < 2.20 and max(ells) > 3.11
    # the linear calF peaks near calL = 2.1 (paper Fig. 2)
    forces = curves["linear"]["dimensionless_force"]
    assert 1.7 < ells[int(np.argmax(forces))] < 2.6


@pytest.mark.slow
def test_report_holds_summary_and_every_figure(full_summary, tmp_path):
    files = write_report(full_summary, tmp_path / "report")
    names = sorted(f.name for f in files)
    assert names == ["force_time.png", "mean_force_vs_L.png", "shape_differences.png",
                     "summary.json", "tail_shapes.png"]
    for f in files:
        assert f.stat().st_size > 1000
    data = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert len(data["conditions"]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # no temporary left behind


@pytest.mark.slow
def test_report_replaces_a_previous_report_but_not_other_directories(full_summary, tmp_path):
    out = tmp_path / "report"
    write_report(full_summary, out)
    (out / "stale.png").write_bytes(b"old")
    write_report(full_summary, out)
    assert not (out / "stale.png").exists() and (out / "summary.json").exists()
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(AnalysisError, match="not overwriting"):
        write_report(full_summary, other)
    assert [p.name for p in other.iterdir()] == ["keep.txt"]


def test_json_has_the_contract_fields(full_summary):
    data = json.loads(summary_json(full_summary))
    required = {"angular_frequency_rad_s", "amplitude_rad", "dimensionless_length", "cycles",
                "measured_mean_force_n", "measured_mean_force_uncertainty_n",
                "predicted_mean_force_n", "method"}
    for cond in data["conditions"]:
        assert required <= set(cond)


def test_standard_topics_only_bag_with_a_tail_file(tmp_path):
    tail_file = tmp_path / "tail.yaml"
    tail_file.write_text(
        "length_m: 0.25\nstiffness_n_m2: 1.3e-3\nviscosity_pa_s: 3.18\ndiameter_m: 0.61e-3\n"
        "wall_distance_m: 0.05\n"
    )
    tail = load_tail_description(tail_file)
    scene = tail.scene(0.814, 2.0)
    segments = [Segment(2.0, 0.814, 6.0), Segment(3.5, 0.6, 7.0)]
    preds = write_bag(tmp_path / "bag", scene, segments, np.random.default_rng(SEED),
                      with_actuation=False, force_rate_hz=150.0)
    summary = analyze_bag(tmp_path / "bag", method="linear", tail=tail, theory_curves=False)
    assert not summary.tail.is_default
    assert "actuation" not in summary.topics
    assert any("inferred from the base angle" in n for n in summary.notes)
    assert len(summary.conditions) == 2
    for cond, seg in zip(summary.conditions, segments, strict=True):
        assert cond.source == "joint_states"
        assert cond.angular_frequency_rad_s == pytest.approx(seg.omega, rel=1e-4)
        assert cond.amplitude_rad == pytest.approx(seg.amplitude, rel=1e-4)
        truth = preds[(seg.omega, seg.amplitude)].mean_force_n
        assert cond.predicted_mean_force_n == pytest.approx(truth, rel=2e-3)
        assert cond.measured_mean_force_n == pytest.approx(truth, rel=2e-3)
    # detection starts at the first upward zero crossing after a dip (one period in), then
    # two periods settle: 6 periods -> cycles [3P, 5P], 7 periods -> [3P, 6P]
    assert [c.cycles for c in summary.conditions] == [2, 3]


def test_bag_with_neither_actuation_nor_joint_states_is_refused(tmp_path):
    write_bag(tmp_path / "bag", paper_scene(), SEGMENTS[:1], np.random.default_rng(SEED),
              with_actuation=False, with_joint_states=False)
    with pytest.raises(AnalysisError, match="actuation cannot be known"):
        analyze_bag(tmp_path / "bag", method="linear")


def test_bag_without_thrust_topic_or_with_an_empty_one_is_refused(tmp_path):
    with BagRecorder(tmp_path / "a") as bag:
        bag.add_topic("/robochlam/actuator/joint_states", "sensor_msgs/msg/JointState")
    with pytest.raises(AnalysisError, match="thrust/measured"):
        analyze_bag(tmp_path / "a")
    with BagRecorder(tmp_path / "b") as bag:
        bag.add_topic("/robochlam/thrust/measured", "geometry_msgs/msg/WrenchStamped")
    with pytest.raises(EmptyTopicError, match="no messages"):
        analyze_bag(tmp_path / "b")
    with pytest.raises(BagNotFoundError):
        analyze_bag(tmp_path / "missing")


def test_too_short_conditions_are_skipped_with_a_note_or_refused(tmp_path):
    write_bag(tmp_path / "bag", paper_scene(), [Segment(1.31, 0.435, 2.5)],
              np.random.default_rng(SEED))
    with pytest.raises(AnalysisError, match="no steady actuation condition"):
        analyze_bag(tmp_path / "bag", method="linear", theory_curves=False)
    summary = analyze_bag(tmp_path / "bag", method="linear", theory_curves=False,
                          settle_periods=0.5)
    assert summary.conditions[0].cycles == 1


def test_progress_is_reported_up_to_completion(full_bag):
    calls = []
    analyze_bag(full_bag[0], method="linear", theory_curves=False,
                progress=lambda f, m: calls.append((f, m)))
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(calls) >= 3


def test_another_tail_changes_the_prediction_not_the_measurement(full_bag, full_summary):
    assert not any("different tails" in n for n in full_summary.notes)
    assert full_summary.conditions[0].recorded_dimensionless_length == pytest.approx(
        full_summary.conditions[0].dimensionless_length)
    stiff = TailDescription(Filament(0.2, 1.3e-3), Drag(6.82, 3.47), "stiffer")
    other = analyze_bag(full_bag[0], method="linear", tail=stiff, theory_curves=False)
    # the live model in the bag used the paper tail: the summary says the tails differ
    assert sum("describe different tails" in n for n in other.notes) == 2
    for a, b in zip(full_summary.conditions, other.conditions, strict=True):
        assert a.measured_mean_force_n == b.measured_mean_force_n
        assert a.dimensionless_length > b.dimensionless_length
        expected = predict(stiff.scene(a.amplitude_rad, a.angular_frequency_rad_s),
                           method="linear").mean_force_n
        assert b.predicted_mean_force_n == pytest.approx(expected, rel=1e-3)



def test_fast_wrench_reading_equals_the_full_decode(rng):
    from robochlam_nodes.analysis.analyze import wrench_stamp_and_force_x
    from robochlam_nodes.bags.messages import deserialize, header, make, serialize

    for frame in ("", "a", "swimmer_body", "seven77", "eight888"):
        for _ in range(5):
            t, fx = float(rng.uniform(0, 1e6)), float(rng.normal())
            force = make("geometry_msgs/msg/Vector3", x=fx, y=1.0, z=2.0)
            raw = serialize(make("geometry_msgs/msg/WrenchStamped", header=header(t, frame),
                                 wrench=make("geometry_msgs/msg/Wrench", force=force)))
            full = deserialize(raw, "geometry_msgs/msg/WrenchStamped")
            stamp = full.header.stamp.sec + full.header.stamp.nanosec * 1e-9
            assert wrench_stamp_and_force_x(raw) == (stamp, full.wrench.force.x)
    assert wrench_stamp_and_force_x(b"\x00\x00\x00\x00" + bytes(40)) is None  # big endian
    assert wrench_stamp_and_force_x(b"\x00\x01\x00\x00") is None


def test_unknown_method_is_refused_before_reading(full_bag):
    from robochlam_nodes.ehd.errors import ModelError

    with pytest.raises(ModelError, match="unknown method 'spline'; registered methods are: auto"):
        analyze_bag(full_bag[0], method="spline")


def test_bag_recorded_from_a_looping_replay_is_refused_not_mixed(tmp_path, full_bag):
    from robochlam_nodes.bags.reader import BagReader

    with BagReader(full_bag[0]) as reader:
        items = list(reader.iter_raw())
        topics = reader.topics()
    span = items[-1].t_ns - items[0].t_ns + 1
    with BagRecorder(tmp_path / "looped") as bag:
        for name, info in topics.items():
            bag.add_topic(name, info.msgtype)
        for loop in range(2):  # same payloads (same header stamps), later bag time
            for item in items:
                bag.write(item.topic, item.t_ns + loop * span, item.raw)
    with pytest.raises(AnalysisError, match=r"jump back.*looping replay"):
        analyze_bag(tmp_path / "looped", method="linear", theory_curves=False)
