"""The sweep plan: which actuation points, in which order, with which protocol timings.

A sweep drives one tail (a :class:`~robochlam_nodes.analysis.tail.TailDescription`) at one
base-angle amplitude a0 through a list of angular frequencies omega. The points can be given as
omegas, or as a range of the dimensionless length calL = L (omega xi_perp / A)^(1/4) (paper,
after eq. 6), converted with the tail: omega = A calL^4 / (xi_perp L^4).

The protocol of every point (:mod:`.protocol`): a no-load tare of ``tare_s``, a ramp up over
``ramp_periods`` periods, ``settle_periods`` periods of settling, ``cycles`` whole periods
averaged, a ramp down over ``ramp_periods`` periods, ``rest_s`` of rest and the end-of-trial
tare (the paper's drift correction interpolates the zero between the two tares).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from robochlam_nodes.analysis.tail import TailDescription, relaxation_time_s
from robochlam_nodes.ehd.methods import method_names
from robochlam_nodes.ehd.scene import omega_for_dimensionless_length
from robochlam_nodes.sweep.errors import SweepPlanError

#: Longest list of points a plan accepts (a typo such as 1:3:1000 must not start a day's run).
MAX_POINTS = 200


def parse_omegas(text: str) -> tuple[float, ...]:
    """Angular frequencies from ``"w1,w2,..."`` [rad/s], each finite and > 0.

    Raises:
        SweepPlanError: Naming the offending item.
    """
    items = [item.strip() for item in str(text).split(",")]
    if not items or any(item == "" for item in items):
        raise SweepPlanError(
            f"--omegas must be a comma-separated list of angular frequencies in rad/s, "
            f"e.g. 0.5,1.31,5.24; got {text!r}"
        )
    out = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise SweepPlanError(f"--omegas: {item!r} is not a number (rad/s)") from None
        if not (math.isfinite(value) and value > 0.0):
            raise SweepPlanError(f"--omegas: each omega must be a finite number > 0 rad/s, "
                                 f"got {item}")
        out.append(value)
    return tuple(out)


def parse_length_range(text: str) -> tuple[float, float, int]:
    """A calL range ``"a:b:n"``: n points from a to b inclusive (a, b > 0, n >= 1).

    Raises:
        SweepPlanError: Naming the offending part.
    """
    parts = str(text).split(":")
    if len(parts) != 3:
        raise SweepPlanError(f"--calL-range must be a:b:n (start, stop, count), got {text!r}")
    try:
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise SweepPlanError(f"--calL-range: start and stop must be numbers, got {text!r}"
                             ) from None
    try:
        n = int(parts[2])
    except ValueError:
        raise SweepPlanError(f"--calL-range: the count must be an integer, got {parts[2]!r}"
                             ) from None
    if not (math.isfinite(a) and math.isfinite(b) and a > 0.0 and b > 0.0):
        raise SweepPlanError(f"--calL-range: start and stop must be > 0, got {a} and {b}")
    if not 1 <= n <= MAX_POINTS:
        raise SweepPlanError(f"--calL-range: the count must be in [1, {MAX_POINTS}], got {n}")
    if n == 1 and a != b:
        raise SweepPlanError(f"--calL-range: one point needs start == stop, got {a} and {b}")
    return a, b, n


#: Bounds of the settings: a sweep point lasts hours at most, not years.
MAX_CYCLES = 10_000
MAX_PERIODS = 1_000.0
MAX_WINDOW_S = 3_600.0


@dataclass(frozen=True, slots=True)
class SweepSettings:
    """Protocol timings and model options shared by every point.

    Attributes:
        amplitude_rad: Base-angle amplitude a0 [rad], in (0, pi/2).
        cycles: Whole periods averaged per point, >= 1.
        settle_periods: Periods excluded after the ramp, >= 0 (the paper: about two).
        ramp_periods: Ramp-up and ramp-down duration in periods, >= 0.
        tare_s: Length of each no-load window [s], > 0.
        rest_s: Rest after the ramp down, before the end tare [s], >= 0.
        method: Model method of the predicted force and the residual: ``auto`` or a name of
            the registry (``ehd.methods.method_names()``).
        tolerance: Relative tolerance passed to the model, in (0, 1).
    """

    amplitude_rad: float = 0.435
    cycles: int = 3
    settle_periods: float = 2.0
    ramp_periods: float = 2.0
    tare_s: float = 1.0
    rest_s: float = 1.0
    method: str = "auto"
    tolerance: float = 0.01

    def __post_init__(self) -> None:
        a = float(self.amplitude_rad)
        if not (math.isfinite(a) and 0.0 < a < math.pi / 2):
            raise ValueError(f"amplitude_rad must be in (0, pi/2) rad, got {self.amplitude_rad}")
        if (isinstance(self.cycles, bool) or int(self.cycles) != self.cycles
                or not 1 <= self.cycles <= MAX_CYCLES):
            raise ValueError(f"cycles must be an integer in 1..{MAX_CYCLES}, got {self.cycles}")
        for name, low, strict, high, unit in (
            ("settle_periods", 0.0, False, MAX_PERIODS, "periods"),
            ("ramp_periods", 0.0, False, MAX_PERIODS, "periods"),
            ("tare_s", 0.0, True, MAX_WINDOW_S, "s"),
            ("rest_s", 0.0, False, MAX_WINDOW_S, "s"),
        ):
            value = float(getattr(self, name))
            ok = math.isfinite(value) and (value > low if strict else value >= low)
            if not ok or value > high:
                raise ValueError(f"{name} must be {'>' if strict else '>='} {low:g} {unit} and "
                                 f"<= {high:g} {unit}, got {getattr(self, name)}")
            object.__setattr__(self, name, value)
        if self.method not in method_names():
            raise ValueError(f"method must be one of {', '.join(method_names())}, "
                             f"got {self.method!r}")
        tol = float(self.tolerance)
        if not (math.isfinite(tol) and 0.0 < tol < 1.0):
            raise ValueError(f"tolerance must be in (0, 1), got {self.tolerance}")
        object.__setattr__(self, "amplitude_rad", a)
        object.__setattr__(self, "cycles", int(self.cycles))
        object.__setattr__(self, "tolerance", tol)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One actuation point of a sweep.

    Attributes:
        index: Position in the plan (0-based).
        angular_frequency_rad_s: omega [rad/s], > 0.
        dimensionless_length: calL of the tail at omega (nominal tail description).
    """

    index: int
    angular_frequency_rad_s: float
    dimensionless_length: float

    @property
    def period_s(self) -> float:
        """2 pi / omega [s]."""
        return 2.0 * math.pi / self.angular_frequency_rad_s


#: Rest before each end tare (and, where asked, settling before the averaged cycles) in the
#: tail's slowest relaxation times, at least (``analysis.tail.relaxation_time_s``).
REST_RELAXATIONS = 3.0
#: Rest and settling of a Scotch-yoke drive, in relaxation times. It ramps the crank's speed at
#: full amplitude and stops the lever at whatever angle the crank reaches: held at the peak, the
#: relaxing tail pulls on the gauge by -32 % of the running thrust after 3 relaxation times,
#: -1.7 % after 6, -0.7 % after 7 (the paper's tail at 3 rad/s, :class:`NonlinearTail`; held at
#: zero, +0.05 % after 3). After a speed ramp over one period, 3 relaxation times of settling
#: leave the next period's mean 1.2 % off at 3 rad/s, 4 leave 0.3 % (2-5.24 rad/s).
YOKE_REST_RELAXATIONS = 7.0
YOKE_SETTLE_RELAXATIONS = 4.0


def settled_for(settings: SweepSettings, tail: TailDescription,
                omega_max_rad_s: float | None = None, yoke: bool = False) -> SweepSettings:
    """``settings`` with the rest (and the settling, given ``omega_max_rad_s``) long enough.

    After the ramp down the tail still relaxes, pulling on the gauge, for a few relaxation
    times: an end tare taken within one of the ramp reads the pull as the zero (on rig-sim, 1 s
    of rest against the paper tail's 1.4 s made the corrected means 45 % and 85 % high). The
    rest is raised to ``REST_RELAXATIONS`` relaxation times; with ``omega_max_rad_s`` the
    settling periods are too, counted at that (the fastest) frequency. A Scotch-yoke drive
    (``yoke``) needs more of both (:data:`YOKE_REST_RELAXATIONS`).
    """
    tau = relaxation_time_s(tail)
    rest_n = YOKE_REST_RELAXATIONS if yoke else REST_RELAXATIONS
    settle_n = YOKE_SETTLE_RELAXATIONS if yoke else REST_RELAXATIONS
    settle = settings.settle_periods
    if omega_max_rad_s is not None:
        settle = max(settle, settle_n * tau * omega_max_rad_s / (2 * math.pi))
    return dataclasses.replace(settings, rest_s=max(settings.rest_s, rest_n * tau),
                               settle_periods=settle)


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """A tail, the protocol settings and the points, in the order they are run.

    Attributes:
        tail: The (nominal) tail and fluid.
        settings: Protocol timings and model options.
        points: The points, indices 0..n-1, at least one.
    """

    tail: TailDescription
    settings: SweepSettings
    points: tuple[SweepPoint, ...]

    def __post_init__(self) -> None:
        if not self.points:
            raise SweepPlanError("a sweep needs at least one point")
        if len(self.points) > MAX_POINTS:
            raise SweepPlanError(f"a sweep holds at most {MAX_POINTS} points, got "
                                 f"{len(self.points)}")
        for k, point in enumerate(self.points):
            if point.index != k:
                raise SweepPlanError(f"point {k} has index {point.index}; indices must be 0..n-1")

    @classmethod
    def from_omegas(cls, tail: TailDescription, settings: SweepSettings,
                    omegas_rad_s: tuple[float, ...] | list[float]) -> SweepPlan:
        """A plan over the given angular frequencies [rad/s] (run in the given order)."""
        points = []
        for k, omega in enumerate(omegas_rad_s):
            omega = float(omega)
            if not (math.isfinite(omega) and omega > 0.0):
                raise SweepPlanError(f"omega {k} must be a finite number > 0 rad/s, got {omega}")
            ell = tail.scene(settings.amplitude_rad, omega).dimensionless_length
            points.append(SweepPoint(k, omega, ell))
        return cls(tail, settings, tuple(points))

    @classmethod
    def from_length_range(cls, tail: TailDescription, settings: SweepSettings,
                          start: float, stop: float, count: int) -> SweepPlan:
        """A plan over ``count`` calL values from ``start`` to ``stop`` (inclusive)."""
        ells = np.linspace(start, stop, count) if count > 1 else np.array([start])
        omegas = [omega_for_dimensionless_length(float(e), tail.filament, tail.drag)
                  for e in ells]
        return cls.from_omegas(tail, settings, omegas)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plan (tail, settings, points)."""
        return {
            "tail": self.tail.to_dict(),
            "settings": self.settings.to_dict(),
            "points": [
                {"index": p.index, "angular_frequency_rad_s": p.angular_frequency_rad_s,
                 "dimensionless_length": p.dimensionless_length}
                for p in self.points
            ],
        }

    def fingerprint(self) -> str:
        """A hash of everything that defines the measurement (not the tail file's path)."""
        data = self.to_dict()
        data["tail"] = {k: v for k, v in data["tail"].items() if k not in ("source",)}
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]
