"""Managed (lifecycle) nodes for the hardware: configure opens, activate streams.

The hardware nodes (actuator, strain gauge, camera) are ``rclpy.lifecycle`` nodes: on_configure
opens and identifies the device, on_activate starts streaming, on_deactivate stops it and
on_cleanup releases the device. A full ROS install can drive them with ``ros2 lifecycle``;
without one (and by default) the node brings itself up: with ``activate_at_start`` true it
configures and activates once the executor spins, and when the configure fails (a device not
plugged in) it stays unconfigured, reports ERROR on /diagnostics and tries again every
``retry_s``.
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """A lifecycle node that can bring itself to active and retry a failed configure."""

    _bring_up_timer = None

    @property
    def lifecycle_state(self) -> str:
        """The current state's label: unconfigured, inactive, active, finalized..."""
        return str(self._state_machine.current_state[1])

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
