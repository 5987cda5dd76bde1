"""A batch of primary samples pairs as the same samples added one by one do."""

import numpy as np
import pytest

from robochlam_nodes.compare.sync import ApproximateTimeSynchronizer


def _streams(rng, case):
    """(kind, t, value) events: 'p' batches of 20 primaries at 1 kHz, 's' secondaries at 100 Hz."""
    t_p = 1e-3 * np.arange(4000, dtype=float)
    t_s = 1e-2 * np.arange(400, dtype=float) + rng.uniform(-2e-3, 2e-3, 400)
    t_s.sort()
    if case == "equal stamps":
        t_s = np.round(t_s, 2)  # several secondaries share stamps, and with primaries
        t_p = np.round(t_p, 2)
    if case == "ties":  # binary fractions: each batch's newest primary exactly midway between
        # two secondaries
        t_p = (np.arange(4000, dtype=float) + 6.0) / 1024
        t_s = 10.0 * np.arange(400, dtype=float) / 1024
    if case == "secondary stalls":
        t_s = t_s[(t_s < 10.0) | (t_s > 20.0)]
    if case == "secondary leads":
        t_s = t_s + 0.05
    if case == "out of order":
        t_p[137::400] -= 0.003
    events = [("p", t_p[i:i + 20], rng.standard_normal(t_p[i:i + 20].size))
              for i in range(0, t_p.size, 20)]
    events += [("s", np.array([t]), np.array([float(i)])) for i, t in enumerate(t_s)]
    # Arrival order: a batch 20-40 ms after its newest stamp (the gauge collects 20 ms), a
    # secondary 0-30 ms after its stamp: batches come both behind and ahead of the secondaries.
    lag = rng.uniform(0.0, 0.03, len(events)) + np.array([0.02 if e[0] == "p" else 0.0
                                                          for e in events])
    order = np.argsort([e[1][-1] + lag[i] for i, e in enumerate(events)], kind="stable")
    return [events[i] for i in order]


@pytest.mark.parametrize("case", ["steady", "equal stamps", "ties", "secondary stalls",
                                  "secondary leads", "out of order"])
@pytest.mark.parametrize("tolerance_s, max_buffer", [(0.006, 1024), (0.002, 1024), (0.01, 30)])
def test_a_batch_pairs_and_counts_as_its_samples_added_one_by_one(rng, case, tolerance_s,
                                                                   max_buffer):
    one = ApproximateTimeSynchronizer(tolerance_s, max_buffer)
    batch = ApproximateTimeSynchronizer(tolerance_s, max_buffer)
    newest_one = newest_batch = None
    for kind, t, v in _streams(rng, case):
        if kind == "s":
            for sync in (one, batch):
                pairs = sync.add_secondary(float(t[0]), float(v[0]))
                if pairs:
                    if sync is one:
                        newest_one = pairs[-1]
                    else:
                        newest_batch = pairs[-1]
            continue
        for tk, vk in zip(t.tolist(), v.tolist(), strict=True):
            pairs = one.add_primary(tk, vk)
            if pairs:
                newest_one = pairs[-1]
        pair = batch.add_primaries(t, v)
        if pair is not None:
            newest_batch = pair
        assert newest_batch == newest_one
        assert batch.stats == one.stats and batch.buffered == one.buffered
    assert one.stats.matched > 0
