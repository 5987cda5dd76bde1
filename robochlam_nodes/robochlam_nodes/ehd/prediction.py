"""The one result record every model method returns."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class Prediction:
    """A periodic-steady-state prediction for one scene.

    "Phase" is always the actuation phase ``omega t + phase_rad`` of the base angle
    ``a0 sin(phase)``. Every force is thrust: the force the tail exerts on the body along
    ``swimmer_body`` +x (= -x of ``tail_base``), positive when it pushes the swimmer forward.
    Shapes are in ``tail_base`` [m]. The record never holds NaN or inf.

    Attributes:
        method: Name of the method that produced it ("linear", "linear-fd", "nonlinear").
        mean_force_n: Period-mean thrust <F> [N].
        dimensionless_length: calL of the scene.
        dimensionless_force: calF = <F> / (a0^2 l_w^2 (xi_perp - xi_par) omega) (eq. 8).
        compute_time_s: Wall time spent computing it [s].
        error_estimate: Estimated relative error of ``mean_force_n`` (>= 0).
        converged: False when the method failed or fell back; ``message`` says why.
        message: Human-readable status.
        phases_rad: One period of phases, increasing in [0, 2 pi), shape (M,).
        force_n: Instantaneous thrust at those phases [N], shape (M,).
        s_m: Arc length (or x for small-slope methods) of the shape samples [m], shape (N,).
        x_m: tail_base x of the centreline [m], shape (M, N).
        y_m: tail_base y of the centreline [m], shape (M, N).
    """

    method: str
    mean_force_n: float
    dimensionless_length: float
    dimensionless_force: float
    compute_time_s: float
    error_estimate: float
    converged: bool
    message: str
    phases_rad: np.ndarray
    force_n: np.ndarray
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray

    def __post_init__(self) -> None:
        for name in (
            "mean_force_n",
            "dimensionless_length",
            "dimensionless_force",
            "compute_time_s",
            "error_estimate",
        ):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, value)
        if self.compute_time_s < 0.0:
            raise ValueError(f"compute_time_s must be >= 0 s, got {self.compute_time_s}")
        if self.error_estimate < 0.0:
            raise ValueError(f"error_estimate must be >= 0, got {self.error_estimate}")
        arrays = {}
        for name in ("phases_rad", "force_n", "s_m", "x_m", "y_m"):
            arr = np.array(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must hold only finite values")
            arr.setflags(write=False)
            arrays[name] = arr
            object.__setattr__(self, name, arr)
        phases = arrays["phases_rad"]
        m = phases.size
        n = arrays["s_m"].size
        if phases.ndim != 1 or m < 1:
            raise ValueError(f"phases_rad must be 1-D and non-empty, got shape {phases.shape}")
        if np.any(phases < 0.0) or np.any(phases >= TWO_PI) or np.any(np.diff(phases) <= 0.0):
            raise ValueError("phases_rad must increase strictly within [0, 2 pi)")
        if arrays["force_n"].shape != (m,):
            raise ValueError(f"force_n must have shape ({m},), got {arrays['force_n'].shape}")
        if arrays["s_m"].ndim != 1 or n < 2:
            raise ValueError(f"s_m must be 1-D with >= 2 samples, got {arrays['s_m'].shape}")
        for name in ("x_m", "y_m"):
            if arrays[name].shape != (m, n):
                raise ValueError(f"{name} must have shape ({m}, {n}), got {arrays[name].shape}")

    def _bracket(self, phase_rad: float) -> tuple[int, int, float]:
        """Indices of the two stored phases around ``phase_rad`` and the weight of the second."""
        phase = float(phase_rad)
        if not math.isfinite(phase):
            raise ValueError(f"phase_rad must be finite, got {phase}")
        p = phase % TWO_PI
        phases = self.phases_rad
        m = phases.size
        if m == 1:
            return 0, 0, 0.0
        j = int(np.searchsorted(phases, p, side="right"))
        i0 = (j - 1) % m
        i1 = j % m
        p0 = phases[i0]
        p1 = phases[i1] if j < m else phases[0] + TWO_PI
        if j == 0:
            p0 = phases[m - 1] - TWO_PI
        w = (p - p0) / (p1 - p0)
        return i0, i1, float(w)

    def force_at(self, phase_rad: float) -> float:
        """Instantaneous thrust [N] at an actuation phase (periodic linear interpolation)."""
        i0, i1, w = self._bracket(phase_rad)
        return float((1.0 - w) * self.force_n[i0] + w * self.force_n[i1])

    def shape_at(self, phase_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centreline (s, x, y) [m] in tail_base at an actuation phase (periodic interpolation)."""
        i0, i1, w = self._bracket(phase_rad)
        x = (1.0 - w) * self.x_m[i0] + w * self.x_m[i1]
        y = (1.0 - w) * self.y_m[i0] + w * self.y_m[i1]
        return self.s_m.copy(), x, y
