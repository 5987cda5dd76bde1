"""Virtual rig: determinism, mean thrust vs the model, drift, frames matching the shape."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.cycles import Cycle
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Actuation, paper_scene
from robochlam_nodes.rig.actuation import ActuationConfig, ActuationGenerator
from robochlam_nodes.rig.strain_gauge import correct_drift, tare
from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig
from robochlam_nodes.vision.calibration import load_calibration, tail_base_to_pixels

OMEGA = 2.62  # rad/s: period 2.4 s keeps the run short
A0 = 0.435
COMMAND_DT = 0.01  # the actuator node's 100 Hz


def _config(**kw) -> VirtualRigConfig:
    return VirtualRigConfig.from_scene(paper_scene(OMEGA, A0), stiffness_factor=1.03, **kw)


def _run(rig: VirtualRig, gen: ActuationGenerator, t_end: float):
    blocks = []
    t = rig.time_s
    while t < t_end - 1e-9:
        t = round(t + COMMAND_DT, 9)
        blocks.append(rig.advance(t, gen.sample(t).base_angle_rad))
    return (np.concatenate([b.t_s for b in blocks]), np.concatenate([b.voltage_v for b in blocks]),
            np.concatenate([b.thrust_n for b in blocks]))


def _mean(corrected, t0: float, t1: float) -> tuple[float, float]:
    """Period mean over the whole periods of [t0, t1) and its uncertainty [N]."""
    period = 2 * math.pi / OMEGA
    n = round((t1 - t0) / period)
    m = corrected.period_mean([Cycle(t0 + k * period, t0 + (k + 1) * period) for k in range(n)])
    return m.mean, m.uncertainty


@pytest.fixture(scope="module")
def trial():
    """Tare 1 s, ramp 2 periods, settle 1 period, measure 3 periods, stop, settle, tare 1 s."""
    cfg = _config(seed=4, drift_rate_v_per_s=3e-5)
    rig = VirtualRig(cfg)
    period = 2 * math.pi / OMEGA
    gen = ActuationGenerator(ActuationConfig(A0, OMEGA, 0.0, 2 * period))
    t_tare0, v_tare0, _ = _run(rig, gen, 1.0)
    gen.start(1.0)
    t_meas0 = 1.0 + 3 * period
    t_meas1 = t_meas0 + 3 * period
    t_run, v_run, f_run = _run(rig, gen, t_meas1)
    gen.stop(t_meas1, ramp_time_s=period / 2)
    t_stop, v_stop, _ = _run(rig, gen, t_meas1 + period / 2 + 4.0)
    t_tare1, v_tare1, _ = _run(rig, gen, rig.time_s + 1.0)
    start, end = tare(t_tare0, v_tare0), tare(t_tare1, v_tare1)
    times = np.concatenate([t_run, t_stop])
    volts = np.concatenate([v_run, v_stop])
    corrected = correct_drift(cfg.gauge_calibration, start, end, times, volts)
    return {"cfg": cfg, "rig": rig, "corrected": corrected, "window": (t_meas0, t_meas1),
            "start": start, "true_force": f_run}


@pytest.mark.slow
def test_virtual_rig_mean_thrust_matches_the_model_for_the_true_scene(trial):
    cfg = trial["cfg"]
    t0, t1 = trial["window"]
    measured, sigma = _mean(trial["corrected"], t0, t1)
    model = predict(cfg.true_scene(Actuation(A0, OMEGA)), method="nonlinear", tolerance=0.002)
    # tolerance: 3 sigma of the measurement + 0.3 % for the rig's integration (5 ms steps) and
    # the remaining start-up transient (0.1 % one period after the ramp) + the model's own
    # error estimate
    allowed = 3 * sigma + (0.003 + model.error_estimate) * abs(model.mean_force_n)
    assert abs(measured - model.mean_force_n) < allowed
    assert sigma < 0.05 * abs(model.mean_force_n)
    # the true scene is stiffer than the nominal one, and the residual shows it
    nominal = predict(paper_scene(OMEGA, A0), method="nonlinear", tolerance=0.002)
    assert abs(nominal.mean_force_n - model.mean_force_n) > 0.002 * abs(model.mean_force_n)


@pytest.mark.slow
def test_injected_drift_is_visible_and_recovered_by_the_correction(trial):
    cfg, rig, corrected = trial["cfg"], trial["rig"], trial["corrected"]
    t0, t1 = trial["window"]
    true_drift = rig.drift_v(corrected.t_s) - rig.drift_v(trial["start"].t_s)
    sigma_zero = math.hypot(corrected.start.sem_v, corrected.end.sem_v)
    assert np.max(np.abs(corrected.drift_v - true_drift)) < 4 * sigma_zero
    mask = (corrected.t_s >= t0) & (corrected.t_s < t1)
    uncorrected = np.mean(cfg.gauge_calibration.force(corrected.voltage_v[mask],
                                                      corrected.start.zero_v))
    measured, sigma = _mean(corrected, t0, t1)
    assert abs(uncorrected - measured) > 10 * sigma  # the drift is visible in the raw data
    true_mean = np.mean(trial["true_force"][-mask.sum():])
    assert abs(measured - true_mean) < 4 * sigma


def test_same_seed_and_commands_give_identical_output():
    def run(seed):
        rig = VirtualRig(_config(seed=seed))
        gen = ActuationGenerator(ActuationConfig(A0, OMEGA, 0.0, 0.5))
        gen.start(0.0)
        _, v, _ = _run(rig, gen, 0.3)
        return v, rig.render_frame(3)

    v1, f1 = run(1)
    v2, f2 = run(1)
    v3, f3 = run(2)
    assert np.array_equal(v1, v2) and np.array_equal(f1, f2)
    assert not np.array_equal(v1, v3) and not np.array_equal(f1, f3)


def test_gauge_noise_does_not_depend_on_how_time_is_split():
    cfg = _config(seed=8, gauge_noise_v=1e-3)
    a, b = VirtualRig(cfg), VirtualRig(cfg)
    blocks_a = [a.advance(t, 0.0) for t in np.arange(1, 41) * 0.05]
    blocks_b = [b.advance(t, 0.0) for t in np.arange(1, 201) * 0.01]
    va = np.concatenate([x.voltage_v - cfg.gauge_gain_v_per_n * x.thrust_n for x in blocks_a])
    vb = np.concatenate([x.voltage_v - cfg.gauge_gain_v_per_n * x.thrust_n for x in blocks_b])
    ia = np.concatenate([x.index for x in blocks_a])
    assert np.array_equal(ia, np.arange(0, 2001))  # the start sample is included
    assert np.allclose(va, vb, rtol=0, atol=1e-15)
    assert np.std(va) == pytest.approx(1e-3, rel=0.1)


def test_rendered_frame_shows_the_simulated_shape(trial, tmp_path):
    rig = trial["rig"]
    gen = ActuationGenerator(ActuationConfig(A0, OMEGA, 0.0, 0.0))
    gen.start(rig.time_s)
    _run(rig, gen, rig.time_s + 0.6)  # bend the tail
    _, x, y = rig.shape()
    assert np.max(np.abs(y)) > 0.01
    frame = rig.render_frame(0, noise=False)
    assert frame.shape == (480, 720)
    u, v = tail_base_to_pixels(rig.calibration, x, y)
    dark = rig.renderer.background.astype(float) - frame
    # along the tail (away from the base and tip), the darkest pixel of a window across the
    # wire is within a pixel of the projected centreline
    for k in range(20, 110, 6):
        uk, vk = round(float(u[k])), float(v[k])
        rows = np.arange(math.floor(vk) - 6, math.floor(vk) + 7)
        window = dark[rows, uk]
        # the wire may be steep: compare with the centreline's v at this column
        v_line = np.interp(uk, u, v) if np.all(np.diff(u) > 0) else vk
        assert abs(rows[int(np.argmax(window))] - v_line) <= 1.0
    path = tmp_path / "cal.yaml"
    rig.write_calibration(path)
    assert load_calibration(path) == rig.calibration
    # A centreline recorded earlier renders that shape, not the current one.
    _run(rig, gen, rig.time_s + 0.3)
    assert np.array_equal(rig.render_frame(0, noise=False, centreline=(x, y)), frame)
    assert not np.array_equal(rig.render_frame(0, noise=False), frame)


def test_advance_rejects_time_going_backwards():
    rig = VirtualRig(_config())
    rig.advance(0.02, 0.0)
    with pytest.raises(ValueError, match="t_s must be finite and >="):
        rig.advance(0.01, 0.0)
    with pytest.raises(ValueError, match="n_points"):
        _config(n_points=4)
