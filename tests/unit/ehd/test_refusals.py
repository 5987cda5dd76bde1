"""Results that are not credible are refused: converged=False with a reason, CLI exit 1.

The scenes are those where the methods used to return nonsense as converged: a tail so soft
(A = 1e-8, 1e-12 N m^2) or an actuation so fast (omega = 3.5e5 rad/s) that calL is 35-350, and
calL = 20 at tolerance 1e-2. The real accuracy map is used (no monkeypatching).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from robochlam_nodes.cli import model as cli
from robochlam_nodes.ehd import linear, methods
from robochlam_nodes.ehd.scene import Actuation, Filament, Scene, paper_scene


def _soft(stiffness_n_m2: float) -> Scene:
    ps = paper_scene()
    return Scene(Filament(ps.filament.length_m, stiffness_n_m2), ps.drag, ps.actuation)


def _fast(omega: float) -> Scene:
    ps = paper_scene()
    return Scene(ps.filament, ps.drag, Actuation(ps.actuation.amplitude_rad, omega))


UNRESOLVED = {
    "A=1e-8": (_soft(1e-8), 1e-2),
    "A=1e-12": (_soft(1e-12), 1e-2),
    "omega=3.5e5": (_fast(3.5e5), 1e-2),
    "calL=20": (paper_scene().at_dimensionless_length(20.0, 0.435), 1e-2),
}


@pytest.mark.parametrize("case", sorted(UNRESOLVED))
def test_periodic_refuses_an_unresolved_orbit(case):
    scene, tol = UNRESOLVED[case]
    pred = methods.predict(scene, method="periodic", tolerance=tol)
    assert not pred.converged
    assert "periodic failed (not resolved: its two force forms differ by" in pred.message
    assert "refused calF" in pred.message
    # What is returned is the fallback, never the refused number.
    assert pred.method == "linear"
    assert pred.mean_force_n == pytest.approx(linear.mean_thrust(scene), rel=1e-9)


def _parse(argv):
    parser = argparse.ArgumentParser(prog="robochlam model")
    cli.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.mark.parametrize(
    "argv",
    [
        ["--stiffness", "1e-8", "--method", "periodic"],
        ["--stiffness", "1e-12", "--method", "periodic"],
        ["--omega", "3.5e5", "--method", "periodic"],
        ["--omega", "3.5e5", "--method", "periodic", "--json"],
    ],
)
def test_cli_exits_1_with_one_line_unless_unconverged_is_allowed(argv, capsys):
    assert cli.run(_parse(argv)) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("ERROR: no converged prediction") and "force forms" in lines[0]
    assert cli.run(_parse([*argv, "--allow-unconverged"])) == 0
    out = capsys.readouterr().out
    if "--json" in argv:
        assert json.loads(out)["converged"] is False
    else:
        assert "(FALLBACK)" in out


@pytest.mark.parametrize("method", ["nonlinear", "sbt"])
def test_a_method_that_runs_out_of_its_time_budget_says_so(method):
    # At calL = 35 both need far more than 0.2 s (nonlinear ran past 240 s unbounded).
    pred = methods.predict(_soft(1e-8), method=method, time_budget_s=0.2)
    assert not pred.converged and pred.method == "linear"
    assert f"{method} ran out of its time budget of 0.2 s" in pred.message


def test_cli_time_budget_option(capsys):
    argv = ["--stiffness", "1e-8", "--method", "nonlinear", "--time-budget", "0.2"]
    assert cli.run(_parse(argv)) == 1
    assert "ran out of its time budget of 0.2 s" in capsys.readouterr().err


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_time_budget_must_be_positive_and_finite(bad):
    with pytest.raises(ValueError, match="time_budget_s"):
        methods.predict(paper_scene(), method="linear", time_budget_s=bad)


def test_an_error_estimate_above_half_is_refused_and_falls_back(monkeypatch):
    def wild(scene, on_step=None, **options):
        pred = linear.solve(scene, n_points=11, n_phases=8)
        return dataclasses.replace(pred, method="nonlinear", error_estimate=0.8)

    monkeypatch.setitem(
        methods.METHODS, "nonlinear", dataclasses.replace(methods.entry("nonlinear"), function=wild)
    )
    pred = methods.predict(paper_scene(), method="nonlinear")
    assert not pred.converged and pred.method == "linear"
    assert "its error estimate 80% exceeds 50%" in pred.message


def test_linear_above_half_is_marked_not_converged_not_raised(monkeypatch):
    monkeypatch.setattr(methods, "_model_error", lambda scene: (0.7, ""))
    pred = methods.predict(paper_scene(), method="linear")
    assert not pred.converged and pred.method == "linear"
    assert pred.message.startswith("linear not credible (its error estimate 70% exceeds 50%")


def test_a_credible_result_is_untouched():
    pred = methods.predict(paper_scene(), method="periodic")
    assert pred.converged and pred.method == "periodic"
