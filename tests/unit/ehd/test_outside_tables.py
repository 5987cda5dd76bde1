"""Look-ups outside the measured tables say so, and ``auto`` then measures instead of trusting.

Scenes: calL 20 and a0 2.5 (outside the accuracy map), A = 1e-12 (calL 346, beyond any
resolution), and a wall closer than the RFT-vs-SBT map reaches (L/h 60).
"""

from __future__ import annotations

import numpy as np
import pytest

from robochlam_nodes.ehd import accuracy, methods, sbt
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament, Scene, paper_scene


def test_accuracy_lookups_say_when_a_scene_is_outside_their_table():
    assert "calL 20 outside the measured" in accuracy.outside("linear", 0.435, 20.0)
    assert "a0 2.5 rad above the measured" in accuracy.outside("periodic", 2.5, 2.2)
    assert "of the nonlinear table" in accuracy.outside("nonlinear", 0.435, 0.3)
    assert accuracy.outside("linear", 0.435, 2.2) == ""
    # Below the smallest a0 the error is second order in a0: inside, not an extrapolation.
    assert accuracy.outside("linear", 0.01, 2.2) == ""
    with pytest.raises(ValueError, match="table must be"):
        accuracy.outside("spectral", 0.435, 2.2)


def _map() -> sbt.RftErrorMap:
    shape = (2, 3, 2, 2)
    return sbt.RftErrorMap({
        "slenderness": [200.0, 3200.0],
        "length_over_wall": [0.0, 1.0, 40.0],
        "dimensionless_lengths": [0.5, 8.0],
        "amplitudes_rad": [0.1, 1.4],
        "relative_error": np.full(shape, 0.02).tolist(),
        "sbt_error_estimate": np.full(shape, 0.001).tolist(),
    })


def test_rft_map_says_which_coordinate_is_outside():
    table = _map()
    scene = paper_scene().at_dimensionless_length(2.2, 0.435)
    assert table.outside(scene, sbt.Wire(3.18, 5e-4, 0.045)) == ""
    assert table.outside(scene, sbt.Wire(3.18, 5e-4, None)) == ""
    assert "L/h 66.7 outside the measured 1-40" in table.outside(scene, sbt.Wire(3.18, 5e-4, 0.003))
    assert "L/a 8e+03 outside" in table.outside(scene, sbt.Wire(3.18, 5e-5, 0.045))
    far = paper_scene().at_dimensionless_length(12.0, 0.435)
    assert "calL 12 outside the measured 0.5-8" in table.outside(far, sbt.Wire(3.18, 5e-4, 0.045))
    small = paper_scene().at_dimensionless_length(2.2, 0.05)
    assert table.outside(small, sbt.Wire(3.18, 5e-4, 0.045)) == ""  # more linear: inside


@pytest.mark.parametrize(
    ("scene", "tolerance"),
    [
        (paper_scene().at_dimensionless_length(20.0, 0.435), 0.01),
        (paper_scene().at_dimensionless_length(2.2, 2.5), 0.01),
    ],
    ids=["calL=20", "a0=2.5"],
)
def test_auto_outside_the_tables_checks_with_two_resolutions(scene, tolerance):
    pred = methods.predict(scene, tolerance=tolerance)
    assert pred.converged and pred.method == "periodic"
    assert "is not a measurement" in pred.message and "checked with periodic at" in pred.message
    # The estimate is what the check measured: at least the difference of the two resolutions.
    n1 = int(pred.message.split("checked with periodic at N = ")[1].split(",")[0])
    k1 = int(pred.message.split("checked with periodic at N = ")[1].split("K = ")[1].split()[0])
    coarse = methods.predict(scene, "periodic", tolerance, n_points=n1, n_harmonics=k1)
    measured = abs(coarse.mean_force_n / pred.mean_force_n - 1.0)
    assert pred.error_estimate >= measured * (1.0 - 1e-9)
    verdict = "within" if pred.error_estimate <= tolerance else "ABOVE"
    assert f"error estimate {pred.error_estimate:.2e} {verdict} tolerance" in pred.message


def test_auto_where_no_resolution_can_reach_refuses_with_the_reason():
    ps = paper_scene()
    scene = Scene(Filament(ps.filament.length_m, 1e-12), ps.drag, ps.actuation)
    pred = methods.predict(scene, tolerance=0.01)
    assert not pred.converged
    assert "is not a measurement (calL 346 outside the measured" in pred.message
    assert "check failed" in pred.message and "force forms differ" in pred.message


def test_auto_with_a_wall_closer_than_the_map_climbs_to_sbt():
    # h = 3 mm (L/h 67, beyond the map's 40) and a = 0.25 mm: RFT's error is not measured there.
    wire = sbt.Wire(3.18, 5e-4, 0.003)
    base = Scene(Filament(0.2, 6.1e-4), Drag.near_wall(3.18, 5e-4, 0.003), Actuation(0.435, 1.0))
    scene = base.at_dimensionless_length(2.2, 0.435)
    pred = methods.predict(scene, tolerance=0.01, wire=wire)
    assert pred.converged and pred.method == "sbt"
    assert "L/h 66.7 outside the measured" in pred.message
    assert "checked with sbt, which measures its own error" in pred.message
    assert pred.error_estimate <= 0.01
