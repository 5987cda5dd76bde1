"""Does the motor follow its command? A stall seen by comparing the commanded and read angles.

A motor that is jammed, unpowered or slipping keeps its encoder still while the actuator goes on
commanding an oscillation. Over the last ``window_s`` of a running actuation the range of the
base angle the encoder reads is compared with the range commanded: below ``min_ratio`` of it
(with at least ``min_range_rad`` commanded) the motor does not follow. The stall's length runs
from the first sample of the window that showed it (the motor stopped following within the
window before: the length is exact to ``window_s``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from robochlam_nodes.checks import require_positive


@dataclass(frozen=True, slots=True)
class FollowingConfig:
    """Thresholds of :class:`FollowingCheck`.

    Attributes:
        window_s: Span over which the ranges are compared [s].
        min_ratio: Read range / commanded range below which the motor does not follow [1].
        min_range_rad: Commanded range below which nothing is judged [rad].
    """

    window_s: float = 1.0
    min_ratio: float = 0.2
    min_range_rad: float = 0.05

    def __post_init__(self) -> None:
        for name in ("window_s", "min_ratio", "min_range_rad"):
            require_positive(name, getattr(self, name))


@dataclass(frozen=True, slots=True)
class Stall:
    """A stall: when it started, how long it lasted or lasts, and what was seen.

    Attributes:
        start_s: Time of the first sample of the window that showed it [s].
        length_s: Up to the last sample (or to the end) [s].
        commanded_range_rad: Base-angle range commanded over the last window [rad].
        read_range_rad: Base-angle range the encoder read over it [rad].
        ended: Whether the motor follows again.
    """

    start_s: float
    length_s: float
    commanded_range_rad: float
    read_range_rad: float
    ended: bool


@dataclass
class FollowingCheck:
    """Feed (time, commanded angle, read angle) samples; :meth:`update` says whether it stalls."""

    config: FollowingConfig = field(default_factory=FollowingConfig)
    _samples: deque[tuple[float, float, float]] = field(default_factory=deque)
    _start: float | None = None

    def reset(self) -> None:
        """Forget the samples (the actuation stopped, or a new drive)."""
        self._samples.clear()
        self._start = None

    def update(self, t_s: float, commanded_rad: float, read_rad: float,
               running: bool) -> Stall | None:
        """Add a sample; the stall now (``ended`` once the motor follows again), or None.

        Args:
            t_s: Sample time [s].
            commanded_rad: Base angle commanded [rad].
            read_rad: Base angle the encoder reads [rad].
            running: Whether the actuation runs (outside a run nothing is judged: a ramp or a
                stop is expected to lag, and an idle motor follows trivially).
        """
        if not running or not (math.isfinite(commanded_rad) and math.isfinite(read_rad)):
            self._samples.clear()
            return self._end(t_s)
        samples = self._samples
        samples.append((t_s, commanded_rad, read_rad))
        while samples and samples[0][0] < t_s - self.config.window_s:
            samples.popleft()
        if t_s - samples[0][0] < 0.9 * self.config.window_s:
            return None  # not a full window yet
        commanded = max(s[1] for s in samples) - min(s[1] for s in samples)
        read = max(s[2] for s in samples) - min(s[2] for s in samples)
        if commanded < self.config.min_range_rad:
            return self._end(t_s)
        if read >= self.config.min_ratio * commanded:
            return self._end(t_s, commanded, read)
        if self._start is None:
            self._start = samples[0][0]
        return Stall(self._start, t_s - self._start, commanded, read, ended=False)

    def _end(self, t_s: float, commanded: float = 0.0, read: float = 0.0) -> Stall | None:
        start, self._start = self._start, None
        if start is None:
            return None
        return Stall(start, t_s - start, commanded, read, ended=True)
