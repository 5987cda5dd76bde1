"""The Prediction record: validation and periodic interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.ehd.prediction import Prediction


def _record(**changes):
    m, n = 16, 5
    phases = np.arange(m) * (2 * math.pi / m)
    fields = dict(
        method="linear",
        mean_force_n=1e-3,
        dimensionless_length=2.2,
        dimensionless_force=0.24,
        compute_time_s=1e-4,
        error_estimate=0.01,
        converged=True,
        message="ok",
        phases_rad=phases,
        force_n=np.sin(phases),
        s_m=np.linspace(0.0, 0.2, n),
        x_m=np.tile(np.linspace(0.0, 0.2, n), (m, 1)),
        y_m=np.outer(np.cos(phases), np.linspace(0.0, 1.0, n)),
    )
    fields.update(changes)
    return Prediction(**fields)


def test_force_at_interpolates_periodically_across_the_wrap():
    pred = _record()
    step = 2 * math.pi / 16
    # Linear interpolation of sin on a 16-point grid: error below step^2/8 = 0.02.
    for phase in (0.05, 1.0, 2 * math.pi - 0.05, -0.05, 4 * math.pi + 1.0):
        assert pred.force_at(phase) == pytest.approx(math.sin(phase), abs=step**2 / 8)
    assert pred.force_at(3 * step) == pytest.approx(math.sin(3 * step), abs=1e-15)
    last = 15 * step
    mid = 0.5 * (last + 2 * math.pi)
    assert pred.force_at(mid) == pytest.approx(0.5 * (math.sin(last) + 0.0), abs=1e-15)


def test_shape_at_interpolates_between_stored_phases():
    pred = _record()
    step = 2 * math.pi / 16
    s, x, y = pred.shape_at(2.5 * step)
    assert s.shape == x.shape == y.shape == (5,)
    expected = 0.5 * (np.cos(2 * step) + np.cos(3 * step)) * np.linspace(0, 1, 5)
    np.testing.assert_allclose(y, expected, atol=1e-15)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"mean_force_n": float("nan")}, "mean_force_n"),
        ({"force_n": np.full(16, np.inf)}, "force_n"),
        ({"error_estimate": -0.1}, "error_estimate"),
        ({"compute_time_s": -1.0}, "compute_time_s"),
        ({"phases_rad": np.linspace(0, 2 * math.pi, 16)}, "phases_rad"),
        ({"x_m": np.zeros((16, 4))}, "x_m"),
        ({"force_n": np.zeros(15)}, "force_n"),
    ],
)
def test_prediction_rejects_non_finite_or_inconsistent_fields(changes, field):
    with pytest.raises(ValueError, match=field):
        _record(**changes)


def test_prediction_arrays_are_read_only_copies():
    force = np.zeros(16)
    pred = _record(force_n=force)
    force[0] = 5.0
    assert pred.force_n[0] == 0.0
    with pytest.raises(ValueError):
        pred.force_n[0] = 1.0
