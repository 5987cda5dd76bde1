"""The live fit's conditions carry the base-angle harmonics the actuation reported."""

import math

import numpy as np

from robochlam_nodes.analysis.tail import paper_tail
from robochlam_nodes.fit.live import LiveConfig, LiveEstimator
from robochlam_nodes.rig.actuation import yoke_harmonics

OMEGA, AMPLITUDE = 1.31, 0.435


def _window(harmonics=()):
    """40 s of a steady actuation (50 Hz) and a noisy 1.7 mN thrust (1 kHz), in time order."""
    est = LiveEstimator(paper_tail(), LiveConfig())
    rng = np.random.default_rng(0)
    for k in range(40_000):
        t = 1e-3 * k
        if k % 20 == 0:
            est.on_actuation(t, (OMEGA * t) % (2 * math.pi), OMEGA, AMPLITUDE, True, harmonics)
        est.on_thrust(t, 1.7e-3 + 1e-4 * float(rng.standard_normal()))
    return est.data()


def test_a_yoke_drives_conditions_carry_its_harmonics_into_the_fit_scene():
    data = _window(tuple(yoke_harmonics(AMPLITUDE, 5)))
    assert data.conditions, data.notes
    act = data.conditions[0].actuation()
    assert abs(act.amplitude_rad / (2 * math.tan(AMPLITUDE / 2)) - 1) < 1e-6
    assert len(act.odd_harmonics_rad) == 2  # k = 3, 5 as reported
    # A sinusoidal drive (no harmonics): the scene is the sinusoid of the amplitude.
    sine = _window().conditions[0].actuation()
    assert sine.is_sinusoidal and sine.amplitude_rad == AMPLITUDE
