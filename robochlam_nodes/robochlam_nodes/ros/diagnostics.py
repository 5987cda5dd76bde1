"""A small /diagnostics publisher (diagnostic_updater is not in the PyPI wheels).

Each node owns one :class:`Diagnostics`; it publishes one DiagnosticStatus per named task at a
fixed period, with counters (malformed messages, dropped frames, ...) as key/values. A task whose
values change with every message sets them in a ``refresh`` hook, once per publish.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from robochlam_nodes.ros.qos import create_publisher
from robochlam_nodes.ros.topics import DIAGNOSTICS

# Levels as plain ints (the message's byte constants, decoded) so they compare and sort.
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]
STALE = DiagnosticStatus.STALE[0]


@dataclass
class _Task:
    level: int = OK
    message: str = "starting"
    values: dict[str, str] = field(default_factory=dict)


class Diagnostics:
    """Publishes the state of a node's tasks on the absolute topic /diagnostics.

    Args:
        node: The node publishing.
        hardware_id: The hardware_id of every status.
        period_s: Publish period [s].
        refresh: Called at the start of every publish (it may ``set`` tasks): values that
            change at a high rate are formatted once per publish, not once per message.
    """

    def __init__(self, node: Node, hardware_id: str = "", period_s: float = 1.0,
                 refresh: Callable[[], None] | None = None) -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._refresh = refresh
        self._tasks: dict[str, _Task] = {}
        self.counters: Counter[str] = Counter()
        self._publisher = create_publisher(
            node, DiagnosticArray, DIAGNOSTICS.name, DIAGNOSTICS.qos()
        )
        self._timer = node.create_timer(period_s, self.publish)

    def set(self, task: str, level: int, message: str, **values: object) -> None:
        """Set a task's level (OK/WARN/ERROR) and reason; values are shown as key/values."""
        entry = self._tasks.setdefault(task, _Task())
        entry.level, entry.message = level, message
        entry.values.update({k: str(v) for k, v in values.items()})

    def count(self, key: str, n: int = 1) -> None:
        """Increment a counter published with every status of this node."""
        self.counters[key] += n

    def level(self, task: str) -> int:
        """The current level of a task (STALE if never set)."""
        return self._tasks[task].level if task in self._tasks else STALE

    def publish(self) -> None:
        """Publish all tasks now (also called by the node's timer)."""
        if self._refresh is not None:
            self._refresh()
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        name = self._node.get_fully_qualified_name().lstrip("/")
        for task, entry in self._tasks.items():
            values = {**entry.values, **{k: str(v) for k, v in self.counters.items()}}
            msg.status.append(
                DiagnosticStatus(
                    level=bytes([entry.level]),  # byte field
                    name=f"{name}: {task}",
                    message=entry.message,
                    hardware_id=self._hardware_id,
                    values=[KeyValue(key=k, value=v) for k, v in values.items()],
                )
            )
        if msg.status:
            self._publisher.publish(msg)
