"""Actuation cycles from the phase: a wrap 2 pi -> 0 of the actuation phase marks a cycle.

The phase is omega t + phase_rad of the base angle a0 sin(phase), wrapped to [0, 2 pi)
(robochlam_msgs/Actuation.phase). A wrap is a drop of more than pi between consecutive samples;
its time is interpolated linearly in the unwrapped phase. Whole cycles run from one wrap to the
next. Transients are excluded by the settle parameter: a cycle counts only if it starts at least
``settle_periods`` periods (default two, as the paper observed) after the actuation started,
i.e. after the last sample before the condition's first (the start lies between them).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
SETTLE_SLACK = 1e-3


@dataclass(frozen=True, slots=True)
class Cycle:
    """One whole actuation cycle [t_start_s, t_end_s) [s]."""

    t_start_s: float
    t_end_s: float

    @property
    def duration_s(self) -> float:
        """Cycle length [s]."""
        return self.t_end_s - self.t_start_s


def _wrap_time(t0: float, p0: float, t1: float, p1: float) -> float:
    span = p1 + TWO_PI - p0
    frac = (TWO_PI - p0) / span if span > 0.0 else 0.0
    return t0 + min(max(frac, 0.0), 1.0) * (t1 - t0)


def wrap_times(t_s: np.ndarray, phase_rad: np.ndarray) -> np.ndarray:
    """Times [s] at which the wrapped phase passes 2 pi -> 0.

    Args:
        t_s: Sample times [s], increasing, shape (K,).
        phase_rad: Actuation phase wrapped to [0, 2 pi), shape (K,).

    Returns:
        The interpolated wrap times, increasing.
    """
    t = np.asarray(t_s, dtype=float)
    p = np.mod(np.asarray(phase_rad, dtype=float), TWO_PI)
    if t.shape != p.shape or t.ndim != 1:
        raise ValueError(f"t_s and phase_rad must be 1-D of one length, got {t.shape}, {p.shape}")
    idx = np.flatnonzero(np.diff(p) < -math.pi)
    return np.array([_wrap_time(t[i], p[i], t[i + 1], p[i + 1]) for i in idx], dtype=float)


def settled_cycles(
    wraps_s: np.ndarray,
    start_s: float,
    period_s: float,
    settle_periods: float = 2.0,
) -> list[Cycle]:
    """Whole cycles between consecutive wraps that start after the settle time.

    Args:
        wraps_s: Wrap times [s], increasing.
        start_s: When the actuation (or the condition) started [s].
        period_s: Actuation period 2 pi / omega [s], > 0.
        settle_periods: Periods excluded as transients after ``start_s`` (>= 0).

    Returns:
        The cycles with ``t_start_s >= start_s + settle_periods * period_s``.
    """
    if not period_s > 0.0:
        raise ValueError(f"period_s must be > 0 s, got {period_s}")
    if not settle_periods >= 0.0:
        raise ValueError(f"settle_periods must be >= 0, got {settle_periods}")
    settle_end = start_s + settle_periods * period_s
    w = np.asarray(wraps_s, dtype=float)
    # A slack of 0.1 % of a period, so that a wrap at the settle time (phase 0 at the start, with
    # a fitted frequency or interpolated wrap times) counts.
    slack = SETTLE_SLACK * period_s
    return [Cycle(float(a), float(b)) for a, b in itertools.pairwise(w)
            if a >= settle_end - slack]


class CycleTracker:
    """Streaming cycle detection from (t, phase) samples with a settle time.

    Args:
        settle_periods: Periods excluded after each (re)start (>= 0).
        condition_tolerance: Relative change of omega or amplitude that starts a new condition
            (the settle time restarts).
    """

    def __init__(self, settle_periods: float = 2.0, condition_tolerance: float = 0.01) -> None:
        if not settle_periods >= 0.0:
            raise ValueError(f"settle_periods must be >= 0, got {settle_periods}")
        if not condition_tolerance > 0.0:
            raise ValueError(f"condition_tolerance must be > 0, got {condition_tolerance}")
        self.settle_periods = float(settle_periods)
        self.condition_tolerance = float(condition_tolerance)
        self.reset()

    def reset(self) -> None:
        """Forget the history; the next sample starts a new actuation."""
        self._idle_t: float | None = None
        self._start: float | None = None
        self._last: tuple[float, float] | None = None
        self._last_wrap: float | None = None
        self._omega: float | None = None
        self._amplitude: float | None = None

    def idle(self, t_s: float) -> None:
        """A sample at ``t_s`` [s] with the actuator not running: forget the history.

        Its time is kept: the next condition starts at most this early, as in
        :func:`robochlam_nodes.analysis.conditions.conditions_from_actuation`.
        """
        self.reset()
        self._idle_t = float(t_s)

    @property
    def start_s(self) -> float | None:
        """Start of the current condition [s] (None before the first sample)."""
        return self._start

    @property
    def omega_rad_s(self) -> float | None:
        """Angular frequency of the current condition [rad/s]."""
        return self._omega

    @property
    def amplitude_rad(self) -> float | None:
        """Amplitude of the current condition [rad]."""
        return self._amplitude

    def settled(self, t_s: float) -> bool:
        """True once the settle time of the current condition has passed at ``t_s``."""
        if self._start is None or self._omega is None:
            return False
        return t_s >= self._start + self.settle_periods * TWO_PI / self._omega

    def update(
        self, t_s: float, phase_rad: float, omega_rad_s: float, amplitude_rad: float
    ) -> tuple[Cycle | None, bool]:
        """Feed one actuation sample.

        Returns:
            (cycle, new_condition): the settled whole cycle closed by this sample, if any, and
            whether this sample started a new condition (first sample, omega or amplitude
            changed beyond the tolerance, or time went backwards).
        """
        if not (math.isfinite(t_s) and math.isfinite(phase_rad)):
            raise ValueError(f"t_s and phase_rad must be finite, got {t_s}, {phase_rad}")
        if not omega_rad_s > 0.0:
            raise ValueError(f"omega_rad_s must be > 0 rad/s, got {omega_rad_s}")
        phase = phase_rad % TWO_PI
        previous_t = self._last[0] if self._last is not None else self._idle_t
        new = (
            self._start is None
            or self._last is None
            or t_s < self._last[0]
            or self._changed(self._omega, omega_rad_s)
            or self._changed(self._amplitude, amplitude_rad)
        )
        if new:
            self.reset()
            # The condition began between the previous sample and this one: it starts at the
            # previous one, unless that is a period or more before (or after: time went back).
            early = previous_t is not None and 0.0 <= t_s - previous_t < TWO_PI / omega_rad_s
            self._start = previous_t if early and previous_t is not None else t_s
            self._omega = omega_rad_s
            self._amplitude = amplitude_rad
            self._last = (t_s, phase)
            return None, True
        assert self._last is not None and self._start is not None
        t0, p0 = self._last
        self._last = (t_s, phase)
        if phase - p0 >= -math.pi:
            return None, False
        wrap = _wrap_time(t0, p0, t_s, phase)
        previous, self._last_wrap = self._last_wrap, wrap
        if previous is None:
            return None, False
        settle_end = self._start + self.settle_periods * TWO_PI / omega_rad_s
        if previous < settle_end - SETTLE_SLACK * TWO_PI / omega_rad_s:
            return None, False
        return Cycle(previous, wrap), False

    def _changed(self, old: float | None, new: float) -> bool:
        if old is None:
            return True
        return abs(new - old) > self.condition_tolerance * max(abs(old), 1e-12)
