"""Record -> analyze as a user runs it: ``run --record`` on the live virtual rig, then every tool.

One 60 s recording (the issue's acceptance check; 20 s and 30 s bags held no steady condition
here: under the shared load the gauge's first thrust arrives 10-15 s after the start, and the
1.31 rad/s condition needs two settle periods and a whole cycle, 14.4 s, after it), then
``analyze --json``, ``fit --json``, ``replay`` and ``track`` on that very bag. The bag holds
the actuator's joint states as rclpy lays them out, with bytes after the last field.

Such a bag has no tare and no rest: its thrust rests on the gauge calibration's zero, and the
virtual rig's gauge drifts 1e-6 N/s from its start (about 3.5e-5 N, 2 % of the thrust, at the
cycles' middle). The gauge states that drift (its calibration's ``drift_spec_v_per_s``), its
readings carry it, and analyze's and fit's error bars must hold the virtual rig's truth with it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from robochlam_nodes.bags.messages import serialize
from robochlam_nodes.bags.reader import BagReader
from ros_harness import ROOT, ProcessPool

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
DURATION_S = 60
TAIL = ROOT / "bags" / "paper_tail.yaml"
pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.timeout(420)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A bag of ``robochlam run --record BAG --duration 60`` on the virtual rig."""
    work = tmp_path_factory.mktemp("loop")
    bag = work / "bag"
    pool = ProcessPool(work)
    try:
        run = pool.start("run", [*ROBOCHLAM, "run", "--record", str(bag),
                                 "--duration", str(DURATION_S)])
        code = run.popen.wait(timeout=DURATION_S + 120)
        assert code == 0, run.output()
        assert "Traceback" not in run.output()
    finally:
        pool.close()
    return bag, work


def _robochlam(*argv: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    """Run a robochlam command to its end (bounded); it must succeed without a traceback."""
    done = subprocess.run([*ROBOCHLAM, *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout_s, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, f"robochlam {' '.join(argv)}:\n{done.stdout}\n{done.stderr}"
    assert "Traceback" not in done.stderr
    return done


def test_the_recorded_joint_states_carry_rclpys_padding_after_their_last_field(recorded):
    bag, _ = recorded
    with BagReader(bag) as reader:
        topic = "/robochlam/actuator/joint_states"
        items = list(reader.iter_raw([topic]))
        padded = [item for item in items if len(serialize(reader.decode(item))) < len(item.raw)]
    assert items and len(padded) == len(items)  # what rosbags' own decoder refuses


def _true_tail(path):
    """The virtual rig's true tail (the graph's defaults) as a tail description file."""
    from robochlam_nodes.nodes.virtual_rig_node import VirtualRigParams

    cfg = VirtualRigParams().config()
    path.write_text(f"length_m: {cfg.filament.length_m}\nstiffness_n_m2: "
                    f"{cfg.filament.stiffness_n_m2}\nxi_perp_pa_s: {cfg.drag.xi_perp_pa_s}\n"
                    f"xi_par_pa_s: {cfg.drag.xi_par_pa_s}\n")
    return path, cfg


def test_analyze_against_the_true_tail_agrees_within_its_stated_uncertainty(recorded):
    bag, work = recorded
    tail, _ = _true_tail(work / "true_tail.yaml")
    done = _robochlam("analyze", str(bag), "--json", "--tail", str(tail), "--out",
                      str(work / "report_true"), "--no-theory-curves")
    conditions = json.loads(done.stdout)["conditions"]
    assert conditions
    for c in conditions:
        assert c["zero"].startswith("the gauge calibration's zero (no tare in the bag), drift "
                                    "not measured: +-"), c["zero"]
        # The zero's part is the drift allowance since the gauge's first sample (seen: 3.5e-5
        # of 3.5e-5 N with the statistical part 4e-6 N, where the uncounted zero had put the
        # mean 8 u off; 1.6e-5 of 3.5e-5 N on a recording under load, its cycles earlier).
        u, systematic = (c["measured_mean_force_uncertainty_n"],
                         c["measured_mean_force_systematic_n"])
        assert 0.0 < systematic <= u
        # The rig drifts at exactly the stated rate, from before the gauge's first sample: the
        # pull is about 1 by construction (seen 0.93); 2 u bounds it.
        assert abs(c["measured_mean_force_n"] - c["predicted_mean_force_n"]) < 2.0 * u, c


def test_analyze_reads_the_bag_and_its_period_means_agree_with_the_predictions(recorded):
    bag, work = recorded
    done = _robochlam("analyze", str(bag), "--json", "--out", str(work / "report"))
    conditions = json.loads(done.stdout)["conditions"]
    assert conditions and all(c["cycles"] >= 2 for c in conditions)
    for c in conditions:
        measured, predicted = c["measured_mean_force_n"], c["predicted_mean_force_n"]
        # The virtual tail is 3 % stiffer than the model's: a few percent apart, within 10 %.
        assert abs(measured - predicted) < 0.10 * abs(predicted), c


def test_fit_reads_the_bag_and_finds_the_virtual_rigs_tail(recorded):
    bag, work = recorded
    done = _robochlam("fit", str(bag), "--tail", str(TAIL), "--json",
                      "--figure", str(work / "fit.png"))
    out = json.loads(done.stdout)
    p = out["parameters"]
    _, cfg = _true_tail(work / "true_tail.yaml")
    # One condition: the gauge offset is kept at 0, and the zero's uncertainty (the drift
    # since the gauge's start) is the zero nuisance. Seen: A and xi_perp 2.0 % above the
    # virtual rig's 6.283e-4 N m^2 and 6.82 Pa s with u 2.1 %, pulls +0.95 (before: u 0.25 %,
    # pulls +7.9). The interval of 3 sigma must hold the truth.
    assert p["gauge_offset_n"]["value"] == 0.0
    zero = p["gauge_zero_n"]
    assert zero is not None and zero["prior_uncertainty_n"] > 0.0
    assert out["zero"][0].startswith("the gauge calibration's zero (no tare in the bag)")
    for key, truth in (("stiffness_n_m2", cfg.filament.stiffness_n_m2),
                       ("xi_perp_pa_s", cfg.drag.xi_perp_pa_s)):
        value, u = p[key]["value"], p[key]["uncertainty"]
        assert math.isfinite(u) and 0.0 < u < 0.05 * value, p
        assert abs(value - truth) < 3.0 * u, (key, value, u, truth)


def test_replay_publishes_the_whole_bag(recorded):
    bag, _ = recorded
    with BagReader(bag) as reader:
        count = reader.message_count
    done = _robochlam("replay", str(bag), "--rate", "10")
    assert f"replayed {count} messages" in done.stdout + done.stderr


def test_track_follows_the_tail_in_the_bags_frames(recorded):
    from robochlam_nodes.vision.calibration import calibration_from_message, save_calibration

    bag, work = recorded
    with BagReader(bag) as reader:
        (calibration,) = [m.msg for m in reader.messages(["/robochlam/camera/tail_calibration"])]
        frames = reader.topics()["/robochlam/camera/image_raw"].count
    save_calibration(calibration_from_message(calibration), work / "calibration.yaml")
    _robochlam("track", str(bag), "--calibration", str(work / "calibration.yaml"),
               "--out", str(work / "shapes.json"), "--quiet")
    shapes = json.loads((work / "shapes.json").read_text())
    assert len(shapes) == frames > 0
    assert sum(s["valid"] for s in shapes) >= 0.9 * frames
