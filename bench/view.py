"""View benchmark: what watching costs, and that it does not slow the graph.

Brings the virtual graph up (`robochlam run`, one process per node, its monitor printing the
stream rates once a second), then runs phases of ``--phase-s`` seconds each:

1. ``graph only``: no view process;
2. ``view, no client``: `robochlam view` beside the graph, nobody watching;
3. ``one Foxglove client``: a protocol client subscribed to the committed layout's topics
   (thrust measured and predicted, residuals, compressed camera, tail markers, diagnostics);
4. ``dashboard page open``: headless Chromium showing the page (Debian's chromium; without it a
   WebSocket client reading the page's stream stands in, and the table says so);
5. ``stalled Foxglove client``: a client subscribed to the raw 720x480 camera stream that
   stops reading: the bridge's resident memory must stay bounded (its per-client backlog drops
   the oldest messages);
6. ``graph only, again``: the view stopped, to show how much the rates move with the machine's
   load alone.

Per phase: the bridge process's CPU (utime + stime from /proc over the phase, % of one core),
its peak resident memory, the CPU of the graph's node processes, the graph's stream rates (the
monitor's lines, median over the phase) and what the clients received.

Writes bench/results/view.{md,json,png}.

    python bench/view.py [--phase-s 20] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
sys.path.insert(0, str(ROOT / "tests"))  # the tests' protocol client and browser driver

RESULTS = ROOT / "bench" / "results"
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")
RATE = re.compile(r"([a-z_/]+)\s+([0-9.]+) Hz")
ADDRESSES = re.compile(
    r"Foxglove WebSocket ws://127\.0\.0\.1:(\d+) \| dashboard http://127\.0\.0\.1:(\d+)/"
)
STREAMS = ("actuator/joint_states", "thrust/measured", "thrust/predicted")


def progress(msg: str) -> None:
    print(f"[bench view {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _stat(pid: int) -> tuple[float, int]:
    """(CPU seconds, resident bytes) of one process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK, int(fields[21]) * PAGE


def _tree(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        out.append(p)
        todo.extend(int(c) for c in children)
    return out


def _tree_stat(pid: int, exclude: set[int] = frozenset()) -> tuple[float, int]:
    cpu, rss = 0.0, 0
    for p in _tree(pid):
        if p in exclude:
            continue
        try:
            c, r = _stat(p)
        except (FileNotFoundError, ProcessLookupError):
            continue
        cpu, rss = cpu + c, rss + r
    return cpu, rss


class Log:
    """A child's output file, read as it grows; each new line stamped with the read time."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0
        self.lines: list[tuple[float, str]] = []
        self._partial = ""

    def poll(self) -> None:
        with open(self.path, errors="replace") as f:
            f.seek(self.offset)
            text = f.read()
            self.offset = f.tell()
        now = time.monotonic()
        text = self._partial + text
        *complete, self._partial = text.split("\n")
        self.lines += [(now, line) for line in complete]

    def text(self) -> str:
        self.poll()
        return "\n".join(line for _, line in self.lines)


def _start(argv: list[str], log_path: Path, env: dict[str, str]) -> subprocess.Popen:
    log = open(log_path, "w")
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env, cwd=ROOT, start_new_session=True)


def _stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout=timeout_s)


class Reader(threading.Thread):
    """A Foxglove client in a thread: subscribes, then reads and counts (or stalls)."""

    def __init__(self, url: str, topics: list[str], stall: bool = False) -> None:
        super().__init__(daemon=True)
        self.url, self.topics, self.stall = url, topics, stall
        self.counts: dict[str, int] = {}
        self.bytes = 0
        self.ready = threading.Event()
        self.done = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        from foxglove_client import FoxgloveClient
        from websockets.sync.client import connect

        try:
            if self.stall:
                self._stall(connect)
                return
            with FoxgloveClient(self.url) as client:
                client.wait_for_channels(self.topics, 60)
                client.subscribe(self.topics)
                self.ready.set()
                while not self.done.is_set():
                    client.pump(0.2)
                    for m in client.pending:
                        self.counts[m.topic] = self.counts.get(m.topic, 0) + 1
                        self.bytes += len(m.payload)
                    client.pending.clear()
        except BaseException as error:  # reported by the phase
            self.error = error
            self.ready.set()

    def _stall(self, connect) -> None:
        # max_queue=1: the library stops reading the socket once one message waits.
        with connect(self.url, subprotocols=["foxglove.sdk.v1"], max_queue=1,
                     max_size=2**22, compression=None, open_timeout=20) as ws:
            channels = {}
            deadline = time.monotonic() + 60
            while not all(t in channels for t in self.topics):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"not advertised: {self.topics}")
                msg = ws.recv(timeout=10)
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": k + 1, "channelId": channels[t]} for k, t in enumerate(self.topics)]}))
            self.ready.set()
            self.done.wait()


class PageStandIn(threading.Thread):
    """Reads the dashboard's WebSocket like the page does (when no Chromium is installed)."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.frames = 0
        self.updates = 0
        self.done = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        with connect(self.url, open_timeout=20, max_size=2**22) as ws:
            while not self.done.is_set():
                try:
                    msg = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(msg, bytes):
                    self.frames += 1
                else:
                    self.updates += 1


def _rates(log: Log, t0: float, t1: float) -> dict[str, float]:
    per: dict[str, list[float]] = {}
    for t, line in log.lines:
        if t0 <= t <= t1 and line.startswith("[robochlam] base angle"):
            for name, value in RATE.findall(line):
                per.setdefault(name, []).append(float(value))
    return {k: statistics.median(v) for k, v in per.items() if v}


def _measure(name: str, phase_s: float, graph: subprocess.Popen, log: Log,
             view: subprocess.Popen | None) -> dict:
    progress(f"phase {name!r}: {phase_s:.0f} s")
    view_pids = set(_tree(view.pid)) if view is not None else set()
    g0, _ = _tree_stat(graph.pid)
    v0 = _tree_stat(view.pid)[0] if view is not None else 0.0
    t0 = time.monotonic()
    peak_rss = 0
    rss_start = None
    while time.monotonic() - t0 < phase_s:
        time.sleep(0.5)
        log.poll()
        if view is not None:
            rss = _tree_stat(view.pid)[1]
            rss_start = rss if rss_start is None else rss_start
            peak_rss = max(peak_rss, rss)
    t1 = time.monotonic()
    g1, _ = _tree_stat(graph.pid, exclude=view_pids)
    out = {
        "phase": name,
        "seconds": t1 - t0,
        "graph_cpu_percent": 100.0 * (g1 - g0) / (t1 - t0),
        "rates_hz": _rates(log, t0 + 1.5, t1),
    }
    if view is not None:
        v1, rss_end = _tree_stat(view.pid)
        out.update(view_cpu_percent=100.0 * (v1 - v0) / (t1 - t0),
                   view_rss_mb_start=(rss_start or rss_end) / 1e6,
                   view_rss_mb_peak=peak_rss / 1e6, view_rss_mb_end=rss_end / 1e6)
    return out


def run(phase_s: float, tmp: Path) -> dict:
    from robochlam_nodes.ros.dds import dds_environment
    from robochlam_nodes.view.layout import build_layout, layout_topics

    env = dds_environment("loopback")
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)  # outside the tests' 1..100
    load_start = os.getloadavg()
    graph = _start([*ROBOCHLAM, "run"], tmp / "graph.log", env)
    log = Log(tmp / "graph.log")
    phases = []
    view = None
    try:
        deadline = time.monotonic() + 120
        while "thrust/measured" not in log.text():
            if graph.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the graph did not come up:\n{log.text()[-3000:]}")
            time.sleep(0.5)
        time.sleep(3.0)
        phases.append(_measure("graph only", phase_s, graph, log, None))

        view = _start([*ROBOCHLAM, "view", "--view-port", "0", "--web-port", "0"],
                      tmp / "view.log", env)
        view_log = Log(tmp / "view.log")
        deadline = time.monotonic() + 120
        while not (match := ADDRESSES.search(view_log.text())):
            if view.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the view did not start:\n{view_log.text()[-3000:]}")
            time.sleep(0.2)
        foxglove = f"ws://127.0.0.1:{match.group(1)}"
        web = int(match.group(2))
        time.sleep(5.0)  # first scans, theory curves
        phases.append(_measure("view, no client", phase_s, graph, log, view))

        topics = sorted(layout_topics(build_layout()))
        reader = Reader(foxglove, topics)
        reader.start()
        reader.ready.wait(90)
        if reader.error is not None:
            raise reader.error
        time.sleep(2.0)
        start_counts = dict(reader.counts)
        phase = _measure("one Foxglove client", phase_s, graph, log, view)
        phase["client_messages_per_s"] = {
            t: (reader.counts.get(t, 0) - start_counts.get(t, 0)) / phase["seconds"]
            for t in topics}
        phases.append(phase)
        reader.done.set()
        reader.join(10)

        phases.append(_page_phase(phase_s, graph, log, view, web, tmp))

        stalled = Reader(foxglove, ["/robochlam/camera/image_raw"], stall=True)
        stalled.start()
        stalled.ready.wait(90)
        if stalled.error is not None:
            raise stalled.error
        phase = _measure("stalled Foxglove client (raw camera)", phase_s, graph, log, view)
        phases.append(phase)
        stalled.done.set()
        stalled.join(10)
        codes_view = _stop(view)
        view = None
        time.sleep(2.0)
        phases.append(_measure("graph only, again (view stopped)", phase_s, graph, log, None))
    finally:
        codes = {}
        if view is not None:
            codes["view"] = _stop(view)
        elif "codes_view" in locals():
            codes["view"] = codes_view
        codes["graph"] = _stop(graph)
    return {
        "phase_s": phase_s,
        "phases": phases,
        "exit_codes": codes,
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def _page_phase(phase_s: float, graph: subprocess.Popen, log: Log, view: subprocess.Popen,
                web: int, tmp: Path) -> dict:
    from browser import Chromium, find_chromium

    chromium = find_chromium()
    if chromium is None:
        stand_in = PageStandIn(f"ws://127.0.0.1:{web}/ws")
        stand_in.start()
        time.sleep(3.0)
        phase = _measure("dashboard stream open (no chromium: a WebSocket reader)", phase_s,
                         graph, log, view)
        phase["page_frames_per_s"] = stand_in.frames / phase["seconds"]
        stand_in.done.set()
        stand_in.join(10)
        return phase
    profile = tmp / "chromium"
    profile.mkdir()
    with Chromium(chromium, profile) as browser:
        browser.goto(f"http://127.0.0.1:{web}/")
        browser.wait_for("Number(document.getElementById('frame-info').dataset.seq) > 0", 90,
                         "the page's first frame")
        time.sleep(2.0)
        seq0 = browser.evaluate("Number(document.getElementById('frame-info').dataset.seq)")
        phase = _measure("dashboard page open (headless Chromium)", phase_s, graph, log, view)
        seq1 = browser.evaluate("Number(document.getElementById('frame-info').dataset.seq)")
        phase["page_frames_per_s"] = (seq1 - seq0) / phase["seconds"]
    return phase


def write(result: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "view.json").write_text(json.dumps(result, indent=2) + "\n")
    phases = result["phases"]
    base = phases[0]["rates_hz"]
    lines = [
        "# View benchmark: the cost of watching",
        "",
        "`python bench/view.py` (or `robochlam bench view`): the virtual graph, one process per "
        "node, and `robochlam view` beside it;",
        f"{result['phase_s']:.0f} s per phase, on a shared machine with {result['cpus']} cores "
        f"(load average {result['load_average_start'][0]:.1f} at the start, "
        f"{result['load_average_end'][0]:.1f} at the end: other work ran meanwhile, so CPU "
        "figures are upper bounds).",
        "",
        "| phase | bridge CPU [% of a core] | bridge RSS peak [MB] | graph CPU [% of a core] | "
        + " | ".join(f"{s} [Hz]" for s in STREAMS) + " |",
        "|---|---|---|---|" + "---|" * len(STREAMS),
    ]
    for p in phases:
        cpu = f"{p['view_cpu_percent']:.1f}" if "view_cpu_percent" in p else "-"
        rss = f"{p['view_rss_mb_peak']:.0f}" if "view_rss_mb_peak" in p else "-"
        rates = " | ".join(f"{p['rates_hz'].get(s, float('nan')):.1f}" for s in STREAMS)
        lines.append(f"| {p['phase']} | {cpu} | {rss} | {p['graph_cpu_percent']:.0f} | {rates} |")
    lines += ["", "Rates are the monitor's (median of its one-second lines in the phase; the "
              "monitor is a Python node of the graph, so on a loaded machine its counts drop "
              "with the load, whatever the view does: compare the two graph-only phases); "
              f"without the view: {', '.join(f'{k} {v:.1f} Hz' for k, v in base.items())}."]
    for p in phases:
        if "client_messages_per_s" in p:
            got = ", ".join(f"{t.removeprefix('/robochlam/')} {v:.1f}/s"
                            for t, v in p["client_messages_per_s"].items())
            lines += ["", f"The Foxglove client received: {got}."]
        if "page_frames_per_s" in p:
            lines += ["", f"The page showed {p['page_frames_per_s']:.1f} camera frames/s "
                      "(the page's frame limit is 10/s)."]
        if p["phase"].startswith("stalled"):
            lines += ["", f"Stalled client: bridge resident memory {p['view_rss_mb_start']:.0f} MB"
                      f" at the start of the phase, {p['view_rss_mb_peak']:.0f} MB at most, "
                      f"{p['view_rss_mb_end']:.0f} MB at the end: the client's backlog of 256 "
                      "messages (256 raw 720x480 mono8 frames are 88 MB) fills, then the oldest "
                      "are dropped and memory grows no further."]
    lines += ["", f"Exit codes at the stop: {result['exit_codes']} (0: clean).", ""]
    (RESULTS / "view.md").write_text("\n".join(lines))
    _plot(result)


def _plot(result: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phases = result["phases"]
    names = [p["phase"].replace(" (", "\n(") for p in phases]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    x = range(len(phases))
    ax1.bar([i - 0.2 for i in x], [p.get("view_cpu_percent", 0.0) for p in phases], 0.4,
            label="bridge process")
    ax1.bar([i + 0.2 for i in x], [p["graph_cpu_percent"] for p in phases], 0.4,
            label="graph's node processes")
    ax1.set_ylabel("CPU [% of one core]")
    ax1.set_xticks(list(x), names, rotation=20, ha="right", fontsize=8)
    ax1.legend()
    ax1.set_title("CPU per phase")
    for s in STREAMS:
        ax2.plot(list(x), [p["rates_hz"].get(s, float("nan")) for p in phases], "o-", label=s)
    ax2.set_yscale("log")
    ax2.set_ylabel("rate [Hz] (monitor)")
    ax2.set_xticks(list(x), names, rotation=20, ha="right", fontsize=8)
    ax2.legend()
    ax2.set_title("graph stream rates")
    fig.tight_layout()
    fig.savefig(RESULTS / "view.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--phase-s", type=float, default=20.0, help="seconds per phase")
    parser.add_argument("--quick", action="store_true", help="6 s phases (a smoke run)")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite view.md and view.png from view.json, measuring nothing")
    args = parser.parse_args(argv)
    if args.report_only:
        write(json.loads((RESULTS / "view.json").read_text()))
        return 0
    phase_s = 6.0 if args.quick else args.phase_s
    with tempfile.TemporaryDirectory(prefix="robochlam-bench-view-") as tmp:
        result = run(phase_s, Path(tmp))
    write(result)
    progress(f"wrote {RESULTS / 'view.md'}")
    return 0 if all(c == 0 for c in result["exit_codes"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
