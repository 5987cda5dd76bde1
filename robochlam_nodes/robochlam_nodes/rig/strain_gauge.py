"""Strain-gauge bridge voltage to thrust: calibration, tare, and the paper's drift correction.

Force model: ``F = gain (V - V_zero)`` with ``gain`` [N/V] from a calibration with known weights
(docs/strain_gauge_calibration.md) and ``V_zero`` the no-load voltage. The sign of ``gain`` makes
F the thrust along ``swimmer_body`` +x.

Thermal drift (paper, experimental section and the error bars of Fig. 3): a no-load reading is
taken at the start and at the end of each trial; the zero drifts linearly in time between them::

    V_zero(t) = V_start + (V_end - V_start) (t - t_start) / (t_end - t_start)

where t_start, t_end are the mid-times of the two no-load windows. Live samples use V_start (they
are *provisional*); once the end reading exists the whole trial is re-evaluated with V_zero(t).

A provisional sample's zero has drifted since it was taken, by an amount no reading measures:
its uncertainty carries the gauge's stated drift (``drift_spec_v_per_s`` of the calibration, a
1-sigma rate) times the time since that zero, ``sigma_drift = spec |t - t_zero|``, with t_zero
the start tare's mid-time in a trial and, outside a trial (the calibration's offset as the
zero), the converter's first sample: the drift since the calibration itself is not known, so
without a tare the allowance counts from the moment the gauge started (exact for the virtual
rig, whose drift starts there; a lower bound on a real rig).

Uncertainty (one standard deviation, from the no-load noise): with sigma_v the standard deviation
of the no-load samples and n their number, a zero is known to ``sem = sigma_v / sqrt(n)``; the
interpolated zero to ``sqrt((1 - w)^2 sem_start^2 + w^2 sem_end^2)``, w = (t - t_start) /
(t_end - t_start). A single sample also carries the noise sigma_v itself, so
``sigma_F = |gain| sqrt(sigma_v^2 + sigma_zero(t)^2)``; a period mean over m samples carries
about ``sqrt(sigma^2 / m + |gain|^2 sigma_zero^2)``, sigma the samples' noise measured in the
trial itself (:func:`trial_period_mean`; the zero error does not average out, it is what the
paper's error bars show).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.rig.errors import GaugeCalibrationError, TrialError

if TYPE_CHECKING:
    from robochlam_nodes.compare.cycles import Cycle
    from robochlam_nodes.compare.means import PeriodMean

CALIBRATION_KEYS = ("gain_n_per_v", "offset_v", "gain_stderr_n_per_v", "offset_stderr_v",
                    "drift_spec_v_per_s")


@dataclass(frozen=True, slots=True)
class GaugeCalibration:
    """Linear strain-gauge calibration F = gain (V - offset).

    Attributes:
        gain_n_per_v: Force per volt [N/V], finite and non-zero (signed: thrust positive).
        offset_v: Bridge voltage at zero load during the calibration [V], finite (trials
            replace it by their own no-load readings).
        gain_stderr_n_per_v: Standard error of the gain [N/V], >= 0.
        offset_stderr_v: Standard error of the offset [V], >= 0.
        drift_spec_v_per_s: The gauge's stated thermal drift of its zero [V/s], one standard
            deviation of the drift rate, >= 0 (0: not stated); provisional samples carry it
            (module docstring).
    """

    gain_n_per_v: float
    offset_v: float
    gain_stderr_n_per_v: float = 0.0
    offset_stderr_v: float = 0.0
    drift_spec_v_per_s: float = 0.0

    def __post_init__(self) -> None:
        gain = float(self.gain_n_per_v)
        if not math.isfinite(gain) or gain == 0.0:
            raise ValueError(f"gain_n_per_v must be finite and non-zero N/V, got {gain}")
        offset = float(self.offset_v)
        if not math.isfinite(offset):
            raise ValueError(f"offset_v must be finite V, got {offset}")
        for name, unit in (("gain_stderr_n_per_v", "N/V"), ("offset_stderr_v", "V"),
                           ("drift_spec_v_per_s", "V/s")):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0 {unit}, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "gain_n_per_v", gain)
        object.__setattr__(self, "offset_v", offset)

    def force(self, voltage_v: np.ndarray | float, zero_v: np.ndarray | float) -> np.ndarray:
        """Thrust [N] for bridge voltage(s) [V] and zero(s) [V]."""
        return self.gain_n_per_v * (np.asarray(voltage_v, dtype=float) - zero_v)


def save_gauge_calibration(cal: GaugeCalibration, path: str | Path) -> None:
    """Write the calibration YAML (the keys of CALIBRATION_KEYS)."""
    data = {k: float(getattr(cal, k)) for k in CALIBRATION_KEYS}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")


def load_gauge_calibration(path: str | Path) -> GaugeCalibration:
    """Read a strain-gauge calibration YAML (gain_n_per_v and offset_v required).

    Raises:
        GaugeCalibrationError: When the file is missing, not YAML, has unknown or missing keys,
            or holds invalid values.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GaugeCalibrationError(f"cannot read gauge calibration {path}: {exc.strerror}"
                                    ) from None
    except yaml.YAMLError as exc:
        raise GaugeCalibrationError(f"gauge calibration {path} is not valid YAML: {exc}"
                                    ) from None
    if not isinstance(data, dict):
        raise GaugeCalibrationError(f"{path}: a gauge calibration must be a mapping")
    unknown = sorted(str(k) for k in data if k not in CALIBRATION_KEYS)
    missing = [k for k in CALIBRATION_KEYS[:2] if k not in data]
    if unknown or missing:
        raise GaugeCalibrationError(
            f"{path}: a gauge calibration holds {', '.join(CALIBRATION_KEYS)} (the last three "
            f"optional); missing: {missing or 'none'}, unknown: {unknown or 'none'}"
        )
    try:
        return GaugeCalibration(**{k: float(v) for k, v in data.items()})
    except (TypeError, ValueError) as exc:
        raise GaugeCalibrationError(f"{path}: invalid gauge calibration: {exc}") from None


@dataclass(frozen=True, slots=True)
class CalibrationFit:
    """Least-squares calibration from known loads.

    Attributes:
        calibration: The resulting calibration (with standard errors).
        sensitivity_v_per_n: Fitted slope dV/dF [V/N].
        sensitivity_stderr_v_per_n: Its standard error [V/N].
        residual_std_v: Standard deviation of the voltage residuals [V].
        n_points: Number of (load, voltage) pairs.
    """

    calibration: GaugeCalibration
    sensitivity_v_per_n: float
    sensitivity_stderr_v_per_n: float
    residual_std_v: float
    n_points: int


def fit_calibration(loads_n: np.ndarray, voltages_v: np.ndarray) -> CalibrationFit:
    """Fit V = offset + F / gain by ordinary least squares (voltage is the noisy quantity).

    Args:
        loads_n: Known applied forces [N] (thrust direction positive), at least 3, two distinct.
        voltages_v: Measured bridge voltages [V] (means of many samples at each load).

    Returns:
        The fit; ``gain = 1 / slope`` with the standard error by the delta method,
        ``stderr(gain) = stderr(slope) / slope^2``.

    Raises:
        GaugeCalibrationError: Too few points, non-finite values, no load variation, or a zero
            slope.
    """
    f = np.asarray(loads_n, dtype=float).ravel()
    v = np.asarray(voltages_v, dtype=float).ravel()
    if f.size != v.size or f.size < 3:
        raise GaugeCalibrationError(
            f"need >= 3 (load, voltage) pairs of equal count, got {f.size} loads and "
            f"{v.size} voltages"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(v))):
        raise GaugeCalibrationError("loads and voltages must be finite")
    f_mean = float(np.mean(f))
    sxx = float(np.sum((f - f_mean) ** 2))
    if sxx <= 1e-30 * max(1.0, f_mean**2) * f.size:
        raise GaugeCalibrationError("the loads must not all be equal")
    v_mean = float(np.mean(v))
    slope = float(np.sum((f - f_mean) * (v - v_mean)) / sxx)
    if slope == 0.0:
        raise GaugeCalibrationError("the voltage does not change with the load (zero slope)")
    intercept = v_mean - slope * f_mean
    residuals = v - (intercept + slope * f)
    dof = f.size - 2
    s2 = float(np.sum(residuals**2)) / dof
    slope_se = math.sqrt(s2 / sxx)
    intercept_se = math.sqrt(s2 * (1.0 / f.size + f_mean**2 / sxx))
    cal = GaugeCalibration(
        gain_n_per_v=1.0 / slope,
        offset_v=intercept,
        gain_stderr_n_per_v=slope_se / slope**2,
        offset_stderr_v=intercept_se,
    )
    return CalibrationFit(cal, slope, slope_se, math.sqrt(s2), int(f.size))


@dataclass(frozen=True, slots=True)
class NoLoadReading:
    """A no-load (tare) reading: the mean of the bridge voltage over a window.

    Attributes:
        t_s: Mid-time of the window [s].
        zero_v: Mean voltage [V].
        noise_v: Standard deviation of the samples [V] (ddof = 1).
        samples: Number of samples (>= 2).
    """

    t_s: float
    zero_v: float
    noise_v: float
    samples: int

    def __post_init__(self) -> None:
        for name in ("t_s", "zero_v", "noise_v"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if self.noise_v < 0.0:
            raise ValueError(f"noise_v must be >= 0 V, got {self.noise_v}")
        if self.samples < 2:
            raise ValueError(f"samples must be >= 2, got {self.samples}")

    @property
    def sem_v(self) -> float:
        """Standard error of the zero [V] = noise / sqrt(samples)."""
        return self.noise_v / math.sqrt(self.samples)


def tare(times_s: np.ndarray, voltages_v: np.ndarray) -> NoLoadReading:
    """A no-load reading from samples taken with no load (mean, std, mid-time).

    Raises:
        TrialError: With fewer than 2 samples or non-finite values.
    """
    t = np.asarray(times_s, dtype=float).ravel()
    v = np.asarray(voltages_v, dtype=float).ravel()
    if t.size != v.size or v.size < 2:
        raise TrialError(f"a tare needs >= 2 samples with times, got {v.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise TrialError("tare samples must be finite")
    return NoLoadReading(
        t_s=0.5 * (float(t[0]) + float(t[-1])),
        zero_v=float(np.mean(v)),
        noise_v=float(np.std(v, ddof=1)),
        samples=int(v.size),
    )


class NoLoadAccumulator:
    """Collects no-load samples for ``duration_s`` from ``t_start_s`` (a tare service window).

    Args:
        t_start_s: Window start [s].
        duration_s: Window length [s], > 0.
    """

    def __init__(self, t_start_s: float, duration_s: float) -> None:
        require_above_zero("duration_s", duration_s, "s")
        self._t0 = float(t_start_s)
        self._t1 = self._t0 + float(duration_s)
        self._t: list[float] = []
        self._v: list[float] = []

    def add(self, t_s: float, voltage_v: float) -> bool:
        """Add one sample (ignored before the window); True once the window is complete."""
        if t_s >= self._t1:
            return True
        if t_s >= self._t0:
            self._t.append(float(t_s))
            self._v.append(float(voltage_v))
        return False

    @property
    def samples(self) -> int:
        """Samples collected."""
        return len(self._v)

    def result(self) -> NoLoadReading:
        """The reading (see `tare`)."""
        return tare(np.array(self._t), np.array(self._v))


@dataclass(frozen=True, slots=True)
class GaugeReading:
    """One converted sample (the fields of robochlam_msgs/StrainGauge).

    Attributes:
        t_s: Sample time [s].
        voltage_v: Raw bridge voltage [V].
        zero_voltage_v: Start-of-trial zero [V].
        drift_v: Drift estimate at this sample [V] (0 while provisional).
        force_n: Thrust [N] along swimmer_body +x.
        uncertainty_n: One standard deviation [N].
        provisional: True until the end-of-trial zero is known.
        trial: Trial counter.
    """

    t_s: float
    voltage_v: float
    zero_voltage_v: float
    drift_v: float
    force_n: float
    uncertainty_n: float
    provisional: bool
    trial: int


@dataclass(frozen=True, slots=True)
class CorrectedTrial:
    """A finished trial with the drift correction applied (arrays of shape (n,)).

    Attributes:
        trial: Trial counter.
        t_s: Sample times [s].
        voltage_v: Raw voltages [V].
        zero_v: Interpolated zero V_zero(t) [V].
        drift_v: V_zero(t) - V_start [V].
        force_n: Drift-corrected thrust [N].
        uncertainty_n: Per-sample standard deviation [N].
        start: Start-of-trial no-load reading.
        end: End-of-trial no-load reading.
        gain_n_per_v: Calibration gain used [N/V].
    """

    trial: int
    t_s: np.ndarray
    voltage_v: np.ndarray
    zero_v: np.ndarray
    drift_v: np.ndarray
    force_n: np.ndarray
    uncertainty_n: np.ndarray
    start: NoLoadReading
    end: NoLoadReading
    gain_n_per_v: float

    def readings(self) -> list[GaugeReading]:
        """The corrected samples as records (provisional False)."""
        return [
            GaugeReading(float(t), float(v), self.start.zero_v, float(d), float(f), float(u),
                         False, self.trial)
            for t, v, d, f, u in zip(self.t_s, self.voltage_v, self.drift_v, self.force_n,
                                     self.uncertainty_n, strict=True)
        ]

    def period_mean(self, cycles: Sequence[Cycle]) -> PeriodMean:
        """Mean thrust over whole cycles with its uncertainty (:func:`trial_period_mean`)."""
        return trial_period_mean(self.t_s, self.force_n, self.uncertainty_n, self.gain_n_per_v,
                                 0.5 * (self.start.noise_v + self.end.noise_v), cycles)


def trial_zero_sigma_n(uncertainty_n: np.ndarray, gain_n_per_v: float, noise_v: float
                       ) -> np.ndarray:
    """The zero's standard error [N] in each sample of a corrected trial.

    A sample's uncertainty is ``|gain| sqrt(noise^2 + sigma_zero^2)`` (module docstring), so the
    zero's part is ``sqrt(u^2 - (gain noise)^2)``; this needs only what the
    robochlam_msgs/CorrectedTrial message carries.
    """
    u = np.asarray(uncertainty_n, dtype=float)
    return np.sqrt(np.clip(u**2 - (gain_n_per_v * noise_v) ** 2, 0.0, None))


def trial_period_mean(
    t_s: np.ndarray,
    force_n: np.ndarray,
    uncertainty_n: np.ndarray,
    gain_n_per_v: float,
    noise_v: float,
    cycles: Sequence[Cycle],
) -> PeriodMean:
    """Period mean of a drift-corrected trial: one implementation for the sweep and the analysis.

    The mean and its statistical part are :func:`robochlam_nodes.compare.means.period_mean` of
    the samples with their measured noise (``sample_noise``); the systematic part is the
    interpolated zero's standard error at the mid-time of the cycles
    (:func:`trial_zero_sigma_n`: the zero error is linear in time, so its average over the
    window is its value at the mid-time), the paper's error bar.

    Args:
        t_s: Sample times [s], increasing.
        force_n: Drift-corrected thrust [N].
        uncertainty_n: Per-sample standard deviation [N].
        gain_n_per_v: Calibration gain [N/V] (0 when unknown: no systematic part).
        noise_v: Mean no-load noise [V].
        cycles: Whole cycles to average.

    Raises:
        CompareError: Without a cycle, or when the samples do not cover one.
    """
    from robochlam_nodes.compare.means import period_mean

    t = np.asarray(t_s, dtype=float)
    systematic = 0.0
    if cycles and math.isfinite(gain_n_per_v) and gain_n_per_v != 0.0:
        zero = trial_zero_sigma_n(uncertainty_n, gain_n_per_v, noise_v)
        t_mid = 0.5 * (cycles[0].t_start_s + cycles[-1].t_end_s)
        systematic = float(np.interp(t_mid, t, zero))
    return period_mean(t, force_n, cycles, systematic_sigma=systematic, sample_noise=True)


def _weight(t: np.ndarray | float, start: NoLoadReading, end: NoLoadReading) -> np.ndarray:
    return (np.asarray(t, dtype=float) - start.t_s) / (end.t_s - start.t_s)


def _zero_variance(w: np.ndarray | float, start: NoLoadReading, end: NoLoadReading) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    return (1.0 - w) ** 2 * start.sem_v**2 + w**2 * end.sem_v**2


def drift_zero(
    start: NoLoadReading, end: NoLoadReading, times_s: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's no-load correction: the zero interpolated linearly between two no-load readings.

    One implementation for the live strain-gauge node (bridge volts) and the offline analysis of
    a bag's rest segments (newtons): the unit is that of the readings.

    Args:
        start: No-load reading before the trial (its ``t_s`` is the window's mid-time).
        end: No-load reading after the trial (end.t_s > start.t_s).
        times_s: Times [s] at which the zero is wanted.

    Returns:
        (zero, its standard error) at ``times_s``, in the readings' unit.

    Raises:
        TrialError: If the end reading does not follow the start reading.
    """
    if not end.t_s > start.t_s:
        raise TrialError(
            f"the end-of-trial zero (t = {end.t_s} s) must follow the start zero "
            f"(t = {start.t_s} s)"
        )
    w = _weight(times_s, start, end)
    zero = start.zero_v + (end.zero_v - start.zero_v) * w
    return zero, np.sqrt(_zero_variance(w, start, end))


def correct_drift(
    calibration: GaugeCalibration,
    start: NoLoadReading,
    end: NoLoadReading,
    times_s: np.ndarray,
    voltages_v: np.ndarray,
    trial: int = 0,
) -> CorrectedTrial:
    """Apply the linear thermal-drift correction to a trial's samples.

    Args:
        calibration: Gauge calibration (its gain; the offset is replaced by the readings).
        start: No-load reading before the trial.
        end: No-load reading after the trial (end.t_s > start.t_s).
        times_s: Sample times [s].
        voltages_v: Raw voltages [V].
        trial: Trial counter.

    Raises:
        TrialError: If the end reading does not follow the start reading.
    """
    t = np.asarray(times_s, dtype=float).ravel()
    v = np.asarray(voltages_v, dtype=float).ravel()
    zero, zero_sigma = drift_zero(start, end, t)
    noise = 0.5 * (start.noise_v + end.noise_v)
    sigma = abs(calibration.gain_n_per_v) * np.sqrt(noise**2 + zero_sigma**2)
    return CorrectedTrial(
        trial=trial,
        t_s=t,
        voltage_v=v,
        zero_v=zero,
        drift_v=zero - start.zero_v,
        force_n=calibration.force(v, zero),
        uncertainty_n=sigma,
        start=start,
        end=end,
        gain_n_per_v=calibration.gain_n_per_v,
    )


class StrainGaugeConverter:
    """Live conversion with trials: provisional values now, the corrected series at trial end.

    Outside a trial the calibration offset serves as the zero (provisional, uncertainty from the
    calibration's offset error). `begin_trial` takes the start zero; samples are converted with
    it and kept; `end_trial` takes the end zero and returns the drift-corrected trial. Every
    provisional sample's uncertainty also carries the drift its zero may have taken since
    (the calibration's ``drift_spec_v_per_s``, module docstring).

    Args:
        calibration: The gauge calibration.
        max_trial_samples: Largest number of samples kept per trial (10 h at 1 kHz by default,
            16 bytes each).
    """

    def __init__(self, calibration: GaugeCalibration, max_trial_samples: int = 36_000_000
                 ) -> None:
        self._cal = calibration
        self._max = int(max_trial_samples)
        self._trial = 0
        self._start: NoLoadReading | None = None
        self._first_t: float | None = None
        self._t = array("d")
        self._v = array("d")

    @property
    def calibration(self) -> GaugeCalibration:
        """The calibration in use."""
        return self._cal

    @property
    def trial(self) -> int:
        """Counter of the current (or last) trial; 0 before the first."""
        return self._trial

    @property
    def in_trial(self) -> bool:
        """True between `begin_trial` and `end_trial`."""
        return self._start is not None

    def begin_trial(self, start: NoLoadReading) -> int:
        """Start a trial with its no-load reading; returns the new trial counter.

        Raises:
            TrialError: If a trial is already open.
        """
        if self._start is not None:
            raise TrialError(f"trial {self._trial} is still open; end it first")
        self._trial += 1
        self._start = start
        self._t, self._v = array("d"), array("d")
        return self._trial

    def process(self, t_s: float, voltage_v: float) -> GaugeReading:
        """Convert one live sample (provisional: start zero, no drift correction).

        Its uncertainty: the zero's error (the calibration offset's, or the start tare's noise
        and standard error) and the drift allowance ``drift_spec |t - t_zero|``.
        """
        cal = self._cal
        if self._first_t is None:
            self._first_t = float(t_s)
        if self._start is None:
            zero, sigma_v = cal.offset_v, cal.offset_stderr_v
            since = self._first_t
        else:
            zero = self._start.zero_v
            sigma_v = math.hypot(self._start.noise_v, self._start.sem_v)
            since = self._start.t_s
            if len(self._v) >= self._max:
                raise TrialError(f"trial {self._trial} exceeds {self._max} samples")
            self._t.append(float(t_s))
            self._v.append(float(voltage_v))
        if cal.drift_spec_v_per_s > 0.0:
            sigma_v = math.hypot(sigma_v, cal.drift_spec_v_per_s * (float(t_s) - since))
        force = cal.gain_n_per_v * (float(voltage_v) - zero)
        return GaugeReading(float(t_s), float(voltage_v), zero, 0.0, force,
                            abs(cal.gain_n_per_v) * sigma_v, True, self._trial)

    def end_trial(self, end: NoLoadReading) -> CorrectedTrial:
        """Close the trial with its end zero and return the drift-corrected series.

        Raises:
            TrialError: If no trial is open or the end precedes the start.
        """
        if self._start is None:
            raise TrialError("no trial is open")
        if not end.t_s > self._start.t_s:
            raise TrialError(
                f"the end-of-trial zero (t = {end.t_s} s) must follow the start zero "
                f"(t = {self._start.t_s} s); the trial stays open"
            )
        start, self._start = self._start, None
        t = np.array(self._t, dtype=float)
        v = np.array(self._v, dtype=float)
        self._t, self._v = array("d"), array("d")
        return correct_drift(self._cal, start, end, t, v, self._trial)
