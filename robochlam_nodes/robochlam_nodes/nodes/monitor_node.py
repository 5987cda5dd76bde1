"""Monitor node: the live terminal view of ``robochlam run``, and the graph's watchdog.

Subscribes to the graph's main topics and prints, once per ``period_s``, the message rates, the
base angle, the measured and predicted thrust and the worst diagnostic.

It also watches the streams: every ``watch_period_s`` it checks that no stream seen before has
been silent for more than ``stall_s`` (WARN; ERROR past three times that) and that no watched
topic has more than ``max_publishers`` publishing nodes (an impostor doubling a stream: ERROR;
the endpoint a killed node leaves in discovery is not counted beside its restarted self). Both
go to /diagnostics (task ``streams`` and ``publishers``) and, when a problem appears, a status
line is printed at once instead of at the next period. A jump of more than ``stall_s`` between
two consecutive stamps of a stream is a gap in its data (a stalled source, or a stalled node
between the source and the stream): reported with its length (task ``gaps`` and the status
line, for ``diagnostics_hold_s``). Besides the 1 kHz and 100 Hz streams, comparator/residuals
and tail/shape/measured are watched. A stalled value is shown as stale, never
as if it were live. Messages with non-finite values, forces beyond ``max_force_n`` or stamps
before 0 are counted as malformed (nothing non-finite is ever displayed).

The streams (actuator/joint_states and thrust/predicted at 100 Hz, the measured thrust in
batches of ~20 ms: ``ros.thrust_input.MeasuredThrust``) do not wake the node per message: they
wait in their queues (:class:`robochlam_nodes.ros.queued.QueuedInputs`, a node
``monitor_streams`` that no executor spins) until the watch check (every ``watch_period_s``) or
a status line takes them in arrival order: no take timer of its own (a timer's wake costs
the executor about 0.2 ms, more than taking a period's messages). The rate of thrust/measured is
the count of its samples in the batches (a counter per batch, not a decoded message per
sample), and the gauge's provisional flag comes with each batch; the monitor does not read
strain_gauge/reading, so the gauge does not publish it unless something else does. Every
message is checked as a guarded callback would check it (stamp, force, bytes that are no such
message), counted when accepted, and the newest accepted value shown. /diagnostics keeps one
guarded callback per message.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import Residuals as ResidualsMsg
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import HEADER_READER, JOINT_STATE_READER
from robochlam_nodes.ros.guard import (
    MAX_FORCE_N,
    checked_finite,
    checked_serialized,
    checked_serialized_thrust,
    clock_seconds,
    guarded,
    live_publishers,
)
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import STATE_WATCH
from robochlam_nodes.ros.queued import QueuedInputs
from robochlam_nodes.ros.thrust_input import MeasuredThrust

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
#: Streams the monitor watches for stalls and second publishers.
WATCHED = (
    topics.JOINT_STATES.name, topics.THRUST_MEASURED.name, topics.THRUST_PREDICTED.name,
    topics.GAUGE_READING.name, topics.RESIDUALS.name, topics.SHAPE_MEASURED.name,
)


@dataclass(frozen=True, slots=True)
class MonitorParams:
    """Parameters of the monitor node."""

    period_s: float = field(default=1.0, metadata=param("time between two lines [s]", 0.05, 60.0))
    stall_s: float = field(
        default=1.0, metadata=param("silence after which a stream is stalled [s]", 0.05, 600.0)
    )
    watch_period_s: float = field(
        default=0.2,
        metadata=param("how often streams and publishers are checked, and the streams' queues "
                       "taken [s]", 0.01, 5.0),
    )
    max_publishers: int = field(
        default=1, metadata=param("publishers expected at most per watched topic", 1, 100)
    )
    max_force_n: float = field(
        default=MAX_FORCE_N,
        metadata=param("physical bound of a displayed force; beyond it rejected [N]", 1e-6, 1e6),
    )

    def __post_init__(self) -> None:
        for name in ("period_s", "stall_s", "watch_period_s", "max_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value}")


class MonitorNode(Node):
    """Prints one status line per period and reports stalls and impostors."""

    def __init__(
        self,
        out: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
        **kwargs,
    ) -> None:
        super().__init__("monitor", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, MonitorParams)
        self.diagnostics = diag.Diagnostics(self, hardware_id="monitor")
        self._out = out or sys.stdout
        self._monotonic = clock
        self.counts: Counter[str] = Counter()
        self.base_angle: float | None = None
        # The actuator's actuation task while WARN or worse (a restarted actuator awaiting its
        # start): shown beside the base angle whatever else is the worst entry.
        self.actuation_note: str | None = None
        self.thrust_measured: float | None = None
        self.thrust_predicted: float | None = None
        self.provisional: bool | None = None
        #: Stamp of the newest thrust/measured [s, ROS time]: the status line says how far it
        #: is behind the clock (a simulated rig that fell behind real time, a delayed gauge).
        self.measured_stamp: float | None = None
        self.worst: tuple[int, str] = (0, "")
        #: Monotonic time [s] of the last message of each watched stream.
        self.last_seen: dict[str, float] = {}
        #: Current problems: stream or topic -> (level, text).
        self.problems: dict[str, tuple[int, str]] = {}
        d = self.diagnostics

        self.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS.name,
            guarded(d, topics.DIAGNOSTICS.name, self._on_diagnostics), 10,
        )
        #: The streams wait in their queues (a node no executor spins, ``monitor_streams``)
        #: until :meth:`drain` takes them: no wake per message.
        self._inputs = QueuedInputs(self, "streams")

        def queued(msg_type: type, topic: str, handler: Callable[[bytes], None],
                   qos: QoSProfile) -> None:
            self._inputs.subscribe(msg_type, topic, guarded(d, topic, handler, msg_type), qos)

        # Read in place (the stamp; the joint's position): the monitor counts these streams
        # and deserializes none of their messages.
        queued(JointState, topics.JOINT_STATES.name, self._on_joint_states, STATE_WATCH)
        queued(WrenchStamped, topics.THRUST_PREDICTED.name, self._on_thrust_predicted, STATE_WATCH)
        self.measured = MeasuredThrust(self, self._inputs, d, self._on_thrust_measured,
                                       lambda: self.params.value.max_force_n)
        queued(ResidualsMsg, topics.RESIDUALS.name,
               self._on_stamped(topics.RESIDUALS.name, "Residuals"), STATE_WATCH)
        queued(TailShapeMsg, topics.SHAPE_MEASURED.name,
               self._on_stamped(topics.SHAPE_MEASURED.name, "TailShape"), STATE_WATCH)
        #: Header stamp [s] of the last message of each watched stream.
        self.last_stamp: dict[str, float] = {}
        #: Gaps that ended within the hold time: stream -> (length [s], monotonic end [s],
        #: its end as UTC text).
        self.gaps: dict[str, tuple[float, float, str]] = {}
        self._last = self.get_clock().now()
        self.diagnostics.set("streams", diag.OK, "no stream seen yet")
        self.diagnostics.set("publishers", diag.OK, "one publisher per watched topic")
        self.create_timer(self.params.value.period_s, self._on_timer)
        self.create_timer(self.params.value.watch_period_s, self._on_watch_timer)

    def destroy_node(self) -> None:
        """Destroy the stream node with this one."""
        self._inputs.destroy()
        super().destroy_node()

    def _seen(self, stream: str, stamp_s: float, n: int = 1,
              first_s: float | None = None) -> None:
        """Count ``n`` accepted samples of ``stream`` and note a gap before them.

        ``stamp_s`` is the newest one's stamp [s], ``first_s`` the first one's (a batch's;
        default ``stamp_s``).
        """
        self.counts[stream] += n
        self.last_seen[stream] = self._monotonic()
        last = self.last_stamp.get(stream)
        first = stamp_s if first_s is None else first_s
        if last is not None and first - last > self.params.value.stall_s:
            # The stream's own time: what a stalled source, or a stalled reader of its
            # source, lost, however late this monitor takes the messages (a looping replay
            # going back is none).
            self._gap(stream, first - last)
        self.last_stamp[stream] = stamp_s

    # -- the streams ---------------------------------------------------------------------------

    def drain(self) -> None:
        """Take every message the streams queued: check each, count and show the accepted."""
        self._inputs.take()


    def _on_thrust_measured(self, t_s: np.ndarray, force_n: np.ndarray,
                            provisional: bool | None) -> None:
        self.thrust_measured = float(force_n[-1])
        self.measured_stamp = float(t_s[-1])  # the newest to arrive (a looping replay goes back)
        if provisional is not None:
            self.provisional = provisional
        self._seen(topics.THRUST_MEASURED.name, float(t_s[-1]), t_s.size, float(t_s[0]))

    def _on_thrust_predicted(self, raw: bytes) -> None:
        stamp, self.thrust_predicted = checked_serialized_thrust(
            raw, clock_seconds(self), self.params.value.max_force_n)
        self._seen(topics.THRUST_PREDICTED.name, stamp)

    def _on_joint_states(self, raw: bytes) -> None:
        stamp, (position, _) = checked_serialized(raw, JOINT_STATE_READER, "JointState",
                                                  clock_seconds(self))
        if position is not None:
            checked_finite({"position": position})
        self._seen(topics.JOINT_STATES.name, stamp)
        if position is not None:
            self.base_angle = position

    def _on_stamped(self, stream: str, type_name: str) -> Callable[[bytes], None]:
        """A handler that checks a serialized message's stamp and counts it seen on ``stream``."""

        def seen(raw: bytes) -> None:
            stamp, _ = checked_serialized(raw, HEADER_READER, type_name, clock_seconds(self))
            self._seen(stream, stamp)

        return seen

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
            if status.name.endswith("/actuator: actuation"):
                self.actuation_note = status.message if diag.WARN <= level < diag.STALE else None
            if level >= self.worst[0]:
                self.worst = (level, f"{status.name}: {status.message}")

    # -- watchdog ------------------------------------------------------------------------------

    def check_streams(self) -> dict[str, tuple[int, str]]:
        """Stalled streams now: stream -> (level, text)."""
        p = self.params.value
        now = self._monotonic()
        out = {}
        for stream, seen in self.last_seen.items():
            silent = now - seen
            if silent > p.stall_s:
                level = diag.ERROR if silent > 3.0 * p.stall_s else diag.WARN
                out[stream] = (level, f"{stream} silent for {silent:.1f} s")
        return out

    def check_publishers(self) -> dict[str, tuple[int, str]]:
        """Watched topics with more publishers than expected: topic -> (level, text)."""
        limit = self.params.value.max_publishers
        out = {}
        for topic in WATCHED:
            full = self.resolve_topic_name(topic)
            if self.count_publishers(full) <= limit:
                continue  # (no more nodes than endpoints: the common case, without the names)
            # By node: a killed node's endpoint, left in discovery until its lease ends, is
            # the same publisher as the node restarted under its name.
            nodes = live_publishers(self, full)
            if len(nodes) <= limit:
                continue
            out[f"publishers:{topic}"] = (
                diag.ERROR,
                f"{len(nodes)} publishers on {topic} (expected {limit}; an impostor?): "
                f"{', '.join(nodes)}",
            )
        return out

    def _gap(self, stream: str, length_s: float) -> None:
        """A gap of ``length_s`` [s] between two consecutive stamps of ``stream``: reported."""
        now = self._monotonic()
        self.gaps[stream] = (length_s, now, diag.utc_text(time.time()))
        hold = self.diagnostics.hold_s
        # Every gap still held, the newest first: two streams stalled at once are both named.
        held = sorted((v[1], k) for k, v in self.gaps.items() if now - v[1] < hold)
        self.diagnostics.report(
            "gaps", diag.WARN, "; ".join(
                f"{k}: a gap of {self.gaps[k][0]:.2f} s, ended {self.gaps[k][2]}"
                for _, k in reversed(held)),
            fine="no gap in the streams", **{f"gap/{stream}_s": f"{length_s:.2f}"})

    def check_gaps(self) -> dict[str, tuple[int, str]]:
        """Gaps of the last ``diagnostics_hold_s``: key -> (level, text) for the status line."""
        now, hold = self._monotonic(), self.diagnostics.hold_s
        self.gaps = {k: v for k, v in self.gaps.items() if now - v[1] < hold}
        return {f"gap:{k}": (diag.WARN, f"{k} had a gap of {length:.1f} s")
                for k, (length, _, _) in self.gaps.items()}

    def _on_watch_timer(self) -> None:
        self.drain()  # a stream's last messages may still wait in its queue
        streams, publishers = self.check_streams(), self.check_publishers()
        problems = {**streams, **publishers, **self.check_gaps()}
        new = any(
            key not in self.problems or level > self.problems[key][0]
            for key, (level, _) in problems.items()
        )
        changed = problems.keys() != self.problems.keys()
        self.problems = problems
        d = self.diagnostics
        for task, found, fine in (
            ("streams", streams, f"{len(self.last_seen)} streams live"),
            ("publishers", publishers, "one publisher per watched topic"),
        ):
            if found:
                level = max(level for level, _ in found.values())
                d.set(task, level, "; ".join(text for _, text in found.values()))
            else:
                d.set(task, diag.OK, fine)
        if new:
            # A new stall or impostor reaches the status line at once, and before /diagnostics
            # (whoever reads the entry finds the line printed).
            self._on_timer()
        if new or changed:
            d.publish()

    # -- status line ---------------------------------------------------------------------------

    def status_line(self, elapsed_s: float, now_s: float | None = None) -> str:
        """The line printed for the last period (``now_s``: ROS time [s], default the clock's)."""
        counts = sorted(self.counts.items())
        rates = " ".join(f"{k} {v / elapsed_s:6.1f} Hz" for k, v in counts)
        stale = {k for k in self.problems if ":" not in k}  # not publishers:, gap:

        def fmt(v: float | None, unit: str, stream: str, scale: float = 1.0) -> str:
            if stream in stale:
                return "  stale  "
            if v is None or not math.isfinite(v * scale):
                return "   --   "
            return f"{v * scale:+8.4f} {unit}"

        level, reason = self.worst
        if self.problems:
            worst = max(problem_level for problem_level, _ in self.problems.values())
            # The monitor's own findings (a stall, an impostor) say more than an entry that
            # merely went stale, so STALE does not outrank them.
            if worst >= min(level, diag.ERROR):
                # Every finding, the worst first: a stall of one stream must not hide another's.
                texts = [text for _, text in sorted(self.problems.values(),
                                                    key=lambda p: -p[0])]
                level, reason = worst, f"{self.get_name()}: {'; '.join(texts)}"
        return (
            f"[robochlam] base angle {fmt(self.base_angle, 'rad', 'actuator/joint_states')}"
            f"{'' if self.actuation_note is None else f' ({self.actuation_note})'} | "
            f"thrust measured {fmt(self.thrust_measured, 'mN', 'thrust/measured', 1e3)}"
            f"{self._flag(now_s)} "
            f"predicted {fmt(self.thrust_predicted, 'mN', 'thrust/predicted', 1e3)}"
            f" | {rates or 'no messages'} | {LEVELS.get(level, level)} {reason}"
        )

    def _flag(self, now_s: float | None) -> str:
        """(provisional or drift-corrected, how far the newest measured stamp is behind now)."""
        flags = []
        if self.provisional is not None:
            flags.append("provisional" if self.provisional else "drift-corrected")
        if self.measured_stamp is not None:
            now = self.get_clock().now().nanoseconds * 1e-9 if now_s is None else now_s
            flags.append(f"{max(now - self.measured_stamp, 0.0):.2f} s behind")
        return f" ({', '.join(flags)})" if flags else ""

    def _on_timer(self) -> None:
        self.drain()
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
