"""Spectral resampling in numpy: the same values as scipy's, exact on what it must reproduce."""

import math

import numpy as np
import pytest
from scipy import signal
from scipy.interpolate import BarycentricInterpolator

from robochlam_nodes.ehd.spectral import (
    barycentric_interpolate,
    barycentric_matrix,
    barycentric_weights,
    periodic_resample,
)


@pytest.mark.parametrize(("n", "m"), [(24, 64), (25, 64), (13, 64), (24, 24), (64, 24),
                                      (65, 30), (4, 9)])
def test_periodic_resample_matches_scipy_signal_resample(n, m):
    rng = np.random.default_rng(n * 100 + m)
    x = rng.normal(size=(n, 3))
    ours = periodic_resample(x, m, axis=0)
    np.testing.assert_allclose(ours, signal.resample(x, m, axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(periodic_resample(x[:, 0], m), signal.resample(x[:, 0], m),
                               rtol=0, atol=1e-12)


def test_periodic_resample_reproduces_a_band_limited_signal_at_the_new_phases():
    n, m = 24, 64
    phase = lambda k: 2.0 * math.pi * np.arange(k) / k  # noqa: E731
    f = lambda t: 0.3 + np.sin(t) - 0.2 * np.cos(5.0 * t) + 0.05 * np.sin(11.0 * t)  # noqa: E731
    np.testing.assert_allclose(periodic_resample(f(phase(n)), m), f(phase(m)), atol=1e-13)


def test_periodic_resample_refuses_an_empty_output():
    with pytest.raises(ValueError, match="n_out"):
        periodic_resample(np.ones(8), 0)


def _chebyshev_lobatto(n: int, length: float) -> np.ndarray:
    return 0.5 * length * (1.0 - np.cos(math.pi * np.arange(n) / (n - 1)))


@pytest.mark.parametrize("n", [5, 13, 25, 49])
def test_barycentric_interpolation_matches_scipy_on_chebyshev_nodes(n):
    rng = np.random.default_rng(n)
    s = _chebyshev_lobatto(n, 0.03)
    values = rng.normal(size=(7, n))
    points = np.linspace(0.0, 0.03, 101)
    ours = barycentric_interpolate(s, values, points, axis=1)
    theirs = BarycentricInterpolator(s, values, axis=1)(points)
    np.testing.assert_allclose(ours, theirs, rtol=1e-10, atol=1e-12)
    assert ours.shape == (7, 101)


def test_barycentric_interpolation_is_exact_for_polynomials_and_at_the_nodes():
    s = _chebyshev_lobatto(9, 2.0)
    p = lambda t: 1.0 - 2.0 * t + 0.5 * t**3 - 0.1 * t**8  # noqa: E731
    points = np.concatenate([np.linspace(0.0, 2.0, 37), s[[0, 4, 8]]])
    np.testing.assert_allclose(barycentric_interpolate(s, p(s), points), p(points), atol=1e-12)


@pytest.mark.parametrize("n", [8, 25, 65])
def test_barycentric_matrix_is_the_identity_at_the_nodes_and_sums_rows_to_one(n):
    # The weights sum to zero, so the second form is 0/0 at a node: it must take the value.
    s = _chebyshev_lobatto(n, 1.0)
    np.testing.assert_array_equal(barycentric_matrix(s, s), np.eye(n))
    between = barycentric_matrix(s, np.linspace(0.0, 1.0, 101))
    np.testing.assert_allclose(between.sum(axis=1), 1.0, atol=1e-13)


def test_barycentric_weights_refuse_repeated_nodes():
    with pytest.raises(ValueError, match="distinct"):
        barycentric_weights(np.array([0.0, 1.0, 1.0]))
