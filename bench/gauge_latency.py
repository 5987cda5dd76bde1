"""Gauge latency benchmark: ADC sample -> thrust/measured through the strain-gauge node alone.

The real-rig path without the virtual rig's simulation: a fake ADC on a pseudo-terminal
(``PtyAdcDevice.start_streaming``) prints 1 kHz samples in real time in batches of ``--batch``
seconds (1 ms: a microcontroller streaming sample by sample), the strain-gauge node runs in its
own process on that port, and a measuring node here takes thrust/measured raw and records, for
each message, its DDS reception time minus its header stamp (the stamp is the sample's device
time mapped to host time by the node's smallest-offset rule, so this is the delay the node and
DDS add to a sample, plus the device's batching). The first ``--warmup`` seconds are left out.

``--repo PATH`` runs the node from another checkout (a "before" row measured in the same
session, e.g. ``git worktree add /tmp/before <commit>``). Results go to
bench/results/gauge_latency.{json,md,png}; a run replaces the rows of its ``--label``.

    python bench/gauge_latency.py [--label after] [--duration 12] [--batch 0.001] [--repo PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
RESULTS = ROOT / "bench" / "results"


def progress(msg: str) -> None:
    print(f"[bench gauge_latency {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def measure(repo: Path, duration_s: float, warmup_s: float, batch_s: float) -> dict:
    """Latencies [ms] of thrust/measured for one run of the node from ``repo``."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from robochlam_nodes.devices.adc import PtyAdcDevice
    from robochlam_nodes.nodes import virtual_device_dir
    from robochlam_nodes.ros.dds import dds_environment

    env = {**os.environ, **dds_environment("loopback")}
    env["PYTHONPATH"] = f"{repo / 'robochlam_nodes'}:{env.get('PYTHONPATH', '')}"
    os.environ.update(dds_environment("loopback"))
    device = PtyAdcDevice(virtual_device_dir() / "adc", sample_period_us=1000)
    device.connect()
    node = subprocess.Popen(
        [sys.executable, "-m", "robochlam_nodes.ros.node_process",
         "robochlam_nodes.nodes.strain_gauge_node", "--ros-args", "--params-file",
         str(ROOT / "robochlam_nodes" / "config" / "robochlam.yaml")],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    meter = rclpy.create_node("bench_gauge_latency", context=context)
    queue = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    sub = meter.create_subscription(WrenchStamped, "/robochlam/thrust/measured",
                                    lambda _m: None, queue, raw=True)
    received: list[tuple[int, int]] = []
    try:
        device.start_streaming(1000.0, batch_s=batch_s)
        end = time.monotonic() + warmup_s + duration_s
        while time.monotonic() < end:
            with sub.handle:
                while (item := sub.handle.take_message(sub.msg_type, True)) is not None:
                    sec, nanosec = struct.unpack_from("<iI", item[0], 4)
                    received.append((sec * 1_000_000_000 + nanosec,
                                     int(item[1]["received_timestamp"])))
            time.sleep(0.01)
    finally:
        node.send_signal(2)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait(5)
        device.stop_streaming()
        device.disconnect()
        meter.destroy_node()
        rclpy.try_shutdown(context=context)
    if not received:
        raise RuntimeError("no thrust/measured received from the strain-gauge node")
    stamps = np.array([s for s, _ in received], dtype=np.int64)
    arrival = np.array([r for _, r in received], dtype=np.int64)
    keep = arrival >= arrival[0] + int(warmup_s * 1e9)
    ms = (arrival[keep] - stamps[keep]) * 1e-6
    span_s = max((arrival[keep][-1] - arrival[keep][0]) * 1e-9, 1e-9)
    return {"n": int(ms.size), "median": float(np.median(ms)),
            "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "rate_hz": float(ms.size / span_s), "hist": np.histogram(
                ms, bins=np.linspace(0.0, 20.0, 81))[0].tolist()}


def write_results(rows: list[dict], results: Path) -> None:
    results.mkdir(parents=True, exist_ok=True)
    (results / "gauge_latency.json").write_text(json.dumps({"rows": rows}, indent=1))
    lines = [
        "# ADC sample -> thrust/measured through the strain-gauge node",
        "",
        "`python bench/gauge_latency.py` (bench/gauge_latency.py): a fake ADC on a pty streams "
        "1 kHz samples in real time, the strain-gauge node runs in its own process, a measuring "
        "node takes thrust/measured raw; latency = DDS reception time - header stamp.",
        "",
        "| label | date, commit | ADC batch [ms] | messages | rate [Hz] | median [ms] | p99 [ms] "
        "| max [ms] | load avg before -> after |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['date']}, {r['commit']} | {1e3 * r['batch_s']:g} | {r['n']} | "
            f"{r['rate_hz']:.0f} | {r['median']:.2f} | {r['p99']:.2f} | {r['max']:.2f} | "
            f"{r['load'][0]:.2f} -> {r['load'][1]:.2f} |"
        )
    lines += ["", f"Machine: {os.cpu_count()} CPUs, Python {platform.python_version()}.", "",
              "![latency histogram](gauge_latency.png)", ""]
    (results / "gauge_latency.md").write_text("\n".join(lines))
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    edges = np.linspace(0.0, 20.0, 81)
    for r in rows:
        ax.stairs(r["hist"], edges, label=f"{r['label']} ({r['commit']}): median "
                  f"{r['median']:.2f} ms")
    ax.set_xlabel("sample stamp -> reception of thrust/measured [ms]")
    ax.set_ylabel("messages")
    ax.legend()
    fig.tight_layout()
    fig.savefig(results / "gauge_latency.png", dpi=110)
    plt.close(fig)


def _commit(repo: Path) -> str:
    out = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True, timeout=30)
    return out.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--label", default="after", help="row label (before, after, ...)")
    parser.add_argument("--duration", type=float, default=12.0, help="measured window [s]")
    parser.add_argument("--warmup", type=float, default=4.0, help="start-up left out [s]")
    parser.add_argument("--batch", type=float, default=0.001, help="ADC batch period [s]")
    parser.add_argument("--repo", type=Path, default=ROOT, help="checkout running the node")
    parser.add_argument("--results", type=Path, default=RESULTS, help="output folder")
    args = parser.parse_args(argv)
    if not (1.0 <= args.duration <= 600.0 and 0.0 <= args.warmup <= 60.0
            and 1e-4 <= args.batch <= 0.1):
        parser.error("--duration 1..600 s, --warmup 0..60 s, --batch 0.1..100 ms")
    os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))  # not the tests'
    before = os.getloadavg()[0]
    progress(f"{args.label}: node from {args.repo}, {args.duration:g} s")
    stats = measure(args.repo.resolve(), args.duration, args.warmup, args.batch)
    row = {"label": args.label, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "commit": _commit(args.repo), "batch_s": args.batch,
           "load": [before, os.getloadavg()[0]], **stats}
    path = args.results / "gauge_latency.json"
    rows = json.loads(path.read_text())["rows"] if path.exists() else []
    rows = [r for r in rows if r["label"] != args.label] + [row]
    write_results(sorted(rows, key=lambda r: r["label"] != "before"), args.results)
    progress(f"median {stats['median']:.2f} ms, p99 {stats['p99']:.2f} ms; wrote "
             f"{args.results / 'gauge_latency.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
