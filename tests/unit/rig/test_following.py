"""FollowingCheck: a motor whose encoder stays still while an oscillation is commanded stalls,
and the stall's length is its duration to within the comparison window."""

import math

import pytest

from robochlam_nodes.rig.following import FollowingCheck, FollowingConfig

A0, OMEGA, DT = 0.435, 2.0, 0.01


def _run(check, t0, t1, stalled_from=math.inf, stalled_to=math.inf, running=True):
    out = []
    held = 0.0
    for k in range(round((t1 - t0) / DT)):
        t = t0 + k * DT
        commanded = A0 * math.sin(OMEGA * t)
        if not stalled_from <= t < stalled_to:
            held = commanded
        out.append((t, check.update(t, commanded, held, running)))
    return out


def test_a_motor_that_follows_is_never_a_stall():
    check = FollowingCheck()
    assert all(s is None for _, s in _run(check, 0.0, 20.0))


def test_a_stall_is_reported_while_it_lasts_and_its_length_when_it_ends():
    check = FollowingCheck(FollowingConfig(window_s=1.0))
    out = _run(check, 0.0, 20.0, stalled_from=5.0, stalled_to=12.0)
    stalls = [(t, s) for t, s in out if s is not None]
    first_t, first = stalls[0]
    assert not first.ended
    assert 5.0 <= first_t <= 5.0 + 1.0 + DT  # seen within a window
    assert first.start_s == pytest.approx(5.0, abs=1.0 + DT)
    assert first.read_range_rad < 0.2 * first.commanded_range_rad
    ended = [s for _, s in stalls if s.ended]
    assert len(ended) == 1
    assert ended[0].length_s == pytest.approx(7.0, abs=1.0 + DT)  # 5 s to 12 s
    # Once it follows again there is nothing to report.
    assert all(s is None for t, s in out if t > 13.5)


def test_nothing_is_judged_outside_a_run_nor_on_a_tiny_command():
    assert all(s is None for _, s in _run(FollowingCheck(), 0.0, 10.0, stalled_from=0.0,
                                          running=False))
    tiny = FollowingCheck(FollowingConfig(min_range_rad=1.0))  # 0.87 rad peak to peak
    assert all(s is None for _, s in _run(tiny, 0.0, 10.0, stalled_from=0.0))


def test_thresholds_must_be_finite_and_positive():
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="window_s"):
            FollowingConfig(window_s=bad)
