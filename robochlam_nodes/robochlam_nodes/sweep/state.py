"""The resume state of a sweep folder: ``sweep_state.json``, rewritten after every point.

It holds the plan's fingerprint and description, the run segments (one bag each, under
``bags/``), the finished points' measurements and the simulated clock. It is written to a
temporary file and renamed over the old one, so an interrupted write leaves the previous state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robochlam_nodes.sweep.errors import SweepStateError
from robochlam_nodes.sweep.plan import SweepPlan
from robochlam_nodes.sweep.protocol import PointMeasurement

STATE_FILE = "sweep_state.json"
STATE_VERSION = 1


@dataclass(slots=True)
class SweepState:
    """Mutable progress of one sweep folder.

    Attributes:
        fingerprint: :meth:`SweepPlan.fingerprint` of the plan being run.
        plan: :meth:`SweepPlan.to_dict` of it (for the reader of the folder).
        segments: Bag directories of the run segments, relative to the folder.
        points: Finished points, in the order measured (no index twice).
        clock_s: Backend clock at the end of the last segment [s].
        backend: Name of the backend that measures the points ("virtual", "live").
    """

    fingerprint: str
    plan: dict[str, Any]
    segments: list[str] = field(default_factory=list)
    points: list[PointMeasurement] = field(default_factory=list)
    clock_s: float = 0.0
    backend: str = "virtual"

    @classmethod
    def new(cls, plan: SweepPlan, backend: str = "virtual") -> SweepState:
        """The state of a sweep that has not started."""
        return cls(plan.fingerprint(), plan.to_dict(), backend=backend)

    def done(self) -> set[int]:
        """Indices of the finished points."""
        return {m.point.index for m in self.points}

    def add(self, measurement: PointMeasurement) -> None:
        """Record a finished point.

        Raises:
            SweepStateError: If the point was already recorded.
        """
        if measurement.point.index in self.done():
            raise SweepStateError(f"point {measurement.point.index} is already finished")
        self.points.append(measurement)
        self.clock_s = max(self.clock_s, measurement.t_end_s)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready state."""
        return {
            "version": STATE_VERSION,
            "fingerprint": self.fingerprint,
            "plan": self.plan,
            "segments": list(self.segments),
            "points": [m.to_dict() for m in self.points],
            "clock_s": self.clock_s,
            "backend": self.backend,
        }


def save_state(state: SweepState, folder: str | Path) -> Path:
    """Write ``folder/sweep_state.json`` atomically; returns its path."""
    from robochlam_nodes.analysis.jsonio import write_json

    return write_json(Path(folder) / STATE_FILE, state.to_dict(), indent=1)


def load_state(folder: str | Path) -> SweepState:
    """Read ``folder/sweep_state.json``.

    Raises:
        SweepStateError: If it is missing, not JSON, of another version, or malformed.
    """
    path = Path(folder) / STATE_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SweepStateError(
            f"{folder} holds no {STATE_FILE}: nothing to resume (run without --resume to start "
            "a new sweep there)"
        ) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepStateError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("version") != STATE_VERSION:
        raise SweepStateError(f"{path} is not a version-{STATE_VERSION} sweep state")
    try:
        state = SweepState(
            fingerprint=str(data["fingerprint"]),
            plan=dict(data["plan"]),
            segments=[str(s) for s in data["segments"]],
            clock_s=float(data["clock_s"]),
            backend=str(data["backend"]),
        )
        for item in data["points"]:
            state.add(PointMeasurement.from_dict(item))
    except (KeyError, TypeError, ValueError) as exc:
        raise SweepStateError(f"{path} is malformed: {exc!r}") from None
    return state
