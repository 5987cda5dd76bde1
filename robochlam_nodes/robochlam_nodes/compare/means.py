"""Period means over whole cycles and the uncertainty of the mean.

The mean of a signal over a cycle is its time average, the integral of the piecewise-linear
interpolant of the samples over [t_start, t_end) divided by the cycle length (so uneven sample
spacing does not bias it). The mean over several cycles is the average of the cycle means.

Uncertainty of the mean (one standard deviation): a statistical part combined in quadrature with
a systematic part that does not average down, e.g. the strain gauge's no-load (zero)
uncertainty, which the paper gives as the source of its error bars.

The statistical part, by default, is the standard error of the cycle means,
``std(cycle means, ddof=1) / sqrt(n)`` (with a single cycle it is unknown: 0). For a measured
signal (``sample_noise=True``; the live comparator always) it comes from the samples' own
noise instead, which is known even for one cycle and is not itself a three-point estimate: in
each cycle the samples are fitted by a constant, a linear trend and up to ``NOISE_HARMONICS``
harmonics of the cycle phase (:func:`cycle_noise`); the pooled residual variance
``sigma^2 = sum rss / sum dof`` is the per-sample noise, and the average of the n cycle means
(cycle k holding m_k samples) has ``sqrt(sum_k sigma^2 / m_k) / n``. If the cycle means scatter
more than that noise allows (chi^2 of the cycle means with n - 1 degrees of freedom,
p < ``SCATTER_P_MIN``: noise correlated over a cycle, or a signal that is not steady), the
standard error of the cycle means is used when it is the larger, and
``PeriodMean.scatter_exceeds_noise`` says so.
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
#: Harmonics of the cycle phase in the waveform the sample noise is measured about.
NOISE_HARMONICS = 8
#: p-value of the cycle means' scatter below which it is taken as real (module docstring).
SCATTER_P_MIN = 0.01


@dataclass(frozen=True, slots=True)
class PeriodMean:
    """Mean of a signal over whole cycles.

    Attributes:
        mean: Average of the cycle means (signal unit, e.g. N).
        uncertainty: One standard deviation of ``mean`` (same unit):
            ``hypot(statistical, systematic)``.
        cycles: Number of cycles averaged.
        cycle_means: Each cycle's mean.
        statistical: Statistical part of ``uncertainty`` (module docstring).
        systematic: Systematic part of ``uncertainty``.
        samples: Samples inside the cycles (0 without their noise).
        noise_sigma: Per-sample noise measured about the cycles' waveforms (None without).
        scatter_p_value: Probability of a cycle-mean scatter at least as large as observed
            given ``noise_sigma`` (None with one cycle or without ``noise_sigma``).
        scatter_exceeds_noise: The cycle means scatter beyond the sample noise
            (p < SCATTER_P_MIN).
    """

    mean: float
    uncertainty: float
    cycles: int
    cycle_means: tuple[float, ...]
    statistical: float = 0.0
    systematic: float = 0.0
    samples: int = 0
    noise_sigma: float | None = None
    scatter_p_value: float | None = None
    scatter_exceeds_noise: bool = False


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


@dataclass(frozen=True, slots=True)
class CycleNoise:
    """The residual of one cycle's samples about their fitted waveform (:func:`cycle_noise`).

    Attributes:
        rss: Residual sum of squares (signal unit squared).
        dof: Samples minus fitted coefficients (>= 1).
        samples: Samples inside the cycle.
    """

    rss: float
    dof: int
    samples: int


def cycle_noise(t_s: np.ndarray, values: np.ndarray, cycle: Cycle,
                harmonics: int = NOISE_HARMONICS) -> CycleNoise | None:
    """Residual of the samples inside ``cycle`` about a constant, a trend and harmonics.

    The number of harmonics is lowered (to no fewer than two) when the cycle holds fewer than
    twice the coefficients; with fewer samples still the cycle tells nothing about the noise.

    Returns:
        The residual, or None without enough samples.
    """
    t = np.asarray(t_s, dtype=float)
    sel = (t >= cycle.t_start_s) & (t < cycle.t_end_s)
    m = int(np.count_nonzero(sel))
    h = min(harmonics, (m // 2 - 2) // 2)
    if h < 2:
        return None
    ph = 2.0 * math.pi * (t[sel] - cycle.t_start_s) / cycle.duration_s
    cols = [np.ones_like(ph), ph / math.pi - 1.0]
    for k in range(1, h + 1):
        cols.extend((np.cos(k * ph), np.sin(k * ph)))
    design = np.column_stack(cols)
    v = np.asarray(values, dtype=float)[sel]
    coef, *_ = np.linalg.lstsq(design, v, rcond=None)
    resid = v - design @ coef
    return CycleNoise(float(resid @ resid), m - design.shape[1], m)


def combine_cycle_means(
    means: Sequence[float] | np.ndarray,
    systematic_sigma: float = 0.0,
    noise: Sequence[CycleNoise | None] | None = None,
) -> PeriodMean:
    """Average cycle means and give the uncertainty of the average (module docstring).

    Args:
        means: One mean per whole cycle (at least one).
        systematic_sigma: Uncertainty that does not average down (>= 0), same unit.
        noise: Per cycle, its samples' residual (:func:`cycle_noise`; None for a cycle without
            enough samples); None: the statistical part is the cycle means' standard error.

    Returns:
        The mean and ``hypot(statistical, systematic)``.
    """
    m = np.asarray(means, dtype=float)
    if m.size == 0:
        raise CompareError("no whole settled cycle to average")
    if not (math.isfinite(systematic_sigma) and systematic_sigma >= 0.0):
        raise ValueError(f"systematic_sigma must be >= 0, got {systematic_sigma}")
    if noise is not None and len(noise) != m.size:
        raise ValueError(f"noise must have one entry per cycle mean ({m.size}), got {len(noise)}")
    sem = float(np.std(m, ddof=1) / math.sqrt(m.size)) if m.size > 1 else 0.0
    statistical, sigma, p_value, exceeds, samples = sem, None, None, False, 0
    known = [c for c in noise or () if c is not None]
    if noise is not None and known:
        sigma = math.sqrt(sum(c.rss for c in known) / sum(c.dof for c in known))
        counts = np.array([c.samples if c is not None else 0 for c in noise], dtype=float)
        samples = int(np.sum(counts))
        # A cycle without its own noise estimate counts with the median cycle's samples.
        counts[counts == 0] = float(np.median([c.samples for c in known]))
        per_cycle = sigma / np.sqrt(counts)
        statistical = float(math.sqrt(float(np.sum(per_cycle**2))) / m.size)
        if m.size > 1 and sigma > 0.0:
            chi2 = float(np.sum(((m - np.mean(m)) / per_cycle) ** 2))
            p_value = chi2_survival(chi2, m.size - 1)
            if p_value < SCATTER_P_MIN:
                exceeds = True
                statistical = max(statistical, sem)
    return PeriodMean(
        mean=float(np.mean(m)),
        uncertainty=math.hypot(statistical, systematic_sigma),
        cycles=int(m.size),
        cycle_means=tuple(float(x) for x in m),
        statistical=statistical,
        systematic=float(systematic_sigma),
        samples=samples,
        noise_sigma=sigma,
        scatter_p_value=p_value,
        scatter_exceeds_noise=exceeds,
    )


def chi2_survival(x: float, dof: int) -> float:
    """P(chi^2 >= x) for ``dof`` >= 1 degrees of freedom (closed form, no scipy in the nodes).

    Even dof: ``exp(-x/2) sum_{j < dof/2} (x/2)^j / j!``; odd dof:
    ``erfc(sqrt(x/2)) + 2 phi(sqrt x) sum_{j=1}^{(dof-1)/2} x^(j-1/2) / (2j-1)!!``.
    """
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    x = max(float(x), 0.0)
    if dof % 2 == 0:
        term = total = math.exp(-0.5 * x)
        for j in range(1, dof // 2):
            term *= 0.5 * x / j
            total += term
    else:
        total = math.erfc(math.sqrt(0.5 * x))
        term = 2.0 * math.exp(-0.5 * x) / math.sqrt(2.0 * math.pi) * math.sqrt(x)
        for j in range(1, (dof - 1) // 2 + 1):
            total += term
            term *= x / (2 * j + 1)
    return min(max(total, 0.0), 1.0)


def period_mean(
    t_s: np.ndarray,
    values: np.ndarray,
    cycles: Sequence[Cycle],
    systematic_sigma: float = 0.0,
    *,
    sample_noise: bool = False,
) -> PeriodMean:
    """Mean of a sampled signal over whole cycles, with its uncertainty.

    Args:
        t_s: Sample times [s], increasing.
        values: Samples (e.g. thrust [N]).
        cycles: Whole cycles to average.
        systematic_sigma: Uncertainty that does not average down (>= 0), same unit.
        sample_noise: Take the statistical part from the samples' measured noise (a measured
            signal; module docstring) instead of the scatter of the cycle means.
    """
    means = cycle_means(t_s, values, cycles)
    noise = [cycle_noise(t_s, values, c) for c in cycles] if sample_noise else None
    return combine_cycle_means(means, systematic_sigma, noise)


def relative_residual(measured: float, predicted: float) -> float | None:
    """(measured - predicted) / |predicted| (None when the prediction is exactly zero)."""
    if predicted == 0.0:
        return None
    return (measured - predicted) / abs(predicted)
