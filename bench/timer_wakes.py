"""Timer wakes: the CPU one tick of an rclpy timer costs, against a Python thread's tick.

Each case is a fresh process with one node that does nothing but tick at ``rate`` Hz, spun the
way the graph spins its nodes (``robochlam_nodes.ros.compose.make_executor`` and slices of
``spin_until_future_complete``), or a plain thread waiting on ``threading.Event.wait`` (the
ADC reader's and the rig's own loops). Measured per case: the process's CPU (utime + stime over
the window) in % of one core, and the CPU per tick beyond the process's 1 Hz floor [us]
(``(cpu(rate) - cpu(1 Hz)) / (rate - 1)``). The graph's queued inputs are taken on timers:
this is the price of each take-timer wake, whatever the take finds.

Writes bench/results/timer_wakes.{md,json,png}.

    python bench/timer_wakes.py [--window 8] [--rates 1 20 200]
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
KINDS = ("events", "single", "thread")

CHILD = """
import sys, threading, time
kind, rate = sys.argv[1], float(sys.argv[2])
ticks = [0]
def tick():
    ticks[0] += 1
if kind == "thread":
    stop = threading.Event()
    period, t0, n = 1.0 / rate, time.monotonic(), 0
    print("ready", flush=True)
    while not stop.wait(max(0.0, t0 + n * period - time.monotonic())):
        tick()
        n += 1
else:
    import rclpy
    from rclpy.task import Future
    from robochlam_nodes.ros.compose import make_executor
    rclpy.init()
    node = rclpy.create_node("bench_timer")
    node.create_timer(1.0 / rate, tick)
    executor = make_executor(kind)
    executor.add_node(node)
    never = Future()
    print("ready", flush=True)
    while True:
        executor.spin_until_future_complete(never, timeout_sec=0.2)
"""


def progress(msg: str) -> None:
    print(f"[timer_wakes] {msg}", file=sys.stderr, flush=True)


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(kind: str, rate: float, window_s: float) -> float:
    """CPU of one ticking process [% of one core] over ``window_s`` after a settling second."""
    from robochlam_nodes.ros.dds import dds_environment

    env = dds_environment("loopback")  # confined to this machine, as the graph is
    env.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    with subprocess.Popen([sys.executable, "-c", CHILD, kind, str(rate)], env=env,
                          stdout=subprocess.PIPE, text=True) as child:
        try:
            assert child.stdout is not None
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError(f"the {kind} child did not start")
            time.sleep(1.0)
            a, t = cpu_seconds(child.pid), time.monotonic()
            time.sleep(window_s)
            return (cpu_seconds(child.pid) - a) / (time.monotonic() - t) * 100.0
        finally:
            child.kill()
            child.wait(timeout=10)


def markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        "# Timer wakes: CPU per tick of an rclpy timer and of a Python thread",
        "",
        f"`python bench/timer_wakes.py` ({meta['date']}, {meta['machine']}, load average "
        f"{meta['load_before']:.2f} before, {meta['load_after']:.2f} after; window "
        f"{meta['window_s']:g} s per case, one run). A fresh process per case ticks a no-op "
        "at the rate, spun as the graph spins its nodes; *per tick* is the CPU beyond the "
        "1 Hz case divided by the extra ticks.",
        "",
        "| how | rate [Hz] | CPU [% core] | per tick [us] |",
        "|---|---:|---:|---:|",
    ]
    for r in rows:
        per = "-" if r["per_tick_us"] is None else f"{r['per_tick_us']:.0f}"
        lines.append(f"| {r['kind']} | {r['rate_hz']:g} | {r['cpu_pct']:.2f} | {per} |")
    lines += ["", "![CPU per tick](timer_wakes.png)", ""]
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for kind in KINDS:
        mine = [r for r in rows if r["kind"] == kind]
        ax.plot([r["rate_hz"] for r in mine], [r["cpu_pct"] for r in mine], "o-", label=kind)
    ax.set_xscale("log")
    ax.set_xlabel("tick rate [Hz]")
    ax.set_ylabel("process CPU [% of one core]")
    ax.set_title("A no-op tick: rclpy executors' timers vs a thread")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=8.0, help="window per case [s]")
    parser.add_argument("--rates", type=float, nargs="+", default=[1.0, 20.0, 200.0])
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    rates = sorted(set(args.rates) | {1.0})
    load_before = os.getloadavg()[0]
    rows = []
    for kind in KINDS:
        floor = None
        for rate in rates:
            progress(f"{kind} at {rate:g} Hz ({args.window:g} s)")
            cpu = measure(kind, rate, args.window)
            floor = cpu if rate == 1.0 else floor
            per = None if rate == 1.0 or floor is None else (
                (cpu - floor) / 100.0 / (rate - 1.0) * 1e6)
            rows.append({"kind": kind, "rate_hz": rate, "cpu_pct": cpu, "per_tick_us": per})
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{os.cpu_count()} CPUs, Python {platform.python_version()}",
            "load_before": load_before, "load_after": os.getloadavg()[0],
            "window_s": args.window}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "timer_wakes.json").write_text(json.dumps({"meta": meta, "rows": rows},
                                                          indent=2) + "\n")
    (args.out / "timer_wakes.md").write_text(markdown(rows, meta))
    plot(rows, args.out / "timer_wakes.png")
    progress(f"wrote {args.out / 'timer_wakes.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
