"""Sweep plans: parsing the points, converting calL to omega, validating the settings."""

import math

import numpy as np
import pytest

from robochlam_nodes.analysis.tail import paper_tail, relaxation_time_s
from robochlam_nodes.sweep.errors import SweepPlanError
from robochlam_nodes.sweep.plan import (
    REST_RELAXATIONS,
    YOKE_REST_RELAXATIONS,
    YOKE_SETTLE_RELAXATIONS,
    SweepPlan,
    SweepSettings,
    parse_length_range,
    parse_omegas,
    settled_for,
)


def test_parse_omegas_reads_a_comma_separated_list():
    assert parse_omegas("0.5, 1.31,5.24") == (0.5, 1.31, 5.24)


@pytest.mark.parametrize(
    ("text", "needle"),
    [("1,abc", "'abc' is not a number"), ("1,-2", "> 0 rad/s"), ("1,,2", "comma-separated"),
     ("", "comma-separated"), ("1,nan", "> 0 rad/s")],
)
def test_parse_omegas_names_the_bad_item(text, needle):
    with pytest.raises(SweepPlanError, match=needle):
        parse_omegas(text)


@pytest.mark.parametrize(
    ("text", "needle"),
    [("1:2", "a:b:n"), ("1:x:3", "numbers"), ("1:2:0", r"count must be in \[1"),
     ("0:2:3", "> 0"), ("1:2:1", "start == stop"), ("1:2:2.5", "integer")],
)
def test_parse_length_range_rejects_malformed_ranges(text, needle):
    with pytest.raises(SweepPlanError, match=needle):
        parse_length_range(text)


def test_length_range_plan_reaches_the_requested_dimensionless_lengths():
    plan = SweepPlan.from_length_range(paper_tail(), SweepSettings(), *parse_length_range(
        "1.5:3.0:4"))
    ells = [p.dimensionless_length for p in plan.points]
    assert ells == pytest.approx([1.5, 2.0, 2.5, 3.0], rel=1e-12)
    # calL = L (omega xi_perp / A)^(1/4) at the paper's 1.31 rad/s is 2.20 (docs/formats.md).
    omega = SweepPlan.from_length_range(paper_tail(), SweepSettings(), 2.20, 2.20, 1).points[0]
    assert omega.angular_frequency_rad_s == pytest.approx(1.31, rel=0.01)
    assert [p.index for p in plan.points] == [0, 1, 2, 3]


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [("amplitude_rad", 2.0, "amplitude_rad must be in"), ("cycles", 0, "cycles must be"),
     ("settle_periods", -1.0, "settle_periods must be >= 0"), ("tare_s", 0.0, "tare_s must be >"),
     ("method", "magic", "method must be one of"), ("tolerance", 1.5, "tolerance")],
)
def test_settings_reject_out_of_range_values_naming_the_field(field, value, needle):
    with pytest.raises(ValueError, match=needle):
        SweepSettings(**{field: value})


def test_fingerprint_changes_with_points_and_settings_but_not_the_tail_file_name():
    tail = paper_tail()
    base = SweepPlan.from_omegas(tail, SweepSettings(), [1.0, 2.0])
    assert base.fingerprint() == SweepPlan.from_omegas(tail, SweepSettings(), [1.0, 2.0]
                                                       ).fingerprint()
    assert base.fingerprint() != SweepPlan.from_omegas(tail, SweepSettings(), [1.0, 2.5]
                                                       ).fingerprint()
    assert base.fingerprint() != SweepPlan.from_omegas(tail, SweepSettings(cycles=4), [1.0, 2.0]
                                                       ).fingerprint()
    import dataclasses
    renamed = dataclasses.replace(tail, source="elsewhere.yaml")
    assert SweepPlan.from_omegas(renamed, SweepSettings(), [1.0, 2.0]).fingerprint() == (
        base.fingerprint())


def test_plan_rejects_a_non_positive_omega():
    with pytest.raises(SweepPlanError, match="omega 1"):
        SweepPlan.from_omegas(paper_tail(), SweepSettings(), [1.0, -math.pi])


def test_the_rest_before_an_end_tare_covers_three_relaxation_times_of_the_tail():
    # The paper's tail: xi_perp L^4 / (A 1.8751^4) = 1.4 s; an end tare 1 s after the ramp down
    # read the still relaxing tail's pull as the zero (+45 % and +85 % on rig-sim).
    tail = paper_tail()
    f, tau = tail.filament, relaxation_time_s(tail)
    assert tau == pytest.approx(tail.drag.xi_perp_pa_s * f.length_m**4
                                / (f.stiffness_n_m2 * 1.8751040687**4))
    assert 1.0 < tau < 2.0
    settings = settled_for(SweepSettings(rest_s=1.0, settle_periods=2.0), tail)
    assert settings.rest_s == pytest.approx(REST_RELAXATIONS * tau)
    assert settings.settle_periods == 2.0  # the user's, unless a frequency is given
    faster = settled_for(SweepSettings(settle_periods=2.0), tail, omega_max_rad_s=10.0)
    assert faster.settle_periods == pytest.approx(REST_RELAXATIONS * tau * 10.0 / (2 * math.pi))
    assert settled_for(SweepSettings(rest_s=30.0), tail).rest_s == 30.0  # a longer rest is kept


def _yoke_run(omega: float, hold_at_peak: bool, dt: float = 0.01):
    """The paper's tail behind a Scotch yoke: a one-period speed ramp, 8 periods, a stop.

    Returns (mean thrust of the 8th period [N], time after RUNNING [s] and thrust of the first
    6 periods [N], time after the stop [s] and thrust while the lever is held [N]).
    """
    from robochlam_nodes.ehd.nonlinear import NonlinearTail

    tail = paper_tail()
    sim = NonlinearTail(tail.filament, tail.drag, n_points=9)
    a, period = 0.4343, 2 * math.pi / omega
    t = phase = 0.0
    ts, fs = [], []
    while t < 9 * period - 1e-9:
        speed = omega * 0.5 * (1 - math.cos(math.pi * min(t / period, 1.0)))
        t += dt
        phase += speed * dt
        sim.step(dt, math.atan(math.tan(a) * math.sin(phase)))
        ts.append(t - period)
        fs.append(sim.thrust_n)
    ts, fs = np.array(ts), np.array(fs)
    steady = float(np.mean(fs[ts > 7 * period]))
    hold = math.atan(math.tan(a) * math.sin(phase))
    if hold_at_peak:
        while abs(math.cos(phase)) > omega * dt:  # on to the lever's peak
            t += dt
            phase += omega * dt
            sim.step(dt, math.atan(math.tan(a) * math.sin(phase)))
        hold = math.atan(math.tan(a) * math.sin(phase))
    rest = []
    for _ in range(int(12.0 / dt)):
        sim.step(dt, hold)
        rest.append(sim.thrust_n)
    return steady, (ts, fs), (dt * np.arange(1, len(rest) + 1), np.array(rest))


@pytest.mark.slow  # 3 s of time stepping
def test_a_yoke_drive_rests_and_settles_long_enough_for_the_tail_it_pulls():
    # The rule's numbers, by the nonlinear model: a lever held at its peak pulls for long.
    tau = relaxation_time_s(paper_tail())
    steady, (ts, fs), (tr, rest) = _yoke_run(3.0, hold_at_peak=True)
    pull = lambda n: abs(float(np.interp(n * tau, tr, rest))) / steady  # noqa: E731
    assert pull(REST_RELAXATIONS) > 0.2  # what 3 relaxation times left in the end tare
    assert pull(YOKE_REST_RELAXATIONS) < 0.01
    period = 2 * math.pi / 3.0
    window = lambda t0: float(np.mean(fs[(ts > t0) & (ts <= t0 + period)]))  # noqa: E731
    assert abs(window(YOKE_SETTLE_RELAXATIONS * tau) / steady - 1) < 0.005
    assert abs(window(period) / steady - 1) > 0.04  # one settling period: the test's bias
    # A lever stopped at zero (the crank at phase pi: an amplitude ramp ends there too) needs
    # only the short rest.
    steady0, _, (tr0, rest0) = _yoke_run(3.0, hold_at_peak=False)
    assert abs(float(np.interp(REST_RELAXATIONS * tau, tr0, rest0))) / steady0 < 0.005
    settings = settled_for(SweepSettings(settle_periods=1.0), paper_tail(), 3.0, yoke=True)
    assert settings.rest_s == pytest.approx(YOKE_REST_RELAXATIONS * tau)
    assert settings.settle_periods == pytest.approx(YOKE_SETTLE_RELAXATIONS * tau / period)
