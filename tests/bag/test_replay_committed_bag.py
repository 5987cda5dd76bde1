"""A committed bag of the virtual rig, replayed into the live model and comparator, gives the
residuals that `robochlam analyze` computes offline from the same bag.

Tolerance: the same number of settled cycles; measured and predicted period means within 0.5 %
(live, the comparator pairs each measured sample with the prediction at the nearest actuation
stamp, 100 Hz; offline, the prediction is evaluated at the measured stamps).
"""

import math
import sys

import pytest
from rclpy.parameter import Parameter

from robochlam_msgs.msg import Residuals
from robochlam_nodes.analysis import analyze_bag, load_tail_description
from robochlam_nodes.nodes.comparator_node import ComparatorNode
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.ros.qos import STATE
from ros_harness import ROOT

BAG = ROOT / "bags" / "virtual_rig_calL3.11"
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
REL_TOL = 5e-3


@pytest.mark.graph
def test_replayed_committed_bag_gives_the_offline_residuals(ros, procs, tmp_path):
    tail_file = tmp_path / "tail.yaml"
    tail_file.write_text(
        "length_m: 0.2\nstiffness_n_m2: 6.1e-4\nxi_perp_pa_s: 6.82\nxi_par_pa_s: 3.47\n"
    )
    offline = analyze_bag(
        BAG, method="linear", tail=load_tail_description(tail_file), theory_curves=False
    )
    assert len(offline.conditions) == 1
    expected = offline.conditions[0]
    assert expected.cycles >= 4

    ros.add(
        ModelNode(context=ros.context, parameter_overrides=[Parameter("method", value="linear")])
    )
    ros.add(
        ComparatorNode(
            context=ros.context, parameter_overrides=[Parameter("publish_rate_hz", value=20.0)]
        )
    )
    residuals = ros.collect(Residuals, "/robochlam/comparator/residuals", STATE)
    replay = procs.start(
        "replay",
        [
            *ROBOCHLAM,
            "replay",
            str(BAG),
            "--rate",
            "2",
            "--wait-for-subscribers",
            "30",
            "--topics",
            "actuator/actuation",
            "thrust/measured",
        ],
    )
    ros.spin_until(lambda: not replay.running(), timeout_s=120, what="the end of the replay")
    assert replay.stop() == 0, replay.output()
    ros.spin_until(
        lambda: residuals and residuals[-1].cycles == expected.cycles,
        timeout_s=30,
        what=f"residuals over {expected.cycles} cycles",
    )
    live = residuals[-1]
    assert live.settled
    assert math.isclose(live.measured_mean_force, expected.measured_mean_force_n, rel_tol=REL_TOL)
    assert math.isclose(live.predicted_mean_force, expected.predicted_mean_force_n, rel_tol=REL_TOL)
    assert math.isclose(
        live.relative_mean_residual, expected.relative_mean_residual, abs_tol=2 * REL_TOL
    )
