"""Monitor node: the live terminal view of ``robochlam run``.

Subscribes to the graph's main topics and prints, once per ``period_s``, the message rates, the
base angle, the measured and predicted thrust and the worst diagnostic.

The streams (actuator/joint_states, thrust/measured, strain_gauge/reading) do not wake the node
per message: they are raw subscriptions of a second node, ``monitor_streams``, that no executor
spins (``robochlam_nodes.ros.taken``); a ``drain_rate_hz`` timer takes what they queued
(counting bytes, no deserialization) and only the newest message of each is deserialized, once
per line.
"""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import dataclass, field
from typing import TextIO

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros.compose import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import STATE
from robochlam_nodes.ros.taken import TakenStreams

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


@dataclass(frozen=True, slots=True)
class MonitorParams:
    """Parameters of the monitor node."""

    period_s: float = field(default=1.0, metadata=param("time between two lines [s]", 0.05, 60.0))
    drain_rate_hz: float = field(
        default=20.0, metadata=param("rate of taking the queued stream messages [Hz]", 1.0, 1000.0)
    )

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period_s must be > 0 s, got {self.period_s}")
        if not self.drain_rate_hz > 0:
            raise ValueError(f"drain_rate_hz must be > 0 Hz, got {self.drain_rate_hz}")


class MonitorNode(Node):
    """Prints one status line per period."""

    def __init__(self, out: TextIO | None = None, **kwargs) -> None:
        super().__init__("monitor", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, MonitorParams)
        self._out = out or sys.stdout
        self.counts: Counter[str] = Counter()
        self.base_angle: float | None = None
        self.thrust_measured: float | None = None
        self.thrust_predicted: float | None = None
        self.provisional: bool | None = None
        self.worst: tuple[int, str] = (0, "")
        #: The streams, taken from by the drain timer: topic -> its name in the line's rates.
        self._streams = TakenStreams(self)
        self._counted = {"actuator/joint_states": "joint_states",
                         "thrust/measured": "thrust/measured", "strain_gauge/reading": None}
        self._streams.add(JointState, "actuator/joint_states", STATE)
        self._streams.add(WrenchStamped, "thrust/measured")
        self._streams.add(StrainGauge, "strain_gauge/reading")
        #: Newest serialized message per stream topic, deserialized when a line is printed.
        self._latest: dict[str, bytes] = {}
        sub = self.create_subscription
        sub(WrenchStamped, "thrust/predicted", self._on_thrust_predicted, STATE)
        sub(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self._last = self.get_clock().now()
        self.create_timer(self.params.value.period_s, self._on_timer)
        self.create_timer(1.0 / self.params.value.drain_rate_hz, self._drain)

    def destroy_node(self) -> None:
        """Destroy the stream node with this one."""
        self._streams.destroy()
        super().destroy_node()

    def _drain(self) -> None:
        """Take every queued stream message: count it, keep the newest one's bytes."""
        for topic, counted in self._counted.items():
            taken = self._streams.take(topic)
            if taken:
                self._latest[topic] = taken[-1]
                if counted is not None:
                    self.counts[counted] += len(taken)

    def _decode_latest(self) -> None:
        """Deserialize the newest message of each stream; a malformed one is skipped."""
        latest, self._latest = self._latest, {}
        for name, data in latest.items():
            try:
                if name == "actuator/joint_states":
                    joint = deserialize_message(data, JointState)
                    if joint.position:
                        self.base_angle = joint.position[0]
                elif name == "thrust/measured":
                    self.thrust_measured = deserialize_message(data, WrenchStamped).wrench.force.x
                else:
                    self.provisional = deserialize_message(data, StrainGauge).provisional
            except Exception as error:  # the bytes came from the network
                self.get_logger().warning(f"undecodable {name} message skipped: {error}")

    def _on_thrust_predicted(self, msg: WrenchStamped) -> None:
        self.counts["thrust/predicted"] += 1
        self.thrust_predicted = msg.wrench.force.x

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
            if level >= self.worst[0]:
                self.worst = (level, f"{status.name}: {status.message}")

    def status_line(self, elapsed_s: float) -> str:
        """The line printed for the last period."""
        counts = sorted(self.counts.items())
        rates = " ".join(f"{k} {v / elapsed_s:6.1f} Hz" for k, v in counts)

        def fmt(v: float | None, unit: str, scale: float = 1.0) -> str:
            return "   --   " if v is None else f"{v * scale:+8.4f} {unit}"

        level, reason = self.worst
        return (
            f"[robochlam] base angle {fmt(self.base_angle, 'rad')} | thrust measured "
            f"{fmt(self.thrust_measured, 'mN', 1e3)}{self._flag()} "
            f"predicted {fmt(self.thrust_predicted, 'mN', 1e3)}"
            f" | {rates or 'no messages'} | {LEVELS.get(level, level)} {reason}"
        )

    def _flag(self) -> str:
        if self.provisional is None:
            return ""
        return " (provisional)" if self.provisional else " (drift-corrected)"

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        elapsed = max((now - self._last).nanoseconds * 1e-9, 1e-9)
        self._last = now
        self._drain()
        self._decode_latest()
        print(self.status_line(elapsed), file=self._out, flush=True)
        self.counts.clear()
        self.worst = (0, "")


#: The node class of this module (``robochlam run`` composes it).
NODE = MonitorNode


def main(args: list[str] | None = None) -> int:
    """Run the monitor node alone."""
    return node_main(MonitorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
