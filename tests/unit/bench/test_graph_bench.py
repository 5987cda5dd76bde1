"""The graph benchmark's helpers: /proc readers, stamp decoding, latency statistics, result rows."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robochlam_nodes.bags.messages import header, make, serialize

BENCH = Path(__file__).resolve().parents[3] / "bench" / "graph.py"


@pytest.fixture(scope="module")
def graph():
    spec = importlib.util.spec_from_file_location("bench_graph_under_test", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stat_reader_takes_utime_and_stime_after_a_name_with_parentheses(graph):
    fields = ["S", "1", "1", "1", "0", "-1", "4194560", "10", "0", "0", "0", "123", "45", "0"]
    text = "4242 (python (node) x) " + " ".join(fields) + "\n"
    assert graph.parse_stat_cpu_ticks(text) == 168
    assert graph.parse_stat_cpu_ticks(Path("/proc/self/stat").read_text()) >= 0


def test_status_and_smaps_rollup_readers(graph):
    status = "Name:\tpython\nVmPeak:\t  500 kB\nVmRSS:\t  91234 kB\nThreads:\t7\n"
    assert graph.parse_status_kb(status) == 91234
    assert graph.parse_status_kb(status, "VmPeak") == 500
    assert graph.parse_status_kb("Name:\tzombie\n") == 0
    rollup = "55d0-7ffd ---p 00000000 00:00 0 [rollup]\nRss:  90000 kB\nPss:  41000 kB\n"
    assert graph.parse_smaps_rollup_pss_kb(rollup) == 41000
    rss, pss = graph.memory_kb(os.getpid())
    assert rss > 0 and 0 < pss <= rss


def test_proc_stat_reader_counts_idle_and_iowait_as_not_busy(graph):
    text = "cpu  100 5 50 800 40 3 2 0 0 0\ncpu0 50 2 25 400 20 1 1 0 0 0\n"
    assert graph.parse_proc_stat_cpu(text) == (160, 1000)


def test_node_processes_are_found_by_their_command_line(graph):
    argv = [sys.executable, "-m", graph.NODE_PROCESS, "robochlam_nodes.nodes.model_node",
            "--ros-args", "--params-file", "x.yaml"]
    assert graph.node_of_cmdline(argv) == "model"
    composed = [sys.executable, "-m", graph.NODE_PROCESS, "robochlam_nodes.nodes.model_node",
                "robochlam_nodes.nodes.monitor_node", "--ros-args"]
    assert graph.node_of_cmdline(composed) == "model+monitor"
    assert graph.node_of_cmdline([sys.executable, "-m", "robochlam_nodes.cli.main"]) is None
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stdin.read()", graph.NODE_PROCESS,
         "robochlam_nodes.nodes.tracker_node"], stdin=subprocess.PIPE)
    try:
        # The new process's command line can read empty for a moment after Popen returns.
        deadline = time.monotonic() + 10.0
        procs = graph.graph_processes(os.getpid())
        while "tracker" not in procs and time.monotonic() < deadline:
            time.sleep(0.01)
            procs = graph.graph_processes(os.getpid())
        assert procs["tracker"] == [child.pid]
        assert procs["launcher"] == [os.getpid()]
    finally:
        child.communicate(b"", timeout=30)


def test_stamp_is_read_from_the_serialized_header(graph):
    msg = make("geometry_msgs/msg/WrenchStamped", header=header(1234.25, "swimmer_body"))
    assert graph.stamp_ns(serialize(msg)) == 1234_250_000_000


def test_latency_statistics(graph):
    stats = graph.latency_stats(np.arange(1, 101, dtype=float))
    assert stats == {"n": 100, "median": 50.5, "p99": pytest.approx(99.01), "max": 100.0}
    assert graph.latency_stats([]) == {"n": 0, "median": None, "p99": None, "max": None}


def test_inputs_are_matched_by_nearest_stamp_within_the_tolerance(graph):
    up_stamps = np.array([300, 100, 200], dtype=np.int64)
    up_received = np.array([3000, 1000, 2000], dtype=np.int64)
    out = graph.match_by_stamp(up_stamps, up_received, np.array([201, 299, 5000, 100]),
                               tolerance_ns=5)
    assert out[:2].tolist() == [2000.0, 3000.0] and np.isnan(out[2]) and out[3] == 1000.0
    assert np.isnan(graph.match_by_stamp(np.array([]), np.array([]), np.array([1]))).all()
    one = graph.match_by_stamp(np.array([10]), np.array([99]), np.array([11, 40]), 2)
    assert one[0] == 99.0 and np.isnan(one[1])


def test_path_latencies_from_logged_messages(graph):
    logs = {name: graph.TopicLog() for name in graph.TOPICS}
    ms = 1_000_000
    for k in range(10):
        stamp = 1_000 * ms + k * ms
        logs["actuation"].add(stamp, stamp + ms, stamp + 2 * ms)  # arrives 2 ms after its stamp
        logs["thrust_predicted"].add(stamp, stamp + 4 * ms, stamp + 5 * ms)
    out = graph.path_latencies(logs, (0, 2_000 * ms))
    predicted = out["actuation -> thrust/predicted"]
    assert predicted["end_to_end"]["median"] == pytest.approx(5.0)
    assert predicted["transport"]["median"] == pytest.approx(1.0)
    assert predicted["in_node"]["median"] == pytest.approx(3.0)
    assert predicted["matched_fraction"] == 1.0
    assert out["gauge sample -> thrust/measured"]["end_to_end"]["n"] == 0


def test_a_new_label_keeps_the_other_rows_and_replaces_its_own(graph):
    previous = [{"label": "before", "case": "a"}, {"label": "after", "case": "a"}]
    merged = graph.merge_rows(previous, [{"label": "after", "case": "b"}], "after")
    assert merged == [{"label": "before", "case": "a"}, {"label": "after", "case": "b"}]


def test_the_table_renders_rows_with_missing_figures(graph, tmp_path):
    row = {
        "label": "before", "date": "2026-12-15 19:00 UTC", "case": "single-process, 1 kHz / 30 fps",
        "graph": "single-process", "gauge_hz_requested": 1000.0, "camera_fps_requested": 30.0,
        "window_s": 12.0, "cpu_percent": {"all nodes": 90.0}, "cpu_total_percent": 90.0,
        "cpu_without_simulation_percent": None, "rss_mb": {"all nodes": 300.0},
        "pss_mb": {"all nodes": 250.0}, "rss_total_mb": 300.0, "pss_total_mb": 250.0,
        "rates_hz": dict.fromkeys(graph.TOPICS, 10.0) | {"thrust_measured": 400.0},
        "latency_ms": {p: {"end_to_end": graph.latency_stats([]),
                           "in_node": graph.latency_stats([1.0])} for p in graph.PATHS},
        "load_before": 3.0, "load_after": 4.0, "machine_busy_percent": 90.0,
        "meter_cpu_percent": 8.0, "exit_code": 0, "notes": ["shared machine"],
    }
    text = graph.markdown([row], {"cpus": 2, "python": "3.11"})
    assert "| single-process, 1 kHz / 30 fps | gauge 400 of 1000 Hz; camera 10.0 of 30" in text
    assert "| 90 | - | - | 300 | 250 | 3.00 -> 4.00 |" in text
    # Per gauge sample: 90 % of a core over 400 samples/s is 2250 us per sample.
    assert "| before | single-process, 1 kHz / 30 fps | 2250 |" in text
    assert "- shared machine" in text
    graph.chart([row], tmp_path / "graph.png")
    assert (tmp_path / "graph.png").read_bytes()[:4] == b"\x89PNG"


def test_goals_are_read_from_their_rows_and_judged_against_their_bounds(graph):
    lat = {p: {"end_to_end": {"median": 1.5, "p99": 12.0}, "in_node": {"median": 4.0}}
           for p in graph.PATHS}
    rates = {"thrust_measured": 2000.0, "image": 60.0, "shape_measured": 48.0}
    base = {"label": "after", "cpu_without_simulation_percent": 39.0, "pss_total_mb": 520.0,
            "latency_ms": lat, "gauge_hz_requested": 2000.0, "camera_fps_requested": 60.0}
    rows = [
        {**base, "case": "multi-process, 1 kHz / 30 fps", "cpu_percent": {"monitor": 2.5}},
        {**base, "case": "compose-analysis, 1 kHz / 30 fps", "cpu_percent": {"virtual_rig": 16.0},
         "gauge_hz_requested": 1000.0, "camera_fps_requested": 30.0,
         "rates_hz": {"thrust_measured": 995.0, "image": 30.0, "shape_measured": 15.0}},
        {**base, "case": "multi-process, 2 kHz / 60 fps", "cpu_percent": {}, "rates_hz": rates},
    ]
    table = {line.split(" | ")[0].lstrip("| "): line for line in graph.goal_lines(rows)}
    assert table["CPU of all nodes but the simulation (the default graph)"].endswith(
        "| 39 **not met** |")
    assert table["CPU of the monitor (in a process of its own)"].endswith("| 2.5 met |")
    assert table["CPU of the virtual rig (the simulation)"].endswith("| 16 **not met** |")
    assert table["memory of the whole graph (PSS)"].endswith("| 520 **not met** |")
    assert table["gauge samples lost at 1 kHz (a starved graph)"].endswith("| 0.5 met |")
    assert table["camera frames lost at 30 fps (a starved graph)"].endswith("| 50 **not met** |")
    assert table["gauge sample -> thrust/measured, p99"].endswith("| 12 **not met** |")
    assert table["gauge samples lost at 2 kHz"].endswith("| 0 met |")
    # 48 of 60 frames tracked: 20 % lost.
    assert table["camera frames lost at 60 fps (not rendered, or not tracked)"].endswith(
        "| 20 **not met** |")


def test_rig_cases_name_their_roles_and_quota(graph):
    names = [c.name for c in graph.RIG_CASES]
    assert names[0] == "--roles rig, compose-analysis, 1 kHz / 30 fps"
    assert names[1] == "--roles rig, compose-analysis, 1 kHz / 30 fps, one core at 50 %"
    assert all(c.roles == "rig" for c in graph.RIG_CASES)


def test_the_rig_role_table_shows_rates_cpu_memory_and_throttling(graph):
    lat = {p: {"end_to_end": graph.latency_stats([0.5, 0.7]),
               "in_node": graph.latency_stats([3.0])} for p in graph.PATHS}
    row = {
        "label": "run 1", "date": "2026-12-24 18:00 UTC", "commit": "abc1234",
        "case": graph.RIG_CASES[2].name, "window_s": 30.0,
        "cpu_percent": {"actuator": 2.0, "strain_gauge": 12.5, "tracker": 6.0, "launcher": 1.0,
                        "virtual_rig": 40.0},
        "cpu_without_simulation_percent": 21.5,
        "pss_mb": {"actuator": 50.0, "strain_gauge": 60.0, "tracker": 70.0, "launcher": 20.0,
                   "virtual_rig": 300.0},
        "rates_hz": {"thrust_measured": 998.0, "image": 30.0, "shape_measured": 29.9},
        "latency_ms": lat, "load_before": 3.0, "load_after": 4.0, "notes": [],
        "throttle": {"description": "x", "periods": 300, "throttled_periods": 12},
        "simulation_behind_s": 0.012,
    }
    text = graph.rig_markdown([row], {"cpus": 2, "python": "3.11"})
    line = next(x for x in text.splitlines() if x.startswith("| run 1 |"))
    assert "| 998 | 30.0 | 29.9 | 22 | 2.0 | 12.5 | 6.0 | 1.0 | 200 |" in line
    assert "| 0.60 / 0.7 / 1 | 3.00 / 3.0 / 3 | 12 of 300 | 0.01 | 3.00 -> 4.00 |" in line


def _cpu_controller_writable() -> bool:
    v2 = Path("/sys/fs/cgroup/cgroup.controllers")
    has_quota = Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us").exists() or (
        v2.exists() and "cpu" in v2.read_text().split())
    return os.geteuid() == 0 and has_quota


@pytest.mark.skipif(not _cpu_controller_writable(), reason="needs root and a cgroup CPU quota")
def test_throttle_pins_a_busy_process_to_one_core_at_its_quota_and_releases_it(graph):
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        core = max(os.sched_getaffinity(0))
        throttle = graph.Throttle([busy.pid], 0.1, core)
        try:
            assert throttle.throttled_pids == [busy.pid]
            assert os.sched_getaffinity(busy.pid) == {core}
            deadline = time.monotonic() + 30.0
            while throttle.stats().get("nr_throttled", 0) == 0:
                assert time.monotonic() < deadline, "a busy loop at 10 % was never throttled"
                time.sleep(0.05)
        finally:
            throttle.release()
        assert not throttle.group.exists()
        assert os.sched_getaffinity(busy.pid) == os.sched_getaffinity(0)
    finally:
        busy.kill()
        busy.wait(timeout=10)
