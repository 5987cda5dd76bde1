"""Synthetic fit data from a known scene: the cheap path for coverage tests and benchmarks.

The measured quantities are made exactly as :mod:`.data` makes them from a bag, from the
model's prediction of a *true* tail, with Gaussian noise of known standard deviation: the
period-mean thrust (plus a gauge offset) and shape frames at uniformly spread phases (lateral
noise per point), reduced to their first harmonics with :func:`~.data.shape_harmonics`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.fit.data import ConditionData, FitData, shape_harmonics


def synthetic_data(
    truth: TailDescription,
    actuations: Sequence[tuple[float, float]],
    rng: np.random.Generator,
    thrust_sigma_n: float = 2e-5,
    shape_sigma_m: float = 3e-4,
    frames: int = 40,
    offset_n: float = 0.0,
    method: str = "linear",
) -> FitData:
    """Fit data of ``truth`` under the given (a0 [rad], omega [rad/s]) actuations.

    Args:
        truth: The true tail and fluid.
        actuations: (amplitude_rad, angular_frequency_rad_s) per condition.
        rng: Noise source.
        thrust_sigma_n: Noise of each period-mean thrust [N] (also its stated uncertainty).
        shape_sigma_m: Lateral noise of each shape sample [m].
        frames: Shape frames per condition (random phases).
        offset_n: Gauge offset added to every thrust [N].
        method: Model method generating the data.

    Returns:
        The fit data (one condition per actuation).
    """
    conds = []
    length = truth.filament.length_m
    for a0, omega in actuations:
        pred = predict(truth.scene(a0, omega), method=method)
        phases = rng.uniform(0.0, 2.0 * np.pi, frames)
        shots = []
        for ph in phases:
            s, _, y = pred.shape_at(float(ph))
            shots.append((s, y + rng.normal(0.0, shape_sigma_m, y.size)))
        harm = shape_harmonics(phases, shots, length)
        thrust = pred.mean_force_n + offset_n + rng.normal(0.0, thrust_sigma_n)
        conds.append(ConditionData(a0, omega, 0.0, 1.0, 3, thrust, thrust_sigma_n, harm))
    return FitData(tuple(conds), ("synthetic data",), "synthetic", frames * len(conds),
                   frames * len(conds))


def synthetic_record(
    truth: TailDescription,
    actuations: Sequence[tuple[float, float]],
    rng: np.random.Generator,
    *,
    cycles: int = 4,
    settle_periods: float = 2.0,
    gauge_noise_n: float = 1e-5,
    gauge_rate_hz: float = 200.0,
    shape_sigma_m: float = 3e-4,
    shapes_per_period: int = 16,
    offset_n: float = 0.0,
    drift_n_per_s: float = 0.0,
    rest_s: float = 3.0,
    rests: bool = True,
    method: str = "linear",
    drift_spec_n_per_s: float = 0.0,
    zero_sigma_n: float = 0.0,
    tolerance: float | None = None,
) -> FitData:
    """Fit data of ``truth`` through the bag's data path, from streams with known noise.

    A record as a bag holds it: a rest of ``rest_s`` (still tail, zero thrust) before,
    between and after the conditions; each condition starts at phase 0 and runs
    ``settle_periods`` + ``cycles`` periods (and a tenth). The gauge samples at
    ``gauge_rate_hz`` the model's instantaneous thrust (zero at rest) plus
    ``offset_n + drift_n_per_s t`` and white noise ``gauge_noise_n``; the tail's shape is
    sampled ``shapes_per_period`` times per period with lateral noise ``shape_sigma_m`` per
    point. The data are then reduced exactly as a bag's are (:func:`~.data.collect_conditions`:
    period means with the samples' measured noise, shape harmonics), and each rest is a no-load
    reading (:func:`robochlam_nodes.rig.strain_gauge.tare`) unless ``rests`` is False.

    Without rests the record is what a bag of provisional thrust holds (``run --record``: the
    start zero only): each condition's zero is known to ``hypot(zero_sigma_n,
    drift_spec_n_per_s t_mid)``, the start zero's error and the gauge's stated drift since it
    (the zero taken at t = 0), as the gauge's readings carry it
    (:func:`robochlam_nodes.analysis.no_load.provisional_zero`).

    ``tolerance`` is passed to the generating ``method`` (None: its default).

    Returns:
        The fit data (one condition per actuation; the rests as :class:`~.data.RestDatum`).
    """
    from robochlam_nodes.analysis.conditions import Condition
    from robochlam_nodes.fit.data import RestDatum, collect_conditions
    from robochlam_nodes.records import TailShape
    from robochlam_nodes.rig.strain_gauge import tare

    two_pi = 2.0 * np.pi
    length = truth.filament.length_m
    t, conds, chunks, shapes, rest_windows = 0.0, [], [], [], []
    for a0, omega in actuations:
        rest_windows.append((t, t + rest_s))
        t += rest_s
        period = two_pi / omega
        # Run on a tenth of a period past the last averaged cycle, as the sweep does, so that
        # its end lies inside the condition's samples.
        duration = (settle_periods + cycles + 0.1) * period
        scene = truth.scene(a0, omega)
        pred = (predict(scene, method=method) if tolerance is None
                else predict(scene, method=method, tolerance=tolerance))
        tc = np.arange(0.0, duration, 0.01)
        conds.append(Condition(a0, omega, t, t + tc[-1], t + tc, np.mod(omega * tc, two_pi),
                               "actuation"))
        tg = t + np.arange(0.0, duration, 1.0 / gauge_rate_hz)
        chunks.append((tg, np.interp(np.mod(omega * (tg - t), two_pi), pred.phases_rad,
                                     pred.force_n, period=two_pi)))
        for ts in t + settle_periods * period + np.arange(cycles * shapes_per_period) * (
                period / shapes_per_period):
            s, x, y = pred.shape_at(float(np.mod(omega * (ts - t), two_pi)))
            shapes.append(TailShape(float(ts), s, x, y + rng.normal(0.0, shape_sigma_m, y.size)))
        t += duration
    rest_windows.append((t, t + rest_s))
    for r0, r1 in rest_windows:
        tg = np.arange(r0, r1, 1.0 / gauge_rate_hz)
        chunks.append((tg, np.zeros_like(tg)))
    tm = np.concatenate([c[0] for c in chunks])
    order = np.argsort(tm, kind="stable")
    tm = tm[order]
    fm = np.concatenate([c[1] for c in chunks])[order]
    fm = fm + offset_n + drift_n_per_s * tm + rng.normal(0.0, gauge_noise_n, tm.size)
    notes: list[str] = []
    data, total, valid = collect_conditions(conds, tm, fm, shapes, length, settle_periods, notes)
    if not rests:
        data = [dataclasses.replace(
            c, zero_sigma_n=math.hypot(zero_sigma_n,
                                       drift_spec_n_per_s * 0.5 * (c.t_start_s + c.t_end_s)),
            zero="start zero only, drift not measured") for c in data]
    rest_data = []
    if rests:
        for r0, r1 in rest_windows:
            sel = (tm >= r0) & (tm < r1)
            reading = tare(tm[sel], fm[sel])
            rest_data.append(RestDatum(reading.t_s, reading.zero_v, reading.sem_v))
    return FitData(tuple(data), ("synthetic record", *notes), "synthetic", total, valid,
                   tuple(rest_data))
