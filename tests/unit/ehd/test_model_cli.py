"""`robochlam model`: options, scene building and output (run in-process)."""

from __future__ import annotations

import argparse
import json
from types import SimpleNamespace

import pytest

from robochlam_nodes.cli import model as cli
from robochlam_nodes.ehd import linear, methods
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import paper_scene


def _parse(argv):
    parser = argparse.ArgumentParser(prog="robochlam model")
    cli.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture(autouse=True)
def _fixed_accuracy(monkeypatch):
    fake = SimpleNamespace(
        linear_relative_error=lambda a0, ell: 0.004 if a0 < 0.5 else 0.05,
        nonlinear_resolution=lambda tol, a0, ell: (16, 20, 0.003),
    )
    monkeypatch.setattr(methods, "_accuracy", lambda: fake)


def test_json_output_for_paper_scene_default(capsys):
    assert cli.run(_parse(["--json"])) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    data = json.loads(out[0])
    for key in ("method", "dimensionless_length", "dimensionless_force", "mean_force_n",
                "compute_time_s", "error_estimate", "converged", "message", "scene"):
        assert key in data
    assert data["method"] == "linear"  # fake map: 0.4 % < 1 %
    assert data["dimensionless_length"] == pytest.approx(2.20, abs=0.005)
    assert data["mean_force_n"] == pytest.approx(linear.mean_thrust(paper_scene()), rel=1e-12)
    assert data["scene"]["xi_perp_pa_s"] == pytest.approx(6.82)


def test_json_with_explicit_method_and_scene_options(capsys):
    argv = ["--length", "0.25", "--stiffness", "1.3e-3", "--xi-perp", "7", "--xi-par", "3.5",
            "--amplitude", "0.3", "--omega", "2.0", "--method", "linear-fd", "--json"]
    assert cli.run(_parse(argv)) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["method"] == "linear-fd"
    expected_ell = 0.25 * (2.0 * 7.0 / 1.3e-3) ** 0.25
    assert data["dimensionless_length"] == pytest.approx(expected_ell, rel=1e-12)
    assert data["scene"]["amplitude_rad"] == 0.3


def test_auto_with_large_amplitude_runs_nonlinear(capsys):
    assert cli.run(_parse(["--amplitude", "0.814", "--json"])) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["method"] == "nonlinear" and data["converged"]
    assert "auto: nonlinear" in data["message"]


def test_geometric_drag_options(capsys):
    argv = ["--viscosity", "3.18", "--diameter", "0.5e-3", "--wall-distance", "0.045",
            "--youngs-modulus", "2e11", "--method", "linear", "--json"]
    assert cli.run(_parse(argv)) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scene"]["xi_perp_pa_s"] == pytest.approx(6.789, abs=1e-3)
    assert data["scene"]["stiffness_n_m2"] == pytest.approx(6.1e-4, rel=0.01)
    args = _parse(["--viscosity", "3.18", "--diameter", "0.5e-3"])
    free = cli.scene_from_args(args).drag
    assert free.difference_pa_s == pytest.approx(2.41, abs=0.01)


def test_human_readable_output(capsys):
    assert cli.run(_parse(["--method", "linear", "--omega", "5.24"])) == 0
    out = capsys.readouterr().out
    assert "calL                  3.1115" in out
    assert "mean thrust" in out and " N" in out


@pytest.mark.parametrize(
    ("argv", "error", "match"),
    [
        (["--length", "-0.2"], ValueError, "length_m"),
        (["--stiffness", "0"], ValueError, "stiffness_n_m2"),
        (["--omega", "nan"], ValueError, "angular_frequency_rad_s"),
        (["--xi-perp", "3"], ModelError, "together"),
        (["--xi-perp", "3", "--xi-par", "4"], ValueError, "allow_xi_par_ge_xi_perp"),
        (["--xi-perp", "3", "--xi-par", "3", "--viscosity", "1"], ModelError, "not both"),
        (["--viscosity", "3.18"], ModelError, "--diameter"),
        (["--wall-distance", "0.04"], ModelError, "--viscosity"),
        (["--youngs-modulus", "2e11"], ModelError, "--diameter"),
        (["--stiffness", "1e-3", "--youngs-modulus", "2e11"], ModelError, "not both"),
        (["--tolerance", "0"], ValueError, "tolerance"),
    ],
)
def test_bad_input_raises_for_the_dispatcher(argv, error, match):
    with pytest.raises(error, match=match):
        cli.run(_parse(argv))


def test_reversed_anisotropy_allowed_when_stated(capsys):
    argv = ["--xi-perp", "3", "--xi-par", "4", "--allow-xi-par-ge-xi-perp", "--method",
            "linear", "--json"]
    assert cli.run(_parse(argv)) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["mean_force_n"] < 0.0  # reversed anisotropy reverses the thrust


def test_unknown_method_is_rejected_by_the_parser():
    with pytest.raises(SystemExit):
        _parse(["--method", "spectral"])
