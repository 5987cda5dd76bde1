"""Synthetic camera frames of the tail: a thin dark wire on an unevenly lit tank.

The frame (mono8, 720 x 480 by default, like the paper's camera) is built from

* a static background, computed once: a smooth illumination falloff (an off-centre bright spot
  and a linear gradient) and the swimmer body, a dark ellipse behind the tail base, slightly
  blurred;
* the wire: its coverage of each pixel follows analytically from the pixel's distance to the
  centreline polyline (computed only near the wire), so the wire is anti-aliased and
  positioned to a fraction of a pixel; it darkens the background by
  ``wire_contrast`` at full coverage and is blurred slightly (optics);
* sensor noise, taken as a window at a seeded random offset into a precomputed noise field,
  so a frame depends only on (seed, frame index).

A frame of the virtual rig's default scene costs about a quarter of a millisecond (0.2 to
0.4 ms on a shared 2-core machine): the wire's coverage about 0.12 ms, the frame of
background and noise 0.03 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from robochlam_nodes.vision.calibration import TailCalibration, tail_base_to_pixels

_NOISE_PAD = 64
_SHIFT = 4
_PIECE_PX = 6.0


@dataclass(frozen=True, slots=True)
class RenderConfig:
    """Appearance of the synthetic frames.

    Attributes:
        width_px: Frame width [px], in [64, 4096].
        height_px: Frame height [px], in [64, 4096].
        wire_width_px: Apparent wire width [px], in [0.5, 8] (0.5 mm at 0.4 mm/px is 1.25).
        wire_contrast: Fraction of the light the wire blocks at full coverage, in (0, 1].
        background_level: Mean background grey level, in (0, 255].
        lighting_variation: Relative amplitude of the uneven illumination, in [0, 0.9].
        body_length_px: Body ellipse length along the rest direction [px], >= 0 (0: no body).
        body_width_px: Body ellipse width [px], >= 0.
        body_level: Body grey level, in [0, 255].
        blur_sigma_px: Gaussian blur of the optics [px], in [0, 3].
        noise_std: Sensor noise standard deviation [grey levels], in [0, 50].
    """

    width_px: int = 720
    height_px: int = 480
    wire_width_px: float = 1.25
    wire_contrast: float = 0.7
    background_level: float = 175.0
    lighting_variation: float = 0.3
    body_length_px: float = 150.0
    body_width_px: float = 80.0
    body_level: float = 60.0
    blur_sigma_px: float = 0.6
    noise_std: float = 3.0

    def __post_init__(self) -> None:
        checks = (
            ("width_px", 64, 4096), ("height_px", 64, 4096), ("wire_width_px", 0.5, 8.0),
            ("background_level", 1e-9, 255.0), ("lighting_variation", 0.0, 0.9),
            ("body_level", 0.0, 255.0), ("blur_sigma_px", 0.0, 3.0), ("noise_std", 0.0, 50.0),
            ("wire_contrast", 1e-9, 1.0), ("body_length_px", 0.0, 4096.0),
            ("body_width_px", 0.0, 4096.0),
        )
        for name, low, high in checks:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}], got {value}")
        for name in ("width_px", "height_px"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"{name} must be an integer, got {getattr(self, name)}")


def _pieces(u: np.ndarray, v: np.ndarray, step: float) -> tuple[np.ndarray, ...]:
    """The segments of the polyline (u, v), each split into equal pieces of at most ``step``.

    The given points are kept exactly; a single point is one zero-length piece.

    Returns:
        ``(au, av, bu, bv, cos, sin, length)`` per piece: its start and end, the direction of its
        segment (1, 0 for a zero-length one) and its length.
    """
    if u.size < 2:
        u, v = np.repeat(u, 2), np.repeat(v, 2)
    du, dv = np.diff(u), np.diff(v)
    length = np.hypot(du, dv)
    scale = 1.0 / np.where(length > 0.0, length, 1.0)
    cos, sin = np.where(length > 0.0, du * scale, 1.0), dv * scale
    if float(np.max(length)) <= step:
        return u[:-1], v[:-1], u[1:], v[1:], cos, sin, length
    n = np.maximum(np.ceil(length / step), 1.0).astype(np.int64)
    k = np.repeat(np.arange(n.size), n)
    j = np.arange(k.size) - np.repeat(np.cumsum(n) - n, n)
    nk = n[k]
    s0, s1 = j / nk, (j + 1) / nk
    ua, ub, va, vb = u[k], u[k + 1], v[k], v[k + 1]
    return ((1.0 - s0) * ua + s0 * ub, (1.0 - s0) * va + s0 * vb,
            (1.0 - s1) * ua + s1 * ub, (1.0 - s1) * va + s1 * vb,
            cos[k], sin[k], length[k] / nk)


class TailRenderer:
    """Renders tail centrelines (tail_base, meters) into frames seen through a calibration.

    Args:
        calibration: Pixel <-> tail_base mapping (docs/formats.md).
        config: Appearance.
        seed: Seed of the noise (frames depend only on seed and frame index).
    """

    def __init__(self, calibration: TailCalibration, config: RenderConfig | None = None,
                 seed: int = 0) -> None:
        self._cal = calibration
        self._cfg = config if config is not None else RenderConfig()
        self._seed = int(seed)
        self._background = self._make_background()
        self._no_noise = np.zeros(self._background.shape, np.int8)
        rng = np.random.default_rng([self._seed, 7])
        h, w = self._cfg.height_px, self._cfg.width_px
        noise = rng.normal(0.0, self._cfg.noise_std, (h + _NOISE_PAD, w + _NOISE_PAD))
        self._noise = np.clip(np.rint(noise), -127, 127).astype(np.int8)
        # The frame without the wire as saturating uint8 sums (under a third of the time of
        # the float pass): the background rounded once, plus the positive and minus the
        # negative part of the noise. That is what the float pass gives, rint(b + n) ==
        # rint(b) + n for an integer n, wherever the background rounds into [0, 255] and is
        # more than 1e-4 from a rounding tie (the float sum b + n errs by at most 3.1e-5
        # below 512); the few other ("odd") pixels are redone by the float pass. With more
        # than 1 % odd pixels (a background saturating the sensor) the whole frame is.
        bg = self._background
        self._level8 = cv2.add(bg, self._no_noise, dtype=cv2.CV_8U)
        self._grain_up = np.maximum(self._noise, 0).astype(np.uint8)
        self._grain_down = np.maximum(-self._noise, 0).astype(np.uint8)
        level = bg.astype(np.float64)
        odd = ((np.abs(level - np.floor(level) - 0.5) <= 1e-4) | (level <= -0.5)
               | (level >= 255.5))
        rows, cols = np.nonzero(odd)
        self._odd: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if rows.size <= odd.size // 100:
            self._odd = (rows, cols, bg[rows, cols][:, None])

    @property
    def calibration(self) -> TailCalibration:
        """The camera calibration."""
        return self._cal

    @property
    def config(self) -> RenderConfig:
        """The appearance."""
        return self._cfg

    @property
    def background(self) -> np.ndarray:
        """The static background (float32, H x W, grey levels), a read-only view."""
        view = self._background.view()
        view.flags.writeable = False
        return view

    def _make_background(self) -> np.ndarray:
        cfg = self._cfg
        h, w = cfg.height_px, cfg.width_px
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        spot = np.exp(-(((u - 0.62 * w) / (0.55 * w)) ** 2 + ((v - 0.35 * h) / (0.6 * h)) ** 2))
        gradient = (u / w - 0.5) * 0.4 + (v / h - 0.5) * 0.2
        light = 1.0 + cfg.lighting_variation * (spot - 0.5 + gradient)
        bg = (cfg.background_level * light).astype(np.float32)
        if cfg.body_length_px > 0.0 and cfg.body_width_px > 0.0:
            e_x, _ = self._cal.axes_px()
            centre = np.array(self._cal.base_pixel) - e_x * (cfg.body_length_px / 2.0)
            angle = math.degrees(math.atan2(e_x[1], e_x[0]))
            mask = np.zeros((h, w), np.uint8)
            scale = 1 << _SHIFT
            axes = (round(cfg.body_length_px / 2 * scale), round(cfg.body_width_px / 2 * scale))
            cv2.ellipse(mask, (round(centre[0] * scale), round(centre[1] * scale)), axes,
                        angle, 0.0, 360.0, 255, -1, cv2.LINE_AA, _SHIFT)
            alpha = mask.astype(np.float32) / 255.0
            bg = bg * (1.0 - alpha) + cfg.body_level * alpha
        if cfg.blur_sigma_px > 0.0:
            bg = cv2.GaussianBlur(bg, (0, 0), cfg.blur_sigma_px)
        return bg.astype(np.float32)

    def wire_coverage(self, u_px: np.ndarray, v_px: np.ndarray
                      ) -> tuple[np.ndarray, int, int]:
        """Fraction of each pixel covered by the wire along the pixel polyline (u, v).

        Pixel (i, j) has its centre at u = j, v = i. A pixel at distance d from the polyline
        through the given points (from its nearest segment) is covered by
        ``max(0, min(d + 1/2, w/2) - max(d - 1/2, -w/2))`` (the exact box-filter coverage of a
        band of width w seen across the pixel), so the wire is anti-aliased and its position
        sub-pixel. Only a box around the wire is returned, and only the pixels near the wire
        are evaluated: a small grid around each piece of the segments split to at most
        ``_PIECE_PX`` (6 px).

        Returns:
            ``(coverage, u0, v0)``: float32 coverage in [0, 1] of the box whose top-left pixel
            is (u0, v0); an empty array when the wire is outside the frame.
        """
        cfg = self._cfg
        u_px = np.asarray(u_px, dtype=float).ravel()
        v_px = np.asarray(v_px, dtype=float).ravel()
        half = 0.5 * cfg.wire_width_px
        pad = math.ceil(half + 3 * cfg.blur_sigma_px) + 2
        clipped = (math.floor(float(np.min(u_px))) - pad, math.floor(float(np.min(v_px))) - pad,
                   math.ceil(float(np.max(u_px))) + pad, math.ceil(float(np.max(v_px))) + pad)
        u0, v0 = max(clipped[0], 0), max(clipped[1], 0)
        u1, v1 = min(clipped[2], cfg.width_px), min(clipped[3], cfg.height_px)
        if u1 <= u0 or v1 <= v0:
            return np.zeros((0, 0), np.float32), 0, 0
        au, av, bu, bv, cos, sin, length = _pieces(u_px, v_px, _PIECE_PX)
        reach = half + 0.5
        cu = np.floor(np.minimum(au, bu) - reach).astype(np.int64)
        cv = np.floor(np.minimum(av, bv) - reach).astype(np.int64)
        # each piece's pixel grid (nu x nv pixels from its corner (cu, cv)) holds every pixel
        # closer to the piece than `reach`; pieces whose grid misses the box are dropped
        nu = math.ceil(float(np.max(np.abs(bu - au))) + 2 * reach) + 1
        nv = math.ceil(float(np.max(np.abs(bv - av))) + 2 * reach) + 1
        if (u0, v0, u1, v1) != clipped:
            keep = (cu + nu > u0) & (cu < u1) & (cv + nv > v0) & (cv < v1)
            au, av, cu, cv = au[keep], av[keep], cu[keep], cv[keep]
            cos, sin, length = cos[keep], sin[keep], length[keep]
        ft = np.float32
        # The grid relative to each piece's start (small numbers: float32 loses nothing), in
        # the piece's frame: along it and across it; ru, rv stay (pieces, 1, nu), (pieces, nv, 1).
        ru = (cu - au).astype(ft)[:, None, None] + np.arange(nu, dtype=ft)
        rv = (cv - av).astype(ft)[:, None, None] + np.arange(nv, dtype=ft)[:, None]
        c, s = cos.astype(ft)[:, None, None], sin.astype(ft)[:, None, None]
        along = ru * c + rv * s
        across = rv * c - ru * s
        # beyond either end of the piece, the distance along it to that end
        end = np.maximum(along, 0.0)
        np.minimum(end, length.astype(ft)[:, None, None], out=end)
        along -= end
        along *= along
        across *= across
        along += across
        near = np.flatnonzero(along < reach * reach)
        # pixels of the box plus a margin of one grid on each side: no pixel of a kept grid
        # falls outside, so no bounds test per pixel; the margin is cut off below
        wide = u1 - u0 + 2 * nu
        base = (cv - (v0 - nv)) * wide + (cu - (u0 - nu))
        flat = (base[:, None, None] + (np.arange(0, nv * wide, wide)[:, None]
                                       + np.arange(nu))).ravel().take(near)
        dist = along.ravel().take(near)
        np.sqrt(dist, out=dist)
        cover = dist + 0.5
        np.minimum(cover, half, out=cover)
        dist -= 0.5
        np.maximum(dist, -half, out=dist)
        cover -= dist
        np.minimum(cover, 1.0, out=cover)
        merged = np.zeros((v1 - v0 + 2 * nv, wide), np.float32)
        # the distance to the polyline is the least over its pieces, and the coverage falls
        # with the distance: the largest coverage over the pieces is the polyline's (a
        # negative coverage of rounding leaves the zero)
        np.maximum.at(merged.ravel(), flat, cover)
        coverage = merged[nv : nv + v1 - v0, nu : nu + u1 - u0]
        if cfg.blur_sigma_px > 0.0:
            return cv2.GaussianBlur(coverage, (0, 0), cfg.blur_sigma_px), u0, v0
        return coverage.copy(), u0, v0

    def render(self, x_m: np.ndarray, y_m: np.ndarray, frame_index: int = 0, *,
               noise: bool = True) -> np.ndarray:
        """One frame of the tail whose centreline is (x_m, y_m) in tail_base [m].

        Args:
            x_m: Centreline x [m], base first, densely sampled (a polyline is drawn).
            y_m: Centreline y [m].
            frame_index: Selects the noise (frames are a function of seed and index).
            noise: Add sensor noise.

        Returns:
            mono8 image (H, W) uint8.
        """
        u, v = tail_base_to_pixels(self._cal, np.asarray(x_m, float), np.asarray(y_m, float))
        cfg = self._cfg
        if noise and cfg.noise_std > 0.0:
            rng = np.random.default_rng([self._seed, 11, int(frame_index)])
            dy, dx = (int(k) for k in rng.integers(0, _NOISE_PAD, 2))
            grain = self._noise[dy : dy + cfg.height_px, dx : dx + cfg.width_px]
        else:
            grain = self._no_noise
        # background + noise, rounded half to even and saturated to uint8 (what
        # np.rint(np.clip(...)).astype(np.uint8) gives; by OpenCV, see __init__); then the
        # wire's patch again with its shadow.
        if grain is self._no_noise:
            image = self._level8.copy()
        elif self._odd is not None:
            window = (slice(dy, dy + cfg.height_px), slice(dx, dx + cfg.width_px))
            image = cv2.add(self._level8, self._grain_up[window])
            cv2.subtract(image, self._grain_down[window], dst=image)
            odd_rows, odd_cols, odd_level = self._odd
            if odd_rows.size:
                odd_grain = grain[odd_rows, odd_cols][:, None]
                image[odd_rows, odd_cols] = cv2.add(odd_level, odd_grain, dtype=cv2.CV_8U)[:, 0]
        else:
            image = cv2.add(self._background, grain, dtype=cv2.CV_8U)
        coverage, u0, v0 = self.wire_coverage(np.asarray(u), np.asarray(v))
        if coverage.size:
            h, w = coverage.shape
            rows, cols = slice(v0, v0 + h), slice(u0, u0 + w)
            # background * (1 - contrast * coverage), in place (the coverage is this call's)
            coverage *= cfg.wire_contrast
            np.subtract(1.0, coverage, out=coverage)
            coverage *= self._background[rows, cols]
            image[rows, cols] = cv2.add(coverage, grain[rows, cols], dtype=cv2.CV_8U)
        return image
