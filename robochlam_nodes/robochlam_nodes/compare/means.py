"""Period means over whole cycles and the uncertainty of the mean.

The mean of a signal over a cycle is its time average, the integral of the piecewise-linear
interpolant of the samples over [t_start, t_end) divided by the cycle length (so uneven sample
spacing does not bias it). The mean over several cycles is the average of the cycle means.

Uncertainty of the mean (one standard deviation): the standard error of the cycle means,
``std(cycle means, ddof=1) / sqrt(n)``, combined in quadrature with a systematic part that does
not average down, e.g. the strain gauge's no-load (zero) uncertainty, which the paper gives as
the source of its error bars. With a single cycle only the systematic part is known.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robochlam_nodes.compare.cycles import Cycle
from robochlam_nodes.compare.errors import CompareError

# A cycle is usable if the samples cover at least this fraction of it; a spacing between two
# samples longer than the rest (1 - MIN_COVERAGE) is a gap, not covered.
MIN_COVERAGE = 0.9


@dataclass(frozen=True, slots=True)
class PeriodMean:
    """Mean of a signal over whole cycles.

    Attributes:
        mean: Average of the cycle means (signal unit, e.g. N).
        uncertainty: One standard deviation of ``mean`` (same unit).
        cycles: Number of cycles averaged.
        cycle_means: Each cycle's mean.
    """

    mean: float
    uncertainty: float
    cycles: int
    cycle_means: tuple[float, ...]


def covered_s(t_s: np.ndarray, t0: float, t1: float) -> float:
    """Time of [t0, t1] the sorted samples ``t_s`` cover [s].

    The span from the first to the last sample inside the interval, less every spacing between
    two samples longer than ``(1 - MIN_COVERAGE) * (t1 - t0)``: a stream that stopped for that
    long (samples lost, a simulation that dropped time) has a gap there, which the linear
    interpolant would fill with a straight line that is no measurement.
    """
    t = np.asarray(t_s, dtype=float)
    if t.size < 2 or not t1 > t0:
        return 0.0
    lo = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(t, t1, side="left")) + 1, t.size)
    inside = np.clip(t[lo:hi], t0, t1)
    spacing = np.diff(inside)
    gaps = spacing[spacing > (1.0 - MIN_COVERAGE) * (t1 - t0)]
    return max(float(inside[-1] - inside[0] - gaps.sum()), 0.0)


def covered_cycles(t_s: np.ndarray, cycles: Sequence[Cycle],
                   settle_periods: float = 0.0) -> list[Cycle]:
    """The cycles the sorted samples ``t_s`` cover (:func:`covered_s`, ``MIN_COVERAGE``).

    A cycle with a gap is left out, and so are the cycles that start less than
    ``settle_periods`` cycles after the gap ends: what follows a gap may be a transient (a
    virtual rig that dropped simulated time restarts its tail at rest), as after a start.
    """
    t = np.asarray(t_s, dtype=float)
    out: list[Cycle] = []
    resumed: float | None = None  # first sample after the newest gap [s]
    for c in cycles:
        if covered_s(t, c.t_start_s, c.t_end_s) < MIN_COVERAGE * c.duration_s:
            lo = int(np.searchsorted(t, c.t_start_s))
            hi = int(np.searchsorted(t, c.t_end_s, side="right"))
            inside = t[max(lo - 1, 0) : min(hi + 1, t.size)]
            spacing = np.diff(inside)
            resumed = (float(inside[int(np.argmax(spacing)) + 1]) if spacing.size
                       else c.t_end_s)
            continue
        if resumed is not None and c.t_start_s < resumed + settle_periods * c.duration_s:
            continue
        out.append(c)
    return out


def interval_mean(t_s: np.ndarray, values: np.ndarray, t0: float, t1: float) -> float:
    """Time average of the piecewise-linear interpolant of (t_s, values) over [t0, t1].

    Raises:
        CompareError: If t1 <= t0 or the samples cover less than 90 % of the interval (a gap
            inside it counts as not covered, see :func:`covered_s`).
    """
    if not t1 > t0:
        raise CompareError(f"interval end {t1} s must be after its start {t0} s")
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.size < 2:
        raise CompareError(f"need >= 2 samples for a mean over [{t0}, {t1}] s, got {t.size}")
    covered = covered_s(t, t0, t1)
    if covered < MIN_COVERAGE * (t1 - t0):
        raise CompareError(
            f"samples cover {covered:.3g} s of the {t1 - t0:.3g} s interval "
            f"[{t0:.6g}, {t1:.6g}] s"
        )
    inside = (t > t0) & (t < t1)
    tt = np.concatenate(([t0], t[inside], [t1]))
    vv = np.concatenate(([np.interp(t0, t, v)], v[inside], [np.interp(t1, t, v)]))
    return float(np.trapezoid(vv, tt) / (t1 - t0))


def cycle_means(t_s: np.ndarray, values: np.ndarray, cycles: Sequence[Cycle]) -> np.ndarray:
    """Mean of the signal over each cycle (see :func:`interval_mean`)."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    out = np.empty(len(cycles))
    for k, cycle in enumerate(cycles):
        lo = max(int(np.searchsorted(t, cycle.t_start_s)) - 1, 0)
        hi = min(int(np.searchsorted(t, cycle.t_end_s)) + 1, t.size)
        out[k] = interval_mean(t[lo:hi], v[lo:hi], cycle.t_start_s, cycle.t_end_s)
    return out


def combine_cycle_means(
    means: Sequence[float] | np.ndarray, systematic_sigma: float = 0.0
) -> PeriodMean:
    """Average cycle means and give the uncertainty of the average.

    Args:
        means: One mean per whole cycle (at least one).
        systematic_sigma: Uncertainty that does not average down (>= 0), same unit.

    Returns:
        The mean and sqrt(sem^2 + systematic^2), sem = std(ddof=1)/sqrt(n) (0 for n = 1).
    """
    m = np.asarray(means, dtype=float)
    if m.size == 0:
        raise CompareError("no whole settled cycle to average")
    if not (math.isfinite(systematic_sigma) and systematic_sigma >= 0.0):
        raise ValueError(f"systematic_sigma must be >= 0, got {systematic_sigma}")
    sem = float(np.std(m, ddof=1) / math.sqrt(m.size)) if m.size > 1 else 0.0
    return PeriodMean(
        mean=float(np.mean(m)),
        uncertainty=math.hypot(sem, systematic_sigma),
        cycles=int(m.size),
        cycle_means=tuple(float(x) for x in m),
    )


def period_mean(
    t_s: np.ndarray,
    values: np.ndarray,
    cycles: Sequence[Cycle],
    systematic_sigma: float = 0.0,
) -> PeriodMean:
    """Mean of a sampled signal over whole cycles, with its uncertainty."""
    return combine_cycle_means(cycle_means(t_s, values, cycles), systematic_sigma)


def relative_residual(measured: float, predicted: float) -> float | None:
    """(measured - predicted) / |predicted| (None when the prediction is exactly zero)."""
    if predicted == 0.0:
        return None
    return (measured - predicted) / abs(predicted)
