"""Managed (lifecycle) nodes for the hardware: configure opens, activate streams.

The hardware nodes (actuator, strain gauge, camera) are ``rclpy.lifecycle`` nodes: on_configure
opens and identifies the device, on_activate starts streaming, on_deactivate stops it and
on_cleanup releases the device. A full ROS install can drive them with ``ros2 lifecycle``;
without one (and by default) the node brings itself up: with ``activate_at_start`` true it
configures and activates once the executor spins, and when the configure fails (a device not
plugged in) it stays unconfigured, reports ERROR on /diagnostics and tries again every
``retry_s``.

A node brought to *finalized* (a ``shutdown`` transition, from ``ros2 lifecycle`` or any client)
cannot come back in its process: ``exit_request`` then asks ``spin_nodes`` to end the process
with :data:`FINALIZED_EXIT`, so ``robochlam run``'s supervisor restarts it (a run in one
process ends, saying why) instead of a live process holding a dead node.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
#: After the first ERROR line of a device that keeps failing, a summary line this often [s].
RETRY_SUMMARY_S = 30.0
#: Exit code of a node process whose lifecycle node was finalized (restarted by the supervisor).
FINALIZED_EXIT = 3


class RetryLog:
    """The log lines of a retried device: the first failure, then a summary every period.

    A device retried every second would otherwise print an ERROR line a second for as long
    as it is missing. A new reason is said at once; the same one again only as a summary
    (how many attempts failed since the last line); the success after failures says so.

    Args:
        summary_s: Least time between two lines of the same reason [s].
        clock: Monotonic clock [s].
    """

    def __init__(self, summary_s: float = RETRY_SUMMARY_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._summary_s = summary_s
        self._clock = clock
        self._reason: str | None = None
        self._since_line = 0
        self._failures = 0
        self._line_t = 0.0

    def failed(self, reason: str) -> str | None:
        """One failed attempt; returns the line to log now, or None."""
        now = self._clock()
        self._failures += 1
        if reason != self._reason:
            self._reason, self._since_line, self._line_t = reason, 0, now
            return reason
        self._since_line += 1
        if now - self._line_t < self._summary_s:
            return None
        line = (f"{reason} (still failing: {self._since_line} more attempt(s) in "
                f"{now - self._line_t:.0f} s, {self._failures} in all)")
        self._since_line, self._line_t = 0, now
        return line

    def succeeded(self) -> str | None:
        """A successful attempt; returns the line to log after failures, or None."""
        failures, self._failures, self._reason = self._failures, 0, None
        return f"succeeded after {failures} failed attempt(s)" if failures else None


class ManagedNode(LifecycleNode):
    """A lifecycle node that can bring itself to active and retry a failed configure."""

    _bring_up_timer = None

    @property
    def lifecycle_state(self) -> str:
        """The current state's label: unconfigured, inactive, active, finalized..."""
        return str(self._state_machine.current_state[1])

    def exit_request(self) -> tuple[int, str] | None:
        """(exit code, reason) when this node's process should end: it is finalized."""
        if self.lifecycle_state != "finalized":
            return None
        return (FINALIZED_EXIT, f"{self.get_name()}: lifecycle shutdown: the node is finalized "
                "and cannot be configured again in this process; its process exits (robochlam "
                "run restarts it)")

    def bring_up(self, retry_s: float) -> None:
        """Configure and activate once the executor spins; retry a failed configure."""
        self._retry_s = float(retry_s)
        # A steady clock: the bring-up must not wait for a /clock (use_sim_time).
        self._bring_up_timer = self.create_timer(
            0.01, self._on_bring_up_timer, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _on_bring_up_timer(self) -> None:
        timer = self._bring_up_timer
        assert timer is not None
        if self.lifecycle_state == "unconfigured" and self.trigger_configure() != SUCCESS:
            timer.timer_period_ns = int(self._retry_s * 1e9)
            return
        if self.lifecycle_state == "inactive":
            self.trigger_activate()
        timer.cancel()
        self.destroy_timer(timer)
        self._bring_up_timer = None

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A callback raised: release what it opened and go back to unconfigured."""
        self.get_logger().error(f"lifecycle error in state {state.label}")
        return SUCCESS
