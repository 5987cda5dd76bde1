"""`robochlam replay` of a bag into the live model node and comparator node gives the period
means that the offline analysis (`robochlam_nodes.analysis.analyze_bag`) computes from that bag.

The bag is synthetic, written with the project's recorder core: actuation at 100 Hz and measured
thrust at 200 Hz from a known model (1.3 x the linear prediction of the paper's tail, plus seeded
noise). The replay runs as a process; the model (method linear) and the comparator run in this
process and see the bag only through DDS.

Tolerance: the same settled cycles (count equal); measured period mean within 0.2 % (identical
samples, unless best-effort delivery of thrust/measured drops a few); predicted period mean
within 0.2 % (live: the model's samples at the 100 Hz actuation stamps; offline: the prediction
at the 200 Hz measured stamps; the trapezoid error of the 2-omega thrust oscillation at that
sampling is ~1e-3 of its amplitude).
"""

import math
import sys

import numpy as np
import pytest
from rclpy.parameter import Parameter

from robochlam_msgs.msg import Residuals
from robochlam_nodes.analysis import analyze_bag
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, qos_profile
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.nodes.comparator_node import ComparatorNode
from robochlam_nodes.nodes.model_node import ModelNode
from robochlam_nodes.ros.qos import STATE

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
NS = "/robochlam"
OMEGA = 5.24  # rad/s: the paper's calL = 3.11, period 1.2 s
AMPLITUDE = 0.435
GAIN = 1.3  # measured = GAIN x linear prediction
DURATION_S = 7.5  # 2 settle periods + 4 whole cycles
T0_S = 100.0
REL_TOL = 2e-3


def _wrench(t, force):
    vec = make("geometry_msgs/msg/Vector3", x=float(force))
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(t, "swimmer_body"),
                          wrench=make("geometry_msgs/msg/Wrench", force=vec)))


def _write_bag(path, rng):
    pred = predict(paper_scene(OMEGA, AMPLITUDE), method="linear")
    events = []
    for t in T0_S + np.arange(0.0, DURATION_S, 0.01):
        phase = (OMEGA * (t - T0_S)) % (2 * math.pi)
        msg = make("robochlam_msgs/msg/Actuation", header=header(t, "tail_base"),
                   amplitude=AMPLITUDE, effective_amplitude=AMPLITUDE, angular_frequency=OMEGA,
                   phase=phase, base_angle=AMPLITUDE * math.sin(phase), state=2)
        events.append((t, f"{NS}/actuator/actuation", serialize(msg)))
    tm = T0_S + np.arange(0.0, DURATION_S, 0.005)
    forces = GAIN * np.interp((OMEGA * (tm - T0_S)) % (2 * math.pi), pred.phases_rad,
                              pred.force_n, period=2 * math.pi)
    forces += rng.normal(0.0, 0.02 * pred.mean_force_n, size=tm.size)
    events += [(t, f"{NS}/thrust/measured", _wrench(t, f)) for t, f in zip(tm, forces, strict=True)]
    events.sort(key=lambda e: e[0])
    with BagRecorder(path) as bag:
        bag.add_topic(f"{NS}/actuator/actuation", "robochlam_msgs/msg/Actuation", [qos_profile()])
        bag.add_topic(f"{NS}/thrust/measured", "geometry_msgs/msg/WrenchStamped",
                      [qos_profile("best_effort")])
        for t, topic, raw in events:
            bag.write(topic, round(t * 1e9), raw)
    return sum(1 for e in events if e[1].endswith("actuation"))


@pytest.mark.graph
def test_replay_into_model_and_comparator_gives_the_offline_period_means(ros, procs, tmp_path,
                                                                        rng):
    bag = tmp_path / "bag"
    n_actuation = _write_bag(bag, rng)
    offline = analyze_bag(bag, method="linear", theory_curves=False)
    assert len(offline.conditions) == 1
    expected = offline.conditions[0]
    assert expected.cycles >= 3

    ros.add(ModelNode(context=ros.context, parameter_overrides=[
        Parameter("method", value="linear")]))
    comparator = ros.add(ComparatorNode(context=ros.context, parameter_overrides=[
        Parameter("publish_rate_hz", value=20.0)]))
    residuals = ros.collect(Residuals, f"{NS}/comparator/residuals", STATE)
    replay = procs.start("replay", [*ROBOCHLAM, "replay", str(bag), "--wait-for-subscribers",
                                    "30"])
    ros.spin_until(lambda: not replay.running(), timeout_s=90, what="the end of the replay")
    code = replay.stop()
    assert code == 0, replay.output()
    assert "replayed" in replay.output()
    ros.spin_until(lambda: comparator.received["actuation"] == n_actuation
                   and comparator.received["thrust_predicted"] == n_actuation,
                   timeout_s=30, what="every actuation and prediction at the comparator")
    ros.spin_until(lambda: residuals and residuals[-1].cycles == expected.cycles,
                   timeout_s=30, what=f"residuals over {expected.cycles} cycles")
    live = residuals[-1]
    assert live.settled
    assert math.isclose(live.measured_mean_force, expected.measured_mean_force_n,
                        rel_tol=REL_TOL)
    assert math.isclose(live.predicted_mean_force, expected.predicted_mean_force_n,
                        rel_tol=REL_TOL)
    assert math.isclose(live.relative_mean_residual, expected.relative_mean_residual,
                        abs_tol=2 * REL_TOL * GAIN)
    # The model's gain is what the comparator sees: +30 % (seeded noise averages out).
    assert math.isclose(live.relative_mean_residual, GAIN - 1.0, abs_tol=0.02)
