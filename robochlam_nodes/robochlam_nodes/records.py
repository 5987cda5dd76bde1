"""Immutable records shared by the science subpackages (ROS-free).

The conversion between these records and ROS messages lives in ``robochlam_nodes.ros.convert``
and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class TailShape:
    """A tail centreline sampled along arc length, in the ``tail_base`` frame.

    Attributes:
        t_s: Time of the shape [s] (stamp of the frame or of the prediction).
        s_m: Arc length from the base [m], increasing, shape (N,).
        x_m: tail_base x [m] (along the undeflected tail), shape (N,).
        y_m: tail_base y [m] (lateral, +x turned 90 degrees counter-clockwise), shape (N,).
        valid: False when the shape must not be used; ``reason`` says why.
        confidence: In [0, 1].
        reason: Empty when valid.
        source: "camera", "linear", "linear-fd", "nonlinear", ...
        length_m: Tail length [m].
    """

    t_s: float
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    valid: bool = True
    confidence: float = 1.0
    reason: str = ""
    source: str = ""
    length_m: float = field(default=0.0)

    def __post_init__(self) -> None:
        s = np.asarray(self.s_m, dtype=float)
        x = np.asarray(self.x_m, dtype=float)
        y = np.asarray(self.y_m, dtype=float)
        if not (s.ndim == x.ndim == y.ndim == 1) or not (s.size == x.size == y.size):
            raise ValueError(
                f"s_m, x_m, y_m must be 1-D of one length, got {s.shape}, {x.shape}, {y.shape}"
            )
        if self.valid and not (
            np.all(np.isfinite(s)) and np.all(np.isfinite(x)) and np.all(np.isfinite(y))
        ):
            raise ValueError("a valid TailShape must hold only finite s_m, x_m, y_m")
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"confidence must be in [0, 1], got {self.confidence}")
        if not np.isfinite(self.t_s):
            raise ValueError(f"t_s must be finite, got {self.t_s}")
        object.__setattr__(self, "s_m", s)
        object.__setattr__(self, "x_m", x)
        object.__setattr__(self, "y_m", y)
        if self.length_m == 0.0 and s.size:
            object.__setattr__(self, "length_m", float(s[-1]))

    @classmethod
    def invalid(cls, t_s: float, reason: str, source: str = "", length_m: float = 0.0) -> TailShape:
        """An empty, invalid shape that says why."""
        empty = np.zeros(0)
        return cls(t_s, empty, empty, empty, False, 0.0, reason, source, length_m)
