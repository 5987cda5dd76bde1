"""The comparator: measured against predicted thrust and tail shape, live.

Feed it the streams as they arrive (stamps in seconds of the header clock) and ask for
:meth:`Comparator.residuals`. It keeps only bounded buffers:

* instantaneous residual: each measured sample is paired with the nearest predicted sample
  within ``tolerance_s`` (:class:`~robochlam_nodes.compare.sync.ApproximateTimeSynchronizer`);
* period means: cycles come from the actuation phase (wrap 2 pi -> 0); settled whole cycles are
  averaged once both force buffers cover them; the last ``max_cycles`` cycle means are kept;
* shape difference (paper Fig. 5): measured and predicted shapes paired by stamp; the last value
  and the average over the last ``max_shapes`` pairs.

Time going backwards on any stream by more than ``tolerance_s`` (a looping bag) resets every
window, as does a change of actuation condition; old and new data are never mixed.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from robochlam_nodes.compare.cycles import Cycle, CycleTracker
from robochlam_nodes.compare.errors import CompareError, ShapeError
from robochlam_nodes.compare.means import (
    CycleNoise,
    combine_cycle_means,
    cycle_noise,
    interval_mean,
    relative_residual,
)
from robochlam_nodes.compare.shape import shape_difference
from robochlam_nodes.compare.sync import ApproximateTimeSynchronizer
from robochlam_nodes.records import TailShape


class StatusLevel(enum.IntEnum):
    """Diagnostic level, numbered as diagnostic_msgs/DiagnosticStatus."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True, slots=True)
class ComparatorConfig:
    """Comparator parameters.

    Attributes:
        tolerance_s: Largest stamp difference of a measured/predicted pair [s] (>= 0).
        buffer_size: Samples kept per force stream (>= 16); must hold one period plus the
            latency of the slower stream (1 kHz x 2 pi / 0.4 rad/s needs ~16 k).
        settle_periods: Periods excluded as transients after a (re)start (>= 0).
        max_cycles: Cycle means kept for the period means (>= 1).
        max_shapes: Shape differences kept for the time average (>= 1).
        warn_relative_residual: |relative mean residual| at or above which status is WARN.
        error_relative_residual: ... ERROR (>= the warn threshold).
        warn_shape_difference: Mean shape difference at or above which status is WARN.
        error_shape_difference: ... ERROR (>= the warn threshold).
        force_uncertainty_n: Systematic uncertainty of the measured mean [N] (gauge zero).
        gap_s: A silence of the measured thrust this long is a gap [s] (> 0): a cycle it falls
            in is not averaged, nor are the cycles of the next ``settle_periods`` (the tail
            after a gap, e.g. a virtual rig that dropped simulated time, is in a transient).
    """

    tolerance_s: float = 0.02
    buffer_size: int = 32768
    settle_periods: float = 2.0
    max_cycles: int = 200
    max_shapes: int = 1000
    warn_relative_residual: float = 0.25
    error_relative_residual: float = 0.6
    warn_shape_difference: float = 0.005
    error_shape_difference: float = 0.02
    force_uncertainty_n: float = 0.0
    gap_s: float = 0.1

    def __post_init__(self) -> None:
        checks = (
            ("tolerance_s", self.tolerance_s >= 0.0, ">= 0 s"),
            ("buffer_size", self.buffer_size >= 16, ">= 16"),
            ("settle_periods", self.settle_periods >= 0.0, ">= 0"),
            ("max_cycles", self.max_cycles >= 1, ">= 1"),
            ("max_shapes", self.max_shapes >= 1, ">= 1"),
            ("warn_relative_residual", self.warn_relative_residual > 0.0, "> 0"),
            (
                "error_relative_residual",
                self.error_relative_residual >= self.warn_relative_residual,
                f">= warn_relative_residual = {self.warn_relative_residual}",
            ),
            ("warn_shape_difference", self.warn_shape_difference > 0.0, "> 0"),
            (
                "error_shape_difference",
                self.error_shape_difference >= self.warn_shape_difference,
                f">= warn_shape_difference = {self.warn_shape_difference}",
            ),
            ("force_uncertainty_n", self.force_uncertainty_n >= 0.0, ">= 0 N"),
            ("gap_s", self.gap_s > 0.0, "> 0 s"),
        )
        for name, ok, allowed in checks:
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise ValueError(f"{name} must be {allowed}, got {value}")


@dataclass(frozen=True, slots=True)
class ResidualRecord:
    """What comparator/residuals publishes (robochlam_msgs/Residuals); None = not known yet.

    Attributes:
        t_s: Stamp of the record [s].
        measured_force_n: Latest paired measured thrust [N].
        predicted_force_n: The predicted thrust paired with it [N].
        residual_force_n: measured - predicted [N].
        measured_mean_force_n: Mean measured thrust over the settled whole cycles [N].
        measured_mean_force_uncertainty_n: One standard deviation of that mean [N]: the samples'
            noise and the systematic part (compare.means.combine_cycle_means).
        predicted_mean_force_n: Mean predicted thrust over the same cycles [N].
        residual_mean_force_n: measured - predicted mean [N].
        relative_mean_residual: residual mean / |predicted mean|.
        shape_difference: Last paired frame's Fig. 5 difference.
        mean_shape_difference: Average of the kept shape differences.
        cycles: Whole cycles in the means.
        settled: False while transients are excluded (no whole settled cycle yet).
    """

    t_s: float
    measured_force_n: float | None
    predicted_force_n: float | None
    residual_force_n: float | None
    measured_mean_force_n: float | None
    measured_mean_force_uncertainty_n: float | None
    predicted_mean_force_n: float | None
    residual_mean_force_n: float | None
    relative_mean_residual: float | None
    shape_difference: float | None
    mean_shape_difference: float | None
    cycles: int
    settled: bool


@dataclass(frozen=True, slots=True)
class ComparatorStats:
    """Counters: windows reset, cycles dropped (not covered by data), sync and shape drops."""

    resets: int
    dropped_cycles: int
    force_pairs_unmatched: int
    force_overflow: int
    shape_pairs_unmatched: int
    shapes_rejected: int


class _Stream:
    """Bounded (t, value) buffer of one force stream with a backwards-time check."""

    def __init__(self, size: int) -> None:
        self.t: deque[float] = deque(maxlen=size)
        self.v: deque[float] = deque(maxlen=size)

    def clear(self) -> None:
        self.t.clear()
        self.v.clear()

    @property
    def last_t(self) -> float | None:
        return self.t[-1] if self.t else None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.fromiter(self.t, float, len(self.t)), np.fromiter(self.v, float, len(self.v))


class Comparator:
    """Measured vs predicted thrust and shape, with bounded windows (see module docstring)."""

    def __init__(self, config: ComparatorConfig | None = None) -> None:
        self.config = config or ComparatorConfig()
        c = self.config
        self._measured = _Stream(c.buffer_size)
        self._predicted = _Stream(c.buffer_size)
        self._force_sync: ApproximateTimeSynchronizer[float, float] = (
            ApproximateTimeSynchronizer(c.tolerance_s, max_buffer=min(c.buffer_size, 4096))
        )
        self._shape_sync: ApproximateTimeSynchronizer[TailShape, TailShape] = (
            ApproximateTimeSynchronizer(c.tolerance_s, max_buffer=64)
        )
        self._cycles = CycleTracker(c.settle_periods)
        self._pending: deque[Cycle] = deque(maxlen=16)
        self._measured_means: deque[float] = deque(maxlen=c.max_cycles)
        self._measured_noise: deque[CycleNoise | None] = deque(maxlen=c.max_cycles)
        self._predicted_means: deque[float] = deque(maxlen=c.max_cycles)
        self._shape_diffs: deque[float] = deque(maxlen=c.max_shapes)
        self._actuation_seen = False
        self._last_pair: tuple[float, float] | None = None
        self._last_shape_diff: float | None = None
        self._last_actuation_t: float | None = None
        self._last_shape_t: dict[str, float] = {}
        self._resets = 0
        self._dropped_cycles = 0
        self._gap_cycles = 0
        #: The newest gap in the measured thrust: (last sample before, first after) [s].
        self._gap: tuple[float, float] | None = None
        self._shapes_rejected = 0

    # -- inputs ------------------------------------------------------------------------------

    def on_measured(self, t_s: float, force_n: float) -> None:
        """A measured thrust sample [N] (thrust/measured force.x) stamped ``t_s`` [s]."""
        last_t = self._measured.last_t
        if not self._accept(last_t, t_s, force_n):
            return
        if last_t is not None and t_s - last_t > self.config.gap_s:
            self._gap = (last_t, t_s)
        self._measured.t.append(t_s)
        self._measured.v.append(force_n)
        for pair in self._force_sync.add_primary(t_s, force_n):
            self._last_pair = (pair.primary, pair.secondary)
        self._evaluate_pending()

    def on_measured_batch(self, t_s: np.ndarray, force_n: np.ndarray) -> None:
        """Measured thrust samples (a batch, in arrival order): what ``on_measured`` of each does.

        A batch of finite samples in stamp order, not before the newest one and with no gap in
        it, is taken at once (numpy; tests/unit/compare/test_comparator_batches.py); any other
        goes sample by sample.
        """
        if t_s.size == 0:
            return
        last_t = self._measured.last_t
        start = float(t_s[0]) if last_t is None else last_t
        steps = np.diff(t_s, prepend=start)
        if (
            not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(force_n)))
            or bool(np.any(steps < 0.0))
            or bool(np.any(steps > self.config.gap_s))
        ):
            for t, force in zip(t_s.tolist(), force_n.tolist(), strict=True):
                self.on_measured(t, force)
            return
        self._measured.t.extend(t_s.tolist())
        self._measured.v.extend(force_n.tolist())
        pair = self._force_sync.add_primaries(t_s, force_n)
        if pair is not None:
            self._last_pair = (pair.primary, pair.secondary)
        self._evaluate_pending()

    def on_predicted(self, t_s: float, force_n: float) -> None:
        """A predicted thrust sample [N] (thrust/predicted force.x) stamped ``t_s`` [s]."""
        if not self._accept(self._predicted.last_t, t_s, force_n):
            return
        self._predicted.t.append(t_s)
        self._predicted.v.append(force_n)
        for pair in self._force_sync.add_secondary(t_s, force_n):
            self._last_pair = (pair.primary, pair.secondary)
        self._evaluate_pending()

    def on_actuation(
        self,
        t_s: float,
        phase_rad: float,
        omega_rad_s: float,
        amplitude_rad: float,
        running: bool = True,
    ) -> None:
        """An actuation sample: phase in [0, 2 pi), omega [rad/s], amplitude [rad].

        ``running=False`` (ramping, stopping, idle) restarts the settle time.
        """
        if not (math.isfinite(t_s) and math.isfinite(phase_rad)):
            return
        if self._last_actuation_t is not None and t_s < self._last_actuation_t - (
            self.config.tolerance_s
        ):
            self.reset()
        if self._last_actuation_t is not None and t_s < self._last_actuation_t:
            return
        self._last_actuation_t = t_s
        self._actuation_seen = True
        if not running or not omega_rad_s > 0.0 or not amplitude_rad > 0.0:
            self._new_condition()
            self._cycles.idle(t_s)
            return
        cycle, new_condition = self._cycles.update(t_s, phase_rad, omega_rad_s, amplitude_rad)
        if new_condition:
            self._new_condition()
        if cycle is not None:
            self._pending.append(cycle)
            self._evaluate_pending()

    def on_shape_measured(self, shape: TailShape) -> None:
        """A measured tail shape (tail/shape/measured)."""
        self._on_shape("measured", shape)

    def on_shape_predicted(self, shape: TailShape) -> None:
        """A predicted tail shape (tail/shape/predicted)."""
        self._on_shape("predicted", shape)

    def reset(self) -> None:
        """Clear every window (called on time going backwards)."""
        self._resets += 1
        self._measured.clear()
        self._predicted.clear()
        self._force_sync.reset()
        self._shape_sync.reset()
        self._cycles.reset()
        self._pending.clear()
        self._measured_means.clear()
        self._measured_noise.clear()
        self._predicted_means.clear()
        self._shape_diffs.clear()
        self._last_pair = None
        self._last_shape_diff = None
        self._last_actuation_t = None
        self._last_shape_t.clear()
        self._gap = None

    # -- outputs -----------------------------------------------------------------------------

    @property
    def stats(self) -> ComparatorStats:
        """Counters since construction."""
        force = self._force_sync.stats
        shapes = self._shape_sync.stats
        return ComparatorStats(
            resets=self._resets,
            dropped_cycles=self._dropped_cycles,
            force_pairs_unmatched=force.unmatched,
            force_overflow=force.overflow,
            shape_pairs_unmatched=shapes.unmatched,
            shapes_rejected=self._shapes_rejected,
        )

    def residuals(self, t_s: float) -> ResidualRecord:
        """The current residuals, stamped ``t_s`` [s]."""
        measured = predicted = residual = None
        if self._last_pair is not None:
            measured, predicted = self._last_pair
            residual = measured - predicted
        m_mean = m_unc = p_mean = r_mean = rel = None
        cycles = len(self._measured_means)
        if cycles:
            m = combine_cycle_means(list(self._measured_means), self.config.force_uncertainty_n,
                                    list(self._measured_noise))
            p = combine_cycle_means(list(self._predicted_means))
            m_mean, m_unc, p_mean = m.mean, m.uncertainty, p.mean
            r_mean = m.mean - p.mean
            rel = relative_residual(m.mean, p.mean)
        mean_shape = float(np.mean(self._shape_diffs)) if self._shape_diffs else None
        return ResidualRecord(
            t_s=t_s,
            measured_force_n=measured,
            predicted_force_n=predicted,
            residual_force_n=residual,
            measured_mean_force_n=m_mean,
            measured_mean_force_uncertainty_n=m_unc,
            predicted_mean_force_n=p_mean,
            residual_mean_force_n=r_mean,
            relative_mean_residual=rel,
            shape_difference=self._last_shape_diff,
            mean_shape_difference=mean_shape,
            cycles=cycles,
            settled=cycles > 0,
        )

    def status(self) -> tuple[StatusLevel, str]:
        """Diagnostic level and reason against the configured thresholds."""
        c = self.config
        if self._measured.last_t is None:
            return StatusLevel.WARN, "no measured thrust received"
        if self._predicted.last_t is None:
            return StatusLevel.WARN, "no predicted thrust received"
        record = self.residuals(self._measured.last_t)
        level, reasons = StatusLevel.OK, []
        if not record.settled:
            reasons.append("settling: no whole settled cycle yet")
        elif record.relative_mean_residual is None:
            level = StatusLevel.WARN
            reasons.append("predicted mean thrust is zero; relative residual undefined")
        else:
            rel = abs(record.relative_mean_residual)
            text = f"relative mean residual {record.relative_mean_residual:+.1%} over " + (
                f"{record.cycles} cycles"
            )
            if rel >= c.error_relative_residual:
                level = StatusLevel.ERROR
                text += f" (>= {c.error_relative_residual:.0%})"
            elif rel >= c.warn_relative_residual:
                level = StatusLevel.WARN
                text += f" (>= {c.warn_relative_residual:.0%})"
            reasons.append(text)
        if record.mean_shape_difference is not None:
            d = record.mean_shape_difference
            text = f"mean shape difference {d:.2e}"
            if d >= c.error_shape_difference:
                level = StatusLevel.ERROR
                text += f" (>= {c.error_shape_difference:.2e})"
            elif d >= c.warn_shape_difference:
                level = max(level, StatusLevel.WARN)
                text += f" (>= {c.warn_shape_difference:.2e})"
            reasons.append(text)
        if self._dropped_cycles:
            reasons.append(f"{self._dropped_cycles} cycles dropped for missing data")
        if self._gap_cycles:
            reasons.append(f"{self._gap_cycles} cycles left out at gaps in the measured thrust")
        return level, "; ".join(reasons)

    # -- internals ---------------------------------------------------------------------------

    def _accept(self, last_t: float | None, t_s: float, value: float) -> bool:
        if not (math.isfinite(t_s) and math.isfinite(value)):
            return False
        if last_t is not None and t_s < last_t - self.config.tolerance_s:
            self.reset()
            return True
        return last_t is None or t_s >= last_t

    def _new_condition(self) -> None:
        self._pending.clear()
        self._measured_means.clear()
        self._measured_noise.clear()
        self._predicted_means.clear()
        self._shape_diffs.clear()

    def _evaluate_pending(self) -> None:
        while self._pending:
            cycle = self._pending[0]
            last_m, last_p = self._measured.last_t, self._predicted.last_t
            if last_m is None or last_p is None or min(last_m, last_p) < cycle.t_end_s:
                if len(self._pending) == self._pending.maxlen:
                    self._pending.popleft()
                    self._dropped_cycles += 1
                    continue
                return
            self._pending.popleft()
            gap = self._gap
            if gap is not None and cycle.t_end_s > gap[0] and cycle.t_start_s < gap[1] + (
                self.config.settle_periods * cycle.duration_s
            ):
                self._gap_cycles += 1
                continue
            try:
                m, noise = self._cycle_mean(self._measured, cycle, noise=True)
                p, _ = self._cycle_mean(self._predicted, cycle, noise=False)
            except CompareError:
                self._dropped_cycles += 1
                continue
            self._measured_means.append(m)
            self._measured_noise.append(noise)
            self._predicted_means.append(p)

    @staticmethod
    def _cycle_mean(stream: _Stream, cycle: Cycle, noise: bool
                    ) -> tuple[float, CycleNoise | None]:
        """The cycle's mean and (``noise``) its samples' noise, as the offline analysis has them."""
        t, v = stream.arrays()
        lo = max(int(np.searchsorted(t, cycle.t_start_s)) - 1, 0)
        hi = min(int(np.searchsorted(t, cycle.t_end_s)) + 1, t.size)
        return (interval_mean(t[lo:hi], v[lo:hi], cycle.t_start_s, cycle.t_end_s),
                cycle_noise(t[lo:hi], v[lo:hi], cycle) if noise else None)

    def _on_shape(self, kind: str, shape: TailShape) -> None:
        last = self._last_shape_t.get(kind)
        if last is not None and shape.t_s < last - self.config.tolerance_s:
            self.reset()
        self._last_shape_t[kind] = shape.t_s
        if not shape.valid:
            self._shapes_rejected += 1
            return
        if kind == "measured":
            pairs = self._shape_sync.add_primary(shape.t_s, shape)
        else:
            pairs = self._shape_sync.add_secondary(shape.t_s, shape)
        for pair in pairs:
            try:
                d = shape_difference(pair.primary, pair.secondary, along="x")
            except ShapeError:
                try:
                    d = shape_difference(pair.primary, pair.secondary, along="s")
                except ShapeError:
                    self._shapes_rejected += 1
                    continue
            self._last_shape_diff = d
            # The Fig. 5 average is over the steady state: once an actuation is known, shapes of
            # its transient (ramp, settle periods) show only in the instantaneous difference.
            if not self._actuation_seen or self._cycles.settled(pair.primary.t_s):
                self._shape_diffs.append(d)
