"""A small /diagnostics publisher (diagnostic_updater is not in the PyPI wheels).

Each node owns one :class:`Diagnostics`; it publishes one DiagnosticStatus per named task at a
fixed period, with counters (dropped frames, rejected messages, ...) as key/values. A task whose
values change with every message sets them in a ``refresh`` hook, once per publish.

A problem that comes and goes (a rejected message, a stall) is ``report``-ed: the task keeps the
level and reason while the problem recurs and reverts to OK once it has not recurred for the
node's ``diagnostics_hold_s`` parameter (5 s by default), saying when it last occurred. Every
rejected message is counted by :meth:`Diagnostics.reject` under ``rejected/<topic>/<reason>``
(the status names the node): a reader tells 1 bad message from 10,000, and why.
"""

from __future__ import annotations

import math
import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node

from robochlam_nodes.ros.qos import create_publisher
from robochlam_nodes.ros.topics import DIAGNOSTICS

# Levels as plain ints (the message's byte constants, decoded) so they compare and sort.
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]
STALE = DiagnosticStatus.STALE[0]

#: The parameter every node with diagnostics declares: how long a reported problem must stay
#: away before its task reverts to OK [s].
HOLD_PARAMETER = "diagnostics_hold_s"
HOLD_S = 5.0
HOLD_RANGE_S = (0.1, 3600.0)
#: The task of rejected input messages.
INPUT_TASK = "input"


def reason_key(reason: str) -> str:
    """A counter name for a rejection reason: lower-case words, numbers and quotes dropped.

    >>> reason_key("phase is not finite (nan)")
    'phase_is_not_finite'
    """
    words = re.sub(r"\([^)]*\)|'[^']*'|\"[^\"]*\"", " ", reason.lower())
    kept = [w for w in re.findall(r"[a-z_][a-z0-9_]*", words) if not any(c.isdigit() for c in w)]
    return "_".join(kept[:8]) or "rejected"


def utc_text(t_s: float) -> str:
    """``t_s`` [s since the epoch] as ``HH:MM:SS.mmm UTC``."""
    whole = math.floor(t_s)
    return f"{time.strftime('%H:%M:%S', time.gmtime(whole))}.{int((t_s - whole) * 1e3):03d} UTC"


@dataclass
class _Task:
    level: int = OK
    message: str = "starting"
    values: dict[str, str] = field(default_factory=dict)
    #: Monotonic time [s] of the last ``report`` (None: set, not reported; never reverts).
    reported_at: float | None = None
    #: Wall time [s] of the last ``report`` (shown after the revert).
    reported_wall: float = 0.0
    #: The message the task reverts to.
    fine: str = "OK"


class Diagnostics:
    """Publishes the state of a node's tasks on the absolute topic /diagnostics.

    Args:
        node: The node publishing (it gets the ``diagnostics_hold_s`` parameter).
        hardware_id: The hardware_id of every status.
        period_s: Publish period [s].
        refresh: Called at the start of every publish (it may ``set`` tasks): values that
            change at a high rate are formatted once per publish, not once per message.
        monotonic: The clock of the hold time [s] (tests pass a manual one).
    """

    def __init__(self, node: Node, hardware_id: str = "", period_s: float = 1.0,
                 refresh: Callable[[], None] | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._refresh = refresh
        self._monotonic = monotonic
        self._tasks: dict[str, _Task] = {}
        self.counters: Counter[str] = Counter()
        #: Rejected messages in all, and (wall time [s], topic, reason) of the last one.
        self.rejected = 0
        self.last_rejected: tuple[float, str, str] | None = None
        if not node.has_parameter(HOLD_PARAMETER):
            low, high = HOLD_RANGE_S
            node.declare_parameter(HOLD_PARAMETER, HOLD_S, ParameterDescriptor(
                description="a reported problem (a rejected message, a stall) that has not "
                            "recurred for this long reverts its diagnostic to OK [s]",
                floating_point_range=[FloatingPointRange(from_value=low, to_value=high)],
            ))
        self._publisher = create_publisher(
            node, DiagnosticArray, DIAGNOSTICS.name, DIAGNOSTICS.qos()
        )
        self._timer = node.create_timer(period_s, self.publish)

    @property
    def node(self) -> Node:
        """The node publishing."""
        return self._node

    @property
    def hold_s(self) -> float:
        """The node's ``diagnostics_hold_s`` [s] (its default if the value is not usable)."""
        value = self._node.get_parameter(HOLD_PARAMETER).value
        low, high = HOLD_RANGE_S
        if isinstance(value, (int, float)) and low <= value <= high:
            return float(value)
        return HOLD_S

    def set(self, task: str, level: int, message: str, **values: object) -> None:
        """Set a task's level (OK/WARN/ERROR) and reason; values are shown as key/values."""
        entry = self._tasks.setdefault(task, _Task())
        entry.level, entry.message = level, message
        entry.reported_at = None
        entry.values.update({k: str(v) for k, v in values.items()})

    def report(self, task: str, level: int, message: str, fine: str = "OK",
               **values: object) -> None:
        """A problem now: ``task`` is at ``level`` until it has not recurred for the hold time.

        Args:
            task: The task name.
            level: WARN or ERROR.
            message: What happened.
            fine: The message once it reverts (followed by when the problem last occurred).
            **values: Key/values shown with the task.
        """
        self.set(task, level, message, **values)
        entry = self._tasks[task]
        entry.reported_at, entry.reported_wall, entry.fine = self._monotonic(), time.time(), fine

    def reject(self, topic: str, reason: str, key: str | None = None, n: int = 1) -> None:
        """Count a rejected message of ``topic`` and report why (task ``input``).

        Args:
            topic: The topic, relative to the namespace (``actuator/actuation``).
            reason: Why, in words (shown in the ``input`` task's message).
            key: The reason's counter name (default: :func:`reason_key` of ``reason``); the
                counter is ``rejected/<topic>/<key>``.
            n: How many were rejected for this reason (the samples of a batch).
        """
        topic = topic.strip("/")
        key = key or reason_key(reason)
        self.counters[f"rejected/{topic}/{key}"] += n
        self.rejected += n
        self.last_rejected = (time.time(), topic, reason)
        self.report(INPUT_TASK, WARN, f"{topic} message rejected: {reason} "
                    f"({self.rejected} rejected in all)",
                    fine="no message rejected", rejected=self.rejected,
                    last_rejected=utc_text(self.last_rejected[0]))

    def rejected_on(self, topic: str) -> int:
        """Messages of ``topic`` rejected so far, whatever the reason."""
        prefix = f"rejected/{topic.strip('/')}/"
        return sum(n for key, n in self.counters.items() if key.startswith(prefix))

    def count(self, key: str, n: int = 1) -> None:
        """Increment a counter published with every status of this node."""
        self.counters[key] += n

    def level(self, task: str) -> int:
        """The current level of a task (STALE if never set)."""
        self._revert()
        return self._tasks[task].level if task in self._tasks else STALE

    def message(self, task: str) -> str:
        """The current message of a task (empty if never set)."""
        self._revert()
        return self._tasks[task].message if task in self._tasks else ""

    def _revert(self) -> None:
        """Tasks whose reported problem has not recurred for the hold time go back to OK."""
        now, hold = self._monotonic(), self.hold_s
        for entry in self._tasks.values():
            if entry.reported_at is None or entry.level == OK or now - entry.reported_at < hold:
                continue
            ago = now - entry.reported_at
            entry.level = OK
            entry.message = (f"{entry.fine} for {ago:.0f} s; the last at "
                             f"{utc_text(entry.reported_wall)}: {entry.message}")

    def publish(self) -> None:
        """Publish all tasks now (also called by the node's timer)."""
        if self._refresh is not None:
            self._refresh()
        self._revert()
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
