"""The live fit's window takes a batch of measured thrust as it takes each of its samples."""

import math

import numpy as np
import pytest

from robochlam_nodes.analysis.tail import paper_tail
from robochlam_nodes.fit.live import LiveConfig, LiveEstimator

OMEGA, AMPLITUDE = 1.31, 0.435


def _fed(batched: bool, stamps: np.ndarray, lead_s: float = 0.0) -> LiveEstimator:
    """The actuation at 50 Hz (``lead_s`` ahead of the thrust), the thrust in 20-sample batches."""
    est = LiveEstimator(paper_tail(), LiveConfig())
    rng = np.random.default_rng(1)
    force = 1.7e-3 + 1e-4 * rng.standard_normal(stamps.size)
    for start in range(0, stamps.size, 20):
        t_act = float(stamps[start]) + lead_s
        est.on_actuation(t_act, (OMEGA * t_act) % (2 * math.pi), OMEGA, AMPLITUDE, True)
        t, f = stamps[start:start + 20], force[start:start + 20]
        if batched:
            est.on_thrust_batch(t, f)
        else:
            for tk, fk in zip(t.tolist(), f.tolist(), strict=True):
                est.on_thrust(tk, fk)
    return est


@pytest.mark.parametrize("case", ["steady", "thrust 1.5 s behind", "time goes back", "ragged"])
def test_a_batch_leaves_the_window_as_its_samples_one_by_one_do(case):
    stamps = 1e-3 * np.arange(30_000, dtype=float)
    lead = 1.5 if case == "thrust 1.5 s behind" else 0.0
    if case == "time goes back":  # a looping replay: the stamps restart 20 s back mid-window
        stamps[20_000:] -= 20.0  # at a batch boundary: the first sample of a batch resets
    if case == "ragged":  # stamps out of order inside batches
        stamps[5::97] -= 0.004
    one, batch = _fed(False, stamps, lead), _fed(True, stamps, lead)
    assert list(batch._thrust) == list(one._thrust)
    assert list(batch._act) == list(one._act)
    a, b = one.data(), batch.data()
    assert (len(a.conditions), a.notes) == (len(b.conditions), b.notes)
