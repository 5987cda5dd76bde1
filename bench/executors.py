"""Executor benchmark: CPU per callback of rclpy's executors on the graph's 1 kHz stream.

A publisher process sends geometry_msgs/WrenchStamped at ``--rate`` Hz (pre-serialized, so it
costs little) for ``--duration`` seconds. A subscriber process spins one node with one of the
executors (SingleThreadedExecutor, MultiThreadedExecutor with 2 threads, and rclpy's experimental
EventsExecutor), with a deserializing subscription or a raw one (``raw=True``: the bytes only),
plus a 1 Hz timer (as a node's diagnostics have). Measured per case, in one run: the
subscriber's CPU time per received message (utime + stime of its process over the window) [us],
in % of one core, and the fraction of messages received.

Writes bench/results/executors.{md,json,png}.

    python bench/executors.py [--duration 8] [--rate 1000] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
TOPIC = "/bench/thrust"
EXECUTORS = ("single", "multi", "events")

PUBLISHER = """
import sys, time, rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import serialize_message
rate, duration = float(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("bench_publisher")
pub = node.create_publisher(WrenchStamped, sys.argv[3], qos_profile_sensor_data)
msg = WrenchStamped()
t0 = time.monotonic()
deadline = t0 + 3.0
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
print("start", flush=True)
n = 0
t0 = time.monotonic()
while True:
    target = t0 + n / rate
    if target - t0 > duration:
        break
    now = time.monotonic()
    if target > now:
        time.sleep(target - now)
    msg.header.stamp.sec = n
    msg.wrench.force.x = float(n)
    pub.publish(serialize_message(msg))
    n += 1
print(f"sent {n}", flush=True)
"""

SUBSCRIBER = """
import os, sys, time, rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
kind, raw, duration, topic = sys.argv[1], sys.argv[2] == "raw", float(sys.argv[3]), sys.argv[4]
rclpy.init()
node = rclpy.create_node("bench_subscriber")
count = [0]
def on_msg(_msg):
    count[0] += 1
node.create_subscription(WrenchStamped, topic, on_msg, qos_profile_sensor_data, raw=raw)
node.create_timer(1.0, lambda: None)
if kind == "single":
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor()
elif kind == "multi":
    from rclpy.executors import MultiThreadedExecutor
    executor = MultiThreadedExecutor(num_threads=2)
else:
    from rclpy.experimental.events_executor import EventsExecutor
    executor = EventsExecutor()
executor.add_node(node)
t_end = time.monotonic() + duration + 6.0
started = None
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.05)
    if started is None and count[0] > 0:
        started = (time.monotonic(), os.times(), count[0])
    if started is not None and time.monotonic() - started[0] >= duration:
        break
if started is None:
    print("received 0 cpu_s 0 wall_s 0", flush=True)
else:
    t1, c1 = time.monotonic(), os.times()
    cpu = (c1.user + c1.system) - (started[1].user + started[1].system)
    print(f"received {count[0] - started[2]} cpu_s {cpu:.4f} wall_s {t1 - started[0]:.4f}",
          flush=True)
"""


def progress(msg: str) -> None:
    print(f"[bench executors {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _loopback_environment() -> dict[str, str]:
    """This process's environment with DDS confined to loopback (the project's profile)."""
    sys.path.insert(0, str(ROOT / "robochlam_nodes"))
    from robochlam_nodes.ros.dds import dds_environment

    env = dds_environment("loopback")
    env.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    return env


def run_case(kind: str, raw: bool, rate: float, duration: float) -> dict[str, float | str]:
    """One executor and subscription kind against one publisher; returns the measurements."""
    env = _loopback_environment()
    topic = f"{TOPIC}_{kind}_{'raw' if raw else 'typed'}"
    sub = subprocess.Popen(
        [sys.executable, "-c", SUBSCRIBER, kind, "raw" if raw else "typed", str(duration - 1.0),
         topic], env=env, stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(rate), str(duration), topic],
                           env=env, stdout=subprocess.PIPE, text=True)
    try:
        sub_out, _ = sub.communicate(timeout=duration + 60)
        pub_out, _ = pub.communicate(timeout=30)
    finally:
        for p in (sub, pub):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    fields = sub_out.split()
    received, cpu_s, wall_s = int(fields[1]), float(fields[3]), float(fields[5])
    sent = int(pub_out.split("sent")[-1].split()[0])
    expected = rate * wall_s
    return {
        "executor": kind,
        "subscription": "raw" if raw else "deserialized",
        "sent": sent,
        "received": received,
        "received_fraction": received / expected if expected else 0.0,
        "cpu_us_per_msg": 1e6 * cpu_s / max(received, 1),
        "cpu_percent": 100.0 * cpu_s / max(wall_s, 1e-9),
    }


def write_results(results: list[dict], rate: float, load: tuple[float, ...]) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "executors.json").write_text(json.dumps(results, indent=1))
    lines = [
        "# rclpy executors: CPU per callback on a 1 kHz stream",
        "",
        f"`python bench/executors.py` (bench/executors.py): one publisher at {rate:g} Hz "
        "(geometry_msgs/WrenchStamped, pre-serialized), one subscriber process per case with a "
        "1 Hz timer beside the subscription; CPU = utime + stime of the subscriber over the "
        "measured window. One run.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, load average at start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (shared with other work).",
        "",
        "| executor | subscription | CPU per message [us] | CPU [% of a core] | received |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['executor']} | {r['subscription']} | {r['cpu_us_per_msg']:.1f} | "
            f"{r['cpu_percent']:.1f} | {100 * r['received_fraction']:.1f} % |"
        )
    single = {r["subscription"]: r["cpu_us_per_msg"] for r in results if r["executor"] == "single"}
    events = {r["subscription"]: r["cpu_us_per_msg"] for r in results if r["executor"] == "events"}
    if single and events:
        lines += ["", "Ratios (single-threaded / events, same run): " + ", ".join(
            f"{k} {single[k] / events[k]:.2f}x" for k in single if k in events)]
    lines += ["", "![CPU per message](executors.png)", ""]
    (RESULTS / "executors.md").write_text("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    labels = [f"{r['executor']}\n{r['subscription']}" for r in results]
    ax.bar(range(len(results)), [r["cpu_us_per_msg"] for r in results], color="tab:blue")
    ax.set_xticks(range(len(results)), labels, fontsize=8)
    ax.set_ylabel("subscriber CPU per message [us]")
    ax.set_title(f"rclpy executors on a {rate:g} Hz WrenchStamped stream")
    fig.tight_layout()
    fig.savefig(RESULTS / "executors.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="seconds per case")
    parser.add_argument("--rate", type=float, default=1000.0, help="publish rate [Hz]")
    parser.add_argument("--quick", action="store_true", help="3 s per case")
    args = parser.parse_args(argv)
    if not (2.0 <= args.duration <= 300.0 and 1.0 <= args.rate <= 20000.0):
        print("ERROR: --duration must be within 2..300 s and --rate 1..20000 Hz", file=sys.stderr)
        return 1
    duration = 3.0 if args.quick else args.duration
    load = os.getloadavg()
    results = []
    cases = [(k, raw) for k in EXECUTORS for raw in (False, True)]
    for i, (kind, raw) in enumerate(cases, 1):
        progress(f"[{i}/{len(cases)}] {kind}, {'raw' if raw else 'deserialized'}")
        results.append(run_case(kind, raw, args.rate, duration))
        progress(f"  {results[-1]['cpu_us_per_msg']:.1f} us/msg, "
                 f"{100 * results[-1]['received_fraction']:.1f} % received")
    write_results(results, args.rate, load)
    progress(f"wrote {RESULTS / 'executors.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
