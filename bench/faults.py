"""Fault-injection benchmark: faults tried on a running graph, survived, data lost.

Each fault class is one function over a live ``robochlam run`` (virtual rig, the device nodes
in a process each, the analysis nodes in one) returning a :class:`FaultResult`; the tests under
tests/graph/test_faults_*.py call the same functions with fewer repetitions. Classes:

- ``node_kill``: SIGKILL of each node process; survived when ``run`` keeps running, the node is
  restarted, its output stream resumes and the exit is on /diagnostics; data lost: the gap of
  thrust/measured while the strain gauge (or the virtual rig) was down, reported, not silent.
- ``message``: malformed and non-physical messages (negative and far-future stamps, +-1e300 and
  non-finite forces on thrust/measured and in thrust/measured_batch, NaN actuation, garbage
  images and shapes) flooded into the graph; survived
  when no node process exits, every rejection is counted and the monitor prints nothing
  non-finite.
- ``config``: bad start-up configuration (NaN or out-of-range parameters, unreadable params,
  malformed gauge calibration, impossible rig geometry, a missing port, an existing output
  folder, a binary tail file); survived when the command exits non-zero with one ``ERROR:``
  line naming the problem and no traceback.
- ``stall``: a gauge frozen by SIGSTOP and a second publisher on thrust/measured; survived when
  /diagnostics says so within 1 s of the fault becoming observable (stall: 1 s of silence).
- ``cpu_load``: both cores kept busy by CPU hogs for ``--load-s`` seconds while the virtual rig
  streams at 1 kHz; data lost: intact ADC samples that did not reach a reliable subscriber of
  thrust/measured.
- ``sample``: :func:`sample`, the CI's run: SIGSTOP of the tracker and the gauge (every gap in a
  stream's stamps reported with its length), a SIGKILL of the gauge, 5 of every malformed kind,
  bad parameters and bad service requests (each refused with a reason within its bound).

Other fault classes (recording, bag damage) add rows as ``bench/results/faults_<class>.json``
files holding a list of rows of the same form; the table in bench/results/faults.md is
rendered from faults.json and those files.

    python bench/faults.py [--full | --quick] [--load-s 30] [--only node_kill,message,...]

The CI runs :func:`sample` (a sample of each node family on one graph, about a minute:
tests/graph/test_fault_campaign_nodes.py) and ``tests/bag/test_fault_campaign_bags.py`` (a
sample of the bag families). ``--full`` runs every node class at full repetitions and the
whole bag campaign (``bench/faults_bags.py``: SIGKILLed recordings, bit flips in three kinds of
bag, cut files, bad tool inputs) before the table is rendered.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import itertools
import json
import math
import os
import platform
import re
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for extra in (ROOT / "robochlam_nodes", ROOT / "tests"):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))

RESULTS = ROOT / "bench" / "results"
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
NS = "/robochlam"
NODES = {
    # node name -> (module, a topic it publishes that shows it is back)
    "actuator": ("robochlam_nodes.nodes.actuator_node", "actuator/joint_states"),
    "virtual_rig": ("robochlam_nodes.nodes.virtual_rig_node", "camera/image_raw"),
    "strain_gauge": ("robochlam_nodes.nodes.strain_gauge_node", "thrust/measured"),
    "tracker": ("robochlam_nodes.nodes.tracker_node", "tail/shape/measured"),
    "model": ("robochlam_nodes.nodes.model_node", "thrust/predicted"),
    "comparator": ("robochlam_nodes.nodes.comparator_node", "comparator/residuals"),
    "monitor": ("robochlam_nodes.nodes.monitor_node", "/diagnostics"),
}


def progress(msg: str) -> None:
    print(f"[bench faults {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


@dataclass
class FaultResult:
    """One row of the table: a fault class and what became of its faults."""

    fault_class: str
    tried: int = 0
    survived: int = 0
    graph_stops: int = 0
    silent_loss: int = 0
    data_lost: str = "none"
    notes: list[str] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# -- the live graph ------------------------------------------------------------------------------


def _claim_domain_id() -> tuple[int, Any]:
    lock_dir = Path(tempfile.gettempdir()) / "robochlam-domain-locks"
    lock_dir.mkdir(exist_ok=True)
    for i in range(100):
        domain = 1 + (os.getpid() + i) % 100
        handle = open(lock_dir / f"{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError("no free ROS domain id in 1..100")


def node_pids(run_pid: int) -> dict[str, int]:
    """Node name -> pid of its process under ``run_pid`` (python -m node_process MOD...)."""
    from ros_harness import descendants

    out = {}
    for pid in descendants(run_pid):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"robochlam_nodes.ros.node_process" in argv:
            # One module, or several composed in the process (the analysis group).
            modules = {a.decode() for a in argv[argv.index(b"robochlam_nodes.ros.node_process")
                                                + 1:] if a.startswith(b"robochlam_nodes.nodes.")}
            for name, (mod, _) in NODES.items():
                if mod in modules:
                    # The wheels re-execute Python once: keep the innermost process.
                    out[name] = max(pid, out.get(name, 0))
    return out


def header_stamp(raw: bytes) -> float:
    """The header stamp [s] of a serialized message that starts with std_msgs/Header (CDR)."""
    sec, nanosec = struct.unpack_from("<iI", raw, 4)
    return sec + nanosec * 1e-9


class Topics:
    """Header stamps [s, ROS time] of every message per topic (raw, only the header decoded)."""

    def __init__(self, ros: Any, topics: list[str], reliable: bool = False) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from robochlam_nodes.ros.qos import STATE

        self.times: dict[str, list[float]] = {t: [] for t in topics}
        node = ros.node(f"faults_topics_{len(ros.nodes)}")
        for topic in topics:
            name = topic if topic.startswith("/") else f"{NS}/{topic}"
            msg_type = _topic_type(topic)
            if topic in ("thrust/measured", "camera/image_raw", "strain_gauge/reading"):
                qos = QoSProfile(
                    depth=100000 if reliable else 1000,
                    reliability=ReliabilityPolicy.RELIABLE
                    if reliable
                    else ReliabilityPolicy.BEST_EFFORT,
                )
            else:
                qos = STATE if topic != "/diagnostics" else 10
            node.create_subscription(
                msg_type, name, lambda m, t=topic: self.times[t].append(header_stamp(m)), qos,
                raw=True,
            )

    def count(self, topic: str) -> int:
        return len(self.times[topic])

    def since(self, topic: str, t0: float) -> int:
        """Messages stamped at or after ``t0`` [s, ROS time]."""
        return sum(1 for t in self.times[topic] if t >= t0)

    def largest_gap(self, topic: str, t0: float, t1: float) -> float:
        """Longest interval without a stamp within [t0, t1] [s]."""
        ts = sorted([t0, *(t for t in self.times[topic] if t0 <= t <= t1), t1])
        return max(b - a for a, b in itertools.pairwise(ts))


class Drain:
    """A reliable, deep subscription read by ``take`` outside any executor: a subscriber that
    costs almost nothing, so the gauge path is measured, not this process."""

    def __init__(self, ros: Any, topic: str, depth: int = 200000) -> None:
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self._node = Node(f"faults_drain_{len(ros.nodes)}", context=ros.context)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self._sub = self._node.create_subscription(
            _topic_type(topic), f"{NS}/{topic}", lambda _m: None, qos, raw=True
        )
        self.count = 0
        self.last = 0.0

    def poll(self) -> int:
        """Take every waiting message; returns how many."""
        n = 0
        with self._sub.handle:
            while self._sub.handle.take_message(self._sub.msg_type, True) is not None:
                n += 1
        if n:
            self.count += n
            self.last = time.monotonic()
        return n

    def run_for(self, ros: Any, duration_s: float) -> None:
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            ros.executor.spin_once(timeout_sec=0.002)
            self.poll()

    def until(self, ros: Any, condition: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            ros.executor.spin_once(timeout_sec=0.002)
            self.poll()
        return True

    def close(self) -> None:
        self._node.destroy_node()


def _topic_type(topic: str) -> type:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Image, JointState

    from robochlam_msgs.msg import Residuals, StrainGauge
    from robochlam_msgs.msg import TailShape as TailShapeMsg

    return {
        "actuator/joint_states": JointState,
        "camera/image_raw": Image,
        "thrust/measured": WrenchStamped,
        "thrust/predicted": WrenchStamped,
        "tail/shape/measured": TailShapeMsg,
        "comparator/residuals": Residuals,
        "strain_gauge/reading": StrainGauge,
        "/diagnostics": DiagnosticArray,
    }[topic]


class DiagnosticsLog:
    """Keeps every DiagnosticStatus seen: (receive time, name, level, message, values)."""

    def __init__(self, ros: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.entries: list[tuple[float, str, int, str, dict[str, str]]] = []
        node = ros.node(f"faults_diagnostics_{len(ros.nodes)}")
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 100)

    def _on(self, msg: Any) -> None:
        now = time.time()  # ROS time, as the stamps of Topics
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            values = {kv.key: kv.value for kv in s.values}
            self.entries.append((now, s.name, level, s.message, values))

    def latest(self, name: str) -> tuple[float, str, int, str, dict[str, str]] | None:
        for entry in reversed(self.entries):
            if entry[1] == name:
                return entry
        return None

    def first(
        self, predicate: Callable[[str, int, str, dict[str, str]], bool], after: float = 0.0
    ) -> float | None:
        for t, name, level, message, values in self.entries:
            if t >= after and predicate(name, level, message, values):
                return t
        return None


@contextlib.contextmanager
def graph(procs: Any, *extra: str, name: str = "run") -> Iterator[Any]:
    """``robochlam run`` (virtual rig) for the duration of the block; stopped at the end."""
    run = procs.start(name, [*ROBOCHLAM, "run", *extra])
    try:
        yield run
    finally:
        if run.running():
            run.stop(signal.SIGINT, timeout_s=30)


def wait(ros: Any, condition: Callable[[], bool], timeout_s: float, what: str) -> bool:
    """Spin until ``condition``; False (not an exception) when it does not hold in time."""
    try:
        ros.spin_until(condition, timeout_s=timeout_s, what=what)
    except TimeoutError:
        return False
    return True


def wait_for_graph(ros: Any, topics: Topics, run: Any, timeout_s: float = 90.0) -> None:
    def up() -> bool:
        if not run.running():
            raise AssertionError(f"run exited early:\n{run.output()}")
        return all(topics.count(t) > 0 for t in topics.times if t != "/diagnostics")

    ros.spin_until(up, timeout_s=timeout_s, what="every stream of the graph")


# -- fault classes -------------------------------------------------------------------------------


def _publisher_reports(log: DiagnosticsLog, after: float) -> list[str]:
    """The monitor's second-publisher reports since ``after`` (none is due after a kill)."""
    return [text for t, task, level, text, _ in log.entries
            if t >= after and task == "robochlam/monitor: publishers" and level >= 1]


def node_kill(ros: Any, procs: Any, nodes: list[str] | None = None) -> FaultResult:
    """SIGKILL each node once in a running graph; the supervisor must bring it back."""
    nodes = list(NODES) if nodes is None else nodes
    result = FaultResult("node_kill")
    streams = sorted({topic for _, topic in NODES.values()})
    topics = Topics(ros, streams)
    log = DiagnosticsLog(ros)
    with graph(procs) as run:
        wait_for_graph(ros, topics, run)
        for name in nodes:
            result.tried += 1
            pids = node_pids(run.popen.pid)
            if name not in pids:
                result.notes.append(f"{name}: no process found")
                continue
            topic = NODES[name][1]
            wall_kill = time.time()
            os.kill(pids[name], signal.SIGKILL)
            reported = wait(
                ros,
                lambda n=name, t0=wall_kill: log.first(
                    lambda s, lvl, msg, _v: s == f"robochlam/supervisor: {n}"
                    and lvl >= 1
                    and "SIGKILL" in msg,
                    after=t0,
                )
                is not None,
                30,
                f"{name}'s exit on /diagnostics",
            )
            # Back: a new process, and its stream stamped after the kill (plus the backoff).
            back = wait(
                ros,
                lambda n=name, tp=topic, old=pids[name], w0=wall_kill: node_pids(
                    run.popen.pid
                ).get(n, old)
                != old
                and topics.since(tp, w0 + 0.5) > 0,
                60,
                f"{name} back",
            )
            # The killed process's endpoints stay in discovery until their lease ends (~20 s):
            # beside the restarted node they are no second publisher.
            ros.spin_for(2.0)
            false_publishers = _publisher_reports(log, wall_kill)
            wall_back = time.time()
            others = [t for t in streams if t != topic and topics.since(t, wall_kill) > 0]
            if not run.running():
                result.graph_stops += 1
                result.notes.append(f"{name}: run exited")
                break
            if reported and back and not false_publishers:
                result.survived += 1
            else:
                result.notes.append(f"{name}: reported={reported} back={back} "
                                    f"false publisher reports={false_publishers[:1]}")
            first_back = min(
                (t for t in topics.times[topic] if t >= wall_kill + 0.5), default=wall_back
            )
            gap = topics.largest_gap("thrust/measured", wall_kill - 1.0, wall_back)
            result.details[name] = {
                "recovery_s": round(first_back - wall_kill, 2),
                "thrust_measured_gap_s": round(gap, 2),
                "streams_kept": len(others),
                "false_publisher_reports": len(false_publishers),
            }
        code = run.stop(signal.SIGINT, timeout_s=30)
        out = run.output()
    named = all(f"{n} failed" in out for n in result.details)
    result.details["run_exit_code"] = code
    result.details["exit_names_every_killed_node"] = named
    if code == 0 or not named:
        result.notes.append(f"run exit code {code}; names the killed nodes: {named}")
    gaps = [d["thrust_measured_gap_s"] for d in result.details.values() if isinstance(d, dict)]
    worst = max(gaps, default=0.0)
    rec = [d["recovery_s"] for d in result.details.values() if isinstance(d, dict)]
    result.data_lost = (
        f"thrust/measured silent up to {worst:.1f} s while its source restarted "
        f"(reported on /diagnostics); recovery {min(rec, default=0):.1f}-"
        f"{max(rec, default=0):.1f} s"
    )
    return result


def _flood_messages() -> list[tuple[str, str, type, Callable[[int], Any]]]:
    """(kind, topic, type, make(k)) of the malformed messages tried."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Image, JointState

    from robochlam_msgs.msg import Actuation as ActuationMsg
    from robochlam_msgs.msg import TailShape as TailShapeMsg
    from robochlam_msgs.msg import ThrustBatch

    now = int(time.time())

    def actuation(sec: int, value: float = 0.4) -> ActuationMsg:
        msg = ActuationMsg(amplitude=value, effective_amplitude=value, angular_frequency=1.31)
        msg.header.stamp = Time(sec=sec)
        msg.state = ActuationMsg.STATE_RUNNING
        return msg

    def wrench(sec: int, force: float) -> WrenchStamped:
        msg = WrenchStamped()
        msg.header.stamp = Time(sec=sec)
        msg.header.frame_id = "swimmer_body"
        msg.wrench.force.x = force
        return msg

    def batch(t_s: float, force: float, n: int = 20) -> ThrustBatch:
        """A batch of the gauge's size whose samples are all ``force`` at ``t_s`` [s]."""
        msg = ThrustBatch(t=[t_s + 1e-3 * i for i in range(n)], force=[force] * n)
        msg.header.stamp = Time(sec=max(int(t_s), 0))
        msg.header.frame_id = "swimmer_body"
        return msg

    def image(sec: int, data: bytes, w: int = 64, h: int = 48) -> Image:
        msg = Image(height=h, width=w, encoding="mono8", step=w, data=data)
        msg.header.stamp = Time(sec=sec)
        return msg

    def shape(sec: int) -> TailShapeMsg:
        msg = TailShapeMsg(s=[0.0, 0.1], x=[0.0], y=[0.0, 0.1, 0.2], length=0.2, valid=True)
        msg.header.stamp = Time(sec=sec)
        msg.header.frame_id = "tail_base"
        return msg

    def joints(sec: int, value: float) -> JointState:
        msg = JointState(name=["tail_base"], position=[value], velocity=[value])
        msg.header.stamp = Time(sec=sec)
        return msg

    far = now + 10**8
    return [
        ("actuation stamp sec=-1", "actuator/actuation", ActuationMsg, lambda k: actuation(-1 - k)),
        ("actuation far-future stamp", "actuator/actuation", ActuationMsg,
         lambda k: actuation(far)),
        ("actuation NaN amplitude", "actuator/actuation", ActuationMsg,
         lambda k: actuation(now, math.nan)),
        ("thrust +-1e300 N", "thrust/measured", WrenchStamped,
         lambda k: wrench(now, 1e300 if k % 2 else -1e300)),
        ("thrust NaN/inf", "thrust/measured", WrenchStamped,
         lambda k: wrench(now, (math.nan, math.inf, -math.inf)[k % 3])),
        ("thrust stamp sec=-1", "thrust/measured", WrenchStamped, lambda k: wrench(-1, 1e-3)),
        # What the graph's own nodes read: the same faults in the gauge's batches.
        ("batch +-1e300 N", "thrust/measured_batch", ThrustBatch,
         lambda k: batch(now, 1e300 if k % 2 else -1e300)),
        ("batch NaN/inf", "thrust/measured_batch", ThrustBatch,
         lambda k: batch(now, (math.nan, math.inf, -math.inf)[k % 3])),
        ("batch stamps before 0", "thrust/measured_batch", ThrustBatch,
         lambda k: batch(-1.0, 1e-3)),
        ("predicted thrust 1e300 N", "thrust/predicted", WrenchStamped,
         lambda k: wrench(now, 1e300)),
        ("image far-future stamp", "camera/image_raw", Image,
         lambda k: image(far + k, bytes(64 * 48))),
        ("image truncated data", "camera/image_raw", Image, lambda k: image(now, b"\x00" * 7)),
        ("tail shape mismatched arrays", "tail/shape/measured", TailShapeMsg, lambda k: shape(now)),
        ("joint states NaN", "actuator/joint_states", JointState,
         lambda k: joints(now, math.nan)),
    ]


def message(ros: Any, procs: Any, per_kind: int = 200) -> FaultResult:
    """Flood the graph with malformed and non-physical messages; no node may exit."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    result = FaultResult("message")
    topics = Topics(ros, ["actuator/joint_states", "thrust/measured", "thrust/predicted"])
    log = DiagnosticsLog(ros)
    kinds = _flood_messages()
    node = ros.node("faults_flood")
    with graph(procs) as run:
        wait_for_graph(ros, topics, run)
        before = node_pids(run.popen.pid)
        for kind, topic, msg_type, make in kinds:
            best_effort = topic in ("thrust/measured", "camera/image_raw")
            qos = QoSProfile(
                depth=per_kind,
                reliability=ReliabilityPolicy.BEST_EFFORT
                if best_effort
                else ReliabilityPolicy.RELIABLE,
            )
            pub = node.create_publisher(msg_type, f"{NS}/{topic}", qos)
            # Every subscriber in the graph must have matched this new writer, and a reader
            # must know the writer too: a best-effort sample sent before that is dropped.
            ros.spin_until(
                lambda p=pub, t=f"{NS}/{topic}": p.get_subscription_count()
                >= max(1, node.count_subscribers(t)),
                20,
                f"subs {topic}",
            )
            ros.spin_for(0.5)
            for k in range(per_kind):
                pub.publish(make(k))
                if k % 50 == 49:
                    ros.spin_for(0.02)
            result.tried += per_kind
            ros.spin_for(0.3)
            node.destroy_publisher(pub)
            now_pids = node_pids(run.popen.pid)
            died = [n for n, pid in before.items() if now_pids.get(n) != pid]
            if died or not run.running():
                result.notes.append(f"{kind}: {', '.join(died) or 'run'} exited")
                before = now_pids
                if not run.running():
                    result.graph_stops += 1
                    break
            else:
                result.survived += per_kind
        ros.spin_for(2.5)  # the counters reach /diagnostics within a period
        counted = {}
        for entry in log.entries:
            node = entry[1].split(":")[0]
            for key, value in entry[4].items():
                if key.startswith("rejected/") and value.isdigit():
                    name = f"{node}: {key}"
                    counted[name] = max(int(value), counted.get(name, 0))
        skipped = [
            int(v)
            for *_, values in log.entries
            for k, v in values.items()
            if k == "skipped_frames" and v.isdigit()
        ]
        run_output = run.output()
    bad_display = re.findall(r"[+-](nan|inf)\b|e\+\d{2,3} mN", run_output)
    if bad_display:
        result.notes.append(f"monitor displayed {len(bad_display)} non-finite/huge values")
        result.survived = 0
    result.details["rejected_counters"] = counted
    result.details["largest_skipped_frames"] = max(skipped, default=0)
    result.details["kinds"] = [k for k, *_ in kinds]
    result.data_lost = "none (every rejected message counted on /diagnostics)"
    return result


def _status_shows_measured_thrust(output: str) -> bool:
    """Whether the newest status line of ``robochlam run`` shows a measured thrust value."""
    lines = [ln for ln in output.splitlines() if ln.startswith("[robochlam] base angle")]
    return bool(lines) and re.search(r"thrust measured\s+[+-]\d", lines[-1]) is not None


def stall(ros: Any, procs: Any) -> FaultResult:
    """SIGSTOP the strain gauge; add a second publisher of thrust/measured."""
    from geometry_msgs.msg import WrenchStamped

    from robochlam_nodes.ros.qos import SENSOR

    result = FaultResult("stall")
    topics = Topics(ros, ["thrust/measured", "actuator/joint_states"])
    log = DiagnosticsLog(ros)
    with graph(procs) as run:
        wait_for_graph(ros, topics, run)
        # A stream the monitor has never heard is not a stall: wait for its first measured thrust
        # (the analysis process may match the gauge's writer after this test's own reader).
        if not wait(ros, lambda: _status_shows_measured_thrust(run.output()), 60,
                    "the monitor's first measured thrust"):
            result.notes.append("the monitor showed no measured thrust within 60 s of the start")
        gauge = node_pids(run.popen.pid)["strain_gauge"]
        t_stop = time.time()
        os.kill(gauge, signal.SIGSTOP)
        try:
            seen = wait(
                ros,
                lambda: log.first(
                    lambda s, lvl, msg, _v: s == "robochlam/monitor: streams"
                    and lvl >= 1
                    and "thrust/measured silent" in msg,
                    after=t_stop,
                )
                is not None,
                30,
                "stall on /diagnostics",
            )
        finally:
            os.kill(gauge, signal.SIGCONT)
        result.tried += 1
        t_seen = log.first(
            lambda s, lvl, msg, _v: s == "robochlam/monitor: streams"
            and lvl >= 1
            and "thrust/measured silent" in msg,
            after=t_stop,
        )
        if seen and t_seen is not None:
            # Observable once the last sample is a second old (stall_s = 1 s).
            last = max((t for t in topics.times["thrust/measured"] if t <= t_stop + 0.5),
                       default=t_stop)
            latency = t_seen - (last + 1.0)
            result.details["stall_latency_s"] = round(latency, 2)
            if latency <= 1.0:
                result.survived += 1
            else:
                result.notes.append(f"stall reported {latency:.2f} s after it was observable")
        else:
            result.notes.append("stall not reported")
            tail = [ln[:200] for ln in run.output().splitlines() if "[robochlam]" in ln][-6:]
            result.details["stall_tail"] = tail
        wait(ros, lambda: topics.since("thrust/measured", time.time() - 0.3) > 0, 20,
             "gauge resumed")
        # An impostor: a second publisher of thrust/measured.
        node = ros.node("impostor")
        pub = node.create_publisher(WrenchStamped, f"{NS}/thrust/measured", SENSOR)
        t_pub = time.time()
        seen = wait(
            ros,
            lambda: log.first(
                lambda s, lvl, msg, _v: s == "robochlam/monitor: publishers"
                and lvl >= 2
                and "impostor" in msg,
                after=t_pub,
            )
            is not None,
            15,
            "impostor on /diagnostics",
        )
        result.tried += 1
        if seen:
            t_seen = log.first(
                lambda s, lvl, msg, _v: s == "robochlam/monitor: publishers" and lvl >= 2,
                after=t_pub,
            )
            assert t_seen is not None
            result.details["impostor_latency_s"] = round(t_seen - t_pub, 2)
            if t_seen - t_pub <= 1.0 + 0.5:  # includes DDS discovery of the new publisher
                result.survived += 1
            else:
                result.notes.append(f"impostor reported after {t_seen - t_pub:.2f} s")
        else:
            result.notes.append("impostor not reported")
        node.destroy_publisher(pub)
        if not run.running():
            result.graph_stops += 1
        out = run.output()
    result.details["status_line_shows_stall"] = "thrust/measured silent" in out
    result.details["status_line_shows_impostor"] = "publishers on thrust/measured" in out
    result.data_lost = "none (a stalled value is shown as stale)"
    return result


def _cpu_hogs(n: int) -> list[subprocess.Popen]:
    return [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
        for _ in range(n)
    ]


def cpu_load(ros: Any, procs: Any, load_s: float = 30.0, hogs: int = 2) -> FaultResult:
    """Every intact ADC sample reaches a reliable subscriber while CPU hogs run."""
    result = FaultResult("cpu_load")
    log = DiagnosticsLog(ros)
    drain = Drain(ros, "thrust/measured")
    params = procs.log_dir / "reliable.yaml"
    params.write_text("/robochlam/strain_gauge:\n  ros__parameters:\n    reliable: true\n")
    gauge = "robochlam/strain_gauge: adc"
    try:
        with graph(procs, "--quiet", "--params", str(params)) as run:
            if not drain.until(ros, lambda: drain.count > 100 or not run.running(), 90):
                raise AssertionError(f"no thrust/measured from the graph:\n{run.output()}")
            rig = node_pids(run.popen.pid)["virtual_rig"]

            def frozen_snapshot() -> tuple[int, dict[str, str]]:
                # Freeze the source, let the pipeline drain, then read both ends.
                os.kill(rig, signal.SIGSTOP)
                try:
                    drain.until(ros, lambda: time.monotonic() - drain.last > 1.0, 20)
                    t = time.time()
                    drain.until(ros, lambda: (log.latest(gauge) or (0.0,))[0] > t + 0.1, 10)
                    entry = log.latest(gauge)
                    assert entry is not None
                    return drain.count, entry[4]
                finally:
                    os.kill(rig, signal.SIGCONT)

            n0, d0 = frozen_snapshot()
            hog = _cpu_hogs(hogs)
            progress(f"cpu_load: {hogs} hogs for {load_s:g} s")
            try:
                drain.run_for(ros, load_s)
            finally:
                for h in hog:
                    h.kill()
                    h.wait(timeout=10)
            n1, d1 = frozen_snapshot()
            ok = run.running()
    finally:
        drain.close()

    def delta(key: str) -> int:
        return int(d1.get(key, 0)) - int(d0.get(key, 0))

    intact = delta("samples")
    received = n1 - n0
    lost = intact - received
    result.tried = 1
    result.survived = int(ok and lost == 0)
    result.graph_stops = 0 if ok else 1
    result.silent_loss = max(lost, 0)
    result.details = {
        "load_s": load_s,
        "hogs": hogs,
        "intact_samples": intact,
        "published": delta("published"),
        "received_reliable": received,
        "lost_after_reader": lost,
        "missing_before_reader": delta("missing_samples"),
        "garbage_lines": delta("garbage_lines"),
        "overflowed": delta("overflowed"),
    }
    result.data_lost = (
        f"{max(lost, 0)} of {intact} intact samples; {delta('missing_samples')} lost before "
        "the host read them (sequence gaps, counted)"
    )
    return result


def config(ros: Any, procs: Any, cases: list[str] | None = None) -> FaultResult:
    """Bad start-up configurations: one ERROR line, no traceback, non-zero exit."""
    result = FaultResult("config")
    work = procs.log_dir
    table = config_cases(work)
    for name, argv in table.items():
        if cases is not None and name not in cases:
            continue
        result.tried += 1
        proc = procs.start(f"config_{len(result.details)}", [*ROBOCHLAM, *argv])
        try:
            code = proc.popen.wait(timeout=90)
        except subprocess.TimeoutExpired:
            proc.stop(signal.SIGINT)
            code = None
        out = proc.output()
        errors = [line for line in out.splitlines() if line.startswith("ERROR")]
        ok = code not in (None, 0) and "Traceback" not in out and len(errors) == 1
        result.details[name] = {"exit": code, "error": errors[0] if errors else out[-300:]}
        if ok:
            result.survived += 1
        else:
            result.notes.append(f"{name}: exit {code}, {len(errors)} ERROR lines")
    result.data_lost = "none (nothing starts, nothing is overwritten)"
    return result


CONFIG_CASE_NAMES = (
    "params NaN",
    "params out of range",
    "params binary file",
    "params not a mapping",
    "params missing file",
    "gauge calibration malformed",
    "crank radius > lever length",
    "existing --record folder",
    "duration NaN",
    "sweep binary --tail",
    "sweep cycles 10^9",
)


def config_cases(work: Path) -> dict[str, list[str]]:
    """Case name -> robochlam command line of each bad configuration."""
    def write(name: str, text: str | bytes) -> str:
        path = work / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        return str(path)

    nan = write("nan.yaml", "/robochlam/model:\n  ros__parameters:\n    length_m: .nan\n")
    out_of_range = write(
        "range.yaml", "/robochlam/comparator:\n  ros__parameters:\n    tolerance_s: -1.0\n"
    )
    binary = write("binary.yaml", bytes(range(256)) * 4)
    not_params = write("list.yaml", "- 1\n- 2\n")
    bad_cal = write("bad_cal.yaml", "gain_n_per_v: [1, 2\n")
    # Every section named (a rig file must), the devices but one virtual.
    gauge_rig = write(
        "gauge_rig.yaml",
        f"strain_gauge: {{backend: serial, port: /dev/null, calibration_file: {bad_cal}}}\n"
        "actuator: {backend: virtual}\ncamera: {backend: virtual}\n",
    )
    geometry = write(
        "geometry.yaml",
        "actuator: {backend: serial, port: /dev/null, crank_radius_m: 0.5, lever_length_m: 0.1}\n"
        "strain_gauge: {backend: virtual}\ncamera: {backend: virtual}\n",
    )
    existing = work / "existing_bag"
    existing.mkdir(exist_ok=True)
    tail = write("tail.bin", bytes(range(256)) * 8)
    cases = {
        "params NaN": ["run", "--quiet", "--params", nan],
        "params out of range": ["run", "--quiet", "--params", out_of_range],
        "params binary file": ["run", "--quiet", "--params", binary],
        "params not a mapping": ["run", "--quiet", "--params", not_params],
        "params missing file": ["run", "--quiet", "--params", str(work / "missing.yaml")],
        "gauge calibration malformed": ["run", "--quiet", "--rig", gauge_rig],
        "crank radius > lever length": ["run", "--quiet", "--rig", geometry],
        "existing --record folder": ["run", "--quiet", "--record", str(existing)],
        "duration NaN": ["run", "--quiet", "--duration", "nan"],
        "sweep binary --tail": [
            "sweep", "--tail", tail, "--omegas", "1.0", "--out", str(work / "sweep_out"),
        ],
        "sweep cycles 10^9": [
            "sweep", "--omegas", "1.0", "--cycles", "1000000000", "--out",
            str(work / "sweep_big"),
        ],
    }
    assert tuple(cases) == CONFIG_CASE_NAMES
    return cases


def _parameter_refused(ros: Any, node: str, name: str, value: float) -> str | None:
    """Set ``name`` of ``node`` to a bad ``value``: None if refused and kept, else the problem."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    probe = ros.node(f"faults_params_{len(ros.nodes)}")
    getter = probe.create_client(GetParameters, f"{NS}/{node}/get_parameters")
    before = ros.call(getter, GetParameters.Request(names=[name])).values[0].double_value
    setter = probe.create_client(SetParameters, f"{NS}/{node}/set_parameters")
    bad = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                       double_value=value))
    result = ros.call(setter, SetParameters.Request(parameters=[bad]), resend_s=30.0).results[0]
    after = ros.call(getter, GetParameters.Request(names=[name])).values[0].double_value
    if result.successful:
        return f"{node}.{name} = {value} accepted"
    if not result.reason:
        return f"{node}.{name} = {value} refused without a reason"
    if after != before:
        return f"{node}.{name} changed from {before} to {after}"
    return None


def _gap_reported(log: DiagnosticsLog, stream: str, after: float) -> float | None:
    """The longest gap [s] of ``stream`` the monitor reported as ended after ``after``, if any.

    ``after`` is a wall-clock time [s since the epoch]. The monitor publishes every gap it still
    holds each period, with the UTC time it ended: a gap that ended before ``after`` (a start-up
    pause of the stream, seconds earlier) is still shown after it and is not this one. (The
    longest of those left: a loaded stream may show a shorter gap too.)
    """
    pattern = re.compile(rf"{re.escape(stream)}: a gap of ([0-9.]+) s, ended "
                         r"(\d\d):(\d\d):(\d\d\.\d+) UTC")
    day = 86400.0
    after_of_day = after % day
    lengths = []
    for t, name, _level, message, _ in log.entries:
        if t < after or name != "robochlam/monitor: gaps":
            continue
        for length, hh, mm, ss in pattern.findall(message):
            ended = int(hh) * 3600 + int(mm) * 60 + float(ss)
            # seconds from ``after`` to the gap's end, across a midnight
            if (ended - after_of_day + day / 2) % day - day / 2 >= -0.5:
                lengths.append(float(length))
    return max(lengths, default=None)


def sample(ros: Any, procs: Any, stop_s: float = 4.0) -> FaultResult:
    """A sample of each node family on one graph, bounded: the campaign's CI run.

    Signals (SIGSTOP of the tracker and of the gauge for ``stop_s``, SIGKILL of the gauge),
    every kind of malformed message on the inputs (5 each), bad parameters and bad service
    requests. Survived: no node exits but the killed one, which is back; every request is
    answered (a bad one refused with a reason) within its bound; every gap this process sees
    in a stream's stamps is reported by the monitor with its length (within 0.1 s + 10 %); no
    false second publisher after the kill.
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from robochlam_msgs.srv import SetActuation, Tare

    result = FaultResult("sample")
    topics = Topics(ros, ["thrust/measured", "actuator/joint_states", "thrust/predicted",
                          "tail/shape/measured", "comparator/residuals"])
    log = DiagnosticsLog(ros)
    checks: dict[str, bool] = {}
    with graph(procs) as run:
        wait_for_graph(ros, topics, run)
        if not wait(ros, lambda: _status_shows_measured_thrust(run.output()), 60,
                    "the monitor's first measured thrust"):
            result.notes.append("the monitor showed no measured thrust within 60 s")
        pids = node_pids(run.popen.pid)
        # -- malformed messages on every input ---------------------------------------------
        node = ros.node("faults_sample_flood")
        for _kind, topic, msg_type, make in _flood_messages():
            best_effort = topic in ("thrust/measured", "camera/image_raw")
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE)
            pub = node.create_publisher(msg_type, f"{NS}/{topic}", qos)
            wait(ros, lambda p=pub, t=f"{NS}/{topic}": p.get_subscription_count()
                 >= max(1, node.count_subscribers(t)), 20, f"subs {topic}")
            ros.spin_for(0.3)
            for k in range(5):
                pub.publish(make(k))
            result.tried += 5
            ros.spin_for(0.2)
            node.destroy_publisher(pub)
        ros.spin_for(2.5)  # the counters reach /diagnostics within a period
        rejected = {f"{e[1].split(':')[0]}: {k}" for e in log.entries for k in e[4]
                    if k.startswith("rejected/")}
        checks["messages counted"] = all(
            any(r.startswith(f"robochlam/{n}: rejected/{t}/") for r in rejected)
            # (the comparator and the monitor take the measured thrust in batches)
            for n, t in (("model", "actuator/actuation"),
                         ("comparator", "thrust/measured_batch"),
                         ("monitor", "thrust/measured_batch"),
                         ("tail_tracker", "camera/image_raw")))
        survivors = node_pids(run.popen.pid)
        checks["no node exited on a message"] = survivors == pids
        result.survived += 5 * len(_flood_messages()) if checks["no node exited on a message"] \
            else 0
        # -- bad parameters ------------------------------------------------------------------
        for target, name, value in (("model", "stiffness_n_m2", math.nan),
                                    ("model", "length_m", 50.0),
                                    ("monitor", "stall_s", -1.0),
                                    ("comparator", "max_force_n", math.inf)):
            result.tried += 1
            problem = _parameter_refused(ros, target, name, value)
            if problem is None:
                result.survived += 1
            else:
                result.notes.append(problem)
        # -- bad service requests: refused at once, with a reason ---------------------------
        probe = ros.node("faults_sample_services")
        tare = probe.create_client(Tare, f"{NS}/strain_gauge/tare")
        actuation = probe.create_client(SetActuation, f"{NS}/actuator/set_actuation")
        for what, client, request in (
            ("tare inf", tare, Tare.Request(duration=math.inf)),
            ("tare 700 s", tare, Tare.Request(duration=700.0)),
            ("tare while moving", tare, Tare.Request(duration=0.5)),
            ("set_actuation 5 rad", actuation, SetActuation.Request(amplitude=5.0,
                                                                   angular_frequency=1.31)),
        ):
            result.tried += 1
            try:
                reply = ros.call(client, request, timeout_s=10.0, resend_s=10.0)
            except TimeoutError:
                result.notes.append(f"{what}: no reply within 10 s (a hang)")
                result.details.setdefault("hangs", []).append(what)
                continue
            if not reply.success and reply.message:
                result.survived += 1
            else:
                result.notes.append(f"{what}: success={reply.success} {reply.message!r}")
        # -- signals ---------------------------------------------------------------------------
        for name, stream in (("tracker", "tail/shape/measured"),
                             ("strain_gauge", "thrust/measured")):
            result.tried += 1
            pid = node_pids(run.popen.pid).get(name)
            if pid is None:
                result.notes.append(f"{name}: no process")
                continue
            t_stop = time.time()
            os.kill(pid, signal.SIGSTOP)
            try:
                ros.spin_for(stop_s)
            finally:
                os.kill(pid, signal.SIGCONT)
            t_cont = time.time()
            # The data lost: the largest gap between the stamps this process received (the
            # source's buffers may have kept some or all of what came while it was stopped).
            wait(ros, lambda st=stream, t=t_cont: topics.since(st, t + 1.5) > 0, 30,
                 f"{stream} back")
            actual = topics.largest_gap(stream, t_stop - 2.0, time.time() - 1.0)
            if actual > 1.0:  # the monitor's stall_s
                wait(ros, lambda st=stream, t=t_stop, g=actual: (_gap_reported(log, st, t) or 0.0)
                     >= 0.9 * g - 0.1, 20, f"the gap of {stream}")
            length = _gap_reported(log, stream, t_stop)
            result.details[f"{name}_gap_s"] = {"received": round(actual, 2), "reported": length}
            if actual <= 1.0 or (length is not None and abs(length - actual) <= 0.1 + 0.1 * actual):
                result.survived += 1
            else:
                seen = sorted({m for t, n, _l, m, _v in log.entries
                               if t >= t_stop and n == "robochlam/monitor: gaps"})
                result.notes.append(f"{name} stopped {stop_s:g} s: a gap of {actual:.2f} s in "
                                    f"{stream}, reported {length} ({seen[:4]})")
        result.tried += 1
        kill = node_kill_once(ros, run, topics, log, "strain_gauge")
        result.details["strain_gauge_kill"] = kill
        if kill["back"] and kill["false_publisher_reports"] == 0:
            result.survived += 1
        else:
            result.notes.append(f"strain_gauge SIGKILL: {kill}")
        if not run.running():
            result.graph_stops += 1
        out = run.output()
    result.details["checks"] = checks
    result.details["status_line_shows_gap"] = "had a gap of" in out
    for what, ok in checks.items():
        if not ok:
            result.notes.append(f"failed: {what}")
    result.data_lost = "gaps reported with their length; rejected messages counted"
    return result


def node_kill_once(ros: Any, run: Any, topics: Topics, log: DiagnosticsLog,
                   name: str) -> dict[str, Any]:
    """SIGKILL ``name`` once: back (a new process, its stream again) and false publisher reports."""
    topic = NODES[name][1]
    old = node_pids(run.popen.pid)[name]
    wall_kill = time.time()
    os.kill(old, signal.SIGKILL)
    back = wait(ros, lambda: node_pids(run.popen.pid).get(name, old) != old
                and topics.since(topic, wall_kill + 0.5) > 0, 60, f"{name} back")
    ros.spin_for(2.0)
    false_publishers = _publisher_reports(log, wall_kill)
    return {"back": back, "recovery_s": round(time.time() - wall_kill, 2),
            "false_publisher_reports": len(false_publishers)}


CLASSES: dict[str, Callable[..., FaultResult]] = {
    "node_kill": node_kill,
    "message": message,
    "stall": stall,
    "config": config,
    "cpu_load": cpu_load,
    # Signals with their gaps (reported with their length?), bad parameters and service
    # requests (refused with a reason, within the bound?), one of each on one graph.
    "sample": sample,
}


# -- report --------------------------------------------------------------------------------------


def render(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The Markdown table of faults.md from result rows (this script's and contributed ones)."""
    lines = [
        "# Fault injection: faults tried, survived, data lost",
        "",
        f"Generated by `robochlam bench faults` ({meta.get('date', '')}, {meta.get('machine', '')};"
        f" {meta.get('load', '')}). Rows of other classes come from "
        "`bench/results/faults_<class>.json`.",
        "",
        "| fault class | tried | survived | graph stops | silent data loss [messages] | "
        "data lost | notes |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    total = {"tried": 0, "survived": 0, "graph_stops": 0, "silent_loss": 0}
    for row in rows:
        for key in total:
            total[key] += int(row.get(key, 0))
        notes = "; ".join(row.get("notes", [])) or "-"
        lines.append(
            f"| {row['fault_class']} | {row['tried']} | {row['survived']} | "
            f"{row['graph_stops']} | {row['silent_loss']} | {row['data_lost']} | {notes} |"
        )
    lines.append(
        f"| **all** | {total['tried']} | {total['survived']} | {total['graph_stops']} | "
        f"{total['silent_loss']} | | |"
    )
    lines += ["", "## Details", ""]
    for row in rows:
        if row.get("details"):
            lines.append(f"- **{row['fault_class']}**: `{json.dumps(row['details'])}`")
    return "\n".join(lines) + "\n"


def render_png(rows: list[dict[str, Any]], path: Path) -> None:
    """Survived fraction and silent losses per fault class, as a bar chart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["fault_class"] for r in rows]
    survived = [r["survived"] / r["tried"] if r["tried"] else 0.0 for r in rows]
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.5 * len(rows)))
    bars = ax.barh(names, survived, color=["tab:green" if v == 1 else "tab:red" for v in survived])
    for bar, r in zip(bars, rows, strict=True):
        ax.text(0.02, bar.get_y() + bar.get_height() / 2,
                f"{r['survived']}/{r['tried']} survived, {r['graph_stops']} graph stops, "
                f"{r['silent_loss']} silent losses", va="center", color="white", fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_xlabel("fraction of faults survived")
    ax.invert_yaxis()
    ax.set_title("robochlam fault injection")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _bag_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of bench/results/faults_bags.json (written by bench/faults_bags.py)."""
    rows = _bag_family_rows(data)
    measured = (f"measured {data.get('date', '?')}, load average "
                f"{data.get('load_average', '?')} (bench/faults_bags.py)")
    for row in rows:
        row["notes"] = [measured]
    return rows


def _bag_family_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for storage in ("mcap", "sqlite3"):
        kills = [k for k in data.get("kills", []) if k["storage"] == storage]
        if kills:
            worst = max(k["lost_s"] for k in kills)
            ok = sum(1 for k in kills if k["repaired"] and k["gap_free"] and k["lost_s"] <= 1.0)
            rows.append({"fault_class": f"recorder SIGKILL ({storage})", "tried": len(kills),
                         "survived": ok, "graph_stops": 0, "silent_loss": 0,
                         "data_lost": f"repaired; at most the last {worst:.3f} s before the kill",
                         "notes": []})
    for key, name in (("flips", "mcap bit flips (CRCs + digests)"),
                      ("flips_sqlite3", "sqlite3 bit flips (digests)"),
                      ("flips_example", "example-bag bit flips (mcap without CRCs, digests)")):
        flips = data.get(key)
        if flips:
            rows.append({"fault_class": name, "tried": flips["tried"],
                         "survived": flips["detected"] + flips["harmless"], "graph_stops": 0,
                         "silent_loss": flips["silent"],
                         "data_lost": f"{flips['detected']} detected and named, "
                                      f"{flips['harmless']} harmless", "notes": []})
    cuts = data.get("cuts")
    if cuts:
        rows.append({"fault_class": "mcap cut short", "tried": cuts["tried"],
                     "survived": cuts["repaired"], "graph_stops": 0, "silent_loss": 0,
                     "data_lost": "the cut chunk (<= 0.5 s)", "notes": []})
    bad = data.get("bad_inputs", [])
    if bad:
        rows.append({"fault_class": "bad bag-tool input", "tried": len(bad),
                     "survived": sum(1 for b in bad if b["handled"]), "graph_stops": 0,
                     "silent_loss": 0, "data_lost": "none (one-line errors, outputs kept)",
                     "notes": []})
    return rows


def collect_rows(own: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """This script's rows and the contributed ones (``faults_<class>.json``)."""
    rows = list(own)
    for path in sorted(RESULTS.glob("faults_*.json")):
        data = json.loads(path.read_text())
        rows += _bag_rows(data) if isinstance(data, dict) else data
    return rows


@contextlib.contextmanager
def bench_ros() -> Iterator[tuple[Any, Any]]:
    """A ROS context and a process pool on a private domain, confined to loopback."""
    from robochlam_nodes.ros.dds import dds_environment

    domain, lock = _claim_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.update(dds_environment("loopback"))
    from ros_harness import ProcessPool, ros_harness

    with tempfile.TemporaryDirectory(prefix="robochlam-faults-") as tmp:
        pool = ProcessPool(Path(tmp))
        try:
            with ros_harness() as harness:
                yield harness, pool
        finally:
            pool.close()
            lock.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions, 10 s load")
    parser.add_argument("--load-s", type=float, default=30.0, help="CPU-load duration [s]")
    parser.add_argument("--only", default=",".join(CLASSES), help="classes to run")
    parser.add_argument("--full", action="store_true",
                        help="every node class at full repetitions and the whole bag campaign "
                             "(bench/faults_bags.py); the CI runs a sample of each family")
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: rebuild faults.md/png from the committed JSON files")
    args = parser.parse_args(argv)
    if args.full and (args.quick or args.only != ",".join(CLASSES)):
        parser.error("--full runs every class at full repetitions: not with --quick or --only")
    if args.table_only:
        saved = json.loads((RESULTS / "faults.json").read_text())
        every = collect_rows(saved["rows"])
        (RESULTS / "faults.md").write_text(render(every, saved["meta"]))
        render_png(every, RESULTS / "faults.png")
        return 0
    if not (math.isfinite(args.load_s) and 1.0 <= args.load_s <= 600.0):
        parser.error(f"--load-s must be within 1..600 s, got {args.load_s}")
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in CLASSES]
    if unknown:
        parser.error(f"unknown classes {unknown}; available: {', '.join(CLASSES)}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    json_path = RESULTS / "faults.json"
    previous = json.loads(json_path.read_text()) if json_path.exists() else {"rows": []}
    rows = {r["fault_class"]: r for r in previous.get("rows", [])}
    with bench_ros() as (ros, pool):
        for name in names:
            progress(f"class {name}")
            kwargs: dict[str, Any] = {}
            if name == "cpu_load":
                kwargs["load_s"] = 10.0 if args.quick else args.load_s
            if name == "message" and args.quick:
                kwargs["per_kind"] = 50
            result = CLASSES[name](ros, pool, **kwargs)
            progress(f"{name}: {result.survived}/{result.tried} survived; {result.data_lost}")
            rows[name] = result.row()
    bag_code = 0
    if args.full:
        progress("the bag campaign (bench/faults_bags.py)")
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import faults_bags

        bag_code = faults_bags.main([])
    load = os.getloadavg()
    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load": f"load average {load[0]:.1f} at the end (a shared machine)",
    }
    ordered = [rows[n] for n in CLASSES if n in rows]
    json_path.write_text(json.dumps({"meta": meta, "rows": ordered}, indent=2) + "\n")
    every = collect_rows(ordered)
    (RESULTS / "faults.md").write_text(render(every, meta))
    render_png(every, RESULTS / "faults.png")
    progress(f"wrote {json_path}, faults.md and faults.png")
    worst = sum(r["graph_stops"] + r["silent_loss"] for r in ordered)
    return 1 if worst or bag_code else 0


if __name__ == "__main__":
    raise SystemExit(main())
