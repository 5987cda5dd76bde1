"""Fig. 5 shape difference on known shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.errors import ShapeError
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.records import TailShape

L = 0.2


def straight(y_offset=0.0, n=51, slope=0.0):
    x = np.linspace(0.0, L, n)
    y = y_offset + slope * x
    return TailShape(0.0, x * math.sqrt(1 + slope**2), x, y, length_m=L)


def test_identical_shapes_differ_by_zero():
    a = straight(slope=0.1)
    assert shape_difference(a, a) == 0.0


def test_constant_offset_gives_offset_over_length_sqrt_n():
    # ||dy|| = d sqrt(N); divided by L N: d / (L sqrt(N))
    d = 1e-3
    value = shape_difference(straight(d), straight(0.0), n_points=25)
    assert value == pytest.approx(d / (L * math.sqrt(25)), rel=1e-12)


def test_same_x_sampling_differs_from_same_s_for_tilted_tails():
    a = straight(slope=0.3)
    b = straight(slope=0.0)
    along_x = shape_difference(a, b, n_points=11)
    # at the same x the vertical distance is 0.3 x over x in [0, L]
    x = np.linspace(0.0, L, 11)
    assert along_x == pytest.approx(np.linalg.norm(0.3 * x) / (L * 11), rel=1e-12)
    along_s = shape_difference(a, b, n_points=11, along="s")
    assert along_s != pytest.approx(along_x)


def test_different_point_counts_are_resampled():
    a = straight(1e-3, n=31)
    b = straight(0.0, n=101)
    assert shape_difference(a, b) == pytest.approx(1e-3 / (L * math.sqrt(31)), rel=1e-12)


def test_folding_tail_is_refused_along_x_but_works_along_s():
    s = np.linspace(0.0, L, 41)
    theta = np.linspace(0.0, 1.2 * math.pi, 41)  # curls back past vertical
    x = np.concatenate(([0.0], np.cumsum(np.cos(theta[:-1]) * np.diff(s))))
    y = np.concatenate(([0.0], np.cumsum(np.sin(theta[:-1]) * np.diff(s))))
    curl = TailShape(0.0, s, x, y, length_m=L)
    with pytest.raises(ShapeError, match="single-valued in x"):
        shape_difference(curl, straight())
    assert shape_difference(curl, curl, along="s") == 0.0


def test_invalid_or_barely_overlapping_shapes_are_refused():
    with pytest.raises(ShapeError, match="invalid: occluded"):
        shape_difference(TailShape.invalid(0.0, "occluded"), straight())
    s = np.linspace(0, 0.05, 5)
    short = TailShape(0.0, s, s, np.zeros(5), length_m=L)
    with pytest.raises(ShapeError, match="share"):
        shape_difference(short, straight())
