"""How far a simulation lags the clock it serves, and when it drops simulated time to catch up.

A simulated device (the virtual rig) produces data stamped with its simulated time, which
follows the clock (ROS time) only while the CPU keeps up. On a starved CPU it falls behind;
unchecked, its stamps drift away from the clock without bound (seen: 98 s behind, every
diagnostic OK). :class:`RealTimeLag` measures the lag, says WARN past ``warn_s`` and ERROR past
``error_s``, and tells the simulation to drop simulated time (jump to the newest command) once
it is ``drop_s`` behind: each jump is counted and its length reported, and the dropped span is
a gap in the data, never data.

No clock is read here: every method takes ``now_s`` (the caller's clock), so the logic is tested
with a manual clock.
"""

from __future__ import annotations

from dataclasses import dataclass

from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.rig.gauge_records import LEVEL_ERROR, LEVEL_OK, LEVEL_WARN


@dataclass(frozen=True, slots=True)
class LagBounds:
    """When a lag is reported and when simulated time is dropped (all [s], > 0).

    Attributes:
        warn_s: A lag past this is a WARN.
        error_s: A lag past this is an ERROR (>= ``warn_s``).
        drop_s: A simulation this far behind jumps to the newest command; a command this old
            is not simulated at all (it is already part of the gap).
        report_s: A jump is reported (WARN) for this long after it happened.
    """

    warn_s: float = 0.25
    error_s: float = 1.0
    drop_s: float = 2.0
    report_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("warn_s", "error_s", "drop_s", "report_s"):
            require_above_zero(name, getattr(self, name), "s")
        if self.error_s < self.warn_s:
            raise ValueError(
                f"error_s must be >= warn_s = {self.warn_s} s, got {self.error_s}"
            )


@dataclass(frozen=True, slots=True)
class LagStatus:
    """The lag report of one period (for /diagnostics).

    Attributes:
        level: LEVEL_OK, LEVEL_WARN or LEVEL_ERROR.
        message: One line saying why.
        behind_s: Lag now [s] (0 when the simulation is at or ahead of the clock).
        worst_behind_s: Largest lag seen since the previous report [s].
        jumps: Jumps (drops of simulated time) so far.
        dropped_s: Simulated time dropped so far [s].
        last_jump_s: Length of the newest jump [s] (0 before the first).
        stale_commands: Commands too old to simulate, skipped so far.
    """

    level: int
    message: str
    behind_s: float
    worst_behind_s: float
    jumps: int
    dropped_s: float
    last_jump_s: float
    stale_commands: int


class RealTimeLag:
    """Tracks the lag of a simulated time behind a clock; decides and counts the jumps.

    Args:
        bounds: The WARN, ERROR and drop bounds.
    """

    def __init__(self, bounds: LagBounds | None = None) -> None:
        self.bounds = bounds or LagBounds()
        self.jumps = 0
        self.dropped_s = 0.0
        self.last_jump_s = 0.0
        self.stale_commands = 0
        self._jump_at: float | None = None  # clock time of the newest jump [s]
        self._worst = 0.0

    @staticmethod
    def behind_s(sim_s: float, now_s: float) -> float:
        """How far ``sim_s`` is behind ``now_s`` [s] (0 when at or ahead of it)."""
        return max(now_s - sim_s, 0.0)

    def observe(self, sim_s: float, now_s: float) -> float:
        """Record the simulation at ``sim_s`` at clock ``now_s``; return its lag [s]."""
        lag = self.behind_s(sim_s, now_s)
        self._worst = max(self._worst, lag)
        return lag

    def must_drop(self, sim_s: float, now_s: float) -> bool:
        """True when a simulation at ``sim_s`` is more than ``drop_s`` behind ``now_s``."""
        return self.observe(sim_s, now_s) > self.bounds.drop_s

    def stale(self, command_s: float, now_s: float) -> bool:
        """True (and counted) when a command stamped ``command_s`` is too old to simulate."""
        if now_s - command_s > self.bounds.drop_s:
            self.stale_commands += 1
            return True
        return False

    def dropped(self, from_s: float, to_s: float, now_s: float) -> float:
        """Count a jump of the simulation from ``from_s`` to ``to_s`` at clock ``now_s``.

        Returns:
            The length of the dropped span [s] (>= 0).
        """
        span = max(to_s - from_s, 0.0)
        self.jumps += 1
        self.dropped_s += span
        self.last_jump_s = span
        self._jump_at = now_s
        return span

    def status(self, sim_s: float | None, now_s: float) -> LagStatus:
        """The report now; the worst lag restarts from the current one.

        Args:
            sim_s: The simulation's time [s]; None before it started.
            now_s: The clock [s].
        """
        b = self.bounds
        lag = 0.0 if sim_s is None else self.observe(sim_s, now_s)
        worst, self._worst = self._worst, lag
        jumped = self._jump_at is not None and now_s - self._jump_at <= b.report_s
        dropped = (f"dropped {self.last_jump_s:.1f} s of simulated time to catch up "
                   f"(jump {self.jumps}, {self.dropped_s:.1f} s in all)")
        if sim_s is None:
            level, message = LEVEL_OK, "no simulation yet"
        elif worst > b.warn_s:
            level = LEVEL_ERROR if worst > b.error_s else LEVEL_WARN
            bound = b.error_s if level == LEVEL_ERROR else b.warn_s
            message = (f"{lag:.2f} s behind real time ({worst:.2f} s at worst since the last "
                       f"report, {'error' if level == LEVEL_ERROR else 'warn'} bound {bound:g} s)")
            if jumped:
                message += f"; {dropped}"
        elif jumped:
            level, message = LEVEL_WARN, f"keeping up again after a jump: {dropped}"
        else:
            level = LEVEL_OK
            message = f"keeping up with real time ({worst * 1e3:.0f} ms behind at worst)"
        return LagStatus(level, message, lag, worst, self.jumps, self.dropped_s,
                         self.last_jump_s, self.stale_commands)
