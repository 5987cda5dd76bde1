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
