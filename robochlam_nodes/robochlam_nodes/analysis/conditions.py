"""Steady actuation conditions of a run: from robochlam_msgs/Actuation, or fitted to the base angle.

With Actuation messages, a condition is a run of consecutive RUNNING samples whose amplitude and
angular frequency stay within ``tolerance`` (relative) of the run's first sample; the phase is
the recorded one. The actuator reached RUNNING somewhere between the run's first sample and the
sample before it, so the condition starts at that earlier sample (the earliest the transition
can have been): a settle time of whole periods counted from there ends on the wrap the
protocol measures from, whichever side of the transition a command fell (the settle time is
then at most one command interval short). Without an earlier sample less than a period before,
it starts at the first sample (at the phase-0 time extrapolated from it, when that sample is
within a step after phase 0).

Without them (a bag from another rig), the base angle psi(0, t) of sensor_msgs/JointState gives
the conditions: upward zero crossings (with hysteresis) cut it into cycles; consecutive cycles
of like period and amplitude form a condition; a least-squares fit of
``a0 sin(omega (t - t0) + phi) + c`` over the condition (omega refined by a bounded scalar
search) gives amplitude, frequency and phase, and the phase is ``omega (t - t0) + phi``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from robochlam_nodes.compare.cycles import TWO_PI, wrap_times
from robochlam_nodes.ehd.scene import Actuation

STATE_RUNNING = 2


@dataclass(frozen=True, slots=True)
class Condition:
    """One steady actuation condition.

    Attributes:
        amplitude_rad: a0 [rad].
        angular_frequency_rad_s: omega [rad/s].
        t_start_s: Start [s] (settle time counts from here).
        t_end_s: End [s].
        phase_t_s: Times of phase samples [s], increasing.
        phase_rad: Actuation phase at those times, wrapped to [0, 2 pi).
        source: "actuation" (recorded) or "joint_states" (fitted).
        fit_rms_rad: RMS residual of the base-angle fit [rad] (0 for recorded conditions).
        harmonic_amplitudes_rad: |psi_k| of the base angle at k omega, k = 1..n [rad], as the
            actuator reported them (its law: a sinusoid or the Scotch yoke's); empty for a
            sinusoid or a fitted condition.
    """

    amplitude_rad: float
    angular_frequency_rad_s: float
    t_start_s: float
    t_end_s: float
    phase_t_s: np.ndarray
    phase_rad: np.ndarray
    source: str
    fit_rms_rad: float = 0.0
    harmonic_amplitudes_rad: tuple[float, ...] = ()

    def actuation(self) -> Actuation:
        """The base angle of the condition for the model (its harmonics included)."""
        return Actuation.reported(self.amplitude_rad, self.angular_frequency_rad_s,
                                  self.harmonic_amplitudes_rad)

    @property
    def period_s(self) -> float:
        """2 pi / omega [s]."""
        return TWO_PI / self.angular_frequency_rad_s

    def wrap_times(self) -> np.ndarray:
        """Times [s] of the phase's upward wraps 2 pi -> 0 within the condition.

        Those between samples (:func:`robochlam_nodes.compare.cycles.wrap_times`) and, when the
        condition opens within one sample step after phase 0 (an actuation started from phase
        0, as the sweep's and the paper's protocol do), the wrap at its opening, extrapolated
        from the first sample: without it a condition's first whole cycle would be lost. A wrap
        after the last sample is not extrapolated (the actuation may have changed there): a
        record ends a little after its last whole cycle, as the sweep's protocol does.
        """
        wraps = wrap_times(self.phase_t_s, self.phase_rad)
        t, omega = self.phase_t_s, self.angular_frequency_rad_s
        if t.size < 2:
            return wraps
        p0 = float(self.phase_rad[0])
        if 0.0 <= p0 <= min(1.5 * omega * float(t[1] - t[0]), 0.25 * TWO_PI):
            t0 = float(t[0]) - p0 / omega
            if not (wraps.size and wraps[0] - t0 < 0.5 * self.period_s):
                wraps = np.concatenate(([t0], wraps))
        return wraps

    def phase_at(self, t_s: np.ndarray) -> np.ndarray:
        """Actuation phase in [0, 2 pi) at times ``t_s`` (interpolated in the unwrapped phase)."""
        unwrapped = np.unwrap(self.phase_rad)
        return np.mod(np.interp(np.asarray(t_s, dtype=float), self.phase_t_s, unwrapped), TWO_PI)


def _close(a: float, b: float, tolerance: float) -> bool:
    return abs(a - b) <= tolerance * max(abs(b), 1e-12)


def conditions_from_actuation(
    t_s: np.ndarray,
    amplitude_rad: np.ndarray,
    omega_rad_s: np.ndarray,
    phase_rad: np.ndarray,
    state: np.ndarray,
    tolerance: float = 0.01,
    harmonics: Sequence[Sequence[float]] | None = None,
) -> list[Condition]:
    """Split recorded Actuation samples into steady conditions (see the module docstring).

    ``harmonics`` (one sequence per sample, the messages' harmonic amplitudes) gives each
    condition the base-angle waveform of its last sample.
    """
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(amplitude_rad, dtype=float)
    w = np.asarray(omega_rad_s, dtype=float)
    p = np.asarray(phase_rad, dtype=float)
    st = np.asarray(state)
    out: list[Condition] = []
    start: int | None = None

    def close_run(i0: int, i1: int) -> None:
        if i1 - i0 >= 2:
            # Samples a period or more apart say nothing about when RUNNING began.
            before = i0 > 0 and t[i0] - t[i0 - 1] < TWO_PI / w[i0]
            start = float(t[i0 - 1] if before else t[i0])
            if not before and i1 - i0 >= 2:
                # A record that opens running, one step after phase 0: it started at phase 0.
                p0 = float(np.mod(p[i0], TWO_PI))
                if p0 <= min(1.5 * w[i0] * (t[i0 + 1] - t[i0]), 0.25 * TWO_PI):
                    start = float(t[i0]) - p0 / float(w[i0])
            out.append(
                Condition(
                    amplitude_rad=float(a[i0]),
                    angular_frequency_rad_s=float(w[i0]),
                    t_start_s=start,
                    t_end_s=float(t[i1 - 1]),
                    phase_t_s=t[i0:i1].copy(),
                    phase_rad=np.mod(p[i0:i1], TWO_PI),
                    source="actuation",
                    harmonic_amplitudes_rad=(
                        tuple(float(v) for v in harmonics[i1 - 1]) if harmonics else ()),
                )
            )

    for i in range(t.size):
        running = st[i] == STATE_RUNNING and a[i] > 0.0 and w[i] > 0.0
        if start is not None and not (
            running and _close(a[i], a[start], tolerance) and _close(w[i], w[start], tolerance)
        ):
            close_run(start, i)
            start = None
        if start is None and running:
            start = i
    if start is not None:
        close_run(start, t.size)
    return out


def _upward_crossings(t: np.ndarray, y: np.ndarray, hysteresis: float) -> np.ndarray:
    times = []
    armed = False
    # A gap in the samples (the actuator stopped publishing) breaks the signal: no crossing
    # may be interpolated across it.
    gap = 10.0 * float(np.median(np.diff(t)))
    for i in range(1, y.size):
        if t[i] - t[i - 1] > gap:
            armed = False
            continue
        if y[i - 1] < -hysteresis:
            armed = True
        if armed and y[i - 1] < 0.0 <= y[i]:
            frac = -y[i - 1] / (y[i] - y[i - 1])
            times.append(t[i - 1] + frac * (t[i] - t[i - 1]))
            armed = False
    return np.array(times)


def _fit_sine(t: np.ndarray, y: np.ndarray, omega0: float) -> tuple[float, float, float, float]:
    """Least-squares a sin(omega t + phi) + c; returns (a, omega, phi, rms)."""

    def linear(omega: float) -> tuple[np.ndarray, float]:
        m = np.column_stack((np.sin(omega * t), np.cos(omega * t), np.ones_like(t)))
        coef, *_ = np.linalg.lstsq(m, y, rcond=None)
        r = y - m @ coef
        return coef, float(np.mean(r * r))

    best = minimize_scalar(
        lambda om: linear(om)[1],
        bounds=(0.9 * omega0, 1.1 * omega0),
        method="bounded",
        options={"xatol": 1e-7 * omega0},
    )
    omega = float(best.x)
    (s, c, _), mse = linear(omega)
    return math.hypot(s, c), omega, math.atan2(c, s), math.sqrt(mse)


def conditions_from_base_angle(
    t_s: np.ndarray,
    angle_rad: np.ndarray,
    min_amplitude_rad: float = 0.05,
    period_tolerance: float = 0.05,
    amplitude_tolerance: float = 0.1,
    min_cycles: int = 3,
) -> list[Condition]:
    """Infer steady conditions from the base-angle signal psi(0, t) (see the module docstring).

    Args:
        t_s: Sample times [s], increasing.
        angle_rad: Base angle [rad] (joint tail_base position), zero at rest.
        min_amplitude_rad: Cycles of smaller half peak-to-peak are not actuation.
        period_tolerance: Relative period spread allowed within a condition.
        amplitude_tolerance: Relative amplitude spread allowed within a condition.
        min_cycles: Fewest cycles that make a condition.

    Returns:
        The conditions in time order.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_rad, dtype=float)
    if t.size < 8:
        return []
    crossings = _upward_crossings(t, y, hysteresis=0.25 * min_amplitude_rad)
    cycles = []
    for c0, c1 in itertools.pairwise(crossings):
        sel = (t >= c0) & (t < c1)
        if np.count_nonzero(sel) < 4:
            continue
        amp = 0.5 * float(np.max(y[sel]) - np.min(y[sel]))
        if amp >= min_amplitude_rad:
            cycles.append((c0, c1, amp))
    groups: list[list[tuple[float, float, float]]] = []
    for cyc in cycles:
        if groups:
            g = groups[-1]
            period_ref = float(np.median([c[1] - c[0] for c in g]))
            amp_ref = float(np.median([c[2] for c in g]))
            contiguous = abs(cyc[0] - g[-1][1]) <= 1e-9 + 0.01 * period_ref
            if (
                contiguous
                and _close(cyc[1] - cyc[0], period_ref, period_tolerance)
                and _close(cyc[2], amp_ref, amplitude_tolerance)
            ):
                g.append(cyc)
                continue
        groups.append([cyc])
    out: list[Condition] = []
    for g in groups:
        if len(g) < min_cycles:
            continue
        t0, t1 = g[0][0], g[-1][1]
        sel = (t >= t0) & (t <= t1)
        tt, yy = t[sel], y[sel]
        period = float(np.median([c[1] - c[0] for c in g]))
        amp, omega, phi, rms = _fit_sine(tt - t0, yy, TWO_PI / period)
        # Phase samples reach a quarter period beyond the group, so that the wraps at its first
        # and last crossing are seen.
        wide = (t >= t0 - 0.25 * period) & (t <= t1 + 0.25 * period)
        tt = t[wide]
        phase = np.mod(omega * (tt - t0) + phi, TWO_PI)
        out.append(
            Condition(
                amplitude_rad=amp,
                angular_frequency_rad_s=omega,
                t_start_s=float(t0),
                t_end_s=float(t1),
                phase_t_s=tt.copy(),
                phase_rad=phase,
                source="joint_states",
                fit_rms_rad=rms,
            )
        )
    return out
