"""Does a device's clock keep the host's time? A frozen or wrong-rate sample clock, found.

The strain gauge stamps each sample with the device's time plus the smallest (host - device)
offset seen. A device clock that freezes or runs slow makes the stamps fall further and further
behind the host (the issue's ADC at half rate shifted thrust stamps by up to 118 s); one that
runs fast keeps pulling the offset down. :class:`DeviceClockCheck` takes, per batch of samples,
the host's receive time and the newest sample's device time, and finds both:

- **lag**: how far the newest sample is behind the host beyond the smallest offset (serial
  latency and batching: milliseconds; a slow or frozen clock: growing without bound);
- **rate**: device time elapsed over host time elapsed across the last ``window_s``.

A fault is reported once it has held for ``persist_s`` (a node that was stopped and drains its
backlog lags for less than that); its length runs from the first batch that showed it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from robochlam_nodes.checks import require_positive


@dataclass(frozen=True, slots=True)
class DeviceClockConfig:
    """Thresholds of :class:`DeviceClockCheck`.

    Attributes:
        max_lag_s: Lag of the newest sample beyond the smallest offset that is a fault [s].
        max_rate_error: |device rate / host rate - 1| that is a fault [1].
        window_s: Host time over which the rate is measured [s].
        persist_s: How long a fault must hold before it is reported [s].
    """

    max_lag_s: float = 1.0
    max_rate_error: float = 0.02
    window_s: float = 5.0
    persist_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("max_lag_s", "max_rate_error", "window_s", "persist_s"):
            require_positive(name, getattr(self, name))


@dataclass(frozen=True, slots=True)
class ClockFault:
    """A device clock fault.

    Attributes:
        start_s: Host time of the first batch that showed it [s].
        length_s: Up to the last batch [s].
        lag_s: How far the newest sample is behind the host now (beyond the offset) [s].
        rate: Device time per host time over the window (nan: window not full) [1].
        ended: Whether the clock keeps time again.
        advanced_s: Device time elapsed since the fault started [s].
    """

    start_s: float
    length_s: float
    lag_s: float
    rate: float
    ended: bool
    advanced_s: float = math.nan

    def describe(self) -> str:
        """The fault in words (frozen, slow or fast, and the stamps' lag)."""
        if self.length_s > 0.0 and self.advanced_s < 0.05 * self.length_s:
            kind = "frozen"
        elif math.isfinite(self.rate):
            kind = f"running at {self.rate:.2f} x the host's rate"
        else:
            kind = "behind the host"
        return f"device clock {kind}; stamps {self.lag_s:.1f} s behind the host"


@dataclass
class DeviceClockCheck:
    """Feed (host time, newest device time) per batch; :meth:`update` says if the clock is off."""

    config: DeviceClockConfig = field(default_factory=DeviceClockConfig)
    _offset: float | None = None
    _history: deque[tuple[float, float]] = field(default_factory=deque)
    _since: float | None = None
    _since_device: float = math.nan
    _reported: bool = False

    def reset(self) -> None:
        """Forget the device (a reconnect or a restarted device starts its clock again)."""
        self._offset, self._since, self._reported = None, None, False
        self._history.clear()

    def update(self, host_s: float, device_s: float) -> ClockFault | None:
        """Add a batch; the fault (once it has held ``persist_s``; ``ended`` when over), or None.

        Args:
            host_s: Host time the batch was received [s].
            device_s: Device time of the newest sample of the batch [s].
        """
        c = self.config
        if device_s < (self._history[-1][1] if self._history else -math.inf) - 1.0:
            self.reset()  # the device clock restarted (a device reset): a new time base
        offset = host_s - device_s
        if self._offset is None or offset < self._offset:
            self._offset = offset
        lag = offset - self._offset
        history = self._history
        history.append((host_s, device_s))
        while len(history) > 2 and history[1][0] <= host_s - c.window_s:
            history.popleft()
        span = host_s - history[0][0]
        rate = (device_s - history[0][1]) / span if span >= 0.9 * c.window_s else math.nan
        faulty = lag > c.max_lag_s or (math.isfinite(rate) and abs(rate - 1.0) > c.max_rate_error)
        if not faulty:
            since, self._since = self._since, None
            reported, self._reported = self._reported, False
            if reported and since is not None:
                return ClockFault(since, host_s - since, lag, rate, ended=True)
            return None
        if self._since is None:
            self._since, self._since_device = host_s, device_s
        if host_s - self._since < c.persist_s:
            return None
        self._reported = True
        return ClockFault(self._since, host_s - self._since, lag, rate, ended=False,
                          advanced_s=device_s - self._since_device)


#: Largest fraction of the device time between two samples by which a falling offset may move
#: their stamps closer together (:class:`DeviceTimeMap`).
OFFSET_SLEW = 0.5


class DeviceTimeMap:
    """Host stamps [s] of a device's samples: device time plus the smallest offset seen.

    The offset (host receive time - device time of the batch's newest sample) only falls, as
    batches arrive with less delay. Applied at once, a fall of more than one sample period would
    stamp the next sample before the last one published (a loaded machine's first batches come
    tens of milliseconds late), so a stamp never goes back: the applied offset follows a falling
    one at most ``OFFSET_SLEW`` of the device time elapsed between two samples (their spacing
    shrinks by at most half until it has caught up). A device clock that goes back (a restarted
    device) starts the offset afresh at that batch; stamps then never fall below the last one.
    """

    def __init__(self) -> None:
        self.offset: float | None = None  # the smallest (receive - device) offset [s]
        self._shift: float | None = None  # the offset applied to the last sample [s]
        self._device_t = math.nan  # device time of the last sample [s]
        self._stamp = -math.inf  # the last stamp [s]

    def batch(self, receive_s: float, newest_device_s: float) -> None:
        """A batch received at host time ``receive_s``; its newest sample at ``newest_device_s``."""
        candidate = receive_s - newest_device_s
        if self.offset is None or candidate < self.offset or newest_device_s < self._device_t:
            self.offset = candidate

    def stamp(self, device_s: float) -> float:
        """The host stamp of the next sample (device time ``device_s``), never below the last."""
        assert self.offset is not None, "batch() first"
        if self._shift is None or device_s < self._device_t:
            shift = self.offset  # the first sample, or a restarted device
        else:
            shift = max(self.offset, self._shift - OFFSET_SLEW * (device_s - self._device_t))
        self._shift, self._device_t = shift, device_s
        self._stamp = max(device_s + shift, self._stamp)
        return self._stamp
