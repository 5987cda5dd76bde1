"""The measured accuracy map: conservative lookups, extrapolation, and honest estimates."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from robochlam_nodes.ehd import accuracy, linear, nonlinear
from robochlam_nodes.ehd.errors import ModelError


def _synthetic() -> dict:
    """A small map with known values (independent of the committed measurements)."""
    return {
        "linear": {
            "amplitudes_rad": [0.1, 0.5, 1.0],
            "dimensionless_lengths": [1.0, 2.0, 4.0],
            "relative_error": [
                [0.001, 0.002, 0.0005],
                [0.02, 0.05, 0.01],
                [0.08, 0.2, 0.04],
            ],
        },
        "convergence": {
            "amplitudes_rad": [0.5, 1.0],
            "dimensionless_lengths": [1.0, 4.0],
            "points": [13, 17, 25],
            "steps_per_period": [16, 32],
            "space_error": [[[1e-3, 1e-5, 1e-7], [1e-1, 1e-3, 1e-5]]] * 2,
            "time_error": [[[2e-3, 1e-4], [1e-3, 5e-5]]] * 2,
        },
        "cost": {
            "points": [13, 17, 25],
            "steps_per_period": [16, 32],
            "cost_s": [[0.01, 0.02], [0.02, 0.04], [0.05, 0.1]],
        },
    }


@pytest.fixture
def table() -> accuracy.AccuracyMap:
    return accuracy.AccuracyMap(_synthetic())


def test_linear_error_is_exact_on_grid_points_and_max_of_neighbours_between(table):
    assert table.linear_relative_error(0.5, 2.0) == pytest.approx(0.05)
    # Between a0 0.5..1.0 and calL 2..4: the largest of the four corners.
    assert table.linear_relative_error(0.7, 3.0) == pytest.approx(0.2)
    assert table.linear_relative_error(0.3, 1.5) == pytest.approx(0.05)


def test_linear_error_extrapolates_quadratically_below_the_smallest_amplitude(table):
    assert table.linear_relative_error(0.05, 2.0) == pytest.approx(0.002 * 0.25)
    assert table.linear_relative_error(0.0, 2.0) == 0.0


def test_linear_error_extrapolates_at_least_quadratically_above_the_largest_amplitude(table):
    # Log-slope of the last two rows at calL = 2 (0.05 -> 0.2 over 0.5 -> 1.0) is 2.
    assert table.linear_relative_error(2.0, 2.0) == pytest.approx(0.2 * 4.0)
    # Outside the calL range the two edge columns are used.
    assert table.linear_relative_error(1.0, 10.0) == pytest.approx(0.2)


def test_nonlinear_resolution_is_the_cheapest_meeting_the_tolerance(table):
    # At (0.7, 2.5) the scenes around give space [1e-1, 1e-3, 1e-5], time [2e-3, 1e-4].
    n, s, err = table.nonlinear_resolution(0.01, 0.7, 2.5)
    assert (n, s) == (17, 16) and err == pytest.approx(1e-3 + 2e-3)
    n, s, err = table.nonlinear_resolution(1e-3, 0.7, 2.5)
    assert (n, s) == (25, 32) and err == pytest.approx(1e-5 + 1e-4)
    # Unreachable tolerance: the most accurate entry and its (larger) error.
    n, s, err = table.nonlinear_resolution(1e-9, 0.7, 2.5)
    assert (n, s) == (25, 32) and err > 1e-9


def test_nonlinear_error_is_inflated_outside_the_measured_calL_range(table):
    inside = table.nonlinear_error(25, 32, 0.7, 3.0)
    outside = table.nonlinear_error(25, 32, 0.7, 8.0)
    assert outside == pytest.approx(10.0 * inside)
    assert table.nonlinear_error(9, 32, 0.7, 3.0) == 1.0  # coarser than anything measured


def test_malformed_map_raises_model_error():
    data = _synthetic()
    broken = copy.deepcopy(data)
    broken["linear"]["relative_error"] = [[0.1, 0.2]]
    with pytest.raises(ModelError, match="shapes"):
        accuracy.AccuracyMap(broken)
    negative = copy.deepcopy(data)
    negative["linear"]["relative_error"][0][0] = -1.0
    with pytest.raises(ModelError, match=">= 0"):
        accuracy.AccuracyMap(negative)
    missing = copy.deepcopy(data)
    del missing["cost"]
    with pytest.raises(ModelError, match="malformed"):
        accuracy.AccuracyMap(missing)


def test_map_file_loads_and_round_trips(tmp_path):
    path = tmp_path / "map.json"
    path.write_text(json.dumps(_synthetic()))
    assert accuracy.AccuracyMap.load(path).linear_relative_error(0.5, 2.0) == pytest.approx(0.05)
    with pytest.raises(ModelError, match="cannot read"):
        accuracy.AccuracyMap.load(tmp_path / "absent.json")


def test_lookups_reject_invalid_arguments():
    with pytest.raises(ValueError, match="amplitude_rad"):
        accuracy.linear_relative_error(float("nan"), 2.0)
    with pytest.raises(ValueError, match="dimensionless_length"):
        accuracy.linear_relative_error(0.4, 0.0)
    with pytest.raises(ValueError, match="tolerance"):
        accuracy.nonlinear_resolution(-0.01, 0.4, 2.0)


def test_committed_map_grows_with_amplitude_and_covers_the_paper_scenes():
    data = json.loads(accuracy.DATA_FILE.read_text())
    err = np.asarray(data["linear"]["relative_error"])
    assert err.shape == (
        len(data["linear"]["amplitudes_rad"]),
        len(data["linear"]["dimensionless_lengths"]),
    )
    # Nonlinear effects grow with amplitude at every calL below the crossover near calL ~ 5.
    lengths = np.asarray(data["linear"]["dimensionless_lengths"])
    for j in np.nonzero(lengths <= 3.2)[0]:
        assert np.all(np.diff(err[:, j]) > 0.0)
    # Paper scenes (a0 = 0.435): linear theory within a few percent, as the paper reports.
    for ell in (1.73, 2.2, 3.11):
        assert 0.002 < accuracy.linear_relative_error(0.435, ell) < 0.06


def test_committed_map_linear_error_matches_a_fresh_measurement():
    scene = accuracy.scene_at(0.814, 2.2)
    force = nonlinear.solve_periodic(scene, 21, 48).mean_force_n
    measured = abs(linear.mean_thrust(scene) / force - 1.0)
    assert accuracy.linear_relative_error(0.814, 2.2) == pytest.approx(measured, rel=0.02)


def test_chosen_nonlinear_resolution_meets_its_estimate():
    scene = accuracy.scene_at(0.814, 2.2)
    reference = nonlinear.solve_periodic(scene, 25, 64, periodic_tolerance=1e-7).mean_force_n
    for tolerance in (0.005, 1e-3):
        n, s, estimate = accuracy.nonlinear_resolution(tolerance, 0.814, 2.2)
        assert estimate <= tolerance
        force = nonlinear.solve_periodic(scene, n, s, periodic_tolerance=0.05 * tolerance)
        actual = abs(force.mean_force_n / reference - 1.0)
        assert actual <= estimate + 0.05 * tolerance + 2e-5
