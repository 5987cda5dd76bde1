"""The dashboard's state: bounded, thread-safe, fed by the bridge, read by every page client.

Memory is bounded whatever the clients do: the thrust series keep the last ``window_s`` seconds
in bins of ``bin_s`` (so at most ``window_s / bin_s`` points each, 2000 by default), one camera
frame (the latest), one shape of each kind, one entry per diagnostic name. Each page client
holds only a :class:`Cursor` into this state; a slow client gets the samples it missed in one
larger update (still within the window) and skips the frames it could not take, which
:attr:`Cursor.frames_skipped` counts.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from robochlam_nodes.bags.messages import stamp_seconds as _stamp
from robochlam_nodes.checks import require_above_zero

#: Levels of diagnostic_msgs/DiagnosticStatus, by value.
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
#: Shapes kept per kind for :meth:`LiveState.shapes_near` (3 s at 30 frames/s).
SHAPE_HISTORY = 90
#: States of robochlam_msgs/Actuation, by value.
ACTUATION_STATES = {0: "idle", 1: "ramping", 2: "running", 3: "stopping"}


class BinnedSeries:
    """A time series averaged into fixed bins, holding the last ``window_s`` seconds.

    Samples arrive in time order (stamps in seconds); the mean of each finished bin becomes one
    point with a sequence number. A stamp earlier than the last one by more than a bin (a replay
    restarting, a clock reset) clears the series and bumps :attr:`epoch`.
    """

    def __init__(self, window_s: float, bin_s: float) -> None:
        require_above_zero("window_s", window_s, "s")
        if not (math.isfinite(bin_s) and 0 < bin_s <= window_s):
            raise ValueError(f"bin_s must be in (0, window_s] s, got {bin_s}")
        self.window_s = float(window_s)
        self.bin_s = float(bin_s)
        self.max_points = math.ceil(window_s / bin_s) + 1
        self._points: deque[tuple[int, float, float]] = deque(maxlen=self.max_points)
        self._next_seq = 1
        self._bin: int | None = None
        self._sum = 0.0
        self._n = 0
        self._last_t = -math.inf
        self.epoch = 0

    def __len__(self) -> int:
        return len(self._points)

    def add(self, t_s: float, value: float) -> None:
        """Add one sample; non-finite samples are ignored (nothing drawn, nothing NaN)."""
        if not (math.isfinite(t_s) and math.isfinite(value)):
            return
        if t_s < self._last_t - self.bin_s:
            self._points.clear()
            self._bin, self._n, self._sum = None, 0, 0.0
            self.epoch += 1
        self._last_t = t_s
        index = math.floor(t_s / self.bin_s)
        if self._bin is not None and index != self._bin:
            self._flush()
        self._bin = index
        self._sum += value
        self._n += 1

    def _flush(self) -> None:
        if self._bin is None or self._n == 0:
            return
        t = (self._bin + 0.5) * self.bin_s
        self._points.append((self._next_seq, t, self._sum / self._n))
        self._next_seq += 1
        self._sum, self._n = 0.0, 0
        while self._points and self._points[0][1] < t - self.window_s:
            self._points.popleft()

    @property
    def last_t(self) -> float | None:
        """Stamp of the newest sample [s] (None: none yet)."""
        return self._last_t if math.isfinite(self._last_t) else None

    @property
    def last_seq(self) -> int:
        """Sequence number of the newest finished point (0: none yet)."""
        return self._next_seq - 1

    def since(self, seq: int) -> tuple[list[float], list[float]]:
        """Times [s] and values of the points newer than ``seq`` (within the window)."""
        ts = [t for s, t, _ in self._points if s > seq]
        vs = [v for s, _, v in self._points if s > seq]
        return ts, vs


@dataclass
class Cursor:
    """What one page client has received so far."""

    epoch: int = -1
    measured_seq: int = 0
    predicted_seq: int = 0
    frame_seq: int = 0
    frames_sent: int = 0
    frames_skipped: int = 0
    updates_sent: int = 0


@dataclass(frozen=True, slots=True)
class Frame:
    """The latest JPEG camera frame."""

    seq: int
    stamp_s: float
    jpeg: bytes


@dataclass
class _Diagnostic:
    level: int
    name: str
    message: str
    hardware_id: str
    seen_s: float


@dataclass
class LiveState:
    """Everything the page shows, updated by the bridge (any thread) and read per client.

    Attributes:
        window_s: Span of the thrust plot [s].
        bin_s: Bin width of the thrust series [s] (1 kHz samples averaged per bin).
        diagnostics_max_age_s: A diagnostic entry not refreshed for this long is dropped [s].
        clock: The time the stamps are on, now [s] (ROS time; the bridge passes its node's
            clock): an update says how far the newest measured thrust is behind it.
    """

    window_s: float = 20.0
    bin_s: float = 0.01
    diagnostics_max_age_s: float = 30.0
    clock: Callable[[], float] = time.time
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        self.measured = BinnedSeries(self.window_s, self.bin_s)
        self.predicted = BinnedSeries(self.window_s, self.bin_s)
        self._frame: Frame | None = None
        self._frame_seq = 0
        self._shapes: dict[str, dict[str, Any]] = {}
        # Recent shapes by kind, to draw over a frame the ones of its own time.
        self._shape_history: dict[str, deque[dict[str, Any]]] = {}
        self._calibration: dict[str, Any] | None = None
        self._actuation: dict[str, Any] | None = None
        self._prediction: dict[str, Any] | None = None
        self._residuals: dict[str, Any] | None = None
        self._points: dict[tuple[float, float], dict[str, Any]] = {}
        self._diagnostics: dict[str, _Diagnostic] = {}
        self._services: list[str] = []
        self.counts: dict[str, int] = {}

    # -- writers (the bridge) -------------------------------------------------------------------

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def add_thrust(self, which: str, t_s: float, force_n: float) -> None:
        """One thrust sample, ``which`` = "measured" or "predicted" [s, N]."""
        series = self.measured if which == "measured" else self.predicted
        with self._lock:
            series.add(t_s, force_n)
            self._count(f"thrust/{which}")

    def set_frame(self, stamp_s: float, jpeg: bytes) -> None:
        """The latest camera frame (JPEG bytes)."""
        with self._lock:
            self._frame_seq += 1
            self._frame = Frame(self._frame_seq, stamp_s, bytes(jpeg))
            self._count("frames")

    def set_shape(self, which: str, stamp_s: float, pixels: list[list[float]] | None,
                  valid: bool) -> None:
        """The latest shape of a kind ("measured"/"predicted") in image pixels, or None."""
        with self._lock:
            entry = {"stamp": stamp_s, "valid": valid, "pixels": pixels}
            self._shapes[which] = entry
            self._shape_history.setdefault(which, deque(maxlen=SHAPE_HISTORY)).append(entry)

    def shapes_near(self, stamp_s: float, max_gap_s: float = 0.1) -> dict[str, dict[str, Any]]:
        """Per kind, the recent shape stamped closest to ``stamp_s`` [s] (within ``max_gap_s``).

        The measured shape of a frame carries the frame's own stamp; the predicted one is the
        model's at the nearest actuation stamp. Kinds with no shape that close are left out.
        """
        with self._lock:
            out = {}
            for which, history in self._shape_history.items():
                best = min(history, key=lambda e: abs(e["stamp"] - stamp_s), default=None)
                if best is not None and abs(best["stamp"] - stamp_s) <= max_gap_s:
                    out[which] = best
            return out

    def set_calibration(self, calibration: dict[str, Any]) -> None:
        """The tail calibration (its four keys, docs/formats.md)."""
        with self._lock:
            self._calibration = dict(calibration)

    def set_actuation(self, msg: Any) -> None:
        """From a decoded robochlam_msgs/Actuation."""
        with self._lock:
            self._actuation = {
                "stamp": _stamp(msg.header.stamp),
                "amplitude": float(msg.amplitude),
                "effective_amplitude": float(msg.effective_amplitude),
                "angular_frequency": float(msg.angular_frequency),
                "base_angle": float(msg.base_angle),
                "state": ACTUATION_STATES.get(int(msg.state), str(int(msg.state))),
                "cycle": int(msg.cycle),
            }

    def set_prediction(self, msg: Any) -> None:
        """From a decoded robochlam_msgs/ThrustPrediction."""
        with self._lock:
            self._prediction = {
                "stamp": _stamp(msg.header.stamp),
                "method": str(msg.method),
                "mean_force": float(msg.mean_force),
                "dimensionless_length": float(msg.dimensionless_length),
                "dimensionless_force": float(msg.dimensionless_force),
                "amplitude": float(msg.amplitude),
                "angular_frequency": float(msg.angular_frequency),
                "converged": bool(msg.converged),
            }

    def set_residuals(self, msg: Any) -> None:
        """From a decoded robochlam_msgs/Residuals; settled period means become Fig. 2 points.

        A point's calF is the measured mean force scaled as the prediction's:
        calF_meas = <F>_meas * calF_pred / <F>_pred (the same a0^2 l_w^2 (xi_perp - xi_par)
        omega), keyed by the actuation (a0, omega) of the latest prediction.
        """
        with self._lock:
            res = {
                "stamp": _stamp(msg.header.stamp),
                "measured_force": float(msg.measured_force),
                "predicted_force": float(msg.predicted_force),
                "residual_force": float(msg.residual_force),
                "measured_mean_force": float(msg.measured_mean_force),
                "measured_mean_force_uncertainty": float(msg.measured_mean_force_uncertainty),
                "predicted_mean_force": float(msg.predicted_mean_force),
                "residual_mean_force": float(msg.residual_mean_force),
                "relative_mean_residual": float(msg.relative_mean_residual),
                "shapes_valid": bool(msg.shapes_valid),
                "shape_difference": float(msg.shape_difference),
                "mean_shape_difference": float(msg.mean_shape_difference),
                "cycles": int(msg.cycles),
                "settled": bool(msg.settled),
            }
            self._residuals = res
            pred = self._prediction
            if pred is None or not res["settled"] or res["cycles"] < 1:
                return
            mean_pred, calf_pred = pred["mean_force"], pred["dimensionless_force"]
            if not (mean_pred != 0.0 and math.isfinite(calf_pred) and calf_pred != 0.0):
                return
            scale = calf_pred / mean_pred  # 1/N
            key = (round(pred["amplitude"], 4), round(pred["angular_frequency"], 4))
            calf = res["measured_mean_force"] * scale
            sigma = abs(res["measured_mean_force_uncertainty"] * scale)
            if math.isfinite(calf) and math.isfinite(sigma):
                self._points[key] = {
                    "amplitude": key[0],
                    "angular_frequency": key[1],
                    "dimensionless_length": pred["dimensionless_length"],
                    "measured": calf,
                    "uncertainty": sigma,
                    "predicted": calf_pred,
                    "cycles": res["cycles"],
                }

    def set_diagnostics(self, statuses: Iterable[Any], now_s: float | None = None) -> None:
        """From the statuses of a decoded diagnostic_msgs/DiagnosticArray."""
        now = time.monotonic() if now_s is None else now_s
        with self._lock:
            for status in statuses:
                level = status.level
                level = level[0] if isinstance(level, bytes | bytearray) else int(level)
                self._diagnostics[str(status.name)] = _Diagnostic(
                    int(level), str(status.name), str(status.message),
                    str(status.hardware_id), now,
                )

    def set_services(self, names: Iterable[str]) -> None:
        """The control services available now (short names: start, stop, ...)."""
        with self._lock:
            self._services = sorted(names)

    # -- readers (the page clients) -------------------------------------------------------------

    def worst_diagnostics(self, n: int = 5, now_s: float | None = None) -> list[dict[str, Any]]:
        """The ``n`` worst current entries (highest level first, then by name)."""
        now = time.monotonic() if now_s is None else now_s
        with self._lock:
            for name in [k for k, d in self._diagnostics.items()
                         if now - d.seen_s > self.diagnostics_max_age_s]:
                del self._diagnostics[name]
            items = sorted(self._diagnostics.values(), key=lambda d: (-d.level, d.name))[:n]
        return [
            {"level": d.level, "level_name": LEVEL_NAMES.get(d.level, str(d.level)),
             "name": d.name, "message": d.message}
            for d in items
        ]

    def update_for(self, cursor: Cursor) -> dict[str, Any]:
        """The JSON-ready update for one client, advancing its cursor past the thrust sent."""
        diagnostics = self.worst_diagnostics()
        with self._lock:
            epoch = self.measured.epoch + self.predicted.epoch
            reset = epoch != cursor.epoch
            if reset:
                cursor.epoch, cursor.measured_seq, cursor.predicted_seq = epoch, 0, 0
            mt, mv = self.measured.since(cursor.measured_seq)
            pt, pv = self.predicted.since(cursor.predicted_seq)
            cursor.measured_seq = self.measured.last_seq
            cursor.predicted_seq = self.predicted.last_seq
            cursor.updates_sent += 1
            newest = self.measured.last_t
            return {
                "type": "update",
                "reset": reset,
                "window_s": self.window_s,
                "measured": {"t": mt, "f": mv},
                "predicted": {"t": pt, "f": pv},
                # A simulated rig behind real time, a delayed gauge: the page says so and draws
                # the measured thrust on its own time axis.
                "measured_behind_s": None if newest is None else max(self.clock() - newest, 0.0),
                "actuation": self._actuation,
                "prediction": self._prediction,
                "residuals": self._residuals,
                "points": sorted(self._points.values(),
                                 key=lambda p: (p["amplitude"], p["dimensionless_length"])),
                "shapes": dict(self._shapes),
                "calibration": self._calibration,
                "diagnostics": diagnostics,
                "services": list(self._services),
                "frame_seq": self._frame_seq,
                "client": {"frames_sent": cursor.frames_sent,
                           "frames_skipped": cursor.frames_skipped},
            }

    def snapshot(self) -> dict[str, Any]:
        """The whole current state as one update (the last window of thrust included)."""
        return self.update_for(Cursor())

    def frame_for(self, cursor: Cursor) -> Frame | None:
        """The latest frame if this client has not had it (frames it missed count as skipped)."""
        with self._lock:
            frame = self._frame
        if frame is None or frame.seq == cursor.frame_seq:
            return None
        if cursor.frame_seq:
            cursor.frames_skipped += max(0, frame.seq - cursor.frame_seq - 1)
        cursor.frame_seq = frame.seq
        cursor.frames_sent += 1
        return frame
