"""Another lab's bag (independent generator, any_lab_bag.py): no-load correction, shapes, names.

Truth: the generator's period means FORCE_N; the bag's gauge carries OFFSET_N + DRIFT_N_PER_S t.
Tolerance: each analysed period mean within 2 of its own standard uncertainties of the truth;
without the correction the offset puts them more than 3 uncertainties off.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robochlam_nodes.analysis.analyze import TopicChoice, analyze_bag, write_report
from robochlam_nodes.analysis.errors import AnalysisError
from robochlam_nodes.analysis.images import read_calibration_file
from robochlam_nodes.cli.main import main
from unit.analysis.any_lab_bag import FORCE_N, RENAMED, write_any_lab_bag

K_SIGMA = 2.0


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_any_lab_bag(tmp_path_factory.mktemp("lab") / "lab")


@pytest.fixture(scope="module")
def lab_summary(lab: Path):
    progress: list[str] = []
    summary = analyze_bag(lab, calibration=read_calibration_file(f"{lab}_calibration.yaml"),
                          theory_curves=False, progress=lambda f, m: progress.append(m))
    return summary, progress


def _means(summary) -> list[tuple[float, float]]:
    return [(c.measured_mean_force_n, c.measured_mean_force_uncertainty_n)
            for c in summary.conditions]


@pytest.mark.slow
def test_period_means_after_the_no_load_correction_match_the_truth(lab_summary) -> None:
    summary, _ = lab_summary
    assert len(summary.conditions) == 3
    for (mean, sigma), truth in zip(_means(summary), FORCE_N, strict=True):
        assert abs(mean - truth) <= K_SIGMA * sigma, (mean, sigma, truth)
    assert len(summary.rests) == 4
    info = summary.conditions[1].no_load
    assert info["interpolated"] and len(info["rests"]) == 2
    assert info["drift_n_per_s"] == pytest.approx(1e-5, rel=0.5)
    assert info["zero_uncertainty_n"] > 0.0


def test_without_the_correction_the_offset_biases_the_means(lab: Path) -> None:
    summary = analyze_bag(lab, tare=False, theory_curves=False)
    for (mean, sigma), truth in zip(_means(summary), FORCE_N, strict=True):
        assert mean - truth > 3.0 * sigma
    assert any("--no-tare" in n for n in summary.notes)


@pytest.mark.slow
def test_camera_frames_are_tracked_with_a_calibration_file_and_fig5_is_drawn(
    lab_summary, tmp_path: Path
) -> None:
    summary, progress = lab_summary
    assert all(c.shape_frames >= 10 for c in summary.conditions)
    assert all("E-linear" in c.shape_differences for c in summary.conditions)
    assert any(m.startswith("tracking frame") for m in progress)
    files = {p.name for p in write_report(summary, tmp_path / "report")}
    assert {"shape_differences.png", "tail_shapes.png", "mean_force_vs_L.png"} <= files


def test_without_a_calibration_the_frames_are_not_tracked_and_the_note_says_why(lab: Path):
    summary = analyze_bag(lab, theory_curves=False)
    assert all(c.shape_frames == 0 for c in summary.conditions)
    assert any("--calibration FILE" in n for n in summary.notes)


@pytest.mark.slow
def test_the_same_bag_as_ros1_gives_the_same_numbers(lab: Path, lab_summary, tmp_path) -> None:
    from rosbags.convert import convert

    ros1 = tmp_path / "lab.bag"
    convert([lab], ros1, "", 2, None, "none", None, None, [], [], [], [])
    summary = analyze_bag(ros1, calibration=read_calibration_file(f"{lab}_calibration.yaml"),
                          theory_curves=False)
    for (a, _), (b, _) in zip(_means(summary), _means(lab_summary[0]), strict=True):
        assert a == pytest.approx(b, rel=1e-9)
    assert [c.shape_frames for c in summary.conditions] == [
        c.shape_frames for c in lab_summary[0].conditions]


@pytest.fixture(scope="module")
def renamed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_any_lab_bag(tmp_path_factory.mktemp("renamed") / "lab", RENAMED)


@pytest.mark.slow
def test_renamed_topics_work_with_the_flags(renamed: Path, lab_summary) -> None:
    choice = TopicChoice(thrust=RENAMED.thrust, angle=RENAMED.joints, joint=RENAMED.joint,
                         image=RENAMED.image, thrust_axis=RENAMED.axis)
    summary = analyze_bag(renamed, topics=choice, theory_curves=False,
                          calibration=read_calibration_file(f"{renamed}_calibration.yaml"))
    for (a, _), (b, _) in zip(_means(summary), _means(lab_summary[0]), strict=True):
        assert a == pytest.approx(b, rel=1e-9)
    assert summary.topics["image"] == RENAMED.image


def test_a_bag_whose_topics_do_not_match_lists_its_topics(renamed: Path, capsys) -> None:
    with pytest.raises(AnalysisError, match=r"it has: /arm/joint_states \(sensor_msgs"):
        analyze_bag(renamed, theory_curves=False)
    with pytest.raises(AnalysisError, match="--joint 'elbow' is not in /arm/joint_states; its "
                                            "joints are: shoulder, oar"):
        analyze_bag(renamed, theory_curves=False, topics=TopicChoice(
            thrust=RENAMED.thrust, angle=RENAMED.joints, joint="elbow"))


@pytest.mark.slow
def test_cli_analyze_with_the_flags_writes_the_report(renamed: Path, tmp_path, capsys) -> None:
    out = tmp_path / "report"
    code = main(["analyze", str(renamed), "--out", str(out), "--json", "--no-theory-curves",
                 "--thrust-topic", RENAMED.thrust, "--angle-topic", RENAMED.joints, "--joint",
                 RENAMED.joint, f"--thrust-axis={RENAMED.axis}", "--image-topic", RENAMED.image,
                 "--calibration", f"{renamed}_calibration.yaml", "--every", "2"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["conditions"]) == 3 and data["integrity"]["ok"]
    assert all(c["shape_frames"] >= 5 for c in data["conditions"])
