"""`robochlam model --method sbt` and the wire options (run in-process)."""

from __future__ import annotations

import argparse
import json

import pytest

from robochlam_nodes.cli import model as cli
from robochlam_nodes.ehd import sbt


def _parse(argv):
    parser = argparse.ArgumentParser(prog="robochlam model")
    cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_sbt_from_the_command_line_reports_cost_and_error(capsys):
    argv = ["--method", "sbt", "--diameter", "5e-4", "--wall-distance", "0.045",
            "--viscosity", "3.18", "--json"]
    assert cli.run(_parse(argv)) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["method"] == "sbt" and data["converged"]
    assert data["compute_time_s"] > 0.0
    assert 0.0 < data["error_estimate"] < 0.01
    assert "a = 0.00025 m, wall at h = 0.045 m" in data["message"]


def test_wire_comes_from_viscosity_and_diameter_only():
    assert cli.wire_from_args(_parse(["--amplitude", "0.3"])) is None
    wire = cli.wire_from_args(_parse(["--viscosity", "3.18", "--diameter", "5e-4"]))
    assert wire == sbt.Wire(3.18, 5e-4, None)
    with pytest.raises(ValueError, match="wall_distance_m"):
        cli.wire_from_args(
            _parse(["--viscosity", "3.18", "--diameter", "5e-4", "--wall-distance", "1e-4"])
        )
