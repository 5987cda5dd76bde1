"""Ground-truth frames of a thin wire for the tail tracker tests and benchmark.

An independent renderer (it shares no code with the tracker or the virtual rig): the tail shape
is given by its tangent angle theta(s, t) in closed form, integrated densely, so its arc length
is exact by construction; the wire is drawn with analytic anti-aliased coverage (a box of the
wire's width blurred by a Gaussian optical PSF, integrated over each pixel with 5x5 samples),
then the scene's conditions are applied: illumination gradient and vignetting, a shadow beside
the wire, the swimmer body, dust specks, air bubbles, an opaque occluder, motion blur (averaging
sub-exposures), sensor noise and JPEG compression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.special import erf

WIDTH = 720
HEIGHT = 480
MPP = 4e-4  # m/px
LENGTH_M = 0.2


@dataclass(frozen=True)
class Scene:
    """Conditions of a rendered sequence (pixel units unless stated)."""

    rest_direction_deg: float = 0.0
    base_pixel: tuple[float, float] = (110.0, 240.0)
    length_m: float = LENGTH_M
    meters_per_pixel: float = MPP
    base_amplitude_rad: float = 0.3
    wave_amplitude_rad: float = 0.5
    wavenumber: float = 2.0 * math.pi * 0.7  # per tail length
    omega_rad_s: float = 4.0
    wire_width_px: float = 1.8
    psf_sigma_px: float = 0.5
    background: float = 200.0
    wire_level: float = 50.0
    gradient: float = 0.0  # relative illumination change across the frame
    vignetting: float = 0.0  # relative darkening at the corners
    shadow_offset_px: float = 0.0
    shadow_strength: float = 0.0
    body: bool = False
    dust: int = 0
    bubbles: int = 0
    occluder: str = ""  # "", "tip", "middle"
    motion_blur: bool = False
    exposure_s: float = 0.004
    noise_sigma: float = 1.0
    jpeg_quality: int = 0  # 0: no compression
    fps: float = 30.0


CONDITIONS: dict[str, Scene] = {
    "clean": Scene(),
    "realistic": Scene(
        rest_direction_deg=12.0,
        base_pixel=(110.0, 330.0),
        gradient=0.25,
        vignetting=0.3,
        shadow_offset_px=5.0,
        shadow_strength=0.12,
        body=True,
        motion_blur=True,
        noise_sigma=3.0,
        jpeg_quality=85,
    ),
    "low_contrast": Scene(
        rest_direction_deg=180.0,
        base_pixel=(610.0, 240.0),
        wire_level=170.0,
        gradient=0.2,
        vignetting=0.25,
        noise_sigma=3.0,
        jpeg_quality=85,
    ),
    "dust_bubbles": Scene(
        rest_direction_deg=90.0,
        base_pixel=(360.0, 470.0),
        length_m=0.16,
        dust=150,
        bubbles=14,
        gradient=0.15,
        noise_sigma=2.5,
        jpeg_quality=85,
        body=True,
    ),
    "inverted": Scene(
        rest_direction_deg=-30.0,
        base_pixel=(100.0, 60.0),
        background=35.0,
        wire_level=210.0,
        vignetting=0.3,
        noise_sigma=2.5,
        body=True,
    ),
    "mjpg": Scene(
        rest_direction_deg=0.0,
        noise_sigma=2.0,
        gradient=0.2,
        jpeg_quality=50,
    ),
    "hard": Scene(
        rest_direction_deg=188.0,
        base_pixel=(620.0, 190.0),
        base_amplitude_rad=0.3,
        wire_width_px=1.2,
        wire_level=165.0,
        gradient=0.3,
        vignetting=0.35,
        shadow_offset_px=4.0,
        shadow_strength=0.2,
        body=True,
        dust=150,
        bubbles=14,
        motion_blur=True,
        noise_sigma=3.5,
        jpeg_quality=75,
    ),
    "large_amplitude": Scene(
        rest_direction_deg=0.0,
        base_pixel=(60.0, 240.0),
        length_m=0.24,
        meters_per_pixel=6.5e-4,
        base_amplitude_rad=0.8,
        wave_amplitude_rad=-1.0,
        wavenumber=2.0 * math.pi * 0.5,
        omega_rad_s=5.0,
        wire_width_px=2.5,
        noise_sigma=2.0,
        body=True,
        motion_blur=True,
        jpeg_quality=85,
    ),
    "occlusion_middle": Scene(
        rest_direction_deg=0.0,
        noise_sigma=2.0,
        occluder="middle",
        jpeg_quality=85,
    ),
    "occlusion": Scene(
        rest_direction_deg=0.0,
        noise_sigma=2.0,
        occluder="tip",
        jpeg_quality=85,
    ),
}


def scene_calibration_values(scene: Scene) -> tuple[float, tuple[float, float], float, float]:
    """(meters_per_pixel, base_pixel, rest_direction_deg, tail_length_m) of a scene."""
    return scene.meters_per_pixel, scene.base_pixel, scene.rest_direction_deg, scene.length_m


def true_shape(scene: Scene, t: float, n: int = 4001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact tail shape at time t: s, x, y [m] in tail_base.

    theta(s, t) = a_b sin(omega t) + a_w (s/L) sin(k s/L - omega t), integrated with the
    trapezoidal rule on n points (position error ~1e-10 m).
    """
    length = scene.length_m
    s = np.linspace(0.0, length, n)
    sigma = s / length
    theta = scene.base_amplitude_rad * math.sin(scene.omega_rad_s * t)
    theta = theta + scene.wave_amplitude_rad * sigma * np.sin(
        scene.wavenumber * sigma - scene.omega_rad_s * t
    )
    ds = np.diff(s)
    c = np.cos(theta)
    si = np.sin(theta)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * ds)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (si[1:] + si[:-1]) * ds)])
    return s, x, y


def to_pixels(scene: Scene, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tail_base [m] -> pixels, written out from the convention (no calibration code reused).

    On screen (u right, w = -v up) the tail axis is at angle d and y at d + 90 deg.
    """
    d = math.radians(scene.rest_direction_deg)
    xs = x / scene.meters_per_pixel
    ys = y / scene.meters_per_pixel
    u_right = xs * math.cos(d) + ys * math.cos(d + math.pi / 2)
    w_up = xs * math.sin(d) + ys * math.sin(d + math.pi / 2)
    return scene.base_pixel[0] + u_right, scene.base_pixel[1] - w_up


_SUB = (np.arange(5) - 2.0) / 5.0


def _coverage(width: int, height: int, pu: np.ndarray, pv: np.ndarray, half_width: float,
              sigma: float, reach: float) -> np.ndarray:
    """Pixel-integrated coverage of a wire of width 2*half_width along the polyline (pu, pv)."""
    out = np.zeros((height, width))
    r = math.ceil(reach)
    offs = np.arange(-r, r + 1)
    cu = np.round(pu[::2]).astype(int)
    cv = np.round(pv[::2]).astype(int)
    uu = (cu[:, None, None] + offs[None, :, None]).repeat(offs.size, axis=2)
    vv = (cv[:, None, None] + offs[None, None, :]).repeat(offs.size, axis=1)
    flat = (vv * width + uu).ravel()
    ok = (uu.ravel() >= 0) & (uu.ravel() < width) & (vv.ravel() >= 0) & (vv.ravel() < height)
    idx = np.unique(flat[ok])
    pix_u = (idx % width).astype(float)
    pix_v = (idx // width).astype(float)
    # local frame of the nearest polyline vertex (spacing <= 0.25 px): the distance of a
    # subsample is exact for a straight wire and off by o^2 / (2 R) <= 0.003 px for a curve of
    # radius R >= 30 px; the end caps are round
    tree = cKDTree(np.stack([pu, pv], axis=1))
    _, near = tree.query(np.stack([pix_u, pix_v], axis=1))
    tu = np.gradient(pu)
    tv = np.gradient(pv)
    tn = np.hypot(tu, tv)
    tu, tv = tu / tn, tv / tn
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(pu), np.diff(pv)))])
    du = (pix_u - pu[near])[:, None] + np.repeat(_SUB, 5)[None, :]
    dv = (pix_v - pv[near])[:, None] + np.tile(_SUB, 5)[None, :]
    along = arc[near][:, None] + du * tu[near][:, None] + dv * tv[near][:, None]
    perp = -du * tv[near][:, None] + dv * tu[near][:, None]
    beyond = np.where(along > arc[-1], along - arc[-1], np.where(along < 0.0, -along, 0.0))
    dist = np.hypot(perp, beyond).ravel()
    s2 = math.sqrt(2.0) * sigma
    f = 0.5 * (erf((half_width - dist) / s2) + erf((half_width + dist) / s2))
    cover = f.reshape(-1, 25).mean(axis=1)
    out.ravel()[idx] = cover
    return out


def _wire_polyline(scene: Scene, t: float, lateral_px: float = 0.0) -> tuple[np.ndarray, ...]:
    _s, x, y = true_shape(scene, t, n=int(scene.length_m / scene.meters_per_pixel * 4) + 1)
    u, v = to_pixels(scene, x, y)
    if lateral_px:
        du = np.gradient(u)
        dv = np.gradient(v)
        nn = np.hypot(du, dv)
        u = u + lateral_px * (dv / nn)
        v = v - lateral_px * (du / nn)
    return u, v


class Renderer:
    """Renders the frames of one scene; dust, bubbles and noise follow a seeded generator."""

    def __init__(self, scene: Scene, seed: int) -> None:
        self.scene = scene
        rng = np.random.default_rng(seed)
        self._noise_seed = int(rng.integers(0, 2**31))
        self._dust = np.column_stack(
            [
                rng.uniform(0, WIDTH, scene.dust),
                rng.uniform(0, HEIGHT, scene.dust),
                rng.uniform(0.6, 1.6, scene.dust),  # radius (sigma) px
                rng.uniform(-20, 20, scene.dust),  # drift px/s
                rng.uniform(-20, 20, scene.dust),
                rng.uniform(0.25, 0.6, scene.dust),  # darkening
            ]
        ).reshape(scene.dust, 6)
        self._bubbles = np.column_stack(
            [
                rng.uniform(0, WIDTH, scene.bubbles),
                rng.uniform(0, HEIGHT, scene.bubbles),
                rng.uniform(5.0, 16.0, scene.bubbles),  # radius px
                rng.uniform(-60, 60, scene.bubbles),
                rng.uniform(-80, -20, scene.bubbles),  # bubbles rise
            ]
        ).reshape(scene.bubbles, 5)
        uu, vv = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
        self._uu, self._vv = uu, vv
        illum = 1.0 + scene.gradient * ((uu - WIDTH / 2) / WIDTH + 0.5 * (vv - HEIGHT / 2) / HEIGHT)
        corner2 = (WIDTH / 2) ** 2 + (HEIGHT / 2) ** 2
        r2 = ((uu - WIDTH / 2) ** 2 + (vv - HEIGHT / 2) ** 2) / corner2
        self._illum = illum * (1.0 - scene.vignetting * r2)

    def _wire_cover(self, t: float) -> np.ndarray:
        sc = self.scene
        times = [t]
        if sc.motion_blur:
            times = [t + sc.exposure_s * f for f in np.linspace(-0.5, 0.5, 5)]
        cover = np.zeros((HEIGHT, WIDTH))
        for tt in times:
            u, v = _wire_polyline(sc, tt)
            cover += _coverage(WIDTH, HEIGHT, u, v, sc.wire_width_px / 2, sc.psf_sigma_px, 4.0)
        return cover / len(times)

    def tip_hidden(self, t: float) -> bool:
        """Whether the tip is hidden at time t: under the occluder or the tail out of frame."""
        _, x, y = true_shape(self.scene, t, n=401)
        u, v = to_pixels(self.scene, x, y)
        if u.min() < 1.0 or u.max() > WIDTH - 2.0 or v.min() < 1.0 or v.max() > HEIGHT - 2.0:
            return True
        if self.scene.occluder != "tip":
            return False
        cu, cv_, rad = self._occluder(t)
        return bool(math.hypot(u[-1] - cu, v[-1] - cv_) < rad + 1.0)

    def _occluder(self, t: float) -> tuple[float, float, float]:
        sc = self.scene
        frac = 0.97 if sc.occluder == "tip" else 0.55
        # the occluder sits on the rest axis and the tail sweeps under it
        u, v = to_pixels(sc, np.array([frac * sc.length_m]), np.array([0.0]))
        return float(u[0]), float(v[0]), 22.0

    def render(self, t: float, index: int) -> np.ndarray:
        """The mono8 frame at time t (index seeds the noise)."""
        sc = self.scene
        bg = sc.background * self._illum
        wire = sc.wire_level * self._illum
        img = bg.copy()
        if sc.shadow_strength > 0.0:
            u, v = _wire_polyline(sc, t, sc.shadow_offset_px)
            sh = _coverage(WIDTH, HEIGHT, u, v, 1.5, 1.5, 6.0)
            img = img + (wire - bg) * sc.shadow_strength * sh
        if sc.body:
            mask = np.zeros((HEIGHT * 8, WIDTH * 8), np.uint8)
            d = math.radians(sc.rest_direction_deg)
            cu = sc.base_pixel[0] - 55.0 * math.cos(d)
            cv_ = sc.base_pixel[1] + 55.0 * math.sin(d)
            cv2.ellipse(mask, (int(cu * 8 + 4), int(cv_ * 8 + 4)), (55 * 8, 30 * 8),
                        -sc.rest_direction_deg, 0, 360, 255, -1)
            body = cv2.resize(mask, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA) / 255.0
            img = img + (0.35 * wire + 0.1 * bg - img) * body
        cover = self._wire_cover(t)
        img = img + (wire - img) * cover
        for du_, dv_, sig, vu, vv, dark in self._dust:
            pu = (du_ + vu * t) % WIDTH
            pv = (dv_ + vv * t) % HEIGHT
            u0, u1 = int(max(0, pu - 6)), int(min(WIDTH, pu + 7))
            v0, v1 = int(max(0, pv - 6)), int(min(HEIGHT, pv + 7))
            g = np.exp(-0.5 * ((self._uu[v0:v1, u0:u1] - pu) ** 2 + (self._vv[v0:v1, u0:u1] - pv)
                               ** 2) / sig**2)
            img[v0:v1, u0:u1] += (wire[v0:v1, u0:u1] - img[v0:v1, u0:u1]) * dark * g
        for bu, bv, rad, vu, vv in self._bubbles:
            pu = (bu + vu * t) % WIDTH
            pv = (bv + vv * t) % HEIGHT
            u0, u1 = int(max(0, pu - rad - 4)), int(min(WIDTH, pu + rad + 5))
            v0, v1 = int(max(0, pv - rad - 4)), int(min(HEIGHT, pv + rad + 5))
            rr = np.hypot(self._uu[v0:v1, u0:u1] - pu, self._vv[v0:v1, u0:u1] - pv)
            rim = np.exp(-0.5 * ((rr - rad) / 0.9) ** 2)
            inside = 0.5 * (1.0 - erf((rr - rad) / 0.7))
            patch = img[v0:v1, u0:u1]
            patch = patch * (1.0 + 0.12 * inside) - 0.45 * rim * bg[v0:v1, u0:u1]
            img[v0:v1, u0:u1] = patch
        if sc.occluder:
            cu, cv_, rad = self._occluder(t)
            rr = np.hypot(self._uu - cu, self._vv - cv_)
            opaque = 0.5 * (1.0 - erf((rr - rad) / 1.0))
            img = img + (0.6 * bg + 0.4 * wire - img) * opaque
        rng = np.random.default_rng(self._noise_seed + index)
        img = img + rng.normal(0.0, sc.noise_sigma, img.shape)
        frame = np.clip(np.round(img), 0, 255).astype(np.uint8)
        if sc.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, sc.jpeg_quality])
            assert ok
            frame = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        return frame


def lateral_and_tip_errors(
    scene: Scene, t: float, s_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray
) -> tuple[np.ndarray, float]:
    """Distances [m] of tracked samples to the true curve, and the tip distance [m]."""
    _, x, y = true_shape(scene, t, n=20001)
    tree = cKDTree(np.stack([x, y], axis=1))
    dist, near = tree.query(np.stack([x_m, y_m], axis=1))
    # refine to the segment distance (points are 1e-5 m apart)
    best = dist.copy()
    for a_off in (-1, 0):
        a = np.clip(near + a_off, 0, x.size - 2)
        ex, ey = x[a + 1] - x[a], y[a + 1] - y[a]
        tt = np.clip(((x_m - x[a]) * ex + (y_m - y[a]) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        best = np.minimum(best, np.hypot(x_m - x[a] - tt * ex, y_m - y[a] - tt * ey))
    tip = math.hypot(x_m[-1] - x[-1], y_m[-1] - y[-1])
    return best, tip


@dataclass(frozen=True)
class SequenceStats:
    """Accuracy of a tracker on one rendered sequence (errors in meters)."""

    frames: int
    visible: int
    valid_visible: int
    hidden: int
    hidden_flagged: int
    hidden_wrong: int  # valid hidden-tip frames farther than 3 mm from the true tip
    lateral_rms_m: float
    lateral_max_m: float
    tip_rms_m: float
    tip_max_m: float
    track_times_s: tuple[float, ...]

    @property
    def valid_fraction(self) -> float:
        return self.valid_visible / max(self.visible, 1)


def evaluate(scene: Scene, frames: list[tuple[float, np.ndarray, bool]], track, clock=None):
    """Run ``track(frame, t) -> TailShape`` over rendered frames and compare with the truth.

    ``frames`` holds (t, frame, tip_hidden); ``clock`` (optional) times each call.
    """
    lat: list[np.ndarray] = []
    tips: list[float] = []
    valid_visible = hidden = hidden_flagged = hidden_wrong = 0
    times = []
    for t, frame, hidden_tip in frames:
        t0 = clock() if clock else 0.0
        shape = track(frame, t)
        if clock:
            times.append(clock() - t0)
        if hidden_tip:
            hidden += 1
            if not shape.valid:
                hidden_flagged += 1
            else:
                _, tip = lateral_and_tip_errors(scene, t, shape.s_m, shape.x_m, shape.y_m)
                hidden_wrong += int(tip > 3e-3)
            continue
        if shape.valid:
            valid_visible += 1
            d, tip = lateral_and_tip_errors(scene, t, shape.s_m, shape.x_m, shape.y_m)
            lat.append(d)
            tips.append(tip)
    all_lat = np.concatenate(lat) if lat else np.zeros(0)
    tips_a = np.asarray(tips)
    return SequenceStats(
        frames=len(frames),
        visible=len(frames) - hidden,
        valid_visible=valid_visible,
        hidden=hidden,
        hidden_flagged=hidden_flagged,
        hidden_wrong=hidden_wrong,
        lateral_rms_m=float(np.sqrt(np.mean(all_lat**2))) if all_lat.size else math.inf,
        lateral_max_m=float(all_lat.max()) if all_lat.size else math.inf,
        tip_rms_m=float(np.sqrt(np.mean(tips_a**2))) if tips_a.size else math.inf,
        tip_max_m=float(tips_a.max()) if tips_a.size else math.inf,
        track_times_s=tuple(times),
    )


def render_sequence(scene: Scene, n_frames: int, seed: int, start_s: float = 0.0):
    """(t, frame, tip_hidden) for n_frames consecutive frames of a scene."""
    renderer = Renderer(scene, seed)
    out = []
    for i in range(n_frames):
        t = start_s + i / scene.fps
        out.append((t, renderer.render(t, i), renderer.tip_hidden(t)))
    return out
