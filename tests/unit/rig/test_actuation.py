"""Actuation generator: ramps, smooth changes, limits, Scotch-yoke kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationLimits,
    ActuationState,
    ScotchYokeLever,
    crank_radius_for_amplitude,
    yoke_harmonics,
)
from robochlam_nodes.rig.errors import ActuationLimitError


def _running(a=0.435, w=1.31, ramp=2.0, exact_yoke=False) -> ActuationGenerator:
    gen = ActuationGenerator(ActuationConfig(a, w, 0.0, ramp), exact_yoke=exact_yoke)
    gen.start(0.0)
    return gen


def test_state_values_match_actuation_msg_constants():
    assert [s.value for s in ActuationState] == [0, 1, 2, 3]
    assert [s.name for s in ActuationState] == ["IDLE", "RAMPING", "RUNNING", "STOPPING"]


def test_default_ramp_is_two_periods():
    cfg = ActuationConfig(0.4, 2.0)
    assert cfg.ramp_time_s == pytest.approx(2 * 2 * math.pi / 2.0)


def test_idle_generator_holds_zero_angle():
    gen = ActuationGenerator(ActuationConfig(0.4, 1.0))
    s = gen.sample(3.0)
    assert s.state == ActuationState.IDLE
    assert s.base_angle_rad == 0.0 and s.base_rate_rad_s == 0.0


def test_ramp_up_follows_raised_cosine_then_runs_at_target():
    gen = _running(a=0.5, w=1.0, ramp=4.0)
    for t in np.linspace(0.0, 3.99, 17):
        s = gen.sample(float(t))
        assert s.state == ActuationState.RAMPING
        expected = 0.5 * 0.5 * (1 - math.cos(math.pi * t / 4.0))
        assert s.effective_amplitude_rad == pytest.approx(expected, abs=1e-12)
        assert s.base_angle_rad == pytest.approx(expected * math.sin(t), abs=1e-12)
    s = gen.sample(10.0)
    assert s.state == ActuationState.RUNNING
    assert s.base_angle_rad == pytest.approx(0.5 * math.sin(10.0), abs=1e-12)
    assert s.cycle == 1  # 10 rad of phase = 1 whole period


def test_base_rate_is_the_time_derivative_of_the_angle_during_a_ramp():
    gen = _running(a=0.5, w=1.7, ramp=3.0)
    h = 1e-6
    for t in (0.3, 1.1, 2.5, 4.0):
        numeric = (gen.sample(t + h).base_angle_rad - gen.sample(t - h).base_angle_rad) / (2 * h)
        assert gen.sample(t).base_rate_rad_s == pytest.approx(numeric, rel=1e-6, abs=1e-8)


def test_frequency_change_keeps_phase_and_angle_continuous():
    gen = _running(a=0.4, w=1.0, ramp=0.5)
    t_change = 7.3
    before = gen.sample(t_change)
    gen.set(0.4, 3.0, 2.0, t_change)
    after = gen.sample(t_change)
    assert after.phase_rad == pytest.approx(before.phase_rad, abs=1e-12)
    assert after.base_angle_rad == pytest.approx(before.base_angle_rad, abs=1e-12)
    assert after.base_rate_rad_s == pytest.approx(before.base_rate_rad_s, abs=1e-12)
    # the angle stays continuous through the whole ramp: max step over 1 ms bounded by rate
    ts = np.arange(t_change, t_change + 4.0, 1e-3)
    angles = np.array([gen.sample(float(t)).base_angle_rad for t in ts])
    assert np.max(np.abs(np.diff(angles))) < 0.4 * 3.0 * 1e-3 * 1.01
    # after the ramp the frequency is the new one
    late = [gen.sample(t) for t in (20.0, 20.1)]
    assert late[0].angular_frequency_rad_s == pytest.approx(3.0)
    dphase = (late[1].phase_rad - late[0].phase_rad) % (2 * math.pi)
    assert dphase == pytest.approx(0.3, abs=1e-9)


def test_amplitude_change_ramps_from_current_value():
    gen = _running(a=0.4, w=2.0, ramp=1.0)
    gen.set(0.2, 2.0, 2.0, 5.0)
    assert gen.sample(5.0).effective_amplitude_rad == pytest.approx(0.4)
    assert gen.sample(6.0).effective_amplitude_rad == pytest.approx(0.3)
    assert gen.sample(6.0).state == ActuationState.RAMPING
    assert gen.sample(7.5).effective_amplitude_rad == pytest.approx(0.2)


def test_stop_ramps_down_to_idle_and_freezes_phase():
    gen = _running(a=0.4, w=2.0, ramp=1.0)
    gen.stop(5.0, ramp_time_s=2.0)
    assert gen.sample(6.0).state == ActuationState.STOPPING
    assert gen.sample(6.0).effective_amplitude_rad == pytest.approx(0.2)
    idle1, idle2 = gen.sample(7.5), gen.sample(9.0)
    assert idle1.state == ActuationState.IDLE and idle1.base_angle_rad == 0.0
    assert idle1.phase_rad == idle2.phase_rad
    gen.start(10.0)
    restarted = gen.sample(10.0)
    assert restarted.phase_rad == 0.0 and restarted.cycle == 0


def test_limits_are_rejected_with_the_limit_named_and_old_config_kept():
    gen = _running(a=0.4, w=2.0)
    with pytest.raises(ActuationLimitError, match="max_amplitude_rad"):
        gen.set(1.2, 1.0, None, 1.0)
    with pytest.raises(ActuationLimitError, match="max_angular_frequency_rad_s"):
        gen.set(0.1, 7.0, None, 1.0)
    with pytest.raises(ActuationLimitError, match="max_base_rate_rad_s"):
        gen.set(0.9, 5.9, None, 1.0)
    with pytest.raises(ValueError, match="angular_frequency_rad_s must be > 0"):
        gen.set(0.4, -1.0, None, 1.0)
    assert gen.config.amplitude_rad == 0.4 and gen.config.angular_frequency_rad_s == 2.0
    with pytest.raises(ActuationLimitError):
        ActuationGenerator(ActuationConfig(0.5, 2.0), ActuationLimits(max_amplitude_rad=0.3))


def test_time_going_backwards_is_rejected():
    gen = _running()
    gen.set(0.3, 1.0, None, 5.0)
    with pytest.raises(ValueError, match="t_s must not precede"):
        gen.sample(4.0)


def test_yoke_harmonics_are_odd_only():
    amps = yoke_harmonics(0.814, n_harmonics=8)
    assert np.all(amps[1::2] < 1e-14)
    assert np.all(amps[0::2] > 1e-6)


def test_yoke_third_harmonic_matches_series_expansion():
    # atan(e sin t) = e sin t - e^3 sin^3 t / 3 + e^5 sin^5 t / 5 ...: b3 = e^3/12 - e^5/16 + O(e^7)
    for a0 in (0.1, 0.2, 0.3):
        eps = math.tan(a0)
        b3 = yoke_harmonics(a0, 3)[2]
        series = eps**3 / 12 - eps**5 / 16
        assert b3 == pytest.approx(series, rel=eps**4)
    # the fundamental: e - e^3/4 + ...
    assert yoke_harmonics(0.1, 1)[0] == pytest.approx(math.tan(0.1) - math.tan(0.1) ** 3 / 4,
                                                      rel=1e-4)


def test_yoke_geometry_amplitude_and_crank_radius_round_trip():
    r = crank_radius_for_amplitude(0.435, 0.05)
    yoke = ScotchYokeLever(r, 0.05)
    assert yoke.amplitude_rad == pytest.approx(0.435, abs=1e-12)
    theta = np.linspace(0, 2 * math.pi, 1001)
    assert np.max(yoke.angle(theta)) == pytest.approx(0.435, abs=1e-5)
    numeric = np.gradient(yoke.angle(theta), theta)
    assert np.allclose(yoke.rate(theta, 1.0)[5:-5], numeric[5:-5], atol=1e-4)
    assert np.allclose(yoke.harmonics(4), yoke_harmonics(0.435, 4))


def test_exact_yoke_generator_reports_harmonics_and_exact_angle():
    gen = _running(a=0.814, w=1.0, ramp=0.0, exact_yoke=True)
    s = gen.sample(1.0)
    assert s.base_angle_rad == pytest.approx(math.atan(math.tan(0.814) * math.sin(1.0)))
    assert s.harmonic_amplitudes_rad[2] > 0.01
    assert s.harmonic_amplitudes_rad[1] < 1e-12
    plain = _running(a=0.814, w=1.0, ramp=0.0).sample(1.0)
    assert plain.harmonic_amplitudes_rad == (0.814, 0.0, 0.0, 0.0, 0.0)


def test_start_while_stopping_resumes_from_the_current_amplitude_without_a_phase_jump():
    gen = _running(a=0.4, w=2.0, ramp=1.0)
    gen.stop(5.0, ramp_time_s=2.0)
    before = gen.sample(6.0)
    gen.start(6.0)
    after = gen.sample(6.0)
    assert after.state == ActuationState.RAMPING
    assert after.effective_amplitude_rad == pytest.approx(before.effective_amplitude_rad)
    assert after.phase_rad == pytest.approx(before.phase_rad)
    assert after.cycle == before.cycle
    assert gen.sample(7.5).effective_amplitude_rad == pytest.approx(0.4)
