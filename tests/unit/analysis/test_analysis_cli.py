"""``robochlam analyze`` through its add_arguments/run pair."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from robochlam_nodes.bags.errors import BagNotFoundError
from robochlam_nodes.cli import analyze as cli
from robochlam_nodes.ehd.scene import paper_scene
from unit.analysis.analysis_synthetic import Segment, write_bag


def parse(argv):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture(scope="module")
def standard_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "bag"
    write_bag(path, paper_scene(), [Segment(1.31, 0.435, 5.0)], np.random.default_rng(7),
              with_actuation=False, force_rate_hz=100.0)
    return path


def test_json_output_lists_conditions_with_the_contract_fields(standard_bag, tmp_path, capsys):
    tail = tmp_path / "tail.yaml"
    tail.write_text(
        "length_m: 0.2\nstiffness_n_m2: 6.1e-4\nxi_perp_pa_s: 6.82\nxi_par_pa_s: 3.47\n"
    )
    args = parse([str(standard_bag), "--out", str(tmp_path / "out"), "--json", "--tail", str(tail),
                  "--method", "linear", "--no-theory-curves"])
    assert cli.run(args) == 0
    data = json.loads(capsys.readouterr().out)
    (cond,) = data["conditions"]
    for key in ("angular_frequency_rad_s", "amplitude_rad", "dimensionless_length", "cycles",
                "measured_mean_force_n", "measured_mean_force_uncertainty_n",
                "predicted_mean_force_n", "method"):
        assert key in cond
    assert cond["method"] == "linear"
    assert cond["angular_frequency_rad_s"] == pytest.approx(1.31, rel=1e-4)
    assert data["tail"]["source"] == str(tail)
    assert (tmp_path / "out" / "summary.json").exists()


def test_text_output_says_the_paper_tail_is_assumed(standard_bag, tmp_path, capsys):
    args = parse([str(standard_bag), "--out", str(tmp_path / "out"), "--method", "linear",
                  "--no-theory-curves"])
    assert cli.run(args) == 0
    out = capsys.readouterr().out
    assert "condition 0: omega 1.31 rad/s" in out
    assert "paper's tail is assumed" in out


def test_errors_propagate_for_the_dispatcher(tmp_path):
    with pytest.raises(BagNotFoundError, match="does not exist"):
        cli.run(parse([str(tmp_path / "nope"), "--out", str(tmp_path / "out")]))
    assert not (tmp_path / "out").exists()
    bad_tail = tmp_path / "t.yaml"
    bad_tail.write_text("length_m: 0.2\n")
    with pytest.raises(ValueError, match="stiffness"):
        cli.run(parse([str(tmp_path / "nope"), "--out", str(tmp_path / "out"), "--tail",
                       str(bad_tail)]))


def test_unknown_method_is_refused_by_the_parser():
    with pytest.raises(SystemExit):
        parse(["bag", "--out", "x", "--method", "spline"])
