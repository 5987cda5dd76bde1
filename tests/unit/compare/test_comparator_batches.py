"""The comparator takes a batch of measured thrust as it takes each of its samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.compare.comparator import Comparator, ComparatorConfig

OMEGA, AMP, MEAN = 2.0, 0.435, 1.6e-3


def _force(phase: float) -> float:
    return MEAN + 1.2e-3 * math.sin(2 * phase + 0.7)


def _run(batched: bool, case: str, rng: np.random.Generator) -> list[tuple]:
    """40 s: actuation and prediction at 100 Hz, the measurement at 1 kHz in batches of 20."""
    comp = Comparator(ComparatorConfig(tolerance_s=0.02))
    t_m = 10.0 + 1e-3 * np.arange(40_000, dtype=float)
    if case == "gaps":  # a 0.3 s silence, and one inside a batch
        t_m = t_m[((t_m < 20.0) | (t_m > 20.3)) & ((t_m < 30.0105) | (t_m > 30.2))]
    if case == "time goes back":  # a replay restarting 25 s back, at a batch boundary and inside
        t_m[20_000:] -= 25.0
        t_m[30_010:] -= 1.0
    if case == "out of order":
        t_m[77::500] -= 0.0005
    f_m = np.array([_force((OMEGA * t) % (2 * math.pi)) for t in t_m]) * 1.1
    f_m += rng.normal(0.0, 5e-5, t_m.size)
    if case == "non-finite":
        f_m[1234] = math.nan
    t_a = 10.0 + 1e-2 * np.arange(4_000, dtype=float)
    # Arrival: a batch 20 ms after its newest sample (the gauge collects 20 ms), the actuation
    # and prediction 4 ms after their stamp.
    events = [(float(t_m[min(i + 19, t_m.size - 1)]) + 0.02, 1, i)
              for i in range(0, t_m.size, 20)]
    events += [(float(t) + 0.004, 0, k) for k, t in enumerate(t_a)]
    events.sort()
    out = []
    for _, kind, i in events:
        if kind == 0:
            t = float(t_a[i])
            phase = (OMEGA * t) % (2 * math.pi)
            comp.on_actuation(t, phase, OMEGA, AMP)
            comp.on_predicted(t, _force(phase))
            continue
        t, f = t_m[i:i + 20], f_m[i:i + 20]
        if batched:
            comp.on_measured_batch(t, f)
        else:
            for tk, fk in zip(t.tolist(), f.tolist(), strict=True):
                comp.on_measured(tk, fk)
        r = comp.residuals(float(t[-1]))
        out.append((r, comp.stats))
    return out


@pytest.mark.slow  # 40 s of streams fed twice per case: about 8 s in all
@pytest.mark.parametrize("case", ["steady", "gaps", "time goes back", "out of order",
                                  "non-finite"])
def test_a_batch_leaves_residuals_and_counters_as_its_samples_one_by_one_do(rng, case):
    seed = int(rng.integers(1 << 30))
    one = _run(False, case, np.random.default_rng(seed))
    batch = _run(True, case, np.random.default_rng(seed))
    assert len(one) == len(batch)
    for a, b in zip(one, batch, strict=True):
        assert a == b
    assert max(r.cycles for r, _ in one) >= 2  # the streams made cycles to compare
