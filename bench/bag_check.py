"""Bag check benchmark: the cost of the message digests on a 10-minute bag.

A synthetic recording at the rig's rates, written with the project's recorder (``BagRecorder``,
flush every 0.5 s of bag time, ``fsync`` on, as the recorder node writes): thrust/measured and
strain_gauge/reading at 1 kHz, actuator/joint_states and actuator/actuation at 100 Hz,
tail/shape/measured (50 points) at 30 Hz; ``--images`` adds camera/image_raw 320x240 mono8 at
5 fps. Per storage (mcap, sqlite3):

* **recording**: CPU time [us] per message of the whole write (BagRecorder, digests included)
  and of the digests alone (the same messages through ``DigestWriter``: CRC-32, the line, the
  buffered write, its flushes), i.e. the recording overhead of the sidecar;
* **checking**: wall and CPU time of ``check_bag`` with the sidecar (every message read and
  compared) and without it (structure, chunk CRCs, counts: the check before the sidecar
  existed), median of ``--repeats`` runs; and of one plain read of every message (what any
  reading tool pays anyway).

Writes bench/results/bag_check.{md,json,png}.

    python bench/bag_check.py [--minutes 10] [--repeats 3] [--storages mcap sqlite3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.bags.digests import SIDECAR_NAME, DigestWriter  # noqa: E402
from robochlam_nodes.bags.integrity import check_bag  # noqa: E402
from robochlam_nodes.bags.messages import header, make, serialize  # noqa: E402
from robochlam_nodes.bags.writer import BagRecorder  # noqa: E402

RESULTS = ROOT / "bench" / "results"
NS = "/robochlam"


def progress(msg: str) -> None:
    print(f"[bench bag_check {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _templates(images: bool) -> list[tuple[str, str, float, bytes]]:
    """(topic, type, rate [Hz], serialized template) of the recorded streams."""
    force = make("geometry_msgs/msg/Vector3", x=1.5e-3)
    wrench = make("geometry_msgs/msg/WrenchStamped", header=header(1.0, "swimmer_body"),
                  wrench=make("geometry_msgs/msg/Wrench", force=force))
    gauge = make("robochlam_msgs/msg/StrainGauge", header=header(1.0, "swimmer_body"),
                 voltage=0.01, force=1.5e-3, uncertainty=1e-5)
    joints = make("sensor_msgs/msg/JointState", header=header(1.0), name=["tail_base"],
                  position=np.array([0.3]), velocity=np.array([0.5]), effort=np.array([]))
    actuation = make("robochlam_msgs/msg/Actuation", header=header(1.0, "tail_base"),
                     amplitude=0.435, effective_amplitude=0.435, angular_frequency=1.31)
    s = np.linspace(0.0, 0.2, 50)
    shape = make("robochlam_msgs/msg/TailShape", header=header(1.0, "tail_base"),
                 source="camera", length=0.2, valid=True, confidence=0.9, s=s, x=s,
                 y=0.01 * np.sin(s * 20))
    out = [
        (f"{NS}/thrust/measured", "geometry_msgs/msg/WrenchStamped", 1000.0, serialize(wrench)),
        (f"{NS}/strain_gauge/reading", "robochlam_msgs/msg/StrainGauge", 1000.0,
         serialize(gauge)),
        (f"{NS}/actuator/joint_states", "sensor_msgs/msg/JointState", 100.0, serialize(joints)),
        (f"{NS}/actuator/actuation", "robochlam_msgs/msg/Actuation", 100.0,
         serialize(actuation)),
        (f"{NS}/tail/shape/measured", "robochlam_msgs/msg/TailShape", 30.0, serialize(shape)),
    ]
    if images:
        frame = make("sensor_msgs/msg/Image", header=header(1.0, "camera"), height=240,
                     width=320, encoding="mono8", step=320,
                     data=np.full(320 * 240, 170, np.uint8))
        out.append((f"{NS}/camera/image_raw", "sensor_msgs/msg/Image", 5.0, serialize(frame)))
    return out


def stream(minutes: float, images: bool) -> Iterator[tuple[str, int, bytes]]:
    """(topic, bag time [ns], bytes) in time order; each message's header stamp is its time."""
    topics = _templates(images)
    t0 = 1_800_000_000_000_000_000
    end = round(minutes * 60e9)
    periods = [round(1e9 / rate) for _, _, rate, _ in topics]
    nxt = [0] * len(topics)
    buffers = [bytearray(raw) for *_, raw in topics]
    while True:
        k = min(range(len(topics)), key=nxt.__getitem__)
        t = nxt[k]
        if t >= end:
            return
        nxt[k] += periods[k]
        stamp = t0 + t
        buf = buffers[k]
        struct.pack_into("<iI", buf, 4, stamp // 1_000_000_000, stamp % 1_000_000_000)
        yield topics[k][0], stamp, bytes(buf)


def _bag_clock() -> tuple[Callable[[], float], Callable[[int], None]]:
    """A clock that follows the bag time, so the recorder flushes every 0.5 s of it."""
    state = {"t": 0.0}

    def now() -> float:
        return state["t"]

    def set_ns(t_ns: int) -> None:
        state["t"] = t_ns * 1e-9

    return now, set_ns


def record(path: Path, storage: str, minutes: float, images: bool) -> dict[str, Any]:
    """Write the bag; CPU [s] of the whole write, of generating the stream, of the digests."""
    topics = _templates(images)
    now, set_ns = _bag_clock()
    count = 0
    cpu0 = time.process_time()
    with BagRecorder(path, storage=storage, clock=now) as bag:  # type: ignore[arg-type]
        for topic, msgtype, _, _ in topics:
            bag.add_topic(topic, msgtype)
        for topic, t_ns, raw in stream(minutes, images):
            set_ns(t_ns)
            bag.write(topic, t_ns, raw)
            count += 1
    write_cpu = time.process_time() - cpu0
    cpu0 = time.process_time()
    for _ in stream(minutes, images):
        pass
    gen_cpu = time.process_time() - cpu0
    # The digests alone: the same lines through DigestWriter, flushed (with fsync) every 0.5 s
    # of bag time as the recorder does.
    side = path.parent / f"{path.name}.digests-only"
    cpu0 = time.process_time()
    writer = DigestWriter(side)
    for topic, msgtype, _, _ in topics:
        writer.add_topic(topic, msgtype, "", [])
    last = 0
    for topic, t_ns, raw in stream(minutes, images):
        writer.add(topic, t_ns, raw)
        if t_ns - last >= 500_000_000:
            writer.flush(sync=True)
            last = t_ns
    writer.close()
    digest_cpu = time.process_time() - cpu0 - gen_cpu
    side.unlink()
    size = sum(p.stat().st_size for p in path.iterdir() if p.name != SIDECAR_NAME)
    return {
        "messages": count,
        "bag_mb": round(size / 1e6, 1),
        "sidecar_mb": round((path / SIDECAR_NAME).stat().st_size / 1e6, 2),
        "record_cpu_us_per_message": round((write_cpu - gen_cpu) / count * 1e6, 2),
        "digest_cpu_us_per_message": round(max(digest_cpu, 0.0) / count * 1e6, 2),
    }


def _timed(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), result


def _read_all(path: Path) -> int:
    from rosbags.rosbag2 import Reader

    n = 0
    with Reader(path) as reader:
        for _ in reader.messages():
            n += 1
    return n


def check_costs(path: Path, repeats: int) -> dict[str, Any]:
    """check_bag with and without the sidecar, and one plain read of every message."""
    wall_with, cpu_with, integrity = _timed(lambda: check_bag(path), repeats)
    assert integrity.ok and integrity.verification == "digests", integrity.describe()
    wall_read, cpu_read, n = _timed(lambda: _read_all(path), repeats)
    bare = path.with_name(path.name + "-bare")
    shutil.copytree(path, bare)
    (bare / SIDECAR_NAME).unlink()
    wall_without, cpu_without, plain = _timed(lambda: check_bag(bare), repeats)
    assert plain.ok, plain.describe()
    shutil.rmtree(bare)
    return {
        "check_with_sidecar_s": round(wall_with, 2), "check_with_sidecar_cpu_s": round(cpu_with, 2),
        "check_without_sidecar_s": round(wall_without, 2),
        "check_without_sidecar_cpu_s": round(cpu_without, 2),
        "plain_read_s": round(wall_read, 2), "plain_read_cpu_s": round(cpu_read, 2),
        "verification_without_sidecar": plain.verification, "read_messages": n,
    }


def write_results(results: dict[str, Any]) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bag_check.json").write_text(json.dumps(results, indent=2) + "\n")
    rows = results["rows"]
    lines = [
        "# Bag check: the cost of the message digests",
        "",
        f"A {results['minutes']:g}-minute synthetic recording at rig rates ({results['streams']}), "
        f"written with BagRecorder (flush and fsync every 0.5 s of bag time). Measured "
        f"{results['date']} on {results['machine']}, load average {results['load_average']} "
        f"(start) / {results['load_average_end']} (end), a machine shared with other jobs; "
        f"median of {results['repeats']} checks. Command: `{results['command']}`.",
        "",
        "| storage | messages | bag [MB] | sidecar [MB] | record CPU [us/msg] | digests CPU "
        "[us/msg] | digests share | check with sidecar [s] | check without [s] | plain read "
        "[s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        share = r["digest_cpu_us_per_message"] / r["record_cpu_us_per_message"]
        lines.append(
            f"| {r['storage']} | {r['messages']} | {r['bag_mb']} | {r['sidecar_mb']} | "
            f"{r['record_cpu_us_per_message']} | {r['digest_cpu_us_per_message']} | "
            f"{share:.0%} | {r['check_with_sidecar_s']} ({r['check_with_sidecar_cpu_s']} CPU) | "
            f"{r['check_without_sidecar_s']} ({r['check_without_sidecar_cpu_s']} CPU) | "
            f"{r['plain_read_s']} ({r['plain_read_cpu_s']} CPU) |")
    rate = rows[0]["messages"] / (results["minutes"] * 60.0) if rows else 0.0
    lines += [""]
    for r in rows:
        verify_us = r["check_with_sidecar_cpu_s"] / r["messages"] * 1e6
        lines.append(
            f"* {r['storage']}: writing the digests costs {r['digest_cpu_us_per_message']} us "
            f"of CPU per message, {r['digest_cpu_us_per_message'] * rate / 1e4:.2f} % of a core "
            f"at the recording's {rate:.0f} messages/s; checking every message costs "
            f"{verify_us:.1f} us of CPU per message, {r['check_with_sidecar_cpu_s']} s of CPU "
            f"for the {results['minutes']:g}-minute bag ({r['check_without_sidecar_cpu_s']} s "
            "without the sidecar). The sidecar is "
            f"{r['sidecar_mb'] / r['bag_mb']:.0%} of the bag's size here (31 B per message: "
            "much less beside images).")
    lines += [
        "* Wall times are those of a machine at the load average above: the CPU times are the "
        "cost.",
        "* *record CPU*: the recorder's CPU per message (BagRecorder.write with the digests, "
        "the stream's generation subtracted); *digests CPU*: the same messages through "
        "DigestWriter alone (CRC-32, the line, buffered writes, a flush with fsync every 0.5 s).",
        "* *check with sidecar*: `check_bag` reading every message and comparing it with its "
        "digest (what analyze, fit, track, replay and repair now do first); *check without*: the "
        "same bag without its sidecar (structure, chunk CRCs, counts; an sqlite3 bag then reads "
        "as `unverifiable`); *plain read*: one rosbags pass over every message, which each tool "
        "pays anyway to read the bag.",
        "",
    ]
    (RESULTS / "bag_check.md").write_text("\n".join(lines))
    _chart(results)


def _chart(results: dict[str, Any]) -> None:
    from matplotlib.figure import Figure

    rows = results["rows"]
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    left, right = fig.subplots(1, 2)
    names = [r["storage"] for r in rows]
    x = np.arange(len(rows))
    left.bar(x - 0.2, [r["record_cpu_us_per_message"] for r in rows], 0.4, label="recording")
    left.bar(x + 0.2, [r["digest_cpu_us_per_message"] for r in rows], 0.4, label="of which digests")
    left.set_xticks(x, names)
    left.set_ylabel("CPU per message [us]")
    left.set_title("recording overhead")
    left.legend(fontsize=8)
    w = 0.27
    right.bar(x - w, [r["check_without_sidecar_s"] for r in rows], w, label="check without sidecar")
    right.bar(x, [r["check_with_sidecar_s"] for r in rows], w, label="check with sidecar")
    right.bar(x + w, [r["plain_read_s"] for r in rows], w, label="plain read")
    right.set_xticks(x, names)
    right.set_ylabel(f"wall time for {results['minutes']:g} min of bag [s]")
    right.set_title("checking")
    right.legend(fontsize=8)
    fig.savefig(RESULTS / "bag_check.png", dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: rebuild bag_check.md/png from bag_check.json")
    parser.add_argument("--minutes", type=float, default=10.0, help="bag span [min]")
    parser.add_argument("--repeats", type=int, default=3, help="checks per bag (median)")
    parser.add_argument("--storages", nargs="+", default=["mcap", "sqlite3"],
                        choices=["mcap", "sqlite3"])
    parser.add_argument("--images", action="store_true", help="add 320x240 images at 5 fps")
    parser.add_argument("--quick", action="store_true", help="1 minute, 1 repeat")
    args = parser.parse_args(argv)
    if args.table_only:
        write_results(json.loads((RESULTS / "bag_check.json").read_text()))
        return 0
    if args.quick:
        args.minutes, args.repeats = 1.0, 1
    if not 0.05 <= args.minutes <= 120.0 or not 1 <= args.repeats <= 20:
        parser.error("--minutes must be in [0.05, 120], --repeats in [1, 20]")
    given = sys.argv[1:] if argv is None else argv
    command = " ".join(["python bench/bag_check.py", *given])
    streams = ", ".join(f"{t.split('/', 2)[2]} {rate:g} Hz"
                        for t, _, rate, _ in _templates(args.images))
    results: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": ", ".join(f"{x:.1f}" for x in os.getloadavg()),
        "minutes": args.minutes, "repeats": args.repeats, "streams": streams,
        "command": command, "rows": [],
    }
    with tempfile.TemporaryDirectory(prefix="robochlam-bagcheck-") as tmp:
        for storage in args.storages:
            bag = Path(tmp) / storage
            progress(f"recording {args.minutes:g} min ({storage})")
            row: dict[str, Any] = {"storage": storage, **record(bag, storage, args.minutes,
                                                                args.images)}
            progress(f"checking {row['messages']} messages ({storage})")
            row.update(check_costs(bag, args.repeats))
            results["rows"].append(row)
            shutil.rmtree(bag)
    results["load_average_end"] = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    write_results(results)
    progress(f"wrote {RESULTS / 'bag_check.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
