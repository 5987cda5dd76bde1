"""Model node benchmark: the cost of one actuation message, against the 100 Hz it must follow.

The model node runs in this process (rclpy, one private context, loopback DDS); its actuation
callback is called directly with pre-built robochlam_msgs/Actuation messages at successive
phases (after the prediction for the scene is in place), so the measured time is the node's own
work per message: the instantaneous thrust at the phase, the WrenchStamped publish, and at
``prediction_rate_hz`` the ThrustPrediction and the predicted TailShape. Reported: the median
and the 99th percentile per message, the messages per second one core sustains, and the share of
a core that 100 Hz takes, for each method.

Writes bench/results/model_node.{md,json,png}.

    python bench/model_node.py [--messages 3000]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

RESULTS = ROOT / "bench" / "results"


def progress(msg: str) -> None:
    print(f"[bench model_node {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def run_case(method: str, amplitude: float, n: int) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from robochlam_msgs.msg import Actuation as ActuationMsg
    from robochlam_nodes.nodes.model_node import ModelNode
    from robochlam_nodes.ros.dds import apply_dds_mode

    apply_dds_mode("loopback")
    context = Context()
    rclpy.init(context=context)
    node = ModelNode(context=context, parameter_overrides=[Parameter("method", value=method)])
    try:
        omega = 1.31

        def message(k: int) -> ActuationMsg:
            t = 100.0 + k / 100.0
            phase = (omega * k / 100.0) % (2 * math.pi)
            msg = ActuationMsg(amplitude=amplitude, effective_amplitude=amplitude,
                               angular_frequency=omega, phase=phase,
                               base_angle=amplitude * math.sin(phase),
                               state=ActuationMsg.STATE_RUNNING)
            msg.header.stamp.sec = int(t)
            msg.header.stamp.nanosec = round((t % 1) * 1e9) % 1_000_000_000
            return msg

        node._on_actuation(message(0))  # the first message computes the prediction
        deadline = time.monotonic() + 60
        while node._pending is not None and time.monotonic() < deadline:
            time.sleep(0.01)
            node._adopt_finished()
        chosen = node.prediction.method if node.prediction is not None else "none"
        msgs = [message(k) for k in range(1, n + 1)]
        times = np.empty(n)
        for k, msg in enumerate(msgs):
            start = time.perf_counter()
            node._on_actuation(msg)
            times[k] = time.perf_counter() - start
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    median = float(np.median(times))
    return {
        "method": method,
        "amplitude_rad": amplitude,
        "prediction_method": chosen,
        "median_us": median * 1e6,
        "p99_us": float(np.percentile(times, 99)) * 1e6,
        "messages_per_s": 1.0 / median,
        "mean_us": float(np.mean(times)) * 1e6,
        # 100 messages per second times the mean cost (the mean includes the 10 Hz records).
        "core_share_at_100hz": 100 * float(np.mean(times)) * 100,
    }


def main(argv: list[str] | None = None) -> int:
    """Measure and write bench/results/model_node.*."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=3000)
    args = parser.parse_args(argv)
    cases = [("linear", 0.435), ("auto", 0.435), ("auto", 0.814), ("nonlinear", 0.814)]
    rows = []
    for method, amplitude in cases:
        progress(f"{method} at a0 = {amplitude}")
        rows.append(run_case(method, amplitude, args.messages))
    load = os.getloadavg()[0]
    date = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "model_node.json").write_text(json.dumps({"date_utc": date, "load_average": load,
                                                         "rows": rows}, indent=2))
    lines = [
        "# Model node: cost per actuation message",
        "",
        f"{args.messages} actuation messages at 100 Hz phases of the paper tail (omega = 1.31 "
        f"rad/s, calL = 2.20), the node's callback timed in-process; {date} UTC, load average "
        f"{load:.2f}. Command: `python bench/model_node.py`. The rig publishes 100 Hz.",
        "",
        "| method | a0 [rad] | prediction used | median [us] | mean [us] | p99 [us] |"
        " messages/s on one core (1 / median) | share of a core at 100 Hz [%] |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['method']} | {r['amplitude_rad']} | {r['prediction_method']} | "
                     f"{r['median_us']:.0f} | {r['mean_us']:.0f} | {r['p99_us']:.0f} | "
                     f"{r['messages_per_s']:.0f} | "
                     f"{r['core_share_at_100hz']:.2f} |")
    (RESULTS / "model_node.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    labels = [f"{r['method']}, a0={r['amplitude_rad']}" for r in rows]
    ax.barh(labels, [r["messages_per_s"] for r in rows], color="tab:green")
    ax.axvline(100, color="r", lw=1, label="100 Hz (the rig)")
    ax.set_xscale("log")
    ax.set_xlabel("actuation messages per second on one core (log)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(RESULTS / "model_node.png", dpi=110)
    print((RESULTS / "model_node.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
