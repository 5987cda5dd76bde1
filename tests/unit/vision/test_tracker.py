"""Tail tracker against rendered frames of known shapes (see wire_scenes.py for the renderer).

Tolerances are the measured figures with a margin (about 3x), all inside the goals of issue 5
(lateral RMS <= 0.05 mm clean/realistic, <= 0.2 mm with dust, bubbles, low contrast; tip RMS
<= 0.5 mm; >= 95 % of visible-tip frames valid; hidden tips flagged or within 3 mm).
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from functools import cache

import cv2
import numpy as np
import pytest

from robochlam_nodes.vision import (
    REASON_BUDGET,
    REASON_LENGTH_MISMATCH,
    REASON_NO_TAIL,
    REASON_TIP_OCCLUDED,
    FrameError,
    TailCalibration,
    TailTracker,
    TrackerConfig,
    track_frame,
)
from unit.vision.wire_scenes import (
    CONDITIONS,
    Renderer,
    evaluate,
    lateral_and_tip_errors,
    render_sequence,
    scene_calibration_values,
    to_pixels,
    true_shape,
)

N_FRAMES = 14
MM = 1e-3


@cache
def _frames(name: str, n: int = N_FRAMES, start_s: float = 0.0):
    return render_sequence(CONDITIONS[name], n, seed=7, start_s=start_s)


def _run(name: str, n: int = N_FRAMES, start_s: float = 0.0):
    scene = CONDITIONS[name]
    tracker = TailTracker(TailCalibration(*scene_calibration_values(scene)))
    return evaluate(scene, _frames(name, n, start_s), lambda f, t: tracker.track(f, t).shape)


# (condition, lateral RMS limit [mm], tip RMS limit [mm])
ACCURACY = [
    ("clean", 0.01, 0.05),
    ("realistic", 0.035, 0.15),
    ("mjpg", 0.02, 0.06),
    ("inverted", 0.01, 0.05),
    ("low_contrast", 0.05, 0.15),
    ("dust_bubbles", 0.06, 0.15),
    ("large_amplitude", 0.04, 0.2),
    ("occlusion_middle", 0.03, 0.06),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "lateral_mm", "tip_mm"), ACCURACY)
def test_tracker_reaches_sub_pixel_accuracy_per_condition(name, lateral_mm, tip_mm):
    stats = _run(name)
    assert stats.visible >= N_FRAMES - 2
    assert stats.valid_fraction >= 0.95, stats
    assert stats.lateral_rms_m <= lateral_mm * MM, stats
    assert stats.tip_rms_m <= tip_mm * MM, stats


@pytest.mark.parametrize("direction", [90.0, 180.0, -45.0])
def test_tracker_works_for_any_rest_direction(direction):
    base = {90.0: (360.0, 470.0), 180.0: (610.0, 240.0), -45.0: (60.0, 40.0)}[direction]
    scene = replace(CONDITIONS["clean"], rest_direction_deg=direction, base_pixel=base,
                    length_m=0.16, noise_sigma=2.0)
    frames = render_sequence(scene, 5, seed=3, start_s=0.4)
    tracker = TailTracker(TailCalibration(*scene_calibration_values(scene)))
    stats = evaluate(scene, frames, lambda f, t: tracker.track(f, t).shape)
    assert stats.valid_visible == stats.visible == 5
    assert stats.lateral_rms_m <= 0.01 * MM
    assert stats.tip_rms_m <= 0.05 * MM


@pytest.mark.slow
def test_hidden_tip_frames_are_flagged_not_wrong():
    stats = _run("occlusion", n=24)
    assert stats.hidden >= 2  # the sequence does hide the tip
    assert stats.hidden_wrong == 0
    assert stats.hidden_flagged >= 1
    assert stats.valid_fraction >= 0.95
    assert stats.lateral_rms_m <= 0.02 * MM


@pytest.mark.slow
def test_auto_polarity_finds_dark_and_bright_wires():
    for name, expected in (("clean", "dark"), ("inverted", "bright")):
        scene = CONDITIONS[name]
        cal = TailCalibration(*scene_calibration_values(scene))
        t, frame, _ = _frames(name)[0]
        result = TailTracker(cal).track(frame, t)
        assert result.shape.valid
        assert result.polarity == expected


def test_bgr8_frame_gives_the_same_shape_as_mono8():
    scene = CONDITIONS["clean"]
    cal = TailCalibration(*scene_calibration_values(scene))
    t, frame, _ = _frames("clean")[3]
    mono = track_frame(frame, cal, t)
    bgr = track_frame(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), cal, t)
    assert mono.valid and bgr.valid
    np.testing.assert_allclose(bgr.y_m, mono.y_m, atol=1e-7)


def test_shape_is_sampled_at_equal_arc_length_from_the_base():
    scene = CONDITIONS["clean"]
    cal = TailCalibration(*scene_calibration_values(scene))
    t, frame, _ = _frames("clean")[5]
    shape = track_frame(frame, cal, t, config=TrackerConfig(n_samples=51))
    assert shape.valid and shape.source == "camera" and shape.reason == ""
    assert shape.s_m.size == 51
    np.testing.assert_allclose(shape.s_m, np.linspace(0.0, scene.length_m, 51), atol=1e-12)
    assert math.hypot(shape.x_m[0], shape.y_m[0]) < 0.01 * MM
    seg = np.hypot(np.diff(shape.x_m), np.diff(shape.y_m))
    np.testing.assert_allclose(seg, scene.length_m / 50, rtol=0.01)
    assert 0.5 < shape.confidence <= 1.0


def test_blank_frame_reports_no_tail_found():
    scene = CONDITIONS["clean"]
    cal = TailCalibration(*scene_calibration_values(scene))
    frame = np.full((480, 720), 180, np.uint8)
    frame = frame + np.random.default_rng(1).integers(0, 3, frame.shape).astype(np.uint8)
    shape = track_frame(frame, cal, 1.5)
    assert not shape.valid
    assert shape.reason == REASON_NO_TAIL
    assert shape.confidence == 0.0 and shape.t_s == 1.5


def test_wrong_calibrated_length_is_reported():
    scene = CONDITIONS["clean"]
    t, frame, _ = _frames("clean")[2]
    mpp, base, direction, _ = scene_calibration_values(scene)
    too_short = track_frame(frame, TailCalibration(mpp, base, direction, 0.17), t)
    assert not too_short.valid and too_short.reason == REASON_LENGTH_MISMATCH
    # a wire that ends early looks like a hidden tip: the tracker cannot tell them apart
    too_long = track_frame(frame, TailCalibration(mpp, base, direction, 0.23), t)
    assert not too_long.valid and too_long.reason == REASON_TIP_OCCLUDED


def test_time_budget_abandons_the_frame():
    scene = CONDITIONS["clean"]
    tracker = TailTracker(TailCalibration(*scene_calibration_values(scene)))
    t, frame, _ = _frames("clean")[0]
    ticks = iter(np.arange(0.0, 100.0, 0.001))

    def clock() -> float:
        return float(next(ticks))

    result = tracker.track(frame, t, clock=clock, budget_s=0.01)
    assert not result.shape.valid and result.shape.reason == REASON_BUDGET
    assert result.n_profiles <= 12
    ok = tracker.track(frame, t, clock=clock, budget_s=10.0)
    assert ok.shape.valid


def test_previous_shape_carries_the_march_across_an_occluder():
    stats = _run("occlusion_middle", n=8, start_s=0.1)
    assert stats.valid_visible == stats.visible
    assert stats.lateral_max_m <= 0.3 * MM


def test_tracker_forgets_its_memory_after_invalid_frames():
    scene = CONDITIONS["clean"]
    tracker = TailTracker(TailCalibration(*scene_calibration_values(scene)), forget_after=2)
    t, frame, _ = _frames("clean")[0]
    assert tracker.track(frame, t).shape.valid
    blank = np.full((480, 720), 200, np.uint8)
    tracker.track(blank, t)
    assert tracker._previous is not None
    tracker.track(blank, t)
    assert tracker._previous is None and tracker._polarity is None


def test_bad_frames_raise_frame_error():
    cal = TailCalibration(4e-4, (10.0, 10.0), 0.0, 0.1)
    with pytest.raises(FrameError, match="uint8"):
        track_frame(np.zeros((48, 72), np.float32), cal)
    with pytest.raises(FrameError, match="shape"):
        track_frame(np.zeros((48, 72, 4), np.uint8), cal)


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="step_px"):
        TrackerConfig(step_px=1.0)
    with pytest.raises(ValueError, match="polarity"):
        TrackerConfig(polarity="grey")
    with pytest.raises(ValueError, match="n_samples"):
        TrackerConfig(n_samples=1)


def test_renderer_draws_a_wire_of_the_requested_contrast():
    # guards the ground truth itself: a straight wire's profile integrates to width * contrast
    scene = replace(CONDITIONS["clean"], base_amplitude_rad=0.0, wave_amplitude_rad=0.0,
                    noise_sigma=0.0, base_pixel=(100.0, 240.3))
    frame = Renderer(scene, 0).render(0.0, 0).astype(float)
    column = frame[230:251, 300]
    deficit = (scene.background - column).sum()
    expected = scene.wire_width_px * (scene.background - scene.wire_level)
    assert deficit == pytest.approx(expected, rel=0.03)
    centre = 230 + ((scene.background - column) * np.arange(21)).sum() / deficit
    assert centre == pytest.approx(240.3, abs=0.05)


def test_vision_imports_without_rclpy():
    code = (
        "import sys; sys.modules['rclpy'] = None; "
        "import robochlam_nodes.vision, robochlam_nodes.vision.tracker, "
        "robochlam_nodes.cli.track"
    )
    env_path = str(__import__("pathlib").Path(__file__).resolve().parents[3] / "robochlam_nodes")
    proc = subprocess.run(
        [sys.executable, "-c", f"import sys; sys.path.insert(0, {env_path!r}); {code}"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("dy", [-12, 12])
def test_start_scan_retries_when_a_ring_beside_the_base_outshines_the_wire(dy):
    # a dark ring (an air bubble's rim) 16 px from the base, touching the wire, darker than it
    scene = CONDITIONS["clean"]
    cal = TailCalibration(*scene_calibration_values(scene))
    t, frame, _ = _frames("clean")[0]
    frame = frame.copy()
    cv2.circle(frame, (126, 240 + dy), 9, 40, 2, cv2.LINE_AA)
    single = track_frame(frame, cal, t, config=TrackerConfig(start_candidates=1))
    assert not single.valid  # the first crossing found is the rim
    shape = track_frame(frame, cal, t)
    assert shape.valid
    d, tip = lateral_and_tip_errors(scene, t, shape.s_m, shape.x_m, shape.y_m)
    assert tip < 0.5 * MM
    assert np.sqrt(np.mean(d**2)) < 0.3 * MM  # the rim still pulls the first 10 px (~1 mm)


def test_noise_estimate_and_median_keep_the_values_of_np_median():
    # the tracker's own medians (a histogram, a partition) stand in for np.median per frame
    from robochlam_nodes.vision.tracker import _median, estimate_noise_sigma

    rng = np.random.default_rng(11)
    for trial in range(200):
        h, w = (int(x) for x in rng.integers(16, 120, 2))
        spread = (0.0, 1.5, 40.0)[trial % 3]
        gray = np.clip(128 + rng.normal(0.0, spread, (h, w)), 0, 255).astype(np.uint8)
        rows = gray[:: max(1, h // 10)].astype(np.int16)
        d2 = rows[:, :-2] - 2 * rows[:, 1:-1] + rows[:, 2:]
        expected = float(np.median(np.abs(d2))) * 1.4826 / math.sqrt(6.0)
        assert estimate_noise_sigma(gray) == expected
        values = rng.normal(0.0, 1.0, int(rng.integers(1, 40)))
        assert _median(values) == float(np.median(values))
    assert math.isnan(_median(np.array([1.0, math.nan, 0.5, 2.0])))


# -- the fast path: the frame measured along the shape extrapolated from the last frames -------


def _clean_tracker() -> tuple[TailTracker, TailCalibration]:
    scene = CONDITIONS["clean"]
    cal = TailCalibration(*scene_calibration_values(scene))
    return TailTracker(cal), cal


def test_fast_path_is_taken_on_a_smooth_sequence_and_agrees_with_the_full_pipeline():
    scene = CONDITIONS["clean"]
    tracker, _ = _clean_tracker()
    fast = []
    for i, (t, frame, _) in enumerate(_frames("clean")):
        previous, earlier, polarity = tracker._previous, tracker._earlier, tracker._polarity
        result = tracker.track(frame, t)
        assert result.shape.valid
        fast.append(result.fast_path)
        if result.fast_path:
            full = tracker._core.track(frame, t, previous, polarity)  # no history: full pipeline
            assert not full.fast_path and full.shape.valid
            gap = np.hypot(result.shape.x_m - full.shape.x_m, result.shape.y_m - full.shape.y_m)
            assert gap.max() < 0.01 * MM, (i, gap.max())
            assert len(earlier) >= 1
        d, tip = lateral_and_tip_errors(scene, t, result.shape.s_m, result.shape.x_m,
                                        result.shape.y_m)
        assert np.sqrt(np.mean(d**2)) < 0.01 * MM and tip < 0.05 * MM
    # the first two frames have no prediction (no earlier shapes), every later one is fast
    assert fast == [False, False] + [True] * (len(fast) - 2)


def test_fast_path_off_in_the_config_runs_the_full_pipeline():
    scene = CONDITIONS["clean"]
    tracker = TailTracker(TailCalibration(*scene_calibration_values(scene)),
                          TrackerConfig(fast_path=False))
    assert not any(tracker.track(frame, t).fast_path for t, frame, _ in _frames("clean")[:5])


def _track_then(frames, last_frame, last_t):
    """Track ``frames`` with a fresh tracker, then ``last_frame`` at ``last_t``: the result of
    the last frame and the full pipeline's result of it from the same memory."""
    tracker, _ = _clean_tracker()
    for t, frame, _ in frames:
        assert tracker.track(frame, t).shape.valid
    previous, polarity = tracker._previous, tracker._polarity
    assert len(tracker._earlier) == 2  # the prediction is quadratic
    result = tracker.track(last_frame, last_t)
    return result, tracker._core.track(last_frame, last_t, previous, polarity)


def test_fast_path_falls_back_when_the_tail_jumps():
    # the frame of 0.4 s later arrives as the next one (a stalled stream, a replay glitch): the
    # prediction is tens of pixels off, the full pipeline finds the tail
    scene = CONDITIONS["clean"]
    frames = _frames("clean")[:6]
    t_jump = frames[-1][0] + 0.4
    frame = Renderer(scene, 7).render(t_jump, 40)
    result, full = _track_then(frames, frame, frames[-1][0] + 1.0 / scene.fps)
    assert not result.fast_path
    assert result.shape.valid
    np.testing.assert_array_equal(result.shape.y_m, full.shape.y_m)
    d, tip = lateral_and_tip_errors(scene, t_jump, result.shape.s_m, result.shape.x_m,
                                    result.shape.y_m)
    assert np.sqrt(np.mean(d**2)) < 0.01 * MM and tip < 0.05 * MM


def _seventh_clean_frame():
    """The clean sequence, the stamp and a copy of its 7th frame, and its tail in pixels."""
    scene = CONDITIONS["clean"]
    frames = _frames("clean")
    t, frame, _ = frames[6]
    _, x, y = true_shape(scene, t)
    u, v = to_pixels(scene, x, y)
    return frames, t, frame.copy(), u, v


def test_fast_path_falls_back_when_the_tip_is_suddenly_hidden():
    # an opaque disc over the last 15 % of the tail: the full pipeline flags the hidden tip
    frames, t, covered, u, v = _seventh_clean_frame()
    cv2.circle(covered, (round(u[-1]), round(v[-1])), 40, 140, -1, cv2.LINE_AA)
    result, full = _track_then(frames[:6], covered, t)
    assert not result.fast_path
    assert not result.shape.valid and result.shape.reason == REASON_TIP_OCCLUDED
    assert full.shape.reason == REASON_TIP_OCCLUDED


def test_fast_path_falls_back_when_the_middle_is_hidden_beyond_the_largest_gap():
    # a band 80 px long across the middle of the tail: longer than max_gap_px (50 px)
    frames, t, covered, u, v = _seventh_clean_frame()
    mid = u.size // 2
    cv2.circle(covered, (round(u[mid]), round(v[mid])), 40, 200, -1, cv2.LINE_AA)
    result, full = _track_then(frames[:6], covered, t)
    assert not result.fast_path
    assert result.shape.valid == full.shape.valid
    assert result.shape.reason == full.shape.reason
    np.testing.assert_array_equal(result.shape.y_m, full.shape.y_m)


@pytest.mark.parametrize("offset_px", [6.0, 8.0])
def test_fast_path_is_not_pulled_by_a_line_beside_the_wire(offset_px):
    # a much darker line beside the middle third of the tail appears from one frame to the next
    scene = CONDITIONS["clean"]
    frames = _frames("clean")
    t, frame, _ = frames[6]
    _, x, y = true_shape(scene, t)
    u, v = to_pixels(scene, x, y)
    du, dv = np.gradient(u), np.gradient(v)
    norm = np.hypot(du, dv)
    third = slice(u.size // 3, 2 * u.size // 3)
    line = np.stack([u + offset_px * dv / norm, v - offset_px * du / norm], axis=1)[third]
    distracted = frame.copy()
    cv2.polylines(distracted, [np.round(line * 16).astype(np.int32)], False, 10, 2, cv2.LINE_AA,
                  shift=4)
    result, full = _track_then(frames[:6], distracted, t)
    if offset_px < 7.0:
        # the line fills the wire's surround there: no consistent ridge along the prediction
        assert not result.fast_path
        np.testing.assert_array_equal(result.shape.y_m, full.shape.y_m)
        return
    assert result.fast_path and result.shape.valid
    d, tip = lateral_and_tip_errors(scene, t, result.shape.s_m, result.shape.x_m,
                                    result.shape.y_m)
    assert np.sqrt(np.mean(d**2)) < 0.01 * MM and d.max() < 0.03 * MM and tip < 0.05 * MM


def test_an_invalid_frame_ends_the_run_of_the_fast_path():
    tracker, _ = _clean_tracker()
    frames = _frames("clean")
    for t, frame, _ in frames[:4]:
        tracker.track(frame, t)
    assert len(tracker._earlier) == 2
    blank = np.full((480, 720), 200, np.uint8)
    assert not tracker.track(blank, frames[4][0]).shape.valid
    assert tracker._earlier == () and tracker._previous is not None
    # two valid frames by the full pipeline rebuild the history, then the fast path resumes
    flags = [tracker.track(frame, t).fast_path for t, frame, _ in frames[5:9]]
    assert flags == [False, False, True, True]


def test_extrapolation_is_exact_for_a_shape_moving_quadratically_in_time():
    from robochlam_nodes.records import TailShape
    from robochlam_nodes.vision.tracker import _extrapolate

    s = np.linspace(0.0, 0.2, 11)

    def shape(t: float) -> TailShape:
        return TailShape(t, s, s * (1.0 - 0.1 * t), 0.02 * s * (1.0 + 3.0 * t + 5.0 * t * t))

    shapes = [shape(0.0), shape(0.03), shape(0.07)]
    x, y = _extrapolate(shapes, 0.1)  # type: ignore[misc]
    np.testing.assert_allclose(x, shape(0.1).x_m, atol=1e-15)
    np.testing.assert_allclose(y, shape(0.1).y_m, atol=1e-15)
    assert _extrapolate(shapes[:1], 0.1) is None  # one shape: no prediction
    assert _extrapolate(shapes, 0.07) is None  # not after the last shape
    assert _extrapolate([shapes[1], shapes[0]], 0.1) is None  # stamps not increasing
    assert _extrapolate(shapes, 0.07 + 3.5 * 0.04) is None  # beyond the horizon
