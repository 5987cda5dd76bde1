"""Monitor node: the live terminal view of ``robochlam run``.

Subscribes to the graph's main topics and prints, once per ``period_s``, the message rates, the
base angle, the measured and predicted thrust and the worst diagnostic.
"""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import dataclass, field
from typing import TextIO

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.compose import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import STATE

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


@dataclass(frozen=True, slots=True)
class MonitorParams:
    """Parameters of the monitor node."""

    period_s: float = field(default=1.0, metadata=param("time between two lines [s]", 0.05, 60.0))

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period_s must be > 0 s, got {self.period_s}")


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
        sub = self.create_subscription
        sub(JointState, topics.JOINT_STATES.name, self._on_joint_states, STATE)
        # Best effort like the stream, but deep enough to count a 1 kHz stream between spins.
        deep = QoSProfile(depth=500, reliability=ReliabilityPolicy.BEST_EFFORT)
        sub(WrenchStamped, topics.THRUST_MEASURED.name, self._on_thrust_measured, deep)
        sub(WrenchStamped, topics.THRUST_PREDICTED.name, self._on_thrust_predicted, STATE)
        sub(StrainGauge, topics.GAUGE_READING.name, self._on_strain_gauge_reading, deep)
        sub(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics, 10)
        self._last = self.get_clock().now()
        self.create_timer(self.params.value.period_s, self._on_timer)

    def _on_joint_states(self, msg: JointState) -> None:
        self.counts["joint_states"] += 1
        if msg.position:
            self.base_angle = msg.position[0]

    def _on_thrust_measured(self, msg: WrenchStamped) -> None:
        self.counts["thrust/measured"] += 1
        self.thrust_measured = msg.wrench.force.x

    def _on_thrust_predicted(self, msg: WrenchStamped) -> None:
        self.counts["thrust/predicted"] += 1
        self.thrust_predicted = msg.wrench.force.x

    def _on_strain_gauge_reading(self, msg: StrainGauge) -> None:
        self.provisional = msg.provisional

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
