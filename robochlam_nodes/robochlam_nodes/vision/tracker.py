"""Camera tail tracker: one frame in, the tail centreline in ``tail_base`` out.

The method, per frame (all in pixel coordinates until the end):

1. Start scan: the ridge response along an arc of radius ``start_radius_px`` around the base
   pixel, within ``max_base_angle_deg`` of the rest direction, gives the candidate directions in
   which the tail leaves the swimmer body and, with ``polarity="auto"``, whether the wire is
   darker or brighter than its surroundings.
2. March: from the best candidate, steps of ``step_px`` along the predicted direction (the
   current heading turned by the previous shape's curvature and pulled towards the previous
   shape's heading, or by the local curvature when there is no previous shape); at each step a
   profile across the predicted direction is searched for the ridge (centre minus the darker
   side, which ignores smooth illumination and step edges), preferring candidates near the
   prediction. Steps without a ridge are bridged along the prediction up to ``max_gap_px``; near
   the tip the search narrows (the free end is straight). A march lost short of the tip is
   retried from the next start candidate.
3. Refinement: profiles perpendicular to a smooth curve through the march points, every
   ``station_spacing_px``, are background-subtracted (the background taken from the profile
   ends) and their centres found by a Gaussian-windowed centroid; the ridge amplitude along the
   arc locates the tip to a fraction of a pixel, the sustained run ending nearest the known
   length being taken as the tail.
4. Fit: a robust least-squares Chebyshev fit of u(s), v(s) through the base pixel and the
   centres; the known tail length decides validity (tip hidden, length mismatch), a hook at the
   free end or a large residual invalidates the shape, and the shape is resampled to
   ``n_samples`` points of equal arc length from s = 0 to s = L.

Fast path (`TailTracker`, ``fast_path``): in a run of valid frames the last shapes, extrapolated
in time (quadratic through three), predict this frame's shape. Steps 1 and 2 are then replaced
by one batch: the march's ridge response across the prediction at every step, sampled in one
remap. When those points follow a smooth correction of the prediction (nearly all see the wire,
the first and the last ones among them; no long gap; a bounded shift) steps 3 and 4 follow as
after a march, and the result stands if the shape is valid with a small residual and nearly every
profile saw the wire. Otherwise (a jump, an occlusion, a hidden tip, a distractor the checks
catch) the full pipeline runs on the frame as without a prediction; ``TrackResult.fast_path``
tells which.

The cost per frame is bounded (a fixed maximum number of profiles, at most
``start_candidates`` marches) and an optional clock with a budget bounds it in time as well.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import cv2
import numpy as np

from robochlam_nodes.records import TailShape
from robochlam_nodes.vision.calibration import (
    TailCalibration,
    pixels_to_tail_base,
    tail_base_to_pixels,
)
from robochlam_nodes.vision.errors import FrameError

REASON_NO_TAIL = "no tail found"
REASON_TIP_OCCLUDED = "tip occluded"
REASON_LENGTH_MISMATCH = "length mismatch"
REASON_POOR_FIT = "poor fit"
REASON_BUDGET = "time budget exceeded"

POLARITIES = ("auto", "dark", "bright")

_SURROUND = 4  # surround offset of the march ridge kernel [px]; the kernel spans +-(4..5) px
_TURN_LEFT = np.array([-1.0, 1.0])  # (t_v, t_u) * this = the normal (-t_v, t_u) of a tangent


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    """Tuning of the tail tracker (pixel units unless stated).

    Attributes:
        n_samples: Number of arc-length samples of the output shape, >= 2.
        polarity: "dark" (dark wire on light), "bright", or "auto" (decided per frame).
        start_radius_px: Radius of the start scan around the base [px], > 2.
        max_base_angle_deg: Half-width of the start scan around the rest direction [deg],
            in (0, 170].
        step_px: March step [px], in [3, 40].
        search_half_width_px: Half-width of the lateral search of a march step [px], in [2, 40].
        continuity_sigma_px: Scale of the preference for candidates near the prediction [px], > 0.
        max_turn_deg: Largest heading change from the prediction in one march step [deg],
            in (0, 80).
        prior_weight: Pull of the previous shape on the predicted heading, in [0, 1].
        tip_reach_px: Lateral search half-width of the march near the tip [px], > 0.
        tip_straight_fraction: Fraction of the length at the tip checked for a hook, in (0, 0.5).
        max_tip_turn_deg: Largest heading change over that stretch before the tip is taken as
            hidden by a distractor [deg], > 0.
        max_residual_px: Largest robust RMS of the centres about the fit [px] of a valid
            shape, > 0 (beyond it: reason "poor fit").
        start_candidates: Start-scan crossings tried when a march is lost early, >= 1.
        min_relative_response: A ridge must reach this fraction of the running wire response,
            in (0, 1).
        noise_factor: A ridge must exceed this many standard deviations of the response
            noise, >= 0.
        max_gap_px: Longest stretch bridged without a ridge before the march stops [px], >= 0.
        station_spacing_px: Spacing of the refinement profiles along the arc [px], in [0.5, 10].
        profile_half_width_px: Half-width of the refinement profiles [px] (integer), in [4, 20].
        centroid_sigma_px: Width of the Gaussian centroid window [px], > 0.
        length_tolerance: Allowed relative difference between the tracked and the calibrated
            length, in (0, 1).
        min_length_tolerance_px: Lower bound of the allowed length difference [px], >= 0.
        tip_amplitude_fraction: The tip is where the ridge amplitude falls below this fraction of
            its median along the tail, in (0, 1).
        max_fit_degree: Highest Chebyshev degree of the centreline fit, in [2, 30].
        fit_points_per_degree: Tail pixels per degree of the fit [px], > 0.
        outlier_px: Floor of the robust rejection threshold of the fit [px], > 0.
        fast_path: With the shapes of the last frames (`TailTracker`), measure the frame along
            the shape extrapolated from them first and run the full pipeline only when that
            measurement fails its checks (see `TailTrackerCore.track`). Never taken for a tail
            shorter than about six ``step_px``, nor with output samples farther apart than
            ``step_px``.
    """

    n_samples: int = 101
    polarity: str = "auto"
    start_radius_px: float = 14.0
    max_base_angle_deg: float = 80.0
    step_px: float = 12.0
    search_half_width_px: float = 10.0
    continuity_sigma_px: float = 4.0
    max_turn_deg: float = 35.0
    prior_weight: float = 0.3
    tip_reach_px: float = 3.0
    tip_straight_fraction: float = 0.08
    max_tip_turn_deg: float = 35.0
    max_residual_px: float = 1.0
    start_candidates: int = 3
    min_relative_response: float = 0.3
    noise_factor: float = 4.0
    max_gap_px: float = 50.0
    station_spacing_px: float = 2.0
    profile_half_width_px: int = 7
    centroid_sigma_px: float = 1.8
    length_tolerance: float = 0.02
    min_length_tolerance_px: float = 4.0
    tip_amplitude_fraction: float = 0.5
    max_fit_degree: int = 14
    fit_points_per_degree: float = 36.0
    outlier_px: float = 0.6
    fast_path: bool = True

    def __post_init__(self) -> None:
        checks: list[tuple[str, bool, str]] = [
            ("n_samples", self.n_samples >= 2, ">= 2"),
            ("start_radius_px", self.start_radius_px > 2.0, "> 2 px"),
            ("max_base_angle_deg", 0.0 < self.max_base_angle_deg <= 170.0, "in (0, 170] deg"),
            ("step_px", 3.0 <= self.step_px <= 40.0, "in [3, 40] px"),
            ("search_half_width_px", 2.0 <= self.search_half_width_px <= 40.0, "in [2, 40] px"),
            ("continuity_sigma_px", self.continuity_sigma_px > 0.0, "> 0 px"),
            ("max_turn_deg", 0.0 < self.max_turn_deg < 80.0, "in (0, 80) deg"),
            ("prior_weight", 0.0 <= self.prior_weight <= 1.0, "in [0, 1]"),
            ("tip_reach_px", self.tip_reach_px > 0.0, "> 0 px"),
            ("tip_straight_fraction", 0.0 < self.tip_straight_fraction < 0.5, "in (0, 0.5)"),
            ("max_tip_turn_deg", self.max_tip_turn_deg > 0.0, "> 0 deg"),
            ("max_residual_px", self.max_residual_px > 0.0, "> 0 px"),
            ("start_candidates", self.start_candidates >= 1, ">= 1"),
            ("min_relative_response", 0.0 < self.min_relative_response < 1.0, "in (0, 1)"),
            ("noise_factor", self.noise_factor >= 0.0, ">= 0"),
            ("max_gap_px", self.max_gap_px >= 0.0, ">= 0 px"),
            ("station_spacing_px", 0.5 <= self.station_spacing_px <= 10.0, "in [0.5, 10] px"),
            ("profile_half_width_px", 4 <= self.profile_half_width_px <= 20, "in [4, 20] px"),
            ("centroid_sigma_px", self.centroid_sigma_px > 0.0, "> 0 px"),
            ("length_tolerance", 0.0 < self.length_tolerance < 1.0, "in (0, 1)"),
            ("min_length_tolerance_px", self.min_length_tolerance_px >= 0.0, ">= 0 px"),
            ("tip_amplitude_fraction", 0.0 < self.tip_amplitude_fraction < 1.0, "in (0, 1)"),
            ("max_fit_degree", 2 <= self.max_fit_degree <= 30, "in [2, 30]"),
            ("fit_points_per_degree", self.fit_points_per_degree > 0.0, "> 0 px"),
            ("outlier_px", self.outlier_px > 0.0, "> 0 px"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)}")
        if self.polarity not in POLARITIES:
            raise ValueError(f"polarity must be one of {POLARITIES}, got {self.polarity!r}")


@dataclass(frozen=True, slots=True)
class TrackResult:
    """The outcome of tracking one frame.

    Attributes:
        shape: The tail shape (tail_base, meters); invalid with a reason when not usable.
        polarity: "dark" or "bright": the polarity used ("" when nothing was found).
        measured_length_m: Length of the tracked ridge from the base to its end [m].
        detected_fraction: Fraction of the tail's refinement profiles that saw the wire, [0, 1].
        lateral_residual_px: Robust RMS of the centres about the fit [px].
        n_profiles: Profiles sampled in this frame (march or fast-path steps, and refinement;
            those of a failed fast path included), the cost measure.
        left_frame: The march reached the image border (the tail leaves the view).
        fast_path: The frame was measured along the shape predicted from the last frames (no
            start scan, no march); False when the full pipeline ran (no prediction, or the
            prediction failed its checks).
    """

    shape: TailShape
    polarity: str = ""
    measured_length_m: float = 0.0
    detected_fraction: float = 0.0
    lateral_residual_px: float = 0.0
    n_profiles: int = 0
    left_frame: bool = False
    fast_path: bool = False


def as_gray(frame: np.ndarray) -> np.ndarray:
    """A mono8 view of a mono8 (HxW or HxWx1) or bgr8 (HxWx3) uint8 frame.

    Raises:
        FrameError: For any other shape or dtype.
    """
    frame = np.asarray(frame)
    if frame.dtype != np.uint8:
        raise FrameError(f"frame must be uint8 (mono8 or bgr8), got {frame.dtype}")
    if frame.ndim == 2:
        gray = frame
    elif frame.ndim == 3 and frame.shape[2] == 1:
        gray = frame[:, :, 0]
    elif frame.ndim == 3 and frame.shape[2] == 3:
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    else:
        raise FrameError(f"frame must be HxW (mono8) or HxWx3 (bgr8), got shape {frame.shape}")
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise FrameError(f"frame must be at least 16x16 px, got {gray.shape[1]}x{gray.shape[0]}")
    return np.ascontiguousarray(gray)


def estimate_noise_sigma(gray: np.ndarray) -> float:
    """Robust standard deviation of the pixel noise [grey levels].

    Median absolute second difference along a sparse set of rows (edges and the wire are too
    rare to move the median); 1.4826 / sqrt(6) turns it into the standard deviation of white noise.
    """
    rows = gray[:: max(1, gray.shape[0] // 10)].astype(np.int16)
    d2 = rows[:, :-2] - 2 * rows[:, 1:-1] + rows[:, 2:]
    # the median (np.median's value) from the histogram of the values 0..1020: no sort
    cum = np.cumsum(np.bincount(np.abs(d2).ravel()))
    n = int(cum[-1])
    low, high = np.searchsorted(cum, ((n - 1) // 2, n // 2), side="right")
    return (int(low) + int(high)) / 2.0 * 1.4826 / math.sqrt(6.0)


def _median(values: np.ndarray) -> float:
    """The median of a 1-D array: the value of ``np.median`` (NaN when one is NaN).

    A partition around the middle (and the end, where NaN sorts) without ``np.median``'s
    overhead, which dominates on the small arrays of a frame.
    """
    n = values.size
    if n == 0:
        return math.nan
    half = n // 2
    part = np.partition(values, (half, n - 1) if n % 2 else (half - 1, half, n - 1))
    if part.dtype.kind == "f" and math.isnan(part[-1]):
        return math.nan
    if n % 2:
        return float(part[half])
    return (float(part[half - 1]) + float(part[half])) / 2.0


def _bilinear(gray: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a uint8 image at float pixel positions (clamped at the borders)."""
    h, w = gray.shape
    u = np.clip(u, 0.0, w - 1.001)
    v = np.clip(v, 0.0, h - 1.001)
    u0 = u.astype(np.intp)
    v0 = v.astype(np.intp)
    corners = np.array([0, w, 1, w + 1]).reshape((4,) + (1,) * u0.ndim)
    # (u0, v0), (u0, v0 + 1), (u0 + 1, v0), (u0 + 1, v0 + 1), in one gather
    q = gray.ravel()[v0 * w + u0 + corners].astype(float)
    rows = q[:2] + (q[2:] - q[:2]) * (u - u0)  # along u on rows v0 and v0 + 1
    return rows[0] + (rows[1] - rows[0]) * (v - v0)


def _chebvander(x: np.ndarray, degree: int) -> np.ndarray:
    """Chebyshev polynomials T_0..T_degree at x, shape (x.size, degree + 1)."""
    out = np.empty((degree + 1, x.size))  # the recurrence along contiguous rows
    rows = list(out)
    rows[0][:] = 1.0
    if degree >= 1:
        rows[1][:] = x
    two_x = 2.0 * x
    for n in range(2, degree + 1):
        np.multiply(two_x, rows[n - 1], out=rows[n])
        rows[n] -= rows[n - 2]
    return out.T.copy()


def _polyline_arc(points: np.ndarray) -> np.ndarray:
    """Cumulative length along a polyline of (N, 2) points [px], from 0 at the first."""
    d = points[1:] - points[:-1]
    arc = np.empty(points.shape[0])
    arc[0] = 0.0
    np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=arc[1:])
    return arc


def _wrap(angle: float) -> float:
    """An angle [rad] wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _screen_angle(du: float, dv: float) -> float:
    """Screen angle [rad] of a pixel displacement (0 = +u, pi/2 = up on screen)."""
    return math.atan2(-dv, du)


class _Prior:
    """Heading of the previous shape along its arc length, in screen angles (1 px table)."""

    __slots__ = ("_grid", "_last")

    def __init__(self, cal: TailCalibration, previous: TailShape) -> None:
        u, v = tail_base_to_pixels(cal, previous.x_m, previous.y_m)
        du = u[1:] - u[:-1]
        dv = v[1:] - v[:-1]
        keep = np.hypot(du, dv) > 1e-9
        s_m = np.asarray(previous.s_m)
        s_mid = (s_m[:-1] + 0.5 * (s_m[1:] - s_m[:-1]))[keep] / cal.meters_per_pixel
        theta = np.unwrap(np.arctan2(-dv[keep], du[keep]))
        n = math.ceil(float(s_mid[-1])) + 2 if s_mid.size else 2
        grid = np.interp(np.arange(n, dtype=float), s_mid, theta) if s_mid.size else np.zeros(n)
        self._grid: list[float] = grid.tolist()
        self._last = n - 1

    def heading(self, s_px: float) -> float:
        if s_px <= 0.0:
            return self._grid[0]
        i = int(s_px)
        if i >= self._last:
            return self._grid[self._last]
        f = s_px - i
        return self._grid[i] * (1.0 - f) + self._grid[i + 1] * f


def _usable_prior(previous: TailShape | None) -> bool:
    return previous is not None and previous.valid and previous.s_m.size >= 3


# the checks of the fast path (`TailTrackerCore._track_fast`)
_FAST_MAX_HORIZON = 3.0  # the prediction reaches at most this many of its last frame intervals
_FAST_OUTLIER_PX = 1.5  # a coarse point this far off the smooth correction is a distractor [px]
_FAST_MIN_DETECTED = 0.8  # fraction of the coarse points that must see the wire
_FAST_MAX_SHIFT = 0.75  # largest smooth correction, as a fraction of the march's free reach
_FAST_MAX_RESIDUAL = 0.5  # largest fit residual, as a fraction of max_residual_px
_FAST_MIN_FRACTION = 0.9  # smallest detected fraction of the refinement profiles


def _extrapolate(
    shapes: Sequence[TailShape], t_s: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The shape at ``t_s`` extrapolated from earlier shapes: x(s), y(s) in tail_base [m].

    The Lagrange polynomial in time through the shapes' samples at equal arc length (linear
    through two shapes, quadratic through three; oldest first). None unless the shapes are valid,
    on one arc-length grid, with increasing stamps before ``t_s``, and ``t_s`` lies at most
    `_FAST_MAX_HORIZON` last intervals beyond the last one.
    """
    times = [shape.t_s for shape in shapes]
    if len(times) < 2 or t_s <= times[-1]:
        return None
    if any(b <= a for a, b in itertools.pairwise(times)):
        return None
    if t_s - times[-1] > _FAST_MAX_HORIZON * (times[-1] - times[-2]):
        return None
    n = shapes[-1].s_m.size
    if any(not shape.valid or shape.s_m.size != n for shape in shapes):
        return None
    x = np.zeros(n)
    y = np.zeros(n)
    for j, shape in enumerate(shapes):
        w = 1.0
        for m, t_m in enumerate(times):
            if m != j:
                w *= (t_s - t_m) / (times[j] - t_m)
        x += w * np.asarray(shape.x_m)
        y += w * np.asarray(shape.y_m)
    return x, y


class _March(NamedTuple):
    """One march along the ridge (pixels)."""

    points: list[tuple[float, float]]  # (u, v) from the start circle on
    detected: list[bool]  # per point: measured (True) or bridged along the prediction
    s_detected: float  # arc length at the last detection [px]
    left_frame: bool  # the march reached the image border
    n_steps: int  # profiles sampled


class _BestMarch(NamedTuple):
    """The longest march over the start candidates."""

    march: _March
    sign: int  # +1 dark wire, -1 bright
    n_profiles: int  # profiles of every march tried
    noise: float  # pixel noise of the frame [grey levels] (`estimate_noise_sigma`)


class _Stations(NamedTuple):
    """Refinement stations along the coarse curve through the march points (pixels)."""

    arc: np.ndarray  # arc length of each station [px]
    centre: np.ndarray  # (N, 2) station position on the coarse curve
    normal: np.ndarray  # (N, 2) unit normal at each station
    s_end: float  # arc length of the coarse curve's end (the last march point) [px]


class _Profiles(NamedTuple):
    """Background-subtracted profiles across the stations."""

    offset: np.ndarray  # centre offset along the normal [px]
    amplitude: np.ndarray  # ridge amplitude relative to the background level
    background: np.ndarray  # background level
    inside: np.ndarray  # the whole profile lies inside the image


class _Tip(NamedTuple):
    """Where the tail ends and which stations belong to it."""

    arc: float  # tip arc length [px]
    use: np.ndarray  # stations used in the fit
    detected_fraction: float
    reference: float  # median relative amplitude along the tail
    noise: float  # noise relative to the background level


class _Fit(NamedTuple):
    """The robust Chebyshev fit of the centreline."""

    coef: np.ndarray
    s_max: float  # arc-length parameter range [px]
    residual_px: float  # robust RMS of the lateral residuals


class _Probe:
    """The ridge response across one march step, in buffers reused from step to step.

    The (3, K) patch is sampled at ``(q + k n) + t e`` [px] (float32 maps, rounded in that
    order; k across, t along the step of tangent e and normal n), its rows summed and the ridge
    kernel applied: (left, right, centre) per candidate offset; the response is the darker side
    minus the centre (dark wire, sign +1) or the centre minus the brighter side (bright wire,
    sign -1).
    """

    __slots__ = (
        "_along", "_cap", "_centre", "_dark", "_k", "_left", "_lrc", "_mx", "_my", "_params",
        "_patch", "_ridge", "_right", "_scalars", "_score", "_sums", "_t", "resp",
    )

    def __init__(self, k_grid: np.ndarray, t_grid: np.ndarray, ridge: np.ndarray, sign: int):
        self._k, self._t, self._ridge, self._dark = k_grid, t_grid, ridge, sign > 0
        # n_u, n_v, q_u, q_v, e_u, e_v of the step as 0-d float32 views: a ufunc with a 0-d
        # operand skips the broadcasting machinery, the cost of these small arrays
        self._params = np.zeros(6, dtype=np.float32)
        self._scalars = tuple(self._params[i : i + 1].reshape(()) for i in range(6))
        self._mx = np.empty_like(k_grid)  # (3, K) maps [px]
        self._my = np.empty_like(k_grid)
        self._along = np.empty_like(k_grid)
        self._patch = np.empty(k_grid.shape, dtype=np.uint8)
        self._sums = np.empty((1, k_grid.shape[1]), dtype=np.float32)  # the patch's row sum
        self._lrc = np.empty(ridge.shape[0], dtype=np.float32)
        self._left, self._right, self._centre = self._lrc.reshape(3, -1)  # views
        self.resp = np.empty(self._left.size, dtype=np.float32)
        self._cap = np.zeros((), dtype=np.float32)
        self._score = np.empty_like(self.resp)

    def strongest(
        self, gray: np.ndarray, step: tuple[float, ...], weight: np.ndarray, cap: float
    ) -> int:
        """The candidate offset with the best score of the step (n_u, n_v, q_u, q_v, e_u, e_v).

        The score is the ridge response, counted up to ``cap``, times ``weight``; the responses
        are left in ``resp`` (valid until the next call).
        """
        self._params[:] = step
        n_u, n_v, q_u, q_v, e_u, e_v = self._scalars
        k, t, mx, my, along = self._k, self._t, self._mx, self._my, self._along
        np.multiply(k, n_u, out=mx)
        np.add(mx, q_u, out=mx)
        np.multiply(t, e_u, out=along)
        np.add(mx, along, out=mx)
        np.multiply(k, n_v, out=my)
        np.add(my, q_v, out=my)
        np.multiply(t, e_v, out=along)
        np.add(my, along, out=my)
        cv2.remap(gray, mx, my, cv2.INTER_LINEAR, self._patch, cv2.BORDER_REPLICATE)
        cv2.reduce(self._patch, 0, cv2.REDUCE_SUM, self._sums, cv2.CV_32F)
        np.matmul(self._ridge, self._sums[0], out=self._lrc)
        resp = self.resp
        if self._dark:
            np.minimum(self._left, self._right, out=resp)
            np.subtract(resp, self._centre, out=resp)
        else:
            np.maximum(self._left, self._right, out=resp)
            np.subtract(self._centre, resp, out=resp)
        self._cap[()] = cap  # rounded to float32, as numpy rounds a Python float operand
        np.minimum(resp, self._cap, out=self._score)
        np.multiply(self._score, weight, out=self._score)
        return int(self._score.argmax())


class _Rejected(Exception):
    """A pipeline step gives up on the frame; ``track`` turns it into an invalid result."""

    def __init__(self, reason: str, polarity: str = "", measured_m: float = 0.0, n: int = 0):
        super().__init__(reason)
        self.reason, self.polarity, self.measured_m, self.n = reason, polarity, measured_m, n


class TailTrackerCore:
    """The per-frame tracking pipeline for one calibration and configuration.

    It keeps no memory between frames (only constant tables); `TailTracker` adds the memory.
    """

    def __init__(self, cal: TailCalibration, config: TrackerConfig | None = None) -> None:
        self.cal = cal
        self.config = config if config is not None else TrackerConfig()
        cfg = self.config
        half = math.ceil(cfg.search_half_width_px) + _SURROUND + 1
        k = np.arange(-half, half + 1, dtype=np.float32)
        t = np.array([-0.35, 0.0, 0.35], dtype=np.float32) * cfg.step_px
        k_grid = np.tile(k, (t.size, 1))  # (3, K) offset across the step of each sample [px]
        t_grid = np.repeat(t[:, None], k.size, axis=1)  # (3, K) offset along the step [px]
        self._march_k, self._march_t = k_grid, t_grid
        kk = np.arange(-half, half + 1, dtype=float)[_SURROUND + 1 : -(_SURROUND + 1)]
        self._march_offsets = kk
        n_out = kk.size
        mats = np.zeros((3, n_out, k.size), dtype=np.float32)
        for i in range(n_out):
            c = i + _SURROUND + 1  # centre sample of output i
            mats[0, i, [c - _SURROUND - 1, c - _SURROUND]] = 0.5
            mats[1, i, [c + _SURROUND, c + _SURROUND + 1]] = 0.5
            mats[2, i, [c - 1, c, c + 1]] = (0.25, 0.5, 0.25)
        # one product gives (left, right, centre) for every candidate; rows of the patch summed
        self._march_ridge = (mats / float(t.size)).reshape(3 * n_out, k.size)
        self._weights: dict[tuple[float, float], np.ndarray] = {}
        self._dense_bases: dict[tuple[int, int], np.ndarray] = {}
        # the start scan's two rings around the base, two samples per pixel of arc
        r = cfg.start_radius_px
        self._scan_dphi = 0.5 / r
        n_half = int(math.radians(cfg.max_base_angle_deg) / self._scan_dphi) + 2 * _SURROUND + 2
        phi = math.radians(cal.rest_direction_deg) + self._scan_dphi * np.arange(
            -n_half, n_half + 1
        )
        radii = np.array([[r], [r + 0.3 * cfg.step_px]])
        self._scan_u = cal.base_pixel[0] + radii * np.cos(phi)  # (2, M) [px]
        self._scan_v = cal.base_pixel[1] - radii * np.sin(phi)
        self._scan_phi = phi[2 * _SURROUND + 1 : -(2 * _SURROUND + 1)]  # ridge centres [rad]
        self._s_out = np.linspace(0.0, cal.tail_length_px, cfg.n_samples)  # output arc [px]
        self._s_out.flags.writeable = False
        self._max_turn_tan = math.tan(math.radians(cfg.max_turn_deg))
        hw = cfg.profile_half_width_px
        self._ref_k = np.arange(-hw, hw + 1, dtype=float)
        # the fast path's steps (`_fast_march`): about step_px apart from the start circle to
        # just short of the tip (the last patch ends there); the steps, then 1 px beyond and
        # before each (the tangent), as linear interpolation of the output samples; the cubic
        # in arc length at the steps (the smooth correction)
        s_last = cal.tail_length_px - 0.35 * cfg.step_px
        n_fast = max(0, math.ceil((s_last - r) / cfg.step_px) + 1)
        self._fast_on = n_fast >= 6 and cal.tail_length_px / (cfg.n_samples - 1) <= cfg.step_px
        fast_s = np.linspace(r, s_last, n_fast)
        self._fast_s_end = s_last
        s_all = np.concatenate([fast_s, fast_s + 1.0, fast_s - 1.0])
        self._fast_interp = np.stack(
            [np.interp(s_all, self._s_out, row) for row in np.eye(cfg.n_samples)], axis=1
        )  # (3 n_fast, n_samples)
        self._fast_basis = _chebvander(np.linspace(-1.0, 1.0, n_fast), 3)
        # a step's patch [px] from (q, n, e) of the u or v coordinate: (q, n, e) @ this
        self._fast_grid = np.stack(
            [np.ones(3 * k.size), np.tile(k, t.size), np.repeat(t, k.size)]
        ).astype(np.float32)

    # -- ridge responses -------------------------------------------------------------------

    @staticmethod
    def _ridge(profile: np.ndarray, spacing: int, sign: int) -> np.ndarray:
        """Surround minus centre (positive on a dark ridge) at every interior sample.

        The surround is the darker side (the lower of the two side means), so a step edge, whose
        one side equals the centre, gives no response while a ridge keeps its full contrast.

        Args:
            profile: Samples along a line, shape (..., K).
            spacing: Samples per pixel along that line (1 or 2).
            sign: +1 for a dark ridge, -1 for a bright one.
        """
        s = _SURROUND * spacing
        c = 0.25 * profile[..., s : -s - 2] + 0.5 * profile[..., s + 1 : -s - 1]
        c = c + 0.25 * profile[..., s + 2 : -s]
        left = 0.5 * (profile[..., : -2 * s - 2] + profile[..., spacing : -2 * s - 2 + spacing])
        right = 0.5 * (profile[..., 2 * s + 2 :] + profile[..., 2 * s + 2 - spacing : -spacing])
        if sign > 0:
            return np.minimum(left, right) - c
        return c - np.maximum(left, right)

    def _start_scan(
        self,
        gray: np.ndarray,
        prior_heading: float | None,
        polarity: str,
    ) -> list[tuple[float, float, int]]:
        """Where the tail may cross the start circle, best first.

        Returns:
            Up to ``start_candidates`` (heading [rad, screen], response, sign) triples: the
            strongest ridge crossings of the arc (sign +1 dark, -1 bright), weighted towards the
            previous shape's base heading when there is one.
        """
        cfg = self.config
        dphi = self._scan_dphi
        rings = _bilinear(gray, self._scan_u, self._scan_v)
        phi_c = self._scan_phi
        weight = np.ones_like(phi_c)
        if prior_heading is not None:
            dev = np.angle(np.exp(1j * (phi_c - prior_heading)))
            weight = np.exp(-0.5 * (dev / math.radians(25.0)) ** 2) * 0.7 + 0.3
        signs = {"auto": (1, -1), "dark": (1,), "bright": (-1,)}[polarity]
        found: list[tuple[float, float, float, int]] = []
        for sign in signs:
            ridge = self._ridge(rings, 2, sign)
            rr = 0.5 * (ridge[0] + ridge[1])
            score = rr * weight
            peak = (score[1:-1] >= score[:-2]) & (score[1:-1] > score[2:]) & (rr[1:-1] > 0.0)
            i = np.flatnonzero(peak) + 1
            r_m, r_0, r_p = rr[i - 1], rr[i], rr[i + 1]
            den = r_m - 2.0 * r_0 + r_p
            frac = np.zeros(i.size)
            bent = den < 0.0
            frac[bent] = np.clip(0.5 * (r_m[bent] - r_p[bent]) / den[bent], -0.5, 0.5)
            heading = phi_c[i] + frac * dphi
            found += zip(
                score[i].tolist(), heading.tolist(), r_0.tolist(), [sign] * i.size, strict=True
            )
        found.sort(reverse=True)
        best = [(h, resp, sign) for _, h, resp, sign in found[: cfg.start_candidates]]
        return best

    # -- the march -------------------------------------------------------------------------

    def _march(
        self,
        gray: np.ndarray,
        start: tuple[float, float],
        heading: float,
        response0: float,
        sign: int,
        noise: float,
        prior: _Prior | None,
        over_budget: Callable[[], bool],
    ) -> _March:
        """March along the ridge from one start candidate."""
        cfg = self.config
        h_img, w_img = gray.shape
        u_max, v_max = w_img - 1.0, h_img - 1.0
        lpx = self.cal.tail_length_px
        tol = max(cfg.length_tolerance * lpx, cfg.min_length_tolerance_px)
        h = cfg.step_px
        s_limit = lpx + tol + h
        s_near_tip = lpx - 1.5 * h
        gap_scale = max(h, 1.0)
        sigma0, reach0 = cfg.continuity_sigma_px, cfg.search_half_width_px
        reach_free = min(reach0, h * self._max_turn_tan)
        min_relative, max_gap = cfg.min_relative_response, cfg.max_gap_px
        u, v = start
        s = cfg.start_radius_px
        points = [(u, v)]
        detected = [True]
        s_detected = s
        prev_heading = heading
        base_offset = heading - prior.heading(s) if prior is not None else 0.0
        running = max(response0, 1e-6)
        floor = cfg.noise_factor * 0.46 * noise
        gap = 0.0
        left_frame = False
        offsets = self._march_offsets.tolist()
        last = len(offsets) - 1
        probe = _Probe(self._march_k, self._march_t, self._march_ridge, sign)
        resp = probe.resp
        n_steps = 0
        max_steps = int((s_limit + max_gap) / (0.5 * h)) + 4
        while s < s_limit and n_steps < max_steps:
            n_steps += 1
            if over_budget():
                break
            ahead = 0.0
            if prior is not None:
                ahead = prior.heading(s + 0.5 * h)
                turn = ahead - prior.heading(s - 0.5 * h)
            else:
                turn = 0.5 * _wrap(heading - prev_heading)
            turn = max(-0.6, min(0.6, turn))
            theta = heading + turn
            if prior is not None:
                # temporal continuity: the previous shape, turned with the base, pulls the
                # prediction (fully while bridging a gap, where there is no measurement)
                pull = 1.0 if gap > 0.0 else cfg.prior_weight
                theta = theta + pull * _wrap(ahead + base_offset - theta)
            ct, st = math.cos(theta), -math.sin(theta)  # tangent in pixels
            nx, ny = -st, ct  # a normal in pixels
            qu, qv = u + h * ct, v + h * st
            if not (0.0 <= qu <= u_max and 0.0 <= qv <= v_max):
                left_frame = True
                break
            sigma = sigma0 * (1.0 + gap / gap_scale)
            reach = reach_free if gap == 0.0 else reach0
            near_tip = s > s_near_tip
            if near_tip:
                # the free end carries no bending moment, so the tail is nearly straight there:
                # anything far off the extrapolation near the tip is a distractor
                sigma = min(sigma, 2.0)
                reach = min(reach, cfg.tip_reach_px)
            # strength counts only up to 1.5x the wire's running response: a much stronger
            # ridge off the prediction (a bubble rim, the body's edge) cannot outbid the wire
            weight = self._continuity_weight(sigma, reach)
            i = probe.strongest(gray, (nx, ny, qu, qv, ct, st), weight, 1.5 * running)
            threshold = max(min_relative * running, floor)
            r_i = resp[i]
            if r_i >= threshold:
                frac = 0.0
                if 0 < i < last:
                    r_m, r_p = resp[i - 1], resp[i + 1]
                    den = r_m - 2.0 * r_i + r_p
                    if den < 0.0:
                        frac = min(0.5, max(-0.5, 0.5 * (r_m - r_p) / den))
                k = offsets[i] + frac
                nu, nv = qu + k * nx, qv + k * ny
                # a much stronger ridge (a bubble rim, the body) must not raise the bar for the wire
                running = 0.8 * running + 0.2 * min(float(r_i), 1.5 * running)
                du, dv = nu - u, nv - v
                step = math.hypot(du, dv)
                # the heading follows the measurement only partly: one point on a distractor
                # (a bubble rim crossing the wire) must not turn the march away from the wire
                measured = _screen_angle(du, dv)
                follow = 0.2 if near_tip else 0.6
                prev_heading, heading = heading, theta + follow * _wrap(measured - theta)
                u, v = nu, nv
                s += step
                s_detected = s
                gap = 0.0
                points.append((u, v))
                detected.append(True)
            else:
                gap += h
                if gap > max_gap:
                    break
                prev_heading, heading = heading, theta
                u, v = qu, qv
                s += h
                points.append((u, v))
                detected.append(False)
        # drop the bridged points after the last detection: they are not part of the tail
        while len(detected) > 1 and not detected[-1]:
            points.pop()
            detected.pop()
        return _March(points, detected, s_detected, left_frame, n_steps)

    def _continuity_weight(self, sigma: float, reach: float) -> np.ndarray:
        """Preference for march candidates near the prediction, cached per (sigma, reach).

        A Gaussian of width ``sigma`` px in the candidate's offset, zero beyond ``reach`` px.
        """
        key = (sigma, reach)
        weight = self._weights.get(key)
        if weight is None:
            offsets = self._march_offsets
            weight = np.exp(-0.5 * (offsets / sigma) ** 2).astype(np.float32)
            weight[np.abs(offsets) > reach] = 0.0
            self._weights[key] = weight
        return weight

    def _fast_march(
        self, gray: np.ndarray, u_px: np.ndarray, v_px: np.ndarray, sign: int, noise: float
    ) -> tuple[_March | None, int]:
        """The march's points measured across a predicted shape, all steps in one batch.

        Steps of about ``step_px`` from the start circle to just short of the predicted tip;
        at each the march's ridge response across the predicted curve (the same patch, kernel,
        continuity weight and cap, against the median response of the steps instead of a running
        one), all patches in one remap. The offsets from the prediction must follow a smooth
        correction (a cubic in arc length, robustly fitted): a point off it by more than
        `_FAST_OUTLIER_PX` is taken as a distractor, like a step without a ridge, and bridged
        along the cubic.

        Args:
            gray: The frame.
            u_px: Predicted pixel columns [px] at the output arc lengths (``n_samples`` from the
                base to the tip).
            v_px: Predicted pixel rows [px] at the same arc lengths.
            sign: +1 dark wire, -1 bright.
            noise: Pixel noise of the frame [grey levels].

        Returns:
            The points (those taken as distractors or without a ridge on the cubic, not
            detected), or None when the measurement fails its checks (fewer than
            `_FAST_MIN_DETECTED` of the points see the wire, the first or one of the last two
            does not, a gap longer than ``max_gap_px``, a correction beyond `_FAST_MAX_SHIFT` of
            the search reach, a step off the image); and the profiles sampled.
        """
        cfg = self.config
        basis = self._fast_basis
        n = basis.shape[0]
        uv = self._fast_interp @ np.column_stack([u_px, v_px])  # (3 n, 2) [px]
        qu, qv = uv[:n, 0], uv[:n, 1]
        h_img, w_img = gray.shape
        if qu.min() < 0.0 or qu.max() > w_img - 1.0 or qv.min() < 0.0 or qv.max() > h_img - 1.0:
            return None, 0
        e = uv[n : 2 * n] - uv[2 * n :]
        en = np.hypot(e[:, 0], e[:, 1])
        if en.min() < 1e-6:
            return None, 0
        eu = e[:, 0] / en
        ev = e[:, 1] / en
        # (q, n, e) per step, u rows then v rows; the march's normal is (-t_v, t_u)
        qne = np.empty((2 * n, 3), dtype=np.float32)
        qne[:n, 0], qne[:n, 1], qne[:n, 2] = qu, -ev, eu
        qne[n:, 0], qne[n:, 1], qne[n:, 2] = qv, eu, ev
        maps = qne @ self._fast_grid  # (2 n, 3 K): each step's (3, K) patch, u then v
        k_size = self._march_k.shape[1]
        patch = cv2.remap(
            gray, maps[:n].reshape(-1, k_size), maps[n:].reshape(-1, k_size), cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        lrc = patch.reshape(n, 3, k_size).sum(axis=1, dtype=np.float32) @ self._march_ridge.T
        n_out = self._march_offsets.size
        left, right, centre = lrc[:, :n_out], lrc[:, n_out : 2 * n_out], lrc[:, 2 * n_out :]
        if sign > 0:
            resp = np.minimum(left, right) - centre
        else:
            resp = centre - np.maximum(left, right)
        reach = min(cfg.search_half_width_px, cfg.step_px * self._max_turn_tan)
        weight = self._continuity_weight(cfg.continuity_sigma_px, reach)
        rows = np.arange(n)
        ref = _median(resp[rows, (resp * weight).argmax(axis=1)])
        floor = cfg.noise_factor * 0.46 * noise
        if not ref >= max(floor, cfg.noise_factor * 0.5 * noise, 1e-6):
            return None, n
        # as in the march: a much stronger ridge off the prediction cannot outbid the wire
        i = (np.minimum(resp, np.float32(1.5 * ref)) * weight).argmax(axis=1)
        last = n_out - 1
        r_i = resp[rows, i]
        r_m = resp[rows, np.maximum(i - 1, 0)]
        r_p = resp[rows, np.minimum(i + 1, last)]
        den = (r_m - 2.0 * r_i + r_p).astype(float)
        frac = np.zeros(n)
        np.divide(0.5 * (r_m - r_p), den, out=frac, where=(i > 0) & (i < last) & (den < 0.0))
        offset = self._march_offsets[i] + np.clip(frac, -0.5, 0.5)
        seen = r_i >= max(cfg.min_relative_response * ref, floor)
        use = seen
        smooth = offset
        for limit in (None, _FAST_OUTLIER_PX):
            if np.count_nonzero(use) < 6:
                return None, n
            coef = self._cheb_solve(basis, offset[:, None], use.astype(float))
            smooth = (basis @ coef)[:, 0]
            dev = np.abs(offset - smooth)
            if limit is None:  # the first fit, pulled by any distractor: a looser bound
                limit = max(_FAST_OUTLIER_PX, 3.0 * 1.4826 * _median(dev[use]))
            use = seen & (dev <= limit)
        if np.count_nonzero(use) < _FAST_MIN_DETECTED * n or not (use[0] and use[-2] and use[-1]):
            return None, n
        gaps = np.diff(np.concatenate([[0], (~use).astype(np.int8), [0]]))
        gap_steps = np.flatnonzero(gaps < 0) - np.flatnonzero(gaps > 0)
        if np.any(gap_steps > cfg.max_gap_px / cfg.step_px):
            return None, n
        if float(np.abs(smooth).max()) > _FAST_MAX_SHIFT * reach:
            return None, n
        offset = np.where(use, offset, smooth)
        points = list(zip((qu - offset * ev).tolist(), (qv + offset * eu).tolist(), strict=True))
        return _March(points, use.tolist(), self._fast_s_end, False, n), n

    # -- geometry helpers ------------------------------------------------------------------

    def _fit_degree(self, length_px: float, n_points: int) -> int:
        cfg = self.config
        deg = round(length_px / cfg.fit_points_per_degree) + 3
        return int(max(2, min(cfg.max_fit_degree, deg, n_points - 2)))

    @staticmethod
    def _cheb_basis(s: np.ndarray, s_max: float, degree: int) -> np.ndarray:
        """Chebyshev polynomials of s [px] mapped from [0, s_max] to [-1, 1], (s.size, degree+1)."""
        return _chebvander(2.0 * s / s_max - 1.0, degree)

    @staticmethod
    def _cheb_solve(basis: np.ndarray, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Weighted least-squares Chebyshev coefficients of u(s), v(s), shape (degree+1, 2).

        Args:
            basis: `_cheb_basis` at the points' s.
            uv: (N, 2) points (u, v) [px].
            w: (N,) weights.

        Normal equations: the Chebyshev basis on [-1, 1] is well conditioned at these degrees.
        """
        a = basis * w[:, None]
        b = uv * w[:, None]
        try:
            return np.linalg.solve(a.T @ a, a.T @ b)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(a, b, rcond=None)[0]

    @classmethod
    def _cheb_eval(cls, coef: np.ndarray, s: np.ndarray, s_max: float) -> np.ndarray:
        return cls._cheb_basis(s, s_max, coef.shape[0] - 1) @ coef

    def _dense_basis(self, n: int, degree: int) -> np.ndarray:
        """`_cheb_basis` at n equally spaced s from 0 to s_max (any s_max), cached per (n, degree).

        The same as ``_cheb_basis(np.linspace(0, s_max, n), s_max, degree)`` to rounding.
        """
        key = (n, degree)
        basis = self._dense_bases.get(key)
        if basis is None:
            if len(self._dense_bases) >= 64:  # a bound on the memory (n * (degree + 1) floats each)
                self._dense_bases.clear()
            basis = _chebvander(np.linspace(-1.0, 1.0, n), degree)
            basis.flags.writeable = False
            self._dense_bases[key] = basis
        return basis

    # -- the pipeline ----------------------------------------------------------------------

    def track(
        self,
        frame: np.ndarray,
        t_s: float = 0.0,
        previous: TailShape | None = None,
        polarity_hint: str | None = None,
        clock: Callable[[], float] | None = None,
        budget_s: float | None = None,
        earlier: Sequence[TailShape] = (),
    ) -> TrackResult:
        """Track the tail in one frame.

        Args:
            frame: mono8 (HxW) or bgr8 (HxWx3) uint8 image.
            t_s: Stamp of the frame [s], copied into the shape.
            previous: The previous frame's shape (tail_base, meters): its curvature guides the
                march and its base direction the start scan. Ignored when invalid.
            polarity_hint: "dark" or "bright" to skip the polarity decision (e.g. the polarity
                of the last valid frame); None to follow ``config.polarity``.
            clock: Monotonic clock [s] used only with ``budget_s``.
            budget_s: Time budget [s]; when exceeded the frame is abandoned as invalid
                (reason "time budget exceeded").
            earlier: Valid shapes of the frames just before ``previous``, oldest first (the
                last two are used). With ``previous`` and ``polarity_hint`` they predict this
                frame's shape (`_extrapolate`), and the fast path (``config.fast_path``)
                measures the frame along it; the full pipeline runs only when that fails its
                checks.

        Returns:
            The shape (source "camera") and tracking diagnostics.
        """
        gray = as_gray(frame)
        over_budget = _make_budget(clock, budget_s)
        noise = estimate_noise_sigma(gray)
        n_fast = 0
        if (
            self.config.fast_path
            and earlier
            and polarity_hint in ("dark", "bright")
            and previous is not None
            and _usable_prior(previous)
        ):
            assert polarity_hint is not None
            fast, n_fast = self._track_fast(gray, t_s, [*earlier[-2:], previous], polarity_hint,
                                            noise)
            if fast is not None:
                return fast
        try:
            best = self._best_march(gray, previous, polarity_hint, over_budget, noise)
            polarity = "dark" if best.sign > 0 else "bright"
            if over_budget():
                raise _Rejected(REASON_BUDGET, polarity, n=best.n_profiles)
            if len(best.march.points) < 3:
                raise _Rejected(REASON_NO_TAIL, polarity, n=best.n_profiles)
            stations = self._stations(best.march, polarity, best.n_profiles)
            n_profiles = best.n_profiles + stations.arc.size
            profiles = self._profiles(gray, stations, best.sign)
            tip = self._tip(stations, profiles, best.noise, polarity, n_profiles)
            fit = self._fit(stations, profiles, tip)
        except _Rejected as rejected:
            shape = TailShape.invalid(t_s, rejected.reason, "camera", self.cal.tail_length_m)
            return TrackResult(
                shape, rejected.polarity, rejected.measured_m, n_profiles=rejected.n + n_fast
            )
        shape = self._shape(t_s, fit, tip)
        return TrackResult(
            shape,
            polarity,
            tip.arc * self.cal.meters_per_pixel,
            tip.detected_fraction,
            fit.residual_px,
            n_profiles + n_fast,
            best.march.left_frame,
        )

    def _track_fast(
        self,
        gray: np.ndarray,
        t_s: float,
        shapes: Sequence[TailShape],
        polarity: str,
        noise: float,
    ) -> tuple[TrackResult | None, int]:
        """The fast path: the frame measured along the shape extrapolated from the last ones.

        The march's points are measured across the prediction in one batch (`_fast_march`),
        then refined, cut at the tip and fitted as after a march. The result stands only when
        the shape is valid, its fit residual at most `_FAST_MAX_RESIDUAL` of
        ``max_residual_px`` and at least `_FAST_MIN_FRACTION` of its profiles saw the wire.

        Args:
            gray: The frame.
            t_s: Stamp of the frame [s].
            shapes: Valid shapes of the last frames, oldest first.
            polarity: "dark" or "bright", the polarity of the last frames.
            noise: Pixel noise of the frame [grey levels].

        Returns:
            The result (``fast_path`` True), or None when a check failed, and the profiles
            sampled.
        """
        cfg = self.config
        s_m = shapes[-1].s_m
        on_grid = s_m.size == cfg.n_samples and abs(s_m[-1] - self.cal.tail_length_m) <= 1e-9
        if not (self._fast_on and on_grid):
            return None, 0  # too short a tail, too few samples, or another calibration's grid
        predicted = _extrapolate(shapes, t_s)
        if predicted is None:
            return None, 0
        u_px, v_px = tail_base_to_pixels(self.cal, *predicted)
        sign = 1 if polarity == "dark" else -1
        march, n_profiles = self._fast_march(gray, u_px, v_px, sign, noise)
        if march is None:
            return None, n_profiles
        try:
            stations = self._stations(march, polarity, n_profiles)
            n_profiles += stations.arc.size
            profiles = self._profiles(gray, stations, sign)
            tip = self._tip(stations, profiles, noise, polarity, n_profiles)
            fit = self._fit(stations, profiles, tip)
        except _Rejected:
            return None, n_profiles
        if (
            fit.residual_px > _FAST_MAX_RESIDUAL * cfg.max_residual_px
            or tip.detected_fraction < _FAST_MIN_FRACTION
        ):
            return None, n_profiles
        shape = self._shape(t_s, fit, tip)
        if not shape.valid:
            return None, n_profiles
        result = TrackResult(
            shape,
            polarity,
            tip.arc * self.cal.meters_per_pixel,
            tip.detected_fraction,
            fit.residual_px,
            n_profiles,
            fast_path=True,
        )
        return result, n_profiles

    def _best_march(
        self,
        gray: np.ndarray,
        previous: TailShape | None,
        polarity_hint: str | None,
        over_budget: Callable[[], bool],
        noise: float,
    ) -> _BestMarch:
        """Start scan, then marches from the best candidates; the longest march wins.

        A march lost short of the tip is retried from the next candidate (a bubble rim near the
        base can outshine the wire there).
        """
        cfg = self.config
        cal = self.cal
        polarity = polarity_hint if polarity_hint in ("dark", "bright") else cfg.polarity
        prior = _Prior(cal, previous) if previous is not None and _usable_prior(previous) else None
        prior_heading = prior.heading(cfg.start_radius_px) if prior is not None else None
        starts = self._start_scan(gray, prior_heading, polarity)
        if not starts:
            raise _Rejected(REASON_NO_TAIL)
        u0, v0 = cal.base_pixel
        r = cfg.start_radius_px
        lpx = cal.tail_length_px
        tol = max(cfg.length_tolerance * lpx, cfg.min_length_tolerance_px)
        best: _March | None = None
        sign = starts[0][2]
        n_march = 0
        for phi0, resp0, cand_sign in starts:
            if resp0 < cfg.noise_factor * 0.5 * noise:
                continue
            start_uv = (u0 + r * math.cos(phi0), v0 - r * math.sin(phi0))
            attempt = self._march(
                gray, start_uv, phi0, resp0, cand_sign, noise, prior, over_budget
            )
            n_march += attempt.n_steps
            if best is None or attempt.s_detected > best.s_detected:
                best, sign = attempt, cand_sign
            if attempt.s_detected >= lpx - tol or attempt.left_frame or over_budget():
                break
        if best is None:
            raise _Rejected(REASON_NO_TAIL, "dark" if sign > 0 else "bright")
        return _BestMarch(best, sign, n_march, noise)

    def _stations(self, march: _March, polarity: str, n_profiles: int) -> _Stations:
        """Stations every ``station_spacing_px`` along a smooth curve through the march.

        They start beyond the start circle and continue straight for a step past the last
        march point (where the tip can be).
        """
        cfg = self.config
        u0, v0 = self.cal.base_pixel
        r = cfg.start_radius_px
        pts = np.array([(u0, v0), *march.points])
        chord = _polyline_arc(pts)
        s_end = float(chord[-1])
        w = np.ones(pts.shape[0])
        w[0] = 30.0
        w[1:][~np.asarray(march.detected)] = 0.3
        deg = min(self._fit_degree(s_end, pts.shape[0]), 8)
        dense_s = np.linspace(0.0, s_end, max(64, int(s_end / 2.0)))
        # the basis at the march points and along the dense curve, in one
        basis = self._cheb_basis(np.concatenate([chord, dense_s]), s_end, deg)
        coef = self._cheb_solve(basis[: chord.size], pts, w)
        dense = basis[chord.size :] @ coef
        dense_len = _polyline_arc(dense)
        curve_len = float(dense_len[-1])
        arc_st = np.arange(0.6 * r, curve_len + cfg.step_px + 4.0, cfg.station_spacing_px)
        if arc_st.size < 4 or curve_len <= 0.6 * r:
            raise _Rejected(REASON_NO_TAIL, polarity, n=n_profiles)
        on_curve = arc_st <= curve_len
        par = np.interp(arc_st[on_curve], dense_len, dense_s)
        c_in = self._cheb_eval(coef, par, s_end)
        tan_end = dense[-1] - dense[-2]
        tan_end = tan_end / max(float(np.hypot(tan_end[0], tan_end[1])), 1e-9)
        ext = arc_st[~on_curve] - curve_len
        c_st = np.concatenate([c_in, dense[-1][None, :] + ext[:, None] * tan_end[None, :]])
        tan = np.empty_like(c_st)  # np.gradient along the stations
        tan[1:-1] = (c_st[2:] - c_st[:-2]) / 2.0
        tan[0] = c_st[1] - c_st[0]
        tan[-1] = c_st[-1] - c_st[-2]
        tnorm = np.hypot(tan[:, 0], tan[:, 1])
        tan /= np.where(tnorm > 1e-9, tnorm, 1.0)[:, None]
        nrm = tan[:, ::-1] * _TURN_LEFT
        return _Stations(arc_st, c_st, nrm, s_end)

    def _profiles(self, gray: np.ndarray, stations: _Stations, sign: int) -> _Profiles:
        """Centre and amplitude of the ridge across every station.

        Each profile is background-subtracted (a line through the least wire-like of the three
        outer samples on each side, so a faint shadow or reflection beside the wire does not
        lift the baseline); the centre is a 3-point parabola refined by two Gaussian-windowed
        centroids.
        """
        cfg = self.config
        c_st, nrm = stations.centre, stations.normal
        k_row = self._ref_k
        k = k_row[:, None]  # (K, 1): the samples of a profile down, the stations across
        uu = c_st[:, 0] + k * nrm[:, 0]
        vv = c_st[:, 1] + k * nrm[:, 1]
        h_img, w_img = gray.shape
        inside = (uu[0] >= 0) & (uu[0] <= w_img - 1) & (vv[0] >= 0)
        inside &= (vv[0] <= h_img - 1) & (uu[-1] >= 0) & (uu[-1] <= w_img - 1)
        inside &= (vv[-1] >= 0) & (vv[-1] <= h_img - 1)
        prof = _bilinear(gray, uu, vv)
        prof *= float(-sign)  # larger = more wire-like
        bl = np.minimum.reduce(prof[:3], axis=0)
        br = np.minimum.reduce(prof[-3:], axis=0)
        kl = float(k_row[1])
        slope = (br - bl) / (2.0 * -kl)
        level = 0.5 * (bl + br)
        d = prof - (level + slope * k)
        bg_level = np.abs(level) + 1.0
        mid = k_row.size // 2
        j = d[mid - 3 : mid + 4].argmax(axis=0) + (mid - 3)  # in [1, K - 2]: half-width >= 4
        cols = np.arange(d.shape[1])
        dm, d0, dp = d[j - 1, cols], d[j, cols], d[j + 1, cols]
        den = dm - 2.0 * d0 + dp
        ok_den = den < -1e-9
        frac = np.zeros_like(d0)
        np.divide(0.5 * (dm - dp), den, out=frac, where=ok_den)
        c = k_row[j] + np.clip(frac, -0.5, 0.5)
        wgt = np.empty_like(d)
        dw = np.empty_like(d)
        mass = np.zeros_like(c)
        for _ in range(2):
            np.subtract(k, c, out=wgt)
            wgt /= cfg.centroid_sigma_px
            np.square(wgt, out=wgt)
            wgt *= -0.5
            np.exp(wgt, out=wgt)
            np.multiply(d, wgt, out=dw)
            mass = np.add.reduce(dw, axis=0)
            good = mass > 1e-6
            dw *= k
            moment = np.add.reduce(dw, axis=0)
            c_new = np.zeros_like(c)
            np.divide(moment, mass, out=c_new, where=good)
            c = np.where(good, np.clip(c_new, k_row[1], k_row[-2]), c)
        amp = mass / np.add.reduce(wgt, axis=0)
        return _Profiles(c, amp / bg_level, bg_level, inside)

    def _tip(
        self,
        stations: _Stations,
        profiles: _Profiles,
        noise: float,
        polarity: str,
        n_profiles: int,
    ) -> _Tip:
        """The tip from the amplitude along the tail, and the stations that belong to it.

        The tip ends the last sustained run above ``tip_amplitude_fraction`` of the median
        amplitude: isolated noise blips, dust specks and compression artefacts beyond the tip
        are shorter than the minimum run, and the known length decides which run ends at the tip
        (a bubble just beyond it makes a later, separate run that must not lengthen the tail).
        """
        cfg = self.config
        lpx = self.cal.tail_length_px
        tol = max(cfg.length_tolerance * lpx, cfg.min_length_tolerance_px)
        arc_st, amp_rel, inside = stations.arc, profiles.amplitude, profiles.inside
        body = inside & (arc_st < min(stations.s_end, lpx))
        if np.count_nonzero(body) < 4:
            raise _Rejected(REASON_NO_TAIL, polarity, n=n_profiles)
        ref = _median(amp_rel[body])
        noise_rel = noise / _median(profiles.background[body])
        seen_level = max(0.35 * ref, cfg.noise_factor * 0.3 * noise_rel)
        if ref <= seen_level * 0.999 or ref <= 0.0:
            raise _Rejected(REASON_NO_TAIL, polarity, n=n_profiles)
        seen = inside & (amp_rel >= seen_level)
        tip_level = cfg.tip_amplitude_fraction * ref
        amp_s = amp_rel.copy()
        amp_s[1:-1] = (amp_rel[:-2] + amp_rel[1:-1] + amp_rel[2:]) / 3.0
        above = np.concatenate([[False], (amp_s >= tip_level) & inside, [False]])
        edges = np.flatnonzero(np.diff(above.astype(np.int8)))
        run_starts, ends = edges[0::2], edges[1::2]  # run i: stations run_starts[i]..ends[i]-1
        min_run = max(2, round(8.0 / cfg.station_spacing_px))
        long_runs = np.flatnonzero(ends - run_starts >= min_run)
        if long_runs.size == 0:
            raise _Rejected(REASON_NO_TAIL, polarity, n=n_profiles)
        run_ends = []
        for run in long_runs:
            last = int(ends[run] - 1)
            end_arc = float(arc_st[last])
            if last + 1 < arc_st.size:
                a0, a1 = float(amp_s[last]), float(amp_s[last + 1])
                if a0 > a1:
                    end_arc += cfg.station_spacing_px * min(1.0, (a0 - tip_level) / (a0 - a1))
            run_ends.append(end_arc)
        tip_arc = min(run_ends, key=lambda e: abs(e - lpx))
        use = seen & (arc_st <= min(tip_arc, lpx + tol))
        if np.count_nonzero(use) < 4:
            raise _Rejected(REASON_NO_TAIL, polarity, tip_arc * self.cal.meters_per_pixel,
                            n_profiles)
        n_tail = int(np.count_nonzero(arc_st <= min(tip_arc, lpx)))
        detected_fraction = float(np.count_nonzero(use & (arc_st <= lpx))) / max(n_tail, 1)
        return _Tip(tip_arc, use, detected_fraction, ref, noise_rel)

    def _fit(self, stations: _Stations, profiles: _Profiles, tip: _Tip) -> _Fit:
        """Robust Chebyshev fit through the base pixel and the centres (outliers dropped)."""
        cfg = self.config
        u0, v0 = self.cal.base_pixel
        use = tip.use
        nrm = stations.normal[use]
        s_fit = np.concatenate([[0.0], stations.arc[use]])
        uv_fit = np.empty((s_fit.size, 2))  # the base pixel, then the centres
        uv_fit[0] = (u0, v0)
        np.add(stations.centre[use], profiles.offset[use, None] * nrm, out=uv_fit[1:])
        wts = np.ones(s_fit.size)
        wts[0] = 50.0
        s_max = float(s_fit[-1])
        deg = self._fit_degree(s_max, s_fit.size)
        basis = self._cheb_basis(s_fit, s_max, deg)
        resid_rms = 0.0
        for _ in range(2):
            coef = self._cheb_solve(basis, uv_fit, wts)
            d = (uv_fit[1:] - basis[1:] @ coef) * nrm
            lat = np.abs(d[:, 0] + d[:, 1])  # lateral residual of each centre [px]
            resid_rms = 1.4826 * _median(lat)
            limit = max(4.0 * resid_rms, cfg.outlier_px)
            wts[1:] = np.where(lat <= limit, 1.0, 0.0)
            if np.count_nonzero(wts[1:]) < deg + 2:
                wts[1:] = 1.0
                break
        return _Fit(coef, s_max, resid_rms)

    def _resample(self, fit: _Fit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fitted curve at ``n_samples`` points of equal arc length up to the known length.

        Returns:
            s [px], u [px], v [px]; beyond the fitted curve's end the curve continues straight.
        """
        curve = self._dense_basis(max(200, int(fit.s_max)), fit.coef.shape[0] - 1) @ fit.coef
        arc = _polyline_arc(curve)
        arc_total = float(arc[-1])
        s_out = self._s_out
        u_out = np.interp(s_out, arc, curve[:, 0])
        v_out = np.interp(s_out, arc, curve[:, 1])
        beyond = s_out > arc_total
        if np.any(beyond):
            tu = curve[-1, 0] - curve[-2, 0]
            tv = curve[-1, 1] - curve[-2, 1]
            tn = math.hypot(tu, tv)
            if tn > 1e-12:
                extra = s_out[beyond] - arc_total
                u_out[beyond] = curve[-1, 0] + extra * tu / tn
                v_out[beyond] = curve[-1, 1] + extra * tv / tn
        return s_out, u_out, v_out

    def _judge(
        self, tip: _Tip, fit: _Fit, u_out: np.ndarray, v_out: np.ndarray
    ) -> tuple[str, float]:
        """Validity reason ("" when valid) and confidence in [0, 1] of a fitted shape.

        The free end is nearly straight (no bending moment); a hook in the last stretch means
        the centreline ran onto a distractor at the tip (a bubble rim, a speck).
        """
        cfg = self.config
        lpx = self.cal.tail_length_px
        tol = max(cfg.length_tolerance * lpx, cfg.min_length_tolerance_px)
        length_error = tip.arc - lpx
        k_end = max(2, round(cfg.tip_straight_fraction * (cfg.n_samples - 1)))
        hook = 0.0
        if k_end + 1 < cfg.n_samples:
            d_u = u_out[-k_end:] - u_out[-k_end - 1 : -1]
            d_v = v_out[-k_end:] - v_out[-k_end - 1 : -1]
            ang = np.unwrap(np.arctan2(d_v, d_u))
            hook = float(ang.max() - ang.min())
        reason = ""
        if tip.arc < 0.1 * lpx:
            reason = REASON_NO_TAIL
        elif length_error < -tol or hook > math.radians(cfg.max_tip_turn_deg):
            reason = REASON_TIP_OCCLUDED
        elif length_error > tol:
            reason = REASON_LENGTH_MISMATCH
        elif fit.residual_px > cfg.max_residual_px:
            reason = REASON_POOR_FIT
        snr = tip.reference / max(tip.noise, 1e-6)
        confidence = tip.detected_fraction * math.exp(-0.5 * (length_error / max(tol, 1e-9)) ** 2)
        confidence *= min(1.0, snr / 10.0) / (1.0 + max(0.0, fit.residual_px - 0.3))
        return reason, float(min(1.0, max(0.0, confidence)))

    def _shape(self, t_s: float, fit: _Fit, tip: _Tip) -> TailShape:
        """The tail shape in tail_base [m] from the fit, judged valid or not."""
        s_out, u_out, v_out = self._resample(fit)
        x_out, y_out = pixels_to_tail_base(self.cal, u_out, v_out)
        reason, confidence = self._judge(tip, fit, u_out, v_out)
        valid = reason == ""
        return TailShape(
            t_s=t_s,
            s_m=s_out * self.cal.meters_per_pixel,
            x_m=x_out,
            y_m=y_out,
            valid=valid,
            confidence=confidence if valid else 0.0,
            reason=reason,
            source="camera",
            length_m=self.cal.tail_length_m,
        )


def _make_budget(
    clock: Callable[[], float] | None, budget_s: float | None
) -> Callable[[], bool]:
    """A predicate that turns True once ``budget_s`` has passed on ``clock`` (never without)."""
    if clock is None or budget_s is None:
        return lambda: False
    t_end = clock() + budget_s
    return lambda: clock() > t_end


def track_frame(
    frame: np.ndarray,
    cal: TailCalibration,
    t_s: float = 0.0,
    previous: TailShape | None = None,
    config: TrackerConfig | None = None,
) -> TailShape:
    """Track the tail in one frame (see the module docstring for the method).

    Args:
        frame: mono8 (HxW) or bgr8 (HxWx3) uint8 image.
        cal: The tail calibration.
        t_s: Stamp of the frame [s].
        previous: The previous frame's shape, for temporal continuity; optional.
        config: Tracker tuning; defaults to `TrackerConfig()`.

    Returns:
        The centreline as ``config.n_samples`` points of equal arc length (s, x, y) in tail_base
        [m] from the base (s = 0) to the tip (s = tail_length_m); invalid with a reason
        ("no tail found", "tip occluded", "length mismatch", "poor fit") when not usable. An
        invalid shape may still hold the best-effort samples (for display), with confidence 0.
    """
    return TailTrackerCore(cal, config).track(frame, t_s, previous).shape


@dataclass(slots=True)
class TailTracker:
    """A tracker that follows one tail through a sequence of frames.

    It remembers the last valid shape (temporal continuity) and the wire polarity found on it,
    and forgets both after ``forget_after`` consecutive invalid frames. Of a run of valid frames
    it keeps the last three shapes: they predict the next frame's shape for the fast path
    (`TailTrackerCore.track`); an invalid frame ends the run.

    Attributes:
        cal: The tail calibration.
        config: Tracker tuning.
        forget_after: Invalid frames after which the memory is dropped, >= 1.
    """

    cal: TailCalibration
    config: TrackerConfig = field(default_factory=TrackerConfig)
    forget_after: int = 5
    _core: TailTrackerCore | None = field(default=None, init=False, repr=False)
    _previous: TailShape | None = field(default=None, init=False, repr=False)
    _earlier: tuple[TailShape, ...] = field(default=(), init=False, repr=False)
    _polarity: str | None = field(default=None, init=False, repr=False)
    _misses: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.forget_after < 1:
            raise ValueError(f"forget_after must be >= 1, got {self.forget_after}")
        self._core = TailTrackerCore(self.cal, self.config)

    def reset(self) -> None:
        """Forget the previous shapes and polarity."""
        self._previous = None
        self._earlier = ()
        self._polarity = None
        self._misses = 0

    def track(
        self,
        frame: np.ndarray,
        t_s: float,
        clock: Callable[[], float] | None = None,
        budget_s: float | None = None,
    ) -> TrackResult:
        """Track one frame, using and updating the memory of the previous frames.

        Args:
            frame: mono8 (HxW) or bgr8 (HxWx3) uint8 image.
            t_s: Stamp of the frame [s].
            clock: Monotonic clock [s], used only with ``budget_s``.
            budget_s: Time budget of this frame [s] (e.g. one frame period).

        Returns:
            The shape and diagnostics of this frame.
        """
        assert self._core is not None
        result = self._core.track(
            frame, t_s, self._previous, self._polarity, clock, budget_s, self._earlier
        )
        if result.shape.valid:
            if self._previous is not None and self._misses == 0:
                self._earlier = (*self._earlier[-1:], self._previous)
            else:
                self._earlier = ()
            self._previous = result.shape
            self._polarity = result.polarity
            self._misses = 0
        else:
            self._earlier = ()
            self._misses += 1
            if self._misses >= self.forget_after:
                self.reset()
        return result
