"""Live estimate: the fit of :mod:`.fitter` refitted over a sliding window of streamed data.

Feed it the actuation, the measured thrust and the measured shapes as they arrive (stamp time);
:meth:`LiveEstimator.estimate` cuts the last ``window_s`` seconds into steady conditions (as the
offline fit does: :func:`robochlam_nodes.analysis.conditions.conditions_from_actuation`, settled
whole cycles, period means, shape harmonics) and fits A and xi_perp, starting from the previous
estimate. With two or more conditions in the window the gauge offset is fitted too; with one it
is held at 0 (a tared gauge), since one condition cannot separate it from the thrust scale.

:func:`band_check` tells whether an estimate left the nominal scene's band: the relative
deviation from nominal, less two standard deviations, exceeds ``band``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from robochlam_nodes.analysis.conditions import conditions_from_actuation
from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.fit.data import FitData, collect_conditions
from robochlam_nodes.fit.errors import FitCancelled
from robochlam_nodes.fit.fitter import DEFAULT_TOLERANCE, Estimate, FitResult, fit_data
from robochlam_nodes.records import TailShape

STATE_RUNNING = 2


@dataclass(frozen=True, slots=True)
class LiveConfig:
    """Window and fit settings of the live estimator.

    Attributes:
        window_s: Length of the sliding window [s], > 0.
        settle_periods: Periods excluded after each condition's start.
        method: Model method ("auto" or a registered name).
        tolerance: Model tolerance for ``auto``.
    """

    window_s: float = 60.0
    settle_periods: float = 2.0
    method: str = "auto"
    tolerance: float = DEFAULT_TOLERANCE

    def __post_init__(self) -> None:
        require_above_zero("window_s", self.window_s, "s")
        if not (math.isfinite(self.settle_periods) and self.settle_periods >= 0.0):
            raise ValueError(f"settle_periods must be >= 0, got {self.settle_periods}")


@dataclass(frozen=True, slots=True)
class LiveEstimate:
    """One refit of the window.

    Attributes:
        result: The fit.
        window_start_s: Start of the first settled cycle used [s].
        window_end_s: End of the last settled cycle used [s].
    """

    result: FitResult
    window_start_s: float
    window_end_s: float


class LiveEstimator:
    """Sliding-window buffers and the refit (no ROS; the estimator node wraps it)."""

    def __init__(self, nominal: TailDescription, config: LiveConfig | None = None) -> None:
        self.nominal = nominal
        self.config = LiveConfig() if config is None else config
        self._act: deque[tuple[float, float, float, float, int]] = deque()
        self._thrust: deque[tuple[float, float]] = deque()
        self._shapes: deque[TailShape] = deque()
        # The reported harmonics of each target amplitude while RUNNING (a drive's law).
        self._harmonics: dict[float, tuple[float, ...]] = {}
        self.last: LiveEstimate | None = None
        self.notes: list[str] = []

    def reset(self) -> None:
        """Drop every buffered sample and the previous estimate (e.g. time went backwards)."""
        self._act.clear()
        self._thrust.clear()
        self._shapes.clear()
        self._harmonics.clear()
        self.last = None

    def _newest(self) -> float:
        times = [q[-1][0] for q in (self._act, self._thrust) if q]
        return max(times) if times else -math.inf

    def _check_time(self, t: float) -> None:
        if t < self._newest() - 1.0:
            self.reset()

    def on_actuation(self, t_s: float, phase_rad: float, omega_rad_s: float,
                     amplitude_rad: float, running: bool,
                     harmonics_rad: Sequence[float] = ()) -> None:
        """One actuation sample: stamp [s], phase, omega, a0, whether RUNNING.

        ``harmonics_rad``: its reported harmonic amplitudes [rad] (a Scotch yoke's; empty: a
        sinusoid).
        """
        self._check_time(t_s)
        self._act.append((t_s, amplitude_rad, omega_rad_s, phase_rad,
                          STATE_RUNNING if running else 0))
        if running and harmonics_rad:
            if len(self._harmonics) > 64:
                self._harmonics.clear()
            self._harmonics[amplitude_rad] = tuple(float(h) for h in harmonics_rad)
        self._prune(t_s)

    def on_thrust(self, t_s: float, force_n: float) -> None:
        """One measured thrust sample (stamp [s], thrust [N])."""
        self._check_time(t_s)
        self._thrust.append((t_s, force_n))

    def on_thrust_batch(self, t_s: np.ndarray, force_n: np.ndarray) -> None:
        """Measured thrust samples in stamp order (a batch): what ``on_thrust`` of each does."""
        if t_s.size and bool(np.all(np.diff(t_s) >= 0.0)):
            # Non-decreasing: only the first sample can be a second behind the newest one.
            self._check_time(float(t_s[0]))
            self._thrust.extend(zip(t_s.tolist(), force_n.tolist(), strict=True))
            return
        for t, force in zip(t_s.tolist(), force_n.tolist(), strict=True):
            self.on_thrust(t, force)

    def on_shape(self, shape: TailShape) -> None:
        """One measured shape (invalid ones are ignored)."""
        if shape.valid and shape.s_m.size >= 2:
            self._shapes.append(shape)

    def _prune(self, now: float) -> None:
        start = now - self.config.window_s
        for q in (self._act, self._thrust):
            while q and q[0][0] < start:
                q.popleft()
        while self._shapes and self._shapes[0].t_s < start:
            self._shapes.popleft()

    def data(self) -> FitData:
        """The window as fit data (conditions with settled cycles)."""
        notes: list[str] = []
        if len(self._act) < 2 or len(self._thrust) < 2:
            return FitData((), ("window not filled yet",), "none", 0, 0)
        act = np.array(self._act, dtype=float)
        thrust = np.array(self._thrust, dtype=float)
        thrust = thrust[np.argsort(thrust[:, 0], kind="stable")]
        conditions = conditions_from_actuation(
            act[:, 0], act[:, 1], act[:, 2], act[:, 3], act[:, 4].astype(int),
            harmonics=[self._harmonics.get(float(a), ()) for a in act[:, 1]])
        shapes = sorted(self._shapes, key=lambda s: s.t_s)
        conds, total, valid = collect_conditions(
            conditions, thrust[:, 0], thrust[:, 1], shapes, self.nominal.filament.length_m,
            self.config.settle_periods, notes)
        source = "tail/shape/measured" if shapes else "none"
        return FitData(tuple(conds), tuple(notes), source, total, valid)

    def estimate(self) -> LiveEstimate:
        """Refit the window now (:meth:`data` then :meth:`fit`)."""
        return self.fit(self.data())

    def fit(self, data: FitData, should_stop: Callable[[], bool] | None = None) -> LiveEstimate:
        """Fit a snapshot of the window (safe to run in a worker thread).

        Args:
            data: The window (:meth:`data`).
            should_stop: Polled at every model evaluation; True abandons the fit with
                :class:`~robochlam_nodes.fit.errors.FitCancelled` (node shutdown).

        Returns:
            The estimate (also kept as :attr:`last`).

        Raises:
            UnderdeterminedError: When the window cannot determine the parameters yet.
            FitError: When the model fails.
        """
        start = self.last.result.tail() if self.last is not None else None
        def poll(_evaluations: int) -> None:
            if should_stop is not None and should_stop():
                raise FitCancelled("live fit abandoned")

        result = fit_data(data, self.nominal, method=self.config.method,
                          tolerance=self.config.tolerance,
                          fit_offset=len(data.conditions) >= 2, start=start, on_step=poll)
        est = LiveEstimate(result, data.conditions[0].t_start_s, data.conditions[-1].t_end_s)
        self.last = est
        return est


def band_check(estimate: Estimate, nominal: float, band: float) -> tuple[bool, float]:
    """Whether an estimate stays in the nominal band, and its relative deviation.

    Args:
        estimate: Fitted value and uncertainty.
        nominal: Nominal value (same unit), > 0.
        band: Accepted relative deviation (e.g. 0.1 for 10 %).

    Returns:
        (inside, relative deviation); outside when ``|x / nominal - 1| - 2 sigma / nominal``
        exceeds ``band`` (the deviation is significant and larger than the band).
    """
    deviation = estimate.value / nominal - 1.0
    significant = abs(deviation) - 2.0 * estimate.uncertainty / nominal
    return bool(significant <= band), float(deviation)
