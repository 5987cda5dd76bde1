"""The live Comparator fed a bag's messages in order gives the period means analyze_bag reports."""

from __future__ import annotations

import numpy as np
import pytest

from robochlam_nodes.analysis.analyze import analyze_bag
from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.compare.comparator import Comparator, ComparatorConfig
from robochlam_nodes.ehd.scene import paper_scene
from unit.analysis.analysis_synthetic import Segment, write_bag


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_comparator_over_a_bag_agrees_with_the_offline_analysis(tmp_path):
    write_bag(tmp_path / "bag", paper_scene(), [Segment(2.0, 0.435, 7.0)],
              np.random.default_rng(3), with_predicted=True, force_rate_hz=300.0)
    summary = analyze_bag(tmp_path / "bag", method="linear", theory_curves=False)
    (cond,) = summary.conditions

    comp = Comparator(ComparatorConfig(tolerance_s=0.02))
    with BagReader(tmp_path / "bag") as reader:
        for item in reader.messages():
            msg, t = item.msg, stamp(item.msg)
            if item.topic.endswith("actuator/actuation"):
                comp.on_actuation(t, msg.phase, msg.angular_frequency, msg.amplitude,
                                  running=msg.state == 2)
            elif item.topic.endswith("thrust/measured"):
                comp.on_measured(t, msg.wrench.force.x)
            elif item.topic.endswith("thrust/predicted"):
                comp.on_predicted(t, msg.wrench.force.x)
    live = comp.residuals(0.0)
    assert live.cycles == cond.cycles == 4
    # same cycles, same samples, same time average: equal to rounding
    assert live.measured_mean_force_n == pytest.approx(cond.measured_mean_force_n, rel=1e-9)
    assert live.predicted_mean_force_n == pytest.approx(cond.recorded_predicted_mean_force_n,
                                                        rel=1e-9)
    assert live.measured_mean_force_uncertainty_n == pytest.approx(
        cond.measured_mean_force_uncertainty_n, rel=1e-9)
