"""The Comparator's results depend on the stamps, not on how the streams interleave on arrival.

A node may hand the core a stream's samples late and in bursts (taken from a queue by a timer)
instead of one callback per sample: the windows, pairs and period means must come out the same.
What does depend on arrival is named in the last test: a reset (time going backwards) clears
every window at the moment it arrives.
"""

from __future__ import annotations

import math

import numpy as np

from robochlam_nodes.compare.comparator import Comparator, ComparatorConfig

OMEGA = 2 * math.pi / 0.8  # 0.8 s period


def _streams(rng, t0=10.0, periods=8.0):
    """(kind, stamp, value) of one run in stamp order: 'a' actuation phase and 'p' predicted
    thrust at 50 Hz, 'm' measured thrust at about 400 Hz (uneven stamps)."""
    events = []
    for t in t0 + np.arange(0.0, periods * 0.8, 1.0 / 50.0):
        phase = (OMEGA * (t - t0)) % (2 * math.pi)
        events.append(("a", float(t), phase))
        events.append(("p", float(t), 1.0e-3 + 4e-4 * math.sin(2 * phase)))
    for t in t0 + np.sort(rng.uniform(0.0, periods * 0.8, int(periods * 0.8 * 400))):
        force = 1.1e-3 + 4e-4 * math.sin(2 * OMEGA * (t - t0)) + 1e-5 * rng.normal()
        events.append(("m", float(t), force))
    return sorted(events, key=lambda e: e[1])


def _arrival(rng, events, late_s):
    """The events in an order they may arrive in: each kind up to ``late_s[kind]`` late, every
    stream in its own order."""
    arrival, last = [], {}
    for k, (kind, t, value) in enumerate(events):
        t_arrive = max(t + rng.uniform(0.0, late_s.get(kind, 0.0)), last.get(kind, -math.inf))
        last[kind] = t_arrive
        arrival.append((t_arrive, k, (kind, t, value)))
    return [event for _, _, event in sorted(arrival)]


def _feed(events, config=None):
    comp = Comparator(config or ComparatorConfig(settle_periods=1.0))
    for kind, t, value in events:
        if kind == "a":
            comp.on_actuation(t, value, OMEGA, 0.4)
        elif kind == "p":
            comp.on_predicted(t, value)
        else:
            comp.on_measured(t, value)
    return comp


def test_residuals_and_counters_are_those_of_stamp_order_whatever_the_arrival(rng):
    events = _streams(rng)
    in_order = _feed(events)
    expected = in_order.residuals(0.0)
    assert expected.cycles >= 5 and expected.measured_force_n is not None
    for late_s in ({"m": 0.05}, {"m": 0.5}, {"p": 0.3}, {"a": 0.3, "p": 0.3}, {"m": 0.3, "a": 0.1},
                   {"m": 0.0, "a": 2.0}):
        late = _feed(_arrival(rng, events, late_s))
        assert late.residuals(0.0) == expected, f"late by up to {late_s}"
        assert late.stats == in_order.stats, f"late by up to {late_s}"


def test_a_reset_clears_the_windows_when_it_arrives():
    # A second run starts over at the same stamps: the first stream to show it resets every
    # window. Measured samples of the first run that arrive after that start the new windows
    # and, when the second run's measured samples go back in time, reset them once more.
    rng = np.random.default_rng(5)
    first, second = _streams(rng, periods=3.0), _streams(rng, periods=3.0)
    assert _feed(first + second).stats.resets == 1
    tail = [e for e in first if e[0] == "m"][-5:]
    head = [e for e in first if e not in tail]
    assert _feed(head + second[:10] + tail + second[10:]).stats.resets == 2
