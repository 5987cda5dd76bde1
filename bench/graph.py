"""Graph benchmark: CPU, memory, message rates and latencies of a running `robochlam run`.

Runs the graph on the virtual rig with one process per node (``--process-per-node``, the
"multi-process" rows), then as ``robochlam run`` starts it (``--compose-analysis``: the analysis
nodes in one process) and ``--single-process``,
each at the default rates (1 kHz gauge, 30 fps camera) and at 2 kHz gauge / 60 fps camera
(a ``--params`` file for the virtual rig: ``gauge_sample_rate_hz``, ``frame_rate_hz``). Each run
waits for steady state (the actuation RUNNING and every output flowing, then ``--settle``
seconds), then measures over ``--window`` seconds:

* per node process: CPU (utime + stime from /proc/<pid>/stat, in % of one core), RSS (VmRSS)
  and PSS (smaps_rollup, which shares the libraries fairly between processes);
* the rates of the main topics, received by a measuring node in this process (best-effort
  subscriptions, raw bytes: only the header stamps are decoded);
* latencies [ms] from a message's header stamp to its reception (the DDS reception time from
  the message info): gauge sample -> thrust/measured, frame -> tail/shape/measured,
  actuation -> thrust/predicted, sample -> comparator/residuals (median, p99, max), and, where
  the input message carries the same stamp, from the input's reception to the output's ("in
  node": the node's own delay, without what happened upstream);
* the machine's load: 1-minute load average before and after, the busy share of all CPUs over
  the window (/proc/stat), and the CPU this measuring process used.

Results go to bench/results/graph.{json,md,png}; a run replaces the rows of its ``--label``
and keeps the others, so a "before" and an "after" table live side by side.

    python bench/graph.py [--label before|after] [--quick] [--window 30] [--settle 3]
                          [--repo PATH] [--roles rig [--core N]]

``--roles rig`` measures the rig side alone (``robochlam run --roles rig``), as is and with its
processes pinned to one core (``--core``) at 50 %, 25 % and 15 % of it (``Throttle``: a cgroup CPU
quota, root only), the simulation and this measuring process outside the throttled set; results
go to bench/results/graph_rig_role.{json,md,png}.

``--repo PATH`` runs the graph from another checkout of robochlam (its ``robochlam_nodes``
first on PYTHONPATH; the messages of this environment), e.g. a "before" row of an older commit
measured in the same session as the "after" row of this one::

    git worktree add /tmp/robochlam-before <commit>
    python bench/graph.py --label before --repo /tmp/robochlam-before
    python bench/graph.py --label after
"""

import argparse
import json
import os
import platform
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# No ``from __future__ import annotations``: `robochlam bench` loads this file as a module that
# is not in sys.modules, where dataclasses cannot resolve string annotations.

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

RESULTS = ROOT / "bench" / "results"
NS = "/robochlam"
CLK_TCK = os.sysconf("SC_CLK_TCK")
NODE_PROCESS = "robochlam_nodes.ros.node_process"
STATE_RUNNING = 2
SIMULATION = "virtual_rig"

#: Subscribed topics: short name -> (topic, message module, type).
TOPICS = {
    "joint_states": ("actuator/joint_states", "sensor_msgs.msg", "JointState"),
    "actuation": ("actuator/actuation", "robochlam_msgs.msg", "Actuation"),
    "thrust_measured": ("thrust/measured", "geometry_msgs.msg", "WrenchStamped"),
    "image": ("camera/image_raw", "sensor_msgs.msg", "Image"),
    "shape_measured": ("tail/shape/measured", "robochlam_msgs.msg", "TailShape"),
    "thrust_predicted": ("thrust/predicted", "geometry_msgs.msg", "WrenchStamped"),
    "residuals": ("comparator/residuals", "robochlam_msgs.msg", "Residuals"),
}
#: Latency paths: label -> (output topic, input topic carrying the same stamp or None).
PATHS = {
    "gauge sample -> thrust/measured": ("thrust_measured", None),
    "frame -> tail/shape/measured": ("shape_measured", "image"),
    "actuation -> thrust/predicted": ("thrust_predicted", "actuation"),
    "sample -> comparator/residuals": ("residuals", "thrust_measured"),
}
NODE_ORDER = ("actuator", "virtual_rig", "strain_gauge", "tracker", "model", "comparator",
              "estimator", "monitor", "model+comparator+estimator+monitor", "launcher",
              "all nodes")


@dataclass(frozen=True)
class GraphCase:
    """One graph configuration to measure."""

    #: "multi-process" (one process per node), "compose-analysis" (the default) or
    #: "single-process"
    graph: str
    gauge_hz: float
    camera_fps: float
    #: ``robochlam run --roles`` (None: the whole graph)
    roles: str | None = None
    #: CPU of the throttled set in fractions of one core, pinned to one core (None: as is)
    quota: float | None = None

    @property
    def name(self) -> str:
        name = f"{self.graph}, {self.gauge_hz / 1000:g} kHz / {self.camera_fps:g} fps"
        if self.roles:
            name = f"--roles {self.roles}, {name}"
        if self.quota is not None:
            name += f", one core at {100 * self.quota:g} %"
        return name

    @property
    def default_rates(self) -> bool:
        return self.gauge_hz == 1000.0 and self.camera_fps == 30.0


CASES = (
    GraphCase("multi-process", 1000.0, 30.0),
    GraphCase("multi-process", 2000.0, 60.0),
    GraphCase("compose-analysis", 1000.0, 30.0),
    GraphCase("compose-analysis", 2000.0, 60.0),
    GraphCase("single-process", 1000.0, 30.0),
    GraphCase("single-process", 2000.0, 60.0),
)
#: ``--roles rig`` (bench/results/graph_rig_role.md): as is, then on one core at a CPU quota
#: standing in for a single-board computer.
RIG_CASES = (
    GraphCase("compose-analysis", 1000.0, 30.0, "rig"),
    GraphCase("compose-analysis", 1000.0, 30.0, "rig", 0.5),
    GraphCase("compose-analysis", 1000.0, 30.0, "rig", 0.25),
    GraphCase("compose-analysis", 1000.0, 30.0, "rig", 0.15),
)
#: What the rig role publishes (its steady state, and its latency paths).
RIG_OUTPUTS = ("thrust_measured", "image", "shape_measured")
RIG_PATHS = ("gauge sample -> thrust/measured", "frame -> tail/shape/measured")


def progress(msg: str) -> None:
    print(f"[bench graph {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# -- /proc readers ---------------------------------------------------------------------------
def parse_stat_cpu_ticks(text: str) -> int:
    """utime + stime [clock ticks] from the text of /proc/<pid>/stat (the name may hold ')')."""
    fields = text.rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def parse_status_kb(text: str, key: str = "VmRSS") -> int:
    """A ``key:  N kB`` line of /proc/<pid>/status [kB]; 0 when absent (a zombie)."""
    for line in text.splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def parse_smaps_rollup_pss_kb(text: str) -> int:
    """The ``Pss:`` total of /proc/<pid>/smaps_rollup [kB]; 0 when absent."""
    return parse_status_kb(text, "Pss")


def parse_proc_stat_cpu(text: str) -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs from the first line of /proc/stat."""
    values = [int(v) for v in text.splitlines()[0].split()[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)  # idle + iowait
    total = sum(values[:8])  # guest time is already counted in user
    return total - idle, total


def node_of_cmdline(argv: Sequence[str]) -> str | None:
    """The node name of a ``python -m robochlam_nodes.ros.node_process <module>...`` command
    (the names joined by '+' for several modules composed in the process)."""
    for i, arg in enumerate(argv[:-1]):
        if arg == NODE_PROCESS:
            names = []
            for module in argv[i + 1:]:
                if not module or module.startswith("-"):
                    break
                names.append(module.rsplit(".", 1)[-1].removesuffix("_node"))
            return "+".join(names) or None
    return None


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return ""


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of ``pid``; 0 once it is gone."""
    text = _read(f"/proc/{pid}/stat")
    return parse_stat_cpu_ticks(text) / CLK_TCK if text else 0.0


def children(pid: int) -> list[int]:
    """Direct children of ``pid`` (every thread's list)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        out += [int(c) for c in _read(f"{task}/children").split()]
    return out


def tree(pid: int) -> list[int]:
    """``pid`` and all its descendants."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children(p)
    return out


def memory_kb(pid: int) -> tuple[int, int]:
    """(RSS, PSS) of ``pid`` [kB]."""
    return (parse_status_kb(_read(f"/proc/{pid}/status")),
            parse_smaps_rollup_pss_kb(_read(f"/proc/{pid}/smaps_rollup")))


def graph_processes(run_pid: int) -> dict[str, list[int]]:
    """Node name -> pids for a `robochlam run` process tree ('launcher': the run process).

    With ``--single-process`` every node lives in the launcher: it is named 'all nodes'.
    """
    out: dict[str, list[int]] = {}
    kids = children(run_pid)
    for kid in kids:
        argv = _read(f"/proc/{kid}/cmdline").split("\0")
        name = node_of_cmdline(argv)
        if name is not None:
            out[name] = tree(kid)
    out["launcher" if out else "all nodes"] = [run_pid]
    return out


# -- message statistics -------------------------------------------------------------------------
def stamp_ns(data: bytes) -> int:
    """``header.stamp`` [ns] of a CDR-serialized message whose first field is a std_msgs/Header."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def latency_stats(values_ms: Iterable[float]) -> dict[str, float | int | None]:
    """Count, median, 99th percentile and maximum of latencies [ms] (None when empty)."""
    values = np.asarray(list(values_ms), dtype=float)
    if values.size == 0:
        return {"n": 0, "median": None, "p99": None, "max": None}
    return {"n": int(values.size), "median": float(np.median(values)),
            "p99": float(np.percentile(values, 99)), "max": float(values.max())}


def match_by_stamp(up_stamps_ns: np.ndarray, up_received_ns: np.ndarray,
                   stamps_ns: np.ndarray, tolerance_ns: int = 2000) -> np.ndarray:
    """Reception time of the input message with (nearly) each stamp; NaN where none matches.

    Stamps travel through float seconds in the nodes (about 0.24 us resolution at today's
    epoch), hence the tolerance.
    """
    out = np.full(len(stamps_ns), np.nan)
    if len(up_stamps_ns) == 0 or len(stamps_ns) == 0:
        return out
    order = np.argsort(up_stamps_ns)
    ups, upr = np.asarray(up_stamps_ns)[order], np.asarray(up_received_ns)[order]
    idx = np.clip(np.searchsorted(ups, stamps_ns), 1, len(ups) - 1) if len(ups) > 1 else (
        np.zeros(len(stamps_ns), dtype=int))
    best = idx.copy()
    if len(ups) > 1:
        left_closer = np.abs(ups[idx - 1] - stamps_ns) < np.abs(ups[idx] - stamps_ns)
        best = np.where(left_closer, idx - 1, idx)
    ok = np.abs(ups[best] - stamps_ns) <= tolerance_ns
    out[ok] = upr[best[ok]].astype(float)
    return out


@dataclass
class TopicLog:
    """What the measuring node received on one topic (header stamp, source and reception ns)."""

    stamp: list[int] = field(default_factory=list)
    source: list[int] = field(default_factory=list)
    received: list[int] = field(default_factory=list)

    def add(self, stamp: int, source: int, received: int) -> None:
        self.stamp.append(stamp)
        self.source.append(source)
        self.received.append(received)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(self.stamp, dtype=np.int64), np.asarray(self.source, dtype=np.int64),
                np.asarray(self.received, dtype=np.int64))


def path_latencies(logs: dict[str, TopicLog], window: tuple[int, int]) -> dict[str, dict]:
    """Stamp -> reception and input reception -> output reception statistics per path [ms]."""
    out = {}
    lo, hi = window
    for label, (topic, upstream) in PATHS.items():
        stamps, sources, received = logs[topic].arrays()
        keep = (received >= lo) & (received <= hi)
        stamps, sources, received = stamps[keep], sources[keep], received[keep]
        entry = {
            "end_to_end": latency_stats((received - stamps) / 1e6),
            "transport": latency_stats((received - sources) / 1e6),
        }
        if upstream is not None:
            up_stamps, _, up_received = logs[upstream].arrays()
            arrived = match_by_stamp(up_stamps, up_received, stamps)
            found = ~np.isnan(arrived)
            entry["in_node"] = latency_stats((received[found] - arrived[found]) / 1e6)
            entry["matched_fraction"] = float(found.mean()) if len(found) else None
        out[label] = entry
    return out


# -- one run ------------------------------------------------------------------------------------
def params_file(case: GraphCase, work: Path) -> Path | None:
    """The ``--params`` file that sets the case's gauge and camera rates (None: the defaults)."""
    if case.default_rates:
        return None
    path = work / "rates.yaml"
    path.write_text(
        f"{NS}/virtual_rig:\n"
        "  ros__parameters:\n"
        f"    gauge_sample_rate_hz: {case.gauge_hz:.1f}\n"
        f"    frame_rate_hz: {case.camera_fps:.1f}\n"
    )
    return path


class Meter:
    """The measuring node: raw best-effort subscriptions, reception times from the message info.

    No executor spins the node: ``spin_for`` takes what the subscriptions queued every few
    milliseconds (``take_message`` returns the bytes and the message info, with the DDS
    reception time), so the meter costs a few microseconds per message instead of an executor
    wake per message: on a 2-core machine the meter shares the CPUs with the graph it measures.
    """

    #: Time between two takes [s]: well within a queue of 1000 at 2 kHz.
    TAKE_PERIOD_S = 0.01

    def __init__(self, domain_id: int) -> None:
        import importlib

        import rclpy
        from rclpy.context import Context
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("bench_graph_meter", context=self.context)
        self.logs = {name: TopicLog() for name in TOPICS}
        self.counts = dict.fromkeys(TOPICS, 0)
        self.running = False
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        self._subscriptions = []
        #: /diagnostics as received (raw), for the simulation's lag behind real time
        self.diagnostics: list[tuple[int, bytes]] = []
        from diagnostic_msgs.msg import DiagnosticArray

        from robochlam_nodes.ros import topics

        self._diagnostics = self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS.name, _never, topics.DIAGNOSTICS.qos(), raw=True)
        for name, (topic, module, type_name) in TOPICS.items():
            msg_type = getattr(importlib.import_module(module), type_name)
            sub = self.node.create_subscription(msg_type, f"{NS}/{topic}", _never, qos, raw=True)
            self._subscriptions.append((name, sub))

    def take(self) -> None:
        """Take every queued message of every topic and log its stamps."""
        for name, sub in self._subscriptions:
            log = self.logs[name]
            taken = 0
            with sub.handle:
                while (item := sub.handle.take_message(sub.msg_type, True)) is not None:
                    data, info = item
                    log.add(stamp_ns(data), int(info["source_timestamp"]),
                            int(info["received_timestamp"]))
                    taken += 1
                    if name == "actuation" and not self.running:
                        self.running = _actuation_state(data) == STATE_RUNNING
            self.counts[name] += taken
        with self._diagnostics.handle:
            while (item := self._diagnostics.handle.take_message(
                    self._diagnostics.msg_type, True)) is not None:
                self.diagnostics.append((int(item[1]["received_timestamp"]), item[0]))

    def simulation_behind_s(self, window: tuple[int, int]) -> float | None:
        """The largest lag of the simulation behind real time [s] reported in ``window`` (its
        /diagnostics ``real_time`` status, ``behind_s``); None when it reported none."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        worst = None
        for received, data in self.diagnostics:
            if not window[0] <= received <= window[1]:
                continue
            for status in deserialize_message(data, DiagnosticArray).status:
                if status.name.endswith("real_time") and SIMULATION in status.name:
                    for kv in status.values:
                        if kv.key == "behind_s":
                            worst = max(float(kv.value), worst or 0.0)
        return worst

    def clear(self) -> None:
        self.diagnostics.clear()
        for log in self.logs.values():
            log.stamp.clear()
            log.source.clear()
            log.received.clear()
        for name in self.counts:
            self.counts[name] = 0

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            self.take()
            left = end - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(self.TAKE_PERIOD_S, left))

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _never(_data: bytes) -> None:
    """The callback of a subscription no executor spins (``Meter.take`` takes its messages)."""


def _actuation_state(data: bytes) -> int:
    from rclpy.serialization import deserialize_message

    from robochlam_msgs.msg import Actuation as ActuationMsg

    return int(deserialize_message(data, ActuationMsg).state)


def _sample_processes(procs: dict[str, list[int]]) -> dict[str, float]:
    return {name: sum(cpu_s(p) for p in pids) for name, pids in procs.items()}


def renice(pids: Iterable[int], niceness: int) -> None:
    """Set every thread of ``pids`` to ``niceness`` (negative values need root)."""
    for pid in pids:
        for task in Path(f"/proc/{pid}/task").glob("*"):
            try:
                os.setpriority(os.PRIO_PROCESS, int(task.name), niceness)
            except (ProcessLookupError, PermissionError):
                pass


#: In the ``--roles`` cases (root only, else left as is): the niceness of the run's session
#: (its autogroup, which the scheduler weighs against every other session's), of the
#: simulation (it stands in for devices, which do not wait for a CPU) and of the rig role's
#: processes (the rig computer is theirs: on a shared machine they take their CPU, up to the
#: quota, before other work; the throttled group gets ``Throttle.WEIGHT`` for the same reason).
SESSION_NICENESS = -10
SIMULATION_NICENESS = -10
RIG_NICENESS = -5


def renice_session(pid: int, niceness: int) -> None:
    """Set the niceness of ``pid``'s autogroup (its session), where the kernel has autogroups."""
    try:
        Path(f"/proc/{pid}/autogroup").write_text(f"{niceness}\n")
    except OSError:
        pass


class Throttle:
    """Processes pinned to one core at a CPU quota: a stand-in for a single-board computer.

    Every thread's affinity is set to ``core``, and the processes move into a cgroup of the CPU
    controller made for them beside this process's own (cgroup v2 ``cpu.max`` where the unified
    hierarchy has the controller, else v1 ``cpu.cfs_quota_us``; root only) with ``quota`` x
    the period. ``release`` moves them back and removes the group. A node the launcher (one of
    the throttled processes) restarts meanwhile forks inside the group and on the core, the
    simulation too; ``throttled_pids`` are the processes moved at the start.
    """

    PERIOD_US = 100_000
    #: CPU weight of the group against the other groups and sessions (10x the default)
    WEIGHT_V1, WEIGHT_V2 = 10240, 1000

    def __init__(self, pids: Sequence[int], quota: float, core: int) -> None:
        self.pids = list(pids)
        self.all_cpus = os.sched_getaffinity(0)
        self.group, self.home, self.v2 = self._make_group(quota)
        for pid in self.pids:
            for task in Path(f"/proc/{pid}/task").glob("*"):
                try:
                    os.sched_setaffinity(int(task.name), {core})
                except ProcessLookupError:
                    pass
            (self.group / "cgroup.procs").write_text(f"{pid}\n")
        self.throttled_pids = [p for p in self.pids
                               if str(p) in (self.group / "cgroup.procs").read_text().split()]
        self.description = (
            f"{len(self.throttled_pids)} processes pinned to CPU {core} at "
            f"{100 * quota:g} % of it (cgroup {'v2 cpu.max' if self.v2 else 'v1 cpu.cfs_quota_us'}"
            f" {int(quota * self.PERIOD_US)} / {self.PERIOD_US} us)")

    def _make_group(self, quota: float) -> tuple[Path, Path, bool]:
        own = {parts[1]: parts[2] for parts in
               (line.split(":", 2) for line in _read("/proc/self/cgroup").splitlines())}
        name = f"robochlam-bench-graph-{os.getpid()}"
        quota_us = max(1000, int(quota * self.PERIOD_US))
        for root in (Path("/sys/fs/cgroup"), Path("/sys/fs/cgroup/unified")):
            if "cpu" in _read(str(root / "cgroup.controllers")).split() and "" in own:
                home = root / own[""].lstrip("/")
                if "cpu" not in _read(str(home / "cgroup.subtree_control")).split():
                    (home / "cgroup.subtree_control").write_text("+cpu\n")
                group = home / name
                group.mkdir()
                (group / "cpu.max").write_text(f"{quota_us} {self.PERIOD_US}\n")
                (group / "cpu.weight").write_text(f"{self.WEIGHT_V2}\n")
                return group, home, True
        v1 = next((k for k in own if "cpu" in k.split(",")), None)
        root_v1 = Path("/sys/fs/cgroup") / (v1 or "cpu")
        if v1 is not None and (root_v1 / "cpu.cfs_quota_us").exists():
            home = root_v1 / own[v1].lstrip("/")
            group = home / name
            group.mkdir()
            (group / "cpu.cfs_period_us").write_text(f"{self.PERIOD_US}\n")
            (group / "cpu.cfs_quota_us").write_text(f"{quota_us}\n")
            (group / "cpu.shares").write_text(f"{self.WEIGHT_V1}\n")
            return group, home, False
        raise RuntimeError("no writable cgroup CPU controller (cgroup v2 cpu.max or v1 "
                           "cpu.cfs_quota_us; run as root) for a throttled case")

    def stats(self) -> dict[str, int]:
        """The group's cpu.stat counters (periods, throttled periods, throttled time)."""
        out = {}
        for line in _read(str(self.group / "cpu.stat")).splitlines():
            key, _, value = line.partition(" ")
            out[key] = int(value)
        return out

    def release(self) -> None:
        for pid in self.pids:
            try:
                (self.home / "cgroup.procs").write_text(f"{pid}\n")
                for task in Path(f"/proc/{pid}/task").glob("*"):
                    os.sched_setaffinity(int(task.name), self.all_cpus)
            except (ProcessLookupError, OSError):
                pass
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                self.group.rmdir()
                return
            except OSError:  # a process still leaving the group
                time.sleep(0.1)
        progress(f"could not remove {self.group}")


def run_case(case: GraphCase, args: argparse.Namespace, work: Path, env: dict[str, str],
             meter: Meter, repo: Path = ROOT) -> dict:
    """Start the graph, wait for steady state, measure over the window, stop it."""
    cmd = [sys.executable, "-m", "robochlam_nodes.cli.main", "run"]
    if case.graph in ("single-process", "compose-analysis"):
        cmd.append(f"--{case.graph}")
    else:
        cmd.append("--process-per-node")
    if case.roles:
        cmd += ["--roles", case.roles]
    extra = params_file(case, work)
    if extra is not None:
        cmd += ["--params", str(extra)]
    throttle: Throttle | None = None
    log_path = work / "run.log"
    load_before = os.getloadavg()
    meter.spin_for(1.0)  # take what the previous case's graph left queued, then forget it
    meter.clear()
    meter.running = False
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, cwd=repo)
    try:
        outputs = list(RIG_OUTPUTS) if case.roles else [topic for topic, _ in PATHS.values()]
        deadline = time.monotonic() + args.startup_timeout
        while not (meter.running and all(meter.counts[t] for t in outputs)):
            if proc.poll() is not None or time.monotonic() > deadline:
                missing = [t for t in outputs if not meter.counts[t]]
                raise RuntimeError(
                    f"{case.name}: no steady state (running={meter.running}, nothing on "
                    f"{missing}); log:\n{log_path.read_text()[-3000:]}")
            meter.spin_for(0.2)
        procs = graph_processes(proc.pid)
        if case.roles:
            renice_session(proc.pid, SESSION_NICENESS)
            for name, pids in procs.items():
                renice(pids, SIMULATION_NICENESS if name == SIMULATION else RIG_NICENESS)
        if case.quota is not None:  # the simulation stands in for the devices: not throttled
            throttle = Throttle([p for name, pids in procs.items() if name != SIMULATION
                                 for p in pids], case.quota, args.core)
            progress(f"{case.name}: {throttle.description}")
        progress(f"{case.name}: running; settling {args.settle:g} s")
        meter.spin_for(args.settle)
        meter.clear()
        throttled0 = throttle.stats() if throttle else {}
        stat0 = parse_proc_stat_cpu(_read("/proc/stat"))
        cpu0 = _sample_processes(procs)
        own0 = cpu_s(os.getpid())
        t0_ns, t0 = time.time_ns(), time.monotonic()
        memory: dict[str, tuple[int, int]] = {}
        for half in (0, 1):
            meter.spin_for(args.window / 2)
            for name, pids in procs.items():  # the larger of two samples
                rss, pss = (sum(v) for v in zip(*(memory_kb(p) for p in pids), strict=True))
                old = memory.get(name, (0, 0))
                memory[name] = (max(old[0], rss), max(old[1], pss))
            if half == 0:
                progress(f"{case.name}: half of the {args.window:g} s window done")
        elapsed = time.monotonic() - t0
        t1_ns = time.time_ns()
        cpu1 = _sample_processes(procs)
        own1 = cpu_s(os.getpid())
        stat1 = parse_proc_stat_cpu(_read("/proc/stat"))
        throttled1 = throttle.stats() if throttle else {}
    finally:
        if throttle is not None:
            throttle.release()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait(timeout=10)
    if code != 0:  # the reason, from the run's own output (its ERROR lines)
        errors = [line for line in log_path.read_text().splitlines() if "ERROR" in line]
        progress(f"{case.name}: the run exited {code}: {' | '.join(errors[-3:]) or 'no ERROR'}")
    busy = (stat1[0] - stat0[0]) / max(1, stat1[1] - stat0[1])
    cpu = {name: 100.0 * (cpu1[name] - cpu0[name]) / elapsed for name in procs}
    counts = {name: sum(1 for r in meter.logs[name].received if t0_ns <= r <= t1_ns)
              for name in TOPICS}
    nodes_total = sum(cpu.values())
    return {
        "case": case.name,
        "graph": case.graph,
        "gauge_hz_requested": case.gauge_hz,
        "camera_fps_requested": case.camera_fps,
        "window_s": elapsed,
        "cpu_percent": cpu,
        "cpu_total_percent": nodes_total,
        "cpu_without_simulation_percent": (
            nodes_total - cpu[SIMULATION] if SIMULATION in cpu else None),
        "rss_mb": {name: m[0] / 1024 for name, m in memory.items()},
        "pss_mb": {name: m[1] / 1024 for name, m in memory.items()},
        "rss_total_mb": sum(m[0] for m in memory.values()) / 1024,
        "pss_total_mb": sum(m[1] for m in memory.values()) / 1024,
        "rates_hz": {name: n / elapsed for name, n in counts.items()},
        "latency_ms": path_latencies(meter.logs, (t0_ns, t1_ns)),
        "load_before": load_before[0],
        "load_after": os.getloadavg()[0],
        "machine_busy_percent": 100.0 * busy,
        "meter_cpu_percent": 100.0 * (own1 - own0) / elapsed,
        "exit_code": code,
        "simulation_behind_s": meter.simulation_behind_s((t0_ns, t1_ns)),
        "roles": case.roles,
        "quota": case.quota,
        "throttle": None if throttle is None else {
            "description": throttle.description,
            "periods": throttled1.get("nr_periods", 0) - throttled0.get("nr_periods", 0),
            "throttled_periods": (throttled1.get("nr_throttled", 0)
                                  - throttled0.get("nr_throttled", 0)),
        },
    }


# -- results ------------------------------------------------------------------------------------
def merge_rows(previous: list[dict], new: list[dict], label: str) -> list[dict]:
    """The rows of other labels, then the new ones (a label's rows are replaced as a whole)."""
    return [r for r in previous if r.get("label") != label] + new


def _f(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _lat(stats: dict | None) -> str:
    if not stats or not stats.get("n"):
        return "-"
    return f"{_f(stats['median'], 2)} / {_f(stats['p99'], 1)} / {_f(stats['max'], 0)}"


def _rate_note(row: dict) -> str:
    gauge = row["rates_hz"]["thrust_measured"]
    camera = row["rates_hz"]["image"]
    notes = []
    if gauge < 0.9 * row["gauge_hz_requested"]:
        notes.append(f"gauge {gauge:.0f} of {row['gauge_hz_requested']:.0f} Hz")
    if camera < 0.9 * row["camera_fps_requested"]:
        notes.append(f"camera {camera:.1f} of {row['camera_fps_requested']:.0f} fps")
    return "; ".join(notes) or "as requested"


def _per_sample_us(row: dict, cpu_percent: float | None) -> float | None:
    """CPU [us] per received gauge sample of a CPU share [% of one core]."""
    rate = row["rates_hz"].get("thrust_measured") or 0.0
    if cpu_percent is None or rate <= 0:
        return None
    return 1e4 * cpu_percent / rate


def _samples_lost(row: dict) -> float:
    """The gauge samples not received [% of the requested rate]."""
    return max(0.0, 100.0 * (1.0 - row["rates_hz"]["thrust_measured"] / row["gauge_hz_requested"]))


def _frames_lost(row: dict) -> float:
    """The camera frames not rendered or not tracked [% of the requested rate]."""
    received = min(row["rates_hz"]["image"], row["rates_hz"]["shape_measured"])
    return max(0.0, 100.0 * (1.0 - received / row["camera_fps_requested"]))


#: The graph's goals: label -> (graph and rates of the row it is read from, the row's value or
#: None, the bound, unit). Memory is PSS: the libraries the processes share counted once.
GOALS: dict[str, tuple[str, Callable[[dict], float | None], float, str]] = {
    "CPU of all nodes but the simulation (the default graph)": (
        "compose-analysis, 1 kHz / 30 fps", lambda r: r["cpu_without_simulation_percent"], 35.0,
        "% core"),
    "CPU of the monitor (in a process of its own)": (
        "multi-process, 1 kHz / 30 fps", lambda r: r["cpu_percent"].get("monitor"), 3.0,
        "% core"),
    "CPU of the virtual rig (the simulation)": (
        "compose-analysis, 1 kHz / 30 fps", lambda r: r["cpu_percent"].get(SIMULATION), 15.0,
        "% core"),
    "memory of the whole graph (PSS)": (
        "compose-analysis, 1 kHz / 30 fps", lambda r: r["pss_total_mb"], 400.0, "MB"),
    "gauge samples lost at 1 kHz (a starved graph)": (
        "compose-analysis, 1 kHz / 30 fps",
        _samples_lost, 1.0, "%"),
    "camera frames lost at 30 fps (a starved graph)": (
        "compose-analysis, 1 kHz / 30 fps",
        _frames_lost, 1.0, "%"),
    "gauge sample -> thrust/measured, median": (
        "compose-analysis, 1 kHz / 30 fps",
        lambda r: r["latency_ms"]["gauge sample -> thrust/measured"]["end_to_end"]["median"],
        2.0, "ms"),
    "gauge sample -> thrust/measured, p99": (
        "compose-analysis, 1 kHz / 30 fps",
        lambda r: r["latency_ms"]["gauge sample -> thrust/measured"]["end_to_end"]["p99"],
        10.0, "ms"),
    "frame -> tail/shape/measured in node, median": (
        "multi-process, 1 kHz / 30 fps",
        lambda r: (r["latency_ms"]["frame -> tail/shape/measured"].get("in_node") or {}).get(
            "median"), 5.0, "ms"),
    "gauge samples lost at 2 kHz": (
        "multi-process, 2 kHz / 60 fps",
        _samples_lost, 1.0, "%"),
    "camera frames lost at 60 fps (not rendered, or not tracked)": (
        "multi-process, 2 kHz / 60 fps",
        _frames_lost, 1.0, "%"),
}


def goal_lines(rows: list[dict]) -> list[str]:
    """The goals table: each label's value of each goal, and whether it is met."""
    labels = list(dict.fromkeys(r["label"] for r in rows))
    lines = ["## Goals", "",
             "Each goal read from one row per label (its graph and rates); a bound is met when "
             "the value is at or below it. Lost samples and frames: the shortfall of the "
             "received rate from the requested one over the window.", "",
             "| goal | row | bound | " + " | ".join(labels) + " |",
             "|---|---|---:|" + "---:|" * len(labels)]
    for goal, (case, value, bound, unit) in GOALS.items():
        cells = []
        for label in labels:
            # The first of the cases (separated by '|') whose row has the value.
            values = (value(r) for c in case.split("|") for r in rows
                      if r["label"] == label and r["case"] == c)
            v = next((x for x in values if x is not None), None)
            cells.append("-" if v is None else
                         f"{v:.3g} {'met' if v <= bound else '**not met**'}")
        shown = case.split("|")[0]
        lines.append(f"| {goal} | {shown} | {bound:g} {unit} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def markdown(rows: list[dict], meta: dict) -> str:
    """bench/results/graph.md from every stored row."""
    lines = [
        "# The running graph: CPU, memory, rates and latency",
        "",
        "`robochlam run` on the virtual rig (`python bench/graph.py`), each graph measured in "
        "steady state (actuation RUNNING and every output flowing, then a settling time) over "
        "a window; CPU in % of one core from /proc/<pid>/stat, memory from /proc/<pid>/status "
        "(RSS) and smaps_rollup (PSS), rates and latencies from a measuring node in the "
        "benchmark's own process (best-effort subscriptions; latencies from header stamp, or "
        "from the input message's reception, to the DDS reception time).",
        "",
        f"Machine: {meta['cpus']} CPUs, Python {meta['python']}. The load average and the busy "
        "share of all CPUs during each window are in the first table (the graph's own load, "
        "and any other work on the machine); read every figure against them. Runs of the same "
        "code minutes apart can differ by a quarter in CPU on this virtual machine, every "
        "process alike (the host's load does not show as steal time): compare rows of one "
        "session.",
        "",
        "## Summary and load",
        "",
        "| label | date, commit | graph | gauge / camera (measured) | CPU all nodes [% core] | "
        "without the simulation | without the simulation, per gauge sample [us] | "
        "RSS total [MB] | PSS total [MB] | load avg before -> after | "
        "all CPUs busy [%] | measuring process CPU [% core] | window [s] |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['date']}, {r.get('commit', '?')} | {r['case']} | "
            f"{_rate_note(r)} | "
            f"{r['cpu_total_percent']:.0f} | {_f(r['cpu_without_simulation_percent'], 0)} | "
            f"{_f(_per_sample_us(r, r['cpu_without_simulation_percent']), 0)} | "
            f"{r['rss_total_mb']:.0f} | {r['pss_total_mb']:.0f} | "
            f"{r['load_before']:.2f} -> {r['load_after']:.2f} | {r['machine_busy_percent']:.0f} | "
            f"{r['meter_cpu_percent']:.0f} | {r['window_s']:.1f} |")
    lines += ["", "On a loaded machine the graph gets less CPU than it asks for and the gauge rate "
              "falls short; *per gauge sample* divides each CPU figure by the rate of "
              "thrust/measured received (CPU seconds per sample: the cost that scales with the "
              "stream, less sensitive to the load than % of a core). At 1 kHz, 10 us per "
              "sample is 1 % of a core.", "", *goal_lines(rows)]
    names = [n for n in NODE_ORDER if any(n in r["cpu_percent"] for r in rows)]
    lines += ["## CPU per gauge sample [us] per process", "",
              "| label | graph | " + " | ".join(names) + " |",
              "|---|---|" + "---:|" * len(names)]
    for r in rows:
        cells = [_f(_per_sample_us(r, r["cpu_percent"][n]), 0) if n in r["cpu_percent"]
                 else "-" for n in names]
        lines.append(f"| {r['label']} | {r['case']} | " + " | ".join(cells) + " |")
    lines += ["", "## CPU [% of one core] and RSS [MB] per process", "",
              "| label | graph | " + " | ".join(names) + " |",
              "|---|---|" + "---:|" * len(names)]
    for r in rows:
        cells = [f"{r['cpu_percent'][n]:.0f} % / {r['rss_mb'][n]:.0f}" if n in r["cpu_percent"]
                 else "-" for n in names]
        lines.append(f"| {r['label']} | {r['case']} | " + " | ".join(cells) + " |")
    lines += ["", "## Received rates [Hz]", "",
              "| label | graph | " + " | ".join(t for t, _, _ in TOPICS.values()) + " |",
              "|---|---|" + "---:|" * len(TOPICS)]
    for r in rows:
        lines.append(f"| {r['label']} | {r['case']} | " + " | ".join(
            f"{r['rates_hz'][n]:.1f}" for n in TOPICS) + " |")
    lines += ["", "## Latency [ms]: median / p99 / max", "",
              "From the output's header stamp (the source's time: the gauge node's stamp of the "
              "ADC sample, the frame's, the actuation's, the newest measured sample's) to its "
              "reception; *in node*: from the reception of the input with the same stamp "
              "(camera/image_raw, actuator/actuation, thrust/measured) to the output's.", "",
              "| label | graph | " + " | ".join(
                  f"{p} | in node" if PATHS[p][1] else p for p in PATHS) + " |",
              "|---|---|" + "---:|" * (len(PATHS) + sum(1 for p in PATHS.values() if p[1]))]
    for r in rows:
        cells = []
        for p, (_, upstream) in PATHS.items():
            entry = r["latency_ms"][p]
            cells.append(_lat(entry["end_to_end"]))
            if upstream:
                cells.append(_lat(entry.get("in_node")))
        lines.append(f"| {r['label']} | {r['case']} | " + " | ".join(cells) + " |")
    notes = sorted({n for r in rows for n in r.get("notes", [])})
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    lines.append("")
    return "\n".join(lines)


RIG_NODES = ("actuator", "strain_gauge", "tracker", "launcher")


def rig_markdown(rows: list[dict], meta: dict) -> str:
    """bench/results/graph_rig_role.md: the rig role as is and on one throttled core."""
    lines = [
        "# The rig role (`robochlam run --roles rig`): CPU, memory, rates and latency",
        "",
        "`python bench/graph.py --roles rig --label LABEL`: the rig side alone (actuator, "
        "strain gauge, tail tracker and their launcher; the virtual rig's simulation stands in "
        "for the motor, the amplifier and the camera) at 1 kHz / 30 fps, then with every rig "
        "process pinned to one core at a CPU quota (a cgroup of the CPU controller, see "
        "`Throttle`): a stand-in for a single-board computer by the tank. The simulation and "
        "the measuring node (which counts the rates) run outside the throttled set. The run's "
        f"session (autogroup) runs at nice {SESSION_NICENESS}, the simulation at nice "
        f"{SIMULATION_NICENESS} (it stands in for devices, which do not wait for a CPU), the rig "
        f"processes at nice {RIG_NICENESS} and the throttled group at 10x the default CPU "
        "weight (on a shared machine they take their CPU, up to the quota, before other work, "
        "as on a computer of their own); "
        "camera/image_raw is the simulation's rendering, tail/shape/measured the tracker's "
        "output. Each figure is over the window, in steady state; CPU in % of one core, PSS "
        "from smaps_rollup.",
        "",
        f"Machine: {meta['cpus']} CPUs (x86, shared with other work: the load average is in "
        f"every row), Python {meta['python']}.",
        "",
        "| label | date, commit | case | thrust/measured [Hz] | camera/image_raw [fps] | "
        "tail/shape/measured [fps] | rig side CPU [% core] | " + " | ".join(RIG_NODES) +
        " | rig side PSS [MB] | gauge sample -> thrust/measured [ms] | frame -> shape, in node "
        "[ms] | throttled periods | simulation behind real time, max [s] | "
        "load avg before -> after | window [s] |",
        "|---|---|---|---:|---:|---:|---:|" + "---:|" * len(RIG_NODES) + "---:|---|---|---:|---:|"
        "---|---:|",
    ]
    for r in rows:
        rig_pss = sum(v for n, v in r["pss_mb"].items() if n != SIMULATION)
        lat = r["latency_ms"]
        thr = r.get("throttle")
        throttled = (f"{thr['throttled_periods']} of {thr['periods']}" if thr else "-")
        lines.append(
            f"| {r['label']} | {r['date']}, {r.get('commit', '?')} | {r['case']} | "
            f"{r['rates_hz']['thrust_measured']:.0f} | {r['rates_hz']['image']:.1f} | "
            f"{r['rates_hz']['shape_measured']:.1f} | "
            f"{_f(r['cpu_without_simulation_percent'], 0)} | "
            + " | ".join(_f(r["cpu_percent"].get(n), 1) for n in RIG_NODES) + " | "
            f"{rig_pss:.0f} | {_lat(lat[RIG_PATHS[0]]['end_to_end'])} | "
            f"{_lat(lat[RIG_PATHS[1]].get('in_node'))} | {throttled} | "
            f"{_f(r.get('simulation_behind_s'), 2)} | "
            f"{r['load_before']:.2f} -> {r['load_after']:.2f} | {r['window_s']:.1f} |")
    lines += ["", "Latencies: median / p99 / max. *Throttled periods*: the 100 ms periods of "
              "the window in which the rig side used up its quota. *Simulation behind real "
              "time*: the virtual rig's own report (/diagnostics real_time, behind_s); the "
              "gauge's stamps are the simulated ADC's sample times, so a simulation behind real "
              "time shows as gauge latency that no rig node caused.", ""]
    notes = sorted({n for r in rows for n in r.get("notes", [])})
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


def chart(rows: list[dict], path: Path) -> None:
    """CPU per process (stacked), memory, and latency medians with p99 whiskers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['label']}: {r['case']}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 3, figsize=(max(16.0, 1.2 * len(rows)), 8.0))
    names = [n for n in NODE_ORDER if any(n in r["cpu_percent"] for r in rows)]
    bottom = np.zeros(len(rows))
    for name in names:
        values = np.array([r["cpu_percent"].get(name, 0.0) for r in rows])
        axes[0].bar(x, values, bottom=bottom, label=name)
        bottom += values
    cpus = os.cpu_count() or 1
    axes[0].plot(x, [r["machine_busy_percent"] * cpus for r in rows], "k_", markersize=30,
                 label="whole machine (all work)")
    axes[0].set_ylabel("CPU [% of one core]")
    axes[0].set_title("CPU per process")
    axes[0].legend(fontsize=7)
    bottom = np.zeros(len(rows))
    for name in names:
        values = np.array([r["pss_mb"].get(name, 0.0) for r in rows])
        axes[1].bar(x, values, bottom=bottom, label=name)
        bottom += values
    axes[1].plot(x, [r["rss_total_mb"] for r in rows], "kx", label="RSS total")
    axes[1].set_ylabel("memory [MB]")
    axes[1].set_title("PSS per process (bars), RSS total (x)")
    axes[1].legend(fontsize=7)
    width = 0.8 / len(PATHS)
    for k, p in enumerate(PATHS):
        med = np.array([r["latency_ms"][p]["end_to_end"]["median"] or np.nan for r in rows])
        p99 = np.array([r["latency_ms"][p]["end_to_end"]["p99"] or np.nan for r in rows])
        pos = x - 0.4 + width * (k + 0.5)
        axes[2].bar(pos, med, width, label=p)
        axes[2].errorbar(pos, med, yerr=[np.zeros_like(med), np.maximum(p99 - med, 0)],
                         fmt="none", ecolor="k", capsize=2)
    axes[2].set_yscale("log")
    axes[2].set_ylabel("latency [ms] (median, whisker to p99)")
    axes[2].set_title("stamp -> reception")
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7, rotation=90)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _git_commit(repo: Path = ROOT) -> str:
    """The checkout's commit (with ``+changes`` when the work tree differs from it)."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return (head or "unknown") + ("+changes" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--label", default="before", help="row label (before, after, ...)")
    # 30 s: three of the estimator's 10 s refits fall in the window, so their effect on the
    # other processes is in the tails of the latencies.
    parser.add_argument("--window", type=float, default=30.0, help="measuring window [s]")
    parser.add_argument("--settle", type=float, default=3.0,
                        help="wait after steady state is reached [s]")
    parser.add_argument("--startup-timeout", type=float, default=120.0,
                        help="longest wait for steady state [s]")
    parser.add_argument("--cases", nargs="+", type=int, default=None,
                        help=("indices into " + "; ".join(c.name for c in CASES)
                              + " (with --roles rig: into "
                              + "; ".join(c.name for c in RIG_CASES)
                              + "); default all").replace("%", "%%"))  # argparse formats
    parser.add_argument("--roles", choices=["rig"], default=None,
                        help="the rig role's cases instead (bench/results/graph_rig_role.*)")
    parser.add_argument("--core", type=int, default=max(os.sched_getaffinity(0)),
                        help="the core a throttled case is pinned to")
    parser.add_argument("--note", action="append", default=[],
                        help="a note stored with these rows (repeatable)")
    parser.add_argument("--quick", action="store_true",
                        help="4 s windows, 1 s settling: a check that it works, not a figure")
    parser.add_argument("--results", type=Path, default=RESULTS, help="output folder")
    parser.add_argument("--repo", type=Path, default=ROOT,
                        help="checkout whose robochlam_nodes runs the graph (default: this one)")
    args = parser.parse_args(argv)
    args.repo = args.repo.resolve()
    if not (args.repo / "robochlam_nodes" / "robochlam_nodes").is_dir():
        parser.error(f"--repo {args.repo}: no robochlam_nodes/robochlam_nodes in it")
    if args.quick:
        args.window, args.settle = 4.0, 1.0
    if not (args.window > 0 and args.settle >= 0):
        parser.error("--window must be > 0 s and --settle >= 0 s")
    cases = RIG_CASES if args.roles else CASES
    if args.cases is None:
        args.cases = list(range(len(cases)))
    if not all(0 <= k < len(cases) for k in args.cases):
        parser.error(f"--cases: indices 0..{len(cases) - 1}")
    stem = "graph_rig_role" if args.roles else "graph"

    from robochlam_nodes.ros.dds import apply_dds_mode, dds_environment

    os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    apply_dds_mode("loopback")
    env = dds_environment("loopback")
    env["PYTHONPATH"] = os.pathsep.join(
        [str(args.repo / "robochlam_nodes"), *filter(None, [env.get("PYTHONPATH")])])
    meta = {"python": platform.python_version(), "cpus": os.cpu_count()}
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    commit = _git_commit(args.repo)
    rows = []
    meter = Meter(int(env["ROS_DOMAIN_ID"]))
    try:
        with tempfile.TemporaryDirectory(prefix="robochlam-bench-graph-") as tmp:
            for k in args.cases:
                case = cases[k]
                work = Path(tmp) / f"case{k}"
                work.mkdir()
                progress(f"{case.name}: starting")
                row = run_case(case, args, work, env, meter, args.repo)
                row.update(label=args.label, date=date, quick=args.quick, commit=commit,
                           notes=[*args.note, *(["--quick run"] if args.quick else [])])
                if _rate_note(row) != "as requested":
                    row["notes"].append(
                        f"{case.name}: {_rate_note(row)} received (a rate the graph did not "
                        "reach, or a parameter the virtual rig does not have)")
                progress(
                    f"{case.name}: CPU {row['cpu_total_percent']:.0f} % "
                    f"({_f(row['cpu_without_simulation_percent'], 0)} % without the simulation), "
                    f"RSS {row['rss_total_mb']:.0f} MB, load {row['load_after']:.2f}, "
                    f"exit {row['exit_code']}")
                rows.append(row)
    finally:
        meter.close()
    args.results.mkdir(parents=True, exist_ok=True)
    json_path = args.results / f"{stem}.json"
    previous = json.loads(json_path.read_text())["rows"] if json_path.exists() else []
    all_rows = merge_rows(previous, rows, args.label)
    json_path.write_text(json.dumps({"meta": meta, "rows": all_rows}, indent=2))
    (args.results / f"{stem}.md").write_text((rig_markdown if args.roles else markdown)(
        all_rows, meta))
    chart(all_rows, args.results / f"{stem}.png")
    progress(f"wrote {args.results / f'{stem}.md'}")
    return 0 if all(r["exit_code"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
