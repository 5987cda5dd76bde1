"""The paper's no-load correction offline: rests of a bag as no-load readings, zero drift removed.

A rest is a stretch between (or around) the steady conditions where the base angle stays
still: the longest run of joint-angle samples within ``still_fraction`` of the neighbouring
amplitude (at least ``min_still_rad``) of the gap's median angle, less ``settle_s`` at its start
(the tail relaxing) and ``guard_s`` at its end. With recorded Actuation and no joint angle, a
rest is the gap between two conditions with the same trims. The mean force over a rest is a
no-load reading (:class:`~robochlam_nodes.rig.strain_gauge.NoLoadReading` in newtons); a
condition is corrected by the zero interpolated linearly in time between the rest before and
the rest after it (:func:`~robochlam_nodes.rig.strain_gauge.drift_zero`, the same function the
strain-gauge node uses live), or by the one rest it has (a constant offset).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from robochlam_nodes.analysis.conditions import Condition
from robochlam_nodes.rig.errors import TrialError
from robochlam_nodes.rig.strain_gauge import NoLoadReading, drift_zero, tare


@dataclass(frozen=True, slots=True)
class RestConfig:
    """How rests are found (times [s], angles [rad])."""

    settle_s: float = 0.2
    guard_s: float = 0.05
    min_duration_s: float = 0.3
    still_fraction: float = 0.05
    min_still_rad: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("settle_s", "guard_s", "min_duration_s", "still_fraction", "min_still_rad"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value}")


class Rest(NamedTuple):
    """A rest segment and its no-load reading (``zero_v`` and ``noise_v`` in newtons)."""

    t_start_s: float
    t_end_s: float
    reading: NoLoadReading


class Correction(NamedTuple):
    """The no-load correction of one condition.

    Attributes:
        force_n: Corrected force at the condition's samples [N].
        zero_sigma_n: Standard error of the zero at the condition's mid-time [N].
        info: JSON-ready description (rests used, offset, drift).
    """

    force_n: np.ndarray
    zero_sigma_n: float
    info: dict[str, Any]


def _gaps(
    conditions: Sequence[Condition], t_first: float, t_last: float
) -> list[tuple[float, float, float]]:
    """(t0, t1, smallest neighbouring amplitude) of the gaps around and between conditions."""
    out = [(t_first, conditions[0].t_start_s, conditions[0].amplitude_rad)]
    for a, b in itertools.pairwise(conditions):
        out.append((a.t_end_s, b.t_start_s, min(a.amplitude_rad, b.amplitude_rad)))
    out.append((conditions[-1].t_end_s, t_last, conditions[-1].amplitude_rad))
    return [g for g in out if g[1] > g[0]]


def _longest_run(mask: np.ndarray) -> tuple[int, int] | None:
    if not np.any(mask):
        return None
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def find_rests(
    conditions: Sequence[Condition],
    t_force: np.ndarray,
    force_n: np.ndarray,
    t_angle: np.ndarray | None = None,
    angle_rad: np.ndarray | None = None,
    config: RestConfig | None = None,
) -> list[Rest]:
    """The rests of a bag with their no-load readings, in time order (see the module docstring).

    Args:
        conditions: The steady conditions, in time order.
        t_force: Force sample times [s], increasing.
        force_n: Force samples [N].
        t_angle: Base-angle sample times [s] (None: rests are the gaps between conditions).
        angle_rad: Base angle [rad].
        config: Thresholds and trims.
    """
    cfg = config or RestConfig()
    if t_force.size < 2 or not conditions:
        return []
    rests = []
    for g0, g1, amp in _gaps(conditions, float(t_force[0]), float(t_force[-1])):
        if t_angle is not None and angle_rad is not None:
            sel = (t_angle >= g0) & (t_angle <= g1)
            if np.count_nonzero(sel) < 2:
                continue
            ta, ya = t_angle[sel], angle_rad[sel]
            tol = max(cfg.still_fraction * amp, cfg.min_still_rad)
            run = _longest_run(np.abs(ya - np.median(ya)) <= tol)
            if run is None:
                continue
            r0, r1 = float(ta[run[0]]), float(ta[run[1] - 1])
        else:
            r0, r1 = g0, g1
        r0, r1 = r0 + cfg.settle_s, r1 - cfg.guard_s
        if r1 - r0 < cfg.min_duration_s:
            continue
        fsel = (t_force >= r0) & (t_force <= r1)
        if np.count_nonzero(fsel) < 2:
            continue
        rests.append(Rest(r0, r1, tare(t_force[fsel], force_n[fsel])))
    return rests


def correct_condition(
    condition: Condition, rests: Sequence[Rest], t_s: np.ndarray, force_n: np.ndarray
) -> Correction | None:
    """Remove the zero from a condition's force with the rests around it (None: no rest).

    Args:
        condition: The condition.
        rests: The bag's rests (:func:`find_rests`).
        t_s: The condition's sample times [s].
        force_n: Its force samples [N].
    """
    before = [r for r in rests if r.t_end_s <= condition.t_start_s + 1e-9]
    after = [r for r in rests if r.t_start_s >= condition.t_end_s - 1e-9]
    start = before[-1] if before else None
    end = after[0] if after else None
    mid = 0.5 * (condition.t_start_s + condition.t_end_s)
    if start is not None and end is not None:
        try:
            zero, _ = drift_zero(start.reading, end.reading, t_s)
            _, sigma_mid = drift_zero(start.reading, end.reading, mid)
        except TrialError:
            return None
        drift = (end.reading.zero_v - start.reading.zero_v) / (end.reading.t_s - start.reading.t_s)
        used = [start, end]
    elif start is not None or end is not None:
        only = start if start is not None else end
        assert only is not None
        zero = np.full(t_s.shape, only.reading.zero_v)
        sigma_mid = np.asarray(only.reading.sem_v)
        drift = None
        used = [only]
    else:
        return None
    offset = float(np.interp(mid, t_s, zero)) if t_s.size else float(zero.mean())
    info = {
        "rests": [
            {"t_start_s": r.t_start_s, "t_end_s": r.t_end_s, "mean_force_n": r.reading.zero_v,
             "noise_n": r.reading.noise_v, "samples": r.reading.samples}
            for r in used
        ],
        "offset_n": offset,
        "drift_n_per_s": drift,
        "zero_uncertainty_n": float(sigma_mid),
        "interpolated": drift is not None,
    }
    return Correction(force_n - zero, float(sigma_mid), info)


class ProvisionalZero(NamedTuple):
    """The zero under provisional thrust (start zero only: no end tare, no rests around it).

    Attributes:
        sigma_n: The zero's 1-sigma at the window's mid-time [N] (0: not known).
        basis: Which zero the numbers rest on, with that uncertainty (one line).
        drift_counted: Whether the gauge's readings carry an allowance for the drift since
            their zero (the gauge calibration's ``drift_spec_v_per_s``).
    """

    sigma_n: float
    basis: str
    drift_counted: bool


def provisional_zero(
    gauge: tuple[np.ndarray, np.ndarray, np.ndarray] | None, t0_s: float, t1_s: float
) -> ProvisionalZero:
    """The zero's uncertainty of provisional samples in [t0_s, t1_s], from strain_gauge/reading.

    A provisional sample's recorded uncertainty is its zero's (the calibration offset's error
    before any tare, trial 0; the start tare's noise and standard error in trial k > 0) plus the
    drift allowance ``|gain| drift_spec |t - t_zero|`` since that zero
    (:class:`robochlam_nodes.rig.strain_gauge.StrainGaugeConverter`). Its value at the window's
    mid-time is the zero's 1-sigma there; in a trial it also holds the gauge's per-sample noise,
    which makes it an upper bound (the start tare's standard error cannot be told from the noise
    in the readings). A drift allowance shows as an uncertainty that grows through the window;
    readings recorded without one (a calibration without a drift spec) leave the drift since the
    zero uncounted, and the basis says so.

    Args:
        gauge: The gauge readings (stamps [s], increasing; their ``uncertainty`` [N]; their
            ``trial`` counter), or None without strain_gauge/reading.
        t0_s: Window start [s].
        t1_s: Window end [s].
    """
    if gauge is None:
        return ProvisionalZero(
            0.0, "as recorded (no strain_gauge/reading, no rest, no corrected trial): the "
            "zero's uncertainty is unknown and not counted", False)
    t_s, uncertainty_n, trial = gauge
    sel = (t_s >= t0_s) & (t_s <= t1_s)
    if np.count_nonzero(sel) < 2:
        return ProvisionalZero(0.0, "no gauge reading in the window: the zero's uncertainty is "
                               "unknown and not counted", False)
    t, u = t_s[sel], uncertainty_n[sel]
    sigma = float(np.interp(0.5 * (t0_s + t1_s), t, u))
    drift_counted = bool(u[-1] > u[0] * (1.0 + 1e-9))
    k = int(np.median(trial[sel]))
    if k == 0:
        zero = "the gauge calibration's zero (no tare in the bag)"
    else:
        zero = f"start tare only (trial {k}, no end tare)"
    if drift_counted:
        basis = f"{zero}, drift not measured: +-{sigma:.2g} N"
        if k != 0:
            basis += " (the gauge's per-sample uncertainty, its noise included: an upper bound)"
    else:
        basis = (f"{zero}, drift neither measured nor counted: the gauge's readings carry no "
                 "drift allowance (its calibration states no drift_spec_v_per_s); the zero's "
                 f"recorded uncertainty +-{sigma:.2g} N")
    return ProvisionalZero(sigma, basis, drift_counted)
