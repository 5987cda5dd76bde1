"""Synthetic frames: wire position, anti-aliasing, determinism, configuration checks."""

from __future__ import annotations

import numpy as np
import pytest

from robochlam_nodes.rig.render import RenderConfig, TailRenderer
from robochlam_nodes.vision.calibration import TailCalibration, tail_base_to_pixels

CAL = TailCalibration(4e-4, (150.0, 240.0), 0.0, 0.2)


def _shape():
    s = np.linspace(0.0, 0.2, 241)
    return s, 0.035 * np.sin(2.5 * s / 0.2) * (s / 0.2)


def _darkness_centroids(renderer, image, u_cols, halfwidth=4):
    dark = renderer.background.astype(float) - image.astype(float)
    centres, peaks = [], []
    for u in u_cols:
        col = dark[:, u]
        v_peak = int(np.argmax(col))
        window = np.arange(v_peak - halfwidth, v_peak + halfwidth + 1)
        weights = np.clip(col[window], 0.0, None)
        centres.append(float(np.sum(window * weights) / np.sum(weights)))
        peaks.append(v_peak)
    return np.array(centres), np.array(peaks)


def test_darkest_pixels_follow_the_projected_centreline_to_a_fraction_of_a_pixel():
    renderer = TailRenderer(CAL, seed=3)
    x, y = _shape()
    image = renderer.render(x, y, noise=False)
    assert image.shape == (480, 720) and image.dtype == np.uint8
    u_line, v_line = tail_base_to_pixels(CAL, x, y)
    u_cols = np.arange(200, 600, 7)
    centres, _ = _darkness_centroids(renderer, image, u_cols)
    expected = np.interp(u_cols, u_line, v_line)
    assert np.max(np.abs(centres - expected)) < 0.2  # px


def test_noisy_frame_keeps_the_wire_within_a_pixel():
    renderer = TailRenderer(CAL, seed=3)
    x, y = _shape()
    image = renderer.render(x, y, frame_index=17)
    u_line, v_line = tail_base_to_pixels(CAL, x, y)
    u_cols = np.arange(200, 600, 7)
    _, peaks = _darkness_centroids(renderer, image, u_cols)
    assert np.max(np.abs(peaks - np.interp(u_cols, u_line, v_line))) <= 1.5


def test_wire_is_anti_aliased_with_sub_pixel_shifts():
    renderer = TailRenderer(CAL, RenderConfig(blur_sigma_px=0.0), seed=0)
    x = np.linspace(0.0, 0.2, 50)
    profiles = []
    for offset_px in (0.0, 0.25, 0.5):
        cov, u0, v0 = renderer.wire_coverage(*tail_base_to_pixels(CAL, x, np.full(50, -offset_px
                                                                                   * 4e-4)))
        profiles.append((cov[:, 250 - u0], v0))
    # a horizontal wire 1.25 px wide: total coverage ~ width, spread over several rows
    for p, _ in profiles:
        assert np.sum(p) == pytest.approx(1.25, abs=0.1)
        assert np.count_nonzero(p > 0.01) >= 2
    # each row's coverage is the exact overlap of the pixel [v - 1/2, v + 1/2] with the wire
    for (p, v0), offset_px in zip(profiles, (0.0, 0.25, 0.5), strict=True):
        rows = v0 + np.arange(p.size)
        centre = 240.0 + offset_px
        exact = np.clip(np.minimum(rows + 0.5, centre + 0.625)
                        - np.maximum(rows - 0.5, centre - 0.625), 0.0, None)
        assert np.max(np.abs(p - exact)) < 0.01


def _coverage_by_formula(config, u, v):
    """The documented coverage over the whole frame: every pixel, every segment (float64)."""
    half = 0.5 * config.wire_width_px
    rows, cols = np.mgrid[0 : config.height_px, 0 : config.width_px].astype(float)
    dist = np.full(rows.shape, np.inf)
    for k in range(len(u) - 1):
        du, dv = u[k + 1] - u[k], v[k + 1] - v[k]
        len2 = du * du + dv * dv
        t = 0.0 if len2 == 0.0 else np.clip(((cols - u[k]) * du + (rows - v[k]) * dv) / len2,
                                            0.0, 1.0)
        dist = np.minimum(dist, np.hypot(cols - u[k] - t * du, rows - v[k] - t * dv))
    return np.clip(np.minimum(dist + 0.5, half) - np.maximum(dist - 0.5, -half), 0.0, 1.0)


@pytest.mark.parametrize(("u", "v", "width"), [
    # one long straight segment, diagonal
    ([31.3, 650.8], [40.7, 401.2], 1.25),
    # from outside the left edge in, out through the bottom edge
    ([-40.0, 80.5, 200.25, 330.0, 410.9], [100.0, 130.4, 300.0, 470.0, 530.0], 1.25),
    # sharp corners, a zero-length segment and a self-crossing, a wider wire
    ([300.0, 420.5, 420.5, 310.2, 380.0, 380.0, 600.3],
     [200.0, 260.1, 260.1, 300.7, 150.0, 150.0, 250.0], 3.3),
    # the tail's own shape, densely sampled, thinner than a pixel
    (list(tail_base_to_pixels(CAL, *_shape())[0]), list(tail_base_to_pixels(CAL, *_shape())[1]),
     0.8),
])
def test_wire_coverage_is_the_box_filter_coverage_of_the_polyline(u, v, width):
    config = RenderConfig(wire_width_px=width, blur_sigma_px=0.0)
    cov, u0, v0 = TailRenderer(CAL, config).wire_coverage(np.array(u), np.array(v))
    expected = _coverage_by_formula(config, np.array(u), np.array(v))
    box = np.zeros(expected.shape, bool)
    box[v0 : v0 + cov.shape[0], u0 : u0 + cov.shape[1]] = True
    assert np.max(np.abs(cov - expected[box].reshape(cov.shape))) < 1e-5
    assert not np.any(expected[~box])  # every covered pixel is in the box
    assert np.sum(cov) == pytest.approx(np.sum(expected), rel=1e-5)


def test_wire_coverage_outside_the_frame_is_empty():
    cov, _, _ = TailRenderer(CAL).wire_coverage(np.array([800.0, 900.0]), np.array([10.0, 50.0]))
    assert cov.size == 0


def test_noise_free_frame_is_the_background_shaded_by_the_coverage():
    renderer = TailRenderer(CAL, seed=3)
    x, y = _shape()
    cov, u0, v0 = renderer.wire_coverage(*tail_base_to_pixels(CAL, x, y))
    full = np.zeros(renderer.background.shape, np.float32)
    full[v0 : v0 + cov.shape[0], u0 : u0 + cov.shape[1]] = cov
    expected = np.clip(np.rint(renderer.background * (1.0 - 0.7 * full)), 0, 255)
    assert np.array_equal(renderer.render(x, y, noise=False), expected.astype(np.uint8))


def test_frames_depend_only_on_seed_and_index():
    x, y = _shape()
    a = TailRenderer(CAL, seed=9).render(x, y, 5)
    b = TailRenderer(CAL, seed=9).render(x, y, 5)
    c = TailRenderer(CAL, seed=9).render(x, y, 6)
    d = TailRenderer(CAL, seed=10).render(x, y, 5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)


def test_background_is_unevenly_lit_and_shows_the_body_at_the_base():
    renderer = TailRenderer(CAL, seed=0)
    bg = renderer.background
    assert bg[240, 100] < 80  # inside the body, just behind the base
    lit = bg[:, 300:].astype(float)
    assert (lit.max() - lit.min()) / lit.mean() > 0.15


def test_render_config_rejects_out_of_range_values():
    with pytest.raises(ValueError, match="wire_width_px must be in"):
        RenderConfig(wire_width_px=0.1)
    with pytest.raises(ValueError, match="width_px must be an integer"):
        RenderConfig(width_px=100.5)
