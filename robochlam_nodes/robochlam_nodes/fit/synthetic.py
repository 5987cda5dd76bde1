"""Synthetic fit data from a known scene: the cheap path for coverage tests and benchmarks.

The measured quantities are made exactly as :mod:`.data` makes them from a bag, from the
model's prediction of a *true* tail, with Gaussian noise of known standard deviation: the
period-mean thrust (plus a gauge offset) and shape frames at uniformly spread phases (lateral
noise per point), reduced to their first harmonics with :func:`~.data.shape_harmonics`.
"""

from __future__ import annotations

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
