"""Approximate-time synchronizer: nearest pairing in tolerance, bounded buffers, counted drops."""

from __future__ import annotations

import bisect

import numpy as np
import pytest

from robochlam_nodes.compare.sync import ApproximateTimeSynchronizer


def test_each_primary_pairs_with_the_nearest_secondary_within_tolerance():
    # exact binary fractions: secondary at 8 Hz, primary at 32 Hz, tolerance half a step
    sync: ApproximateTimeSynchronizer[str, str] = ApproximateTimeSynchronizer(0.0625)
    pairs = []
    for k in range(10):  # 0 .. 1.125 s
        pairs += sync.add_secondary(0.125 * k, f"s{k}")
    for k in range(40):  # 0 .. 1.21875 s, arriving after the secondary samples
        pairs += sync.add_primary(k / 32, f"p{k}")
    assert len(pairs) == 36  # primaries from 1.125 s on wait for a later secondary sample
    for pair in pairs:
        assert abs(pair.t_primary - pair.t_secondary) <= 0.0625
        offset = pair.t_primary / 0.125 - round(pair.t_primary / 0.125)
        if abs(offset) != 0.5:  # not a tie: the nearest one
            assert pair.secondary == f"s{round(pair.t_primary / 0.125)}"


def test_primary_waits_for_a_possibly_nearer_secondary():
    sync: ApproximateTimeSynchronizer[int, int] = ApproximateTimeSynchronizer(0.1)
    assert sync.add_secondary(0.0, 0) == []
    assert sync.add_primary(0.08, 1) == []  # a secondary at 0.1 would be nearer
    (pair,) = sync.add_secondary(0.1, 2)
    assert (pair.primary, pair.secondary) == (1, 2)


def test_primary_without_partner_is_counted_unmatched():
    sync: ApproximateTimeSynchronizer[int, int] = ApproximateTimeSynchronizer(0.01)
    sync.add_secondary(0.0, 0)
    sync.add_primary(0.5, 1)
    assert sync.add_secondary(1.0, 2) == []
    assert sync.stats.unmatched == 1 and sync.stats.matched == 0


def test_buffers_stay_bounded_and_overflow_is_counted():
    sync: ApproximateTimeSynchronizer[int, int] = ApproximateTimeSynchronizer(0.01, max_buffer=8)
    for k in range(1000):  # no secondary ever arrives
        sync.add_primary(k * 1e-3, k)
        assert sync.buffered[0] <= 8
    assert sync.stats.overflow == 1000 - 8
    for k in range(100):
        sync.add_secondary(2.0 + k, k)
        assert sync.buffered[1] <= 8


def test_out_of_order_samples_are_ignored_and_reset_clears():
    sync: ApproximateTimeSynchronizer[int, int] = ApproximateTimeSynchronizer(0.01)
    sync.add_primary(1.0, 1)
    sync.add_primary(0.5, 2)
    assert sync.stats.out_of_order == 1
    sync.reset()
    assert sync.buffered == (0, 0)
    sync.add_primary(0.5, 3)  # accepted after a reset
    assert sync.buffered == (1, 0)


def test_invalid_parameters_are_refused():
    with pytest.raises(ValueError, match="tolerance_s"):
        ApproximateTimeSynchronizer(-1.0)
    with pytest.raises(ValueError, match="max_buffer"):
        ApproximateTimeSynchronizer(0.1, max_buffer=0)


def _nearest(secondary: list[float], t_p: float, tolerance_s: float) -> int | None:
    """Index of the partner of t_p: of the last secondary at or before it (the last of equal
    stamps) and the first after it, the nearer within the tolerance, the one before on a tie
    (None: no partner)."""
    k = bisect.bisect_right(secondary, t_p)
    candidates = [i for i in (k - 1, k) if 0 <= i < len(secondary)]
    best = min(candidates, key=lambda i: abs(secondary[i] - t_p))
    return best if abs(secondary[best] - t_p) <= tolerance_s else None


def test_pairs_depend_on_the_stamps_not_on_how_the_two_streams_interleave(rng):
    # stamps on a 1 ms grid: ties and equal stamps happen
    primary = np.round(1.0 + np.cumsum(rng.choice([0.0, 1e-3, 2e-3], 2000)), 3).tolist()
    secondary = np.round(1.0 + np.cumsum(rng.choice([0.0, 1e-2, 2e-2], 150)), 3).tolist()
    tolerance_s = 4e-3
    expected = {}
    for k, t_p in enumerate(primary):
        if secondary[-1] > t_p:  # decided: the secondary stream went past it
            expected[k] = _nearest(secondary, t_p, tolerance_s)
    for lead_s in (0.0, 0.05, -0.05, 5.0, -5.0):  # either stream ahead, or all of one first
        sync: ApproximateTimeSynchronizer[int, int] = ApproximateTimeSynchronizer(
            tolerance_s, max_buffer=4096)
        pairs, i, j = [], 0, 0
        while i < len(primary) or j < len(secondary):
            if j < len(secondary) and (i == len(primary) or secondary[j] <= primary[i] + lead_s):
                pairs += sync.add_secondary(secondary[j], j)
                j += 1
            else:
                pairs += sync.add_primary(primary[i], i)
                i += 1
        assert {p.primary: p.secondary for p in pairs} == {
            k: s for k, s in expected.items() if s is not None}, f"lead {lead_s} s"
        assert sync.stats.unmatched == sum(s is None for s in expected.values())
