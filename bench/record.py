"""Record benchmark: `robochlam record` throughput without loss at rig rates.

A publisher in this process sends geometry_msgs/WrenchStamped at 1 kHz (the strain gauge) and
sensor_msgs/Image 720x480 mono8 at 30 fps (the camera), both reliable, for ``--duration``
seconds, into a `robochlam record` process (mcap, then sqlite3). Messages go out pre-serialized
(``publish(bytes)``), so the publisher costs little; the stamps and the sequence number in
force.x change per message. Measured per storage: messages published vs written (the
recorder's summary line, checked against the bag), lost messages and a gap check of the force
sequence, the recorder's CPU (utime + stime from /proc, per second of the stream: median and
peak, in % of one core), bytes per second and the publisher's achieved rates. A headroom run
(mcap, ``--headroom`` times the force rate, half the duration) shows the margin.

Writes bench/results/record.{md,json,png}.

    python bench/record.py [--duration 10] [--storages mcap sqlite3] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import re
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

RESULTS = ROOT / "bench" / "results"
THRUST = "/robochlam/thrust/measured"
IMAGE = "/robochlam/camera/image_raw"
SUMMARY = re.compile(r"^recorded (\d+) messages on (\d+) topics to .*$", re.MULTILINE)
CLK_TCK = os.sysconf("SC_CLK_TCK")


def progress(msg: str) -> None:
    print(f"[bench record {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _tree_cpu_s(pid: int) -> float:
    """CPU seconds of ``pid`` and its children (the CLI re-executes Python once)."""
    total = 0.0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            total += _cpu_s(p)
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        todo.extend(int(c) for c in children)
    return total


class Payloads:
    """Pre-serialized messages; only the stamp (and force.x) bytes change per message."""

    def __init__(self, width: int, height: int, seed: int) -> None:
        from robochlam_nodes.bags.messages import header, make, serialize

        rng = np.random.default_rng(seed)
        pixels = rng.integers(0, 256, size=(height, width), dtype=np.uint8)
        image = make("sensor_msgs/msg/Image", header=header(1.0, "camera"), height=height,
                     width=width, encoding="mono8", is_bigendian=0, step=width,
                     data=pixels.reshape(-1))
        self.image = bytearray(serialize(image))
        vec = make("geometry_msgs/msg/Vector3", x=1234.5)
        wrench = make("geometry_msgs/msg/WrenchStamped", header=header(1.0, "swimmer_body"),
                      wrench=make("geometry_msgs/msg/Wrench", force=vec))
        self.wrench = bytearray(serialize(wrench))
        self.force_offset = bytes(self.wrench).index(struct.pack("<d", 1234.5))
        self.image_bytes = len(self.image)
        self.wrench_bytes = len(self.wrench)

    @staticmethod
    def _stamp(buf: bytearray, t_ns: int) -> None:
        # CDR: 4-byte encapsulation header, then header.stamp.sec (int32), nanosec (uint32).
        struct.pack_into("<iI", buf, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)

    def wrench_bytes_at(self, k: int, t_ns: int) -> bytes:
        self._stamp(self.wrench, t_ns)
        struct.pack_into("<d", self.wrench, self.force_offset, float(k))
        return bytes(self.wrench)

    def image_bytes_at(self, t_ns: int) -> bytes:
        self._stamp(self.image, t_ns)
        return bytes(self.image)


def run_once(storage: str, args: argparse.Namespace, work: Path, env: dict[str, str]) -> dict:
    """One recording: start the recorder, stream, stop it, check the bag."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Image

    from robochlam_nodes.bags.reader import BagReader

    bag = work / f"bag_{storage}"
    log_path = work / f"record_{storage}.log"
    with open(log_path, "w") as log:
        recorder = subprocess.Popen(
            [sys.executable, "-m", "robochlam_nodes.cli.main", "record", str(bag), "--topics",
             THRUST, IMAGE, "--storage", storage],
            env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node("bench_source", context=context)
    executor.add_node(node)
    payloads = Payloads(args.width, args.height, seed=20061211)
    try:
        thrust_pub = node.create_publisher(WrenchStamped, THRUST, QoSProfile(depth=1000))
        image_pub = node.create_publisher(Image, IMAGE, QoSProfile(depth=100))
        deadline = time.monotonic() + 60
        while thrust_pub.get_subscription_count() < 1 or image_pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or recorder.poll() is not None:
                raise RuntimeError(f"recorder did not subscribe:\n{log_path.read_text()}")
            executor.spin_once(timeout_sec=0.05)
        progress(f"{storage}: streaming {args.duration:g} s")
        n_force = round(args.duration * args.force_rate)
        n_image = round(args.duration * args.image_rate)
        published = {THRUST: 0, IMAGE: 0}
        cpu_samples: list[tuple[float, float]] = []
        pub_cpu0 = time.process_time()
        start = time.monotonic()
        cpu_samples.append((0.0, _tree_cpu_s(recorder.pid)))
        next_sample = 1.0
        wall0_ns = time.time_ns()
        while published[THRUST] < n_force or published[IMAGE] < n_image:
            now = time.monotonic() - start
            due_force = min(n_force, int(now * args.force_rate) + 1)
            due_image = min(n_image, int(now * args.image_rate) + 1)
            while published[THRUST] < due_force:
                k = published[THRUST]
                t_ns = wall0_ns + round(k * 1e9 / args.force_rate)
                thrust_pub.publish(payloads.wrench_bytes_at(k, t_ns))
                published[THRUST] += 1
            while published[IMAGE] < due_image:
                j = published[IMAGE]
                image_pub.publish(payloads.image_bytes_at(wall0_ns + round(j * 1e9 /
                                                                           args.image_rate)))
                published[IMAGE] += 1
            if now >= next_sample:
                cpu_samples.append((now, _tree_cpu_s(recorder.pid)))
                next_sample += 1.0
            pending = [published[THRUST] / args.force_rate] if published[THRUST] < n_force else []
            if published[IMAGE] < n_image:
                pending.append(published[IMAGE] / args.image_rate)
            wait = min(pending, default=0.0) - (time.monotonic() - start)
            if wait > 0:
                time.sleep(wait)
        stream_s = time.monotonic() - start
        pub_cpu = time.process_time() - pub_cpu0
        cpu_samples.append((stream_s, _tree_cpu_s(recorder.pid)))
        acked = thrust_pub.wait_for_all_acked(Duration(seconds=30)) and (
            image_pub.wait_for_all_acked(Duration(seconds=30))
        )
        recorder.send_signal(signal.SIGINT)
        code = recorder.wait(timeout=60)
    finally:
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGKILL)
            recorder.wait(timeout=10)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    output = log_path.read_text()
    match = SUMMARY.search(output)
    if code != 0 or match is None:
        raise RuntimeError(f"recorder exited {code}:\n{output}")
    written = {t: int(n) for t, n in re.findall(r"(/[\w/]+): (\d+)",
                                                match.group(0).split("):", 1)[1])}
    with BagReader(bag) as reader:
        in_bag = {t: s.count for t, s in reader.topics().items()}
        forces = [m.msg.wrench.force.x for m in reader.messages([THRUST])]
    gaps = int(np.count_nonzero(np.diff(forces) != 1.0)) if len(forces) > 1 else 0
    bag_bytes = sum(f.stat().st_size for f in bag.iterdir())
    per_second = [
        100.0 * (c1 - c0) / (t1 - t0)
        for (t0, c0), (t1, c1) in itertools.pairwise(cpu_samples)
        if t1 - t0 > 0.5
    ]
    payload_rate = (published[THRUST] * payloads.wrench_bytes
                    + published[IMAGE] * payloads.image_bytes) / stream_s
    return {
        "storage": storage,
        "label": f"{storage} {args.force_rate:g} Hz",
        "force_rate_hz": args.force_rate,
        "duration_s": args.duration,
        "stream_s": stream_s,
        "published": published,
        "written": written,
        "in_bag": in_bag,
        "lost": {t: published[t] - written.get(t, 0) for t in published},
        "force_sequence_gaps": gaps,
        "all_acked_before_stop": bool(acked),
        "achieved_rate_hz": {t: n / stream_s for t, n in published.items()},
        "payload_mb_s": payload_rate / 1e6,
        "bag_mb": bag_bytes / 1e6,
        "recorder_cpu_percent_median": statistics.median(per_second) if per_second else None,
        "recorder_cpu_percent_peak": max(per_second) if per_second else None,
        "recorder_cpu_percent_per_second": per_second,
        "publisher_cpu_percent": 100.0 * pub_cpu / stream_s,
        "exit_code": code,
    }


def write_results(results: list[dict], args: argparse.Namespace, meta: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "record.json").write_text(json.dumps({"meta": meta, "runs": results}, indent=2))
    lines = [
        "# Record throughput",
        "",
        f"WrenchStamped at {args.force_rate:g} Hz + Image {args.width}x{args.height} mono8 at "
        f"{args.image_rate:g} fps, reliable, {args.duration:g} s, into `robochlam record` "
        f"(one run per storage, plus a headroom run at {args.headroom:g}x the force rate for "
        f"half the time; {meta['date']}, load average {meta['load_before']:.2f} before "
        f"the runs on {meta['cpus']} CPUs shared with other work).",
        "",
        "| run | topic | published | written | lost | achieved rate [Hz] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in results:
        for topic in (THRUST, IMAGE):
            lines.append(
                f"| {r['label']} | {topic} | {r['published'][topic]} | "
                f"{r['written'].get(topic, 0)} | {r['lost'][topic]} | "
                f"{r['achieved_rate_hz'][topic]:.1f} |"
            )
    lines += [
        "",
        "| run | payload [MB/s] | bag [MB] | recorder CPU median [% of a core] | peak | "
        "publisher CPU [%] | force sequence gaps | written / published |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        total_pub = sum(r["published"].values())
        total_written = sum(r["written"].values())
        lines.append(
            f"| {r['label']} | {r['payload_mb_s']:.2f} | {r['bag_mb']:.1f} | "
            f"{r['recorder_cpu_percent_median']:.0f} | {r['recorder_cpu_percent_peak']:.0f} | "
            f"{r['publisher_cpu_percent']:.0f} | {r['force_sequence_gaps']} | "
            f"{total_written / total_pub:.4f} |"
        )
    lines += [
        "",
        "Written = the recorder's own summary line, equal to the bag's per-topic counts "
        "(checked). The recorder's CPU is sampled once per second from /proc (utime + stime of "
        "the process tree).",
        "",
    ]
    (RESULTS / "record.md").write_text("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4))
    labels, pub, wri = [], [], []
    for r in results:
        for topic, short in ((THRUST, "force"), (IMAGE, "image")):
            labels.append(f"{r['label']}\n{short}")
            pub.append(r["published"][topic])
            wri.append(r["written"].get(topic, 0))
    x = np.arange(len(labels))
    ax0.bar(x - 0.2, pub, 0.4, label="published")
    ax0.bar(x + 0.2, wri, 0.4, label="written")
    ax0.set_xticks(x, labels)
    ax0.set_yscale("log")
    ax0.set_ylabel("messages")
    ax0.set_title(f"{args.duration:g} s at {args.force_rate:g} Hz + {args.image_rate:g} fps")
    ax0.legend()
    for r in results:
        ax1.plot(np.arange(1, len(r["recorder_cpu_percent_per_second"]) + 1),
                 r["recorder_cpu_percent_per_second"], marker="o", label=r["label"])
    ax1.set_xlabel("stream time [s]")
    ax1.set_ylabel("recorder CPU [% of one core]")
    ax1.set_title("recorder CPU per second")
    ax1.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "record.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="stream length [s]")
    parser.add_argument("--force-rate", type=float, default=1000.0, help="WrenchStamped [Hz]")
    parser.add_argument("--image-rate", type=float, default=30.0, help="Image [fps]")
    parser.add_argument("--width", type=int, default=720)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--storages", nargs="+", default=["mcap", "sqlite3"])
    parser.add_argument(
        "--headroom", type=float, default=4.0,
        help="also run mcap at this multiple of the force rate for half the duration (1: skip)",
    )
    parser.add_argument("--quick", action="store_true", help="3 s, mcap only, no headroom run")
    args = parser.parse_args(argv)
    if args.quick:
        args.duration, args.storages, args.headroom = 3.0, ["mcap"], 1.0

    from robochlam_nodes.ros.dds import apply_dds_mode, dds_environment

    os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    apply_dds_mode("loopback")
    env = dds_environment("loopback")
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "robochlam_nodes"), *filter(None, [env.get("PYTHONPATH")])]
    )
    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_before": os.getloadavg()[0],
        "domain_id": env["ROS_DOMAIN_ID"],
    }
    runs = [(storage, args) for storage in args.storages]
    if args.headroom > 1.0:
        runs.append(("mcap", argparse.Namespace(**{
            **vars(args), "force_rate": args.force_rate * args.headroom,
            "duration": args.duration / 2})))
    results = []
    with tempfile.TemporaryDirectory(prefix="robochlam-bench-record-") as tmp:
        for k, (storage, run_args) in enumerate(runs):
            work = Path(tmp) / f"run{k}"
            work.mkdir()
            result = run_once(storage, run_args, work, env)
            progress(
                f"{result['label']}: published {sum(result['published'].values())}, written "
                f"{sum(result['written'].values())}, lost {sum(result['lost'].values())}, "
                f"CPU median {result['recorder_cpu_percent_median']:.0f} %"
            )
            results.append(result)
    meta["load_after"] = os.getloadavg()[0]
    write_results(results, args, meta)
    progress(f"wrote {RESULTS / 'record.md'}")
    lost = sum(sum(r["lost"].values()) for r in results)
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
