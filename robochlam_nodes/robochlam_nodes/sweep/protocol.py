"""The measurement protocol of one sweep point, over a backend interface (no ROS, no clock).

Per point (times on the backend's clock, T = 2 pi / omega)::

    tare (start zero) -> start: ramp up over ramp_periods T -> RUNNING at t_run
    -> settle until t_avg0 = t_run + settle_periods T
    -> average whole periods until t_avg1 = t_avg0 + cycles T
    -> run on 0.05 T, stop: ramp down over ramp_periods T -> rest_s
    -> tare (end zero, closes the trial)

The phase starts at 0 and the ramp changes only the amplitude, so t_run, t_avg0 and t_avg1 fall
on upward phase wraps: the average is over whole actuation cycles. The mean force comes from
the backend's drift-corrected trial (:func:`trial_window_mean`: the zero interpolated
linearly between the two tares, the paper's correction) by
:func:`robochlam_nodes.rig.strain_gauge.trial_period_mean`, the implementation
``robochlam analyze`` runs on the recorded trial, so that both give one answer. While the point
runs, the provisional samples (start zero only) feed a running mean that the progress hook
shows.

A backend is anything with the methods of :class:`SweepBackend`: the in-process virtual rig
with a simulated clock (:mod:`.virtual`) or a live rig driven over ROS.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from robochlam_nodes.compare.cycles import Cycle
from robochlam_nodes.compare.errors import CompareError
from robochlam_nodes.ehd.scene import Actuation
from robochlam_nodes.rig.strain_gauge import CorrectedTrial, NoLoadReading
from robochlam_nodes.sweep.errors import BackendError, SweepInterrupted
from robochlam_nodes.sweep.plan import SweepPoint, SweepSettings

#: Called with the provisional samples (times [s], thrust [N]) as the backend produces them.
SampleSink = Callable[[np.ndarray, np.ndarray], None]
#: Returns True when the sweep must stop (a StopFlag, or a test's hook).
StopRequest = Callable[[], bool]
#: Slices of a period between stop checks and progress updates while the actuator runs.
CHUNKS_PER_PERIOD = 4
#: Periods the actuator keeps running after the averaged window before the ramp down starts.
STOP_MARGIN_PERIODS = 0.05


class SweepBackend(Protocol):
    """What the protocol needs from a rig. Times are the backend's clock [s]."""

    def now_s(self) -> float:
        """The backend's current time [s]."""
        ...

    def tare(self, duration_s: float, end_of_trial: bool) -> NoLoadReading:
        """Take a no-load reading over ``duration_s`` (blocks until done).

        The start tare opens a trial; the end tare closes it, after which
        :meth:`corrected_trial` returns the drift-corrected series.
        """
        ...

    def start(self, amplitude_rad: float, angular_frequency_rad_s: float,
              ramp_time_s: float) -> float:
        """Start the actuation from rest now; returns the time it reaches RUNNING [s]."""
        ...

    def run_until(self, t_s: float, on_samples: SampleSink | None = None,
                  record_shapes: bool = False) -> None:
        """Let the rig run until ``t_s``; provisional samples go to ``on_samples``."""
        ...

    def stop(self, ramp_time_s: float) -> float:
        """Ramp the actuation down now; returns the time it is IDLE [s]."""
        ...

    def harmonic_amplitudes(self) -> tuple[float, ...]:
        """The harmonic amplitudes of the last RUNNING actuation [rad].

        |psi_k| at k omega, k = 1..n, in sine phase (the drive's law: a Scotch yoke's odd
        harmonics); empty for a sinusoid or when unknown.
        """
        ...

    def trial_mean(self, t_from_s: float, t_to_s: float, cycles: int
                   ) -> tuple[float, float, int]:
        """Drift-corrected mean thrust of the last closed trial over [t_from_s, t_to_s).

        The window holds ``cycles`` whole periods (:func:`trial_window_mean`). Returns the mean
        [N], its one-sigma uncertainty [N] and the samples in the window.

        Raises:
            BackendError: If no trial was closed or it does not cover the window.
        """
        ...


@dataclass(frozen=True, slots=True)
class Progress:
    """What the protocol reports while it runs (for a progress bar).

    Attributes:
        point: The point being measured.
        points_total: Points in the plan.
        points_done: Points finished before this one (this run and earlier runs).
        stage: "tare", "ramp", "settle", "average", "ramp down", "end tare" or "done".
        fraction: Fraction of this point's protocol time elapsed, in [0, 1].
        running_mean_force_n: Mean provisional thrust over the averaged window so far [N]
            (None before the window starts).
    """

    point: SweepPoint
    points_total: int
    points_done: int
    stage: str
    fraction: float
    running_mean_force_n: float | None


ProgressHook = Callable[[Progress], None]


@dataclass(frozen=True, slots=True)
class PointMeasurement:
    """The measured result of one point (backend clock, thrust along swimmer_body +x).

    Attributes:
        point: The point.
        t_start_s: Start of the start tare [s].
        t_running_s: Time the actuation reached RUNNING [s].
        t_average_start_s: Start of the averaged whole periods [s].
        t_average_end_s: End of the averaged whole periods [s].
        t_end_s: End of the end tare [s].
        cycles: Whole periods averaged.
        mean_force_n: Drift-corrected mean thrust over the averaged periods [N].
        mean_force_uncertainty_n: Its one-sigma uncertainty [N] (the samples' noise and the zero
            error).
        provisional_mean_force_n: Mean of the live (start-zero) samples over the same window [N].
        start: Start-of-trial no-load reading.
        end: End-of-trial no-load reading.
        samples: Gauge samples in the averaged window.
        segment: Index of the run segment (bag) that holds the point.
        harmonic_amplitudes_rad: The actuation's reported harmonics while it ran
            (:meth:`SweepBackend.harmonic_amplitudes`); empty for a sinusoid.
    """

    point: SweepPoint
    t_start_s: float
    t_running_s: float
    t_average_start_s: float
    t_average_end_s: float
    t_end_s: float
    cycles: int
    mean_force_n: float
    mean_force_uncertainty_n: float
    provisional_mean_force_n: float
    start: NoLoadReading
    end: NoLoadReading
    samples: int
    segment: int
    harmonic_amplitudes_rad: tuple[float, ...] = ()

    def actuation(self, amplitude_rad: float) -> Actuation:
        """The base angle of the point at the sweep's amplitude (its harmonics included)."""
        return Actuation.reported(amplitude_rad, self.point.angular_frequency_rad_s,
                                  self.harmonic_amplitudes_rad)

    @property
    def drift_v(self) -> float:
        """Zero drift between the two tares [V]."""
        return self.end.zero_v - self.start.zero_v

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (the state file and summary.json)."""
        def reading(r: NoLoadReading) -> dict[str, float]:
            return {"t_s": r.t_s, "zero_v": r.zero_v, "noise_v": r.noise_v, "samples": r.samples}

        return {
            "index": self.point.index,
            "angular_frequency_rad_s": self.point.angular_frequency_rad_s,
            "dimensionless_length": self.point.dimensionless_length,
            "t_start_s": self.t_start_s,
            "t_running_s": self.t_running_s,
            "t_average_start_s": self.t_average_start_s,
            "t_average_end_s": self.t_average_end_s,
            "t_end_s": self.t_end_s,
            "cycles": self.cycles,
            "mean_force_n": self.mean_force_n,
            "mean_force_uncertainty_n": self.mean_force_uncertainty_n,
            "provisional_mean_force_n": self.provisional_mean_force_n,
            "start_tare": reading(self.start),
            "end_tare": reading(self.end),
            "samples": self.samples,
            "segment": self.segment,
            "harmonic_amplitudes_rad": list(self.harmonic_amplitudes_rad),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PointMeasurement:
        """Inverse of :meth:`to_dict` (raises KeyError/TypeError/ValueError if malformed)."""
        def reading(r: dict[str, Any]) -> NoLoadReading:
            return NoLoadReading(float(r["t_s"]), float(r["zero_v"]), float(r["noise_v"]),
                                 int(r["samples"]))

        point = SweepPoint(int(data["index"]), float(data["angular_frequency_rad_s"]),
                           float(data["dimensionless_length"]))
        return cls(
            point=point,
            t_start_s=float(data["t_start_s"]),
            t_running_s=float(data["t_running_s"]),
            t_average_start_s=float(data["t_average_start_s"]),
            t_average_end_s=float(data["t_average_end_s"]),
            t_end_s=float(data["t_end_s"]),
            cycles=int(data["cycles"]),
            mean_force_n=float(data["mean_force_n"]),
            mean_force_uncertainty_n=float(data["mean_force_uncertainty_n"]),
            provisional_mean_force_n=float(data["provisional_mean_force_n"]),
            start=reading(data["start_tare"]),
            end=reading(data["end_tare"]),
            samples=int(data["samples"]),
            segment=int(data["segment"]),
            harmonic_amplitudes_rad=tuple(
                float(v) for v in data.get("harmonic_amplitudes_rad", ())),
        )


def trial_window_mean(trial: CorrectedTrial, t_from_s: float, t_to_s: float, cycles: int
                      ) -> tuple[float, float, int]:
    """Mean thrust, uncertainty and sample count of a corrected trial over [t_from_s, t_to_s).

    The window is cut into ``cycles`` equal whole periods, averaged by
    :meth:`~robochlam_nodes.rig.strain_gauge.CorrectedTrial.period_mean`.

    Raises:
        BackendError: If the trial does not cover the window (allowing a tenth of it missing at
            the end, where the last samples of a live stream may still be in flight).
    """
    t = trial.t_s
    span = t_to_s - t_from_s
    if t.size == 0 or t[0] > t_from_s or t[-1] < t_to_s - 0.1 * span:
        raise BackendError(
            f"the corrected trial {trial.trial} does not cover the averaged window "
            f"[{t_from_s:.3f}, {t_to_s:.3f}) s"
        )
    if cycles < 1:
        raise BackendError(f"the averaged window needs at least one cycle, got {cycles}")
    period = span / cycles
    whole = [Cycle(t_from_s + k * period, t_from_s + (k + 1) * period) for k in range(cycles)]
    try:
        mean = trial.period_mean(whole)
    except CompareError as exc:
        raise BackendError(f"the corrected trial {trial.trial}: {exc}") from None
    return mean.mean, mean.uncertainty, int(np.count_nonzero((t >= t_from_s) & (t < t_to_s)))


class _RunningMean:
    """Mean of the provisional samples inside [t0, t1)."""

    def __init__(self, t0: float, t1: float) -> None:
        self.t0, self.t1 = t0, t1
        self.total = 0.0
        self.count = 0

    def __call__(self, t_s: np.ndarray, force_n: np.ndarray) -> None:
        sel = (t_s >= self.t0) & (t_s < self.t1)
        self.count += int(np.count_nonzero(sel))
        self.total += float(np.sum(force_n[sel]))

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None


def measure_point(
    backend: SweepBackend,
    settings: SweepSettings,
    point: SweepPoint,
    *,
    segment: int = 0,
    points_total: int = 1,
    points_done: int = 0,
    progress: ProgressHook | None = None,
    stop: StopRequest | None = None,
) -> PointMeasurement:
    """Run the protocol of one point (module docstring) and return its measurement.

    Args:
        backend: The rig.
        settings: Protocol timings.
        point: The point.
        segment: Run-segment index recorded with the result.
        points_total: Points in the plan (for the progress report).
        points_done: Points finished before this one (for the progress report).
        progress: Optional hook called at each stage and several times per period.
        stop: Optional stop request, checked between stages and between slices of a period.

    Raises:
        SweepInterrupted: When ``stop()`` turns true; the point is abandoned.
        BackendError: When the backend's trial does not cover the averaged window.
    """
    period = point.period_s
    ramp = settings.ramp_periods * period
    t_start = backend.now_s()
    # Expected length of the protocol, for the progress fraction only.
    total = (2 * settings.tare_s + 2 * ramp + settings.rest_s
             + (settings.settle_periods + settings.cycles + STOP_MARGIN_PERIODS) * period)

    def report(stage: str, mean: float | None) -> None:
        if progress is not None:
            frac = min(max((backend.now_s() - t_start) / total, 0.0), 1.0) if total > 0 else 1.0
            progress(Progress(point, points_total, points_done, stage, frac, mean))

    def check() -> None:
        if stop is not None and stop():
            raise SweepInterrupted(
                f"sweep interrupted during point {point.index + 1}/{points_total} "
                f"(omega {point.angular_frequency_rad_s:.4g} rad/s)"
            )

    check()
    report("tare", None)
    start = backend.tare(settings.tare_s, end_of_trial=False)
    check()
    t_run = backend.start(settings.amplitude_rad, point.angular_frequency_rad_s, ramp)
    t_avg0 = t_run + settings.settle_periods * period
    t_avg1 = t_avg0 + settings.cycles * period
    running = _RunningMean(t_avg0, t_avg1)
    step = period / CHUNKS_PER_PERIOD
    for stage, t_until, shapes in (("ramp", t_run, False), ("settle", t_avg0, False),
                                   ("average", t_avg1, True)):
        n = max(1, math.ceil((t_until - backend.now_s()) / step - 1e-9))
        t_from = backend.now_s()
        for k in range(1, n + 1):
            report(stage, running.mean)
            backend.run_until(t_until if k == n else t_from + (t_until - t_from) * k / n,
                              running, shapes)
            check()
    # Run on for a moment past the window so that the recorded phase shows its closing wrap
    # (an analysis of the bag then counts the last averaged cycle too).
    backend.run_until(t_avg1 + STOP_MARGIN_PERIODS * period, None, False)
    harmonics = backend.harmonic_amplitudes()
    t_idle = backend.stop(ramp)
    report("ramp down", running.mean)
    backend.run_until(t_idle + settings.rest_s, None, False)
    check()
    report("end tare", running.mean)
    end = backend.tare(settings.tare_s, end_of_trial=True)
    mean, sigma, samples = backend.trial_mean(t_avg0, t_avg1, settings.cycles)
    provisional = running.mean
    if provisional is None:
        raise BackendError(f"no provisional samples in the averaged window of point "
                           f"{point.index + 1}")
    result = PointMeasurement(
        point=point,
        t_start_s=t_start,
        t_running_s=t_run,
        t_average_start_s=t_avg0,
        t_average_end_s=t_avg1,
        t_end_s=backend.now_s(),
        cycles=settings.cycles,
        mean_force_n=mean,
        mean_force_uncertainty_n=sigma,
        provisional_mean_force_n=provisional,
        start=start,
        end=end,
        samples=samples,
        segment=segment,
        harmonic_amplitudes_rad=harmonics,
    )
    report("done", mean)
    return result
