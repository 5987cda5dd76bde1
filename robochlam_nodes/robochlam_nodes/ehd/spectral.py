"""Spectral interpolation of a solver's output, in numpy alone.

Two interpolants keep the accuracy of a spectral solution when it is resampled on a finer grid:

* :func:`periodic_resample`: trigonometric (FFT) interpolation of samples uniform in a periodic
  variable (the phase), the same values as ``scipy.signal.resample``;
* :func:`barycentric_interpolate`: the polynomial through the values at given nodes (Chebyshev
  points in arc length), in the second barycentric form, the same values as
  ``scipy.interpolate.BarycentricInterpolator``; :func:`barycentric_matrix` is the same
  interpolant as a matrix, for a solver that resamples its nodes at every step (nonlinear).

They live here rather than being imported from scipy because ``scipy.signal`` loads
``scipy.stats`` and ``scipy.interpolate`` loads ``scipy.optimize`` and ``scipy.spatial``:
about 50 MB of resident memory in every process that resamples a prediction (the model node).
tests/unit/ehd/test_spectral.py compares both with scipy.
"""

from __future__ import annotations

import numpy as np


def periodic_resample(values: np.ndarray, n_out: int, axis: int = 0) -> np.ndarray:
    """``values`` uniform over one period along ``axis``, trigonometrically interpolated.

    Args:
        values: Real samples at ``k * T / n`` for k = 0..n-1 along ``axis``.
        n_out: Number of output samples, at ``k * T / n_out``.
        axis: The periodic axis.

    Returns:
        The trigonometric interpolant (``n_out >= n``) or its truncation (``n_out < n``) at the
        new samples: scipy.signal.resample's result, with the same treatment of an even
        length's Nyquist component (split between +/- frequencies, or folded back).
    """
    x = np.asarray(values, dtype=float)
    n = x.shape[axis]
    if n_out < 1:
        raise ValueError(f"n_out must be >= 1, got {n_out}")
    if n_out == n:
        return x.copy()
    spectrum = np.fft.rfft(x, axis=axis)
    shape = list(x.shape)
    shape[axis] = n_out // 2 + 1
    out = np.zeros(shape, dtype=complex)
    kept = min(n, n_out)
    head = [slice(None)] * x.ndim
    head[axis] = slice(0, kept // 2 + 1)
    out[tuple(head)] = spectrum[tuple(head)]
    if kept % 2 == 0:
        nyquist = [slice(None)] * x.ndim
        nyquist[axis] = kept // 2
        # Downsampling folds the negative frequency onto the kept Nyquist bin; upsampling
        # splits the old Nyquist bin between +/- frequencies (irfft then doubles it again
        # unless it is the new Nyquist).
        out[tuple(nyquist)] *= 2.0 if n_out < n else 0.5
    return np.fft.irfft(out, n=n_out, axis=axis) * (n_out / n)


def barycentric_weights(nodes: np.ndarray) -> np.ndarray:
    """Weights ``1 / prod_{k != j} (x_j - x_k)`` of distinct ``nodes``, scaled to max |w| = 1."""
    x = np.asarray(nodes, dtype=float)
    if x.ndim != 1 or x.size < 1:
        raise ValueError("nodes must be a non-empty 1-D array")
    span = float(np.ptp(x)) or 1.0
    diff = (x[:, None] - x[None, :]) * (4.0 / span)  # scaled against over/underflow
    np.fill_diagonal(diff, 1.0)
    if np.any(diff == 0.0):
        raise ValueError("nodes must be distinct")
    w = 1.0 / np.prod(diff, axis=1)
    return w / np.max(np.abs(w))


def barycentric_matrix(nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The matrix taking values at ``nodes`` to their interpolating polynomial at ``points``.

    Args:
        nodes: Distinct 1-D nodes (any units).
        points: 1-D evaluation points (the nodes' units).

    Returns:
        ``(points.size, nodes.size)`` matrix M with ``M @ values`` the interpolant at
        ``points``; a point that is a node takes that node's value exactly.
    """
    x = np.asarray(nodes, dtype=float)
    t = np.asarray(points, dtype=float).ravel()
    w = barycentric_weights(x)
    diff = t[:, None] - x[None, :]
    exact = diff == 0.0
    hit = exact.any(axis=1)
    diff[hit] = 1.0
    kernel = w / diff
    # At a node the second form is 0/0 in exact arithmetic (the weights sum to zero).
    kernel[hit] = exact[hit]
    return kernel / kernel.sum(axis=1, keepdims=True)


def barycentric_interpolate(
    nodes: np.ndarray, values: np.ndarray, points: np.ndarray, axis: int = 0
) -> np.ndarray:
    """The interpolating polynomial of ``values`` at ``nodes`` (along ``axis``) at ``points``.

    Args:
        nodes: Distinct 1-D nodes (any units).
        values: Values at the nodes; ``axis`` runs along the nodes.
        points: 1-D evaluation points (the nodes' units).
        axis: The axis of ``values`` along the nodes; in the result it runs along ``points``.
    """
    x = np.asarray(nodes, dtype=float)
    f = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    if f.shape[-1] != x.size:
        raise ValueError(f"{x.size} nodes but {f.shape[-1]} values along axis {axis}")
    return np.moveaxis(f @ barycentric_matrix(x, points).T, -1, axis)
