"""Foxglove gate benchmark: what the subprotocol gate in front of foxglove-sdk costs.

The view bridge's Foxglove server is foxglove-sdk behind a
:class:`~robochlam_nodes.view.subprotocol_gate.SubprotocolGate` that maps
``foxglove.websocket.v1`` to the SDK's name and then copies every byte. This measures that copy
on the bridge's heaviest stream: ``thrust/measured`` WrenchStamped CDR messages at 1 kHz, logged
in batches of ``--batch`` (the bridge drains DDS in batches too), plus ``--jpeg-hz`` frames of
``--jpeg-bytes`` (the compressed camera), to one client in another process. Phases of
``--duration`` seconds:

1. ``SDK alone``: foxglove-sdk's server with the bridge's settings, no gate (the "before": a
   ``foxglove.sdk.v1`` client, the only kind it accepts);
2. ``gate, foxglove.sdk.v1 client``;
3. ``gate, foxglove.websocket.v1 client`` (the clients the gate exists for);

``--rounds`` times, interleaved, so that the shared machine's load moves all phases alike.

Per phase: this process's CPU (utime + stime over the phase, % of one core: the logging loop,
the SDK's threads and the gate's), the messages per second the client received, and the delay
from ``log`` to the client's ``recv`` (same host clock; median and 99th percentile).

Writes bench/results/foxglove_gate.{md,json,png}.

    python bench/foxglove_gate.py [--duration 12] [--rounds 3] [--batch 0.01]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
sys.path.insert(0, str(ROOT / "tests"))  # the tests' protocol client

RESULTS = ROOT / "bench" / "results"
THRUST = "/robochlam/thrust/measured"
COMPRESSED = "/robochlam/camera/image_raw/compressed"
WRENCH = "geometry_msgs/msg/WrenchStamped"
JPEG = "sensor_msgs/msg/CompressedImage"


def progress(msg: str) -> None:
    print(f"[bench foxglove_gate {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr,
          flush=True)


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class _SdkAlone:
    """foxglove-sdk's server with the bridge's settings and no gate (what the bridge was)."""

    def __init__(self, backlog: int) -> None:
        import foxglove
        from foxglove import Channel, Context, Schema
        from foxglove.websocket import Capability

        from robochlam_nodes.view.schemas import CDR, ROS2MSG, message_definition

        self._context = Context()
        self._server = foxglove.start_server(
            name="robochlam", host="127.0.0.1", port=0, capabilities=[Capability.Services],
            supported_encodings=[CDR], context=self._context, message_backlog_size=backlog)
        self._channels = {
            topic: Channel(topic, schema=Schema(name=msgtype, encoding=ROS2MSG,
                                                data=message_definition(msgtype).encode()),
                           message_encoding=CDR, context=self._context)
            for topic, msgtype in ((THRUST, WRENCH), (COMPRESSED, JPEG))}
        self.url = f"ws://127.0.0.1:{self._server.port}"

    def log(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        self._channels[topic].log(payload, log_time=log_time_ns)

    def stop(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self._server.stop()


class _Gated:
    """The bridge's server as it is: the SDK behind the gate."""

    def __init__(self, backlog: int) -> None:
        from robochlam_nodes.view.foxglove_bridge import FoxgloveBridge, FoxgloveConfig
        from robochlam_nodes.view.schemas import message_definition

        self._bridge = FoxgloveBridge(FoxgloveConfig(port=0, backlog=backlog))
        for topic, msgtype in ((THRUST, WRENCH), (COMPRESSED, JPEG)):
            self._bridge.add_topic(topic, msgtype, message_definition(msgtype))
        self.url = self._bridge.url

    def log(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        self._bridge.log(topic, payload, log_time_ns)

    def stop(self) -> None:
        self._bridge.stop()


def client_main(url: str, subprotocol: str, duration_s: float) -> int:
    """The client process: subscribe to both topics, count and time messages, print JSON."""
    from foxglove_client import FoxgloveClient

    delays: dict[str, list[float]] = {THRUST: [], COMPRESSED: []}
    with FoxgloveClient(url, subprotocols=[subprotocol]) as client:
        chosen = client.subprotocol
        client.wait_for_channels([THRUST, COMPRESSED], 20)
        client.subscribe([THRUST, COMPRESSED])
        print(json.dumps({"event": "subscribed"}), flush=True)
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            if not client.read_frame(0.2):
                continue
            now_ns = time.time_ns()
            for message in client.pending:
                delays[message.topic].append((now_ns - message.log_time_ns) * 1e-6)
            client.pending.clear()
    print(json.dumps({"event": "done", "subprotocol": chosen, "delays_ms": delays}), flush=True)
    return 0


def _payloads(jpeg_bytes: int) -> tuple[bytes, bytes]:
    from robochlam_nodes.bags.messages import header, make, serialize

    wrench = serialize(make(WRENCH, header=header(1.0, "swimmer_body")))
    jpeg = serialize(make(JPEG, header=header(1.0, "camera"), format="jpeg",
                          data=np.zeros(jpeg_bytes, np.uint8)))
    return wrench, jpeg


def phase(label: str, server: _SdkAlone | _Gated, subprotocol: str, args: argparse.Namespace
          ) -> dict:
    """One phase: the client subscribes, this process logs for ``--duration`` seconds."""
    wrench, jpeg = _payloads(args.jpeg_bytes)
    client = subprocess.Popen(
        [sys.executable, __file__, "--client", server.url, subprotocol,
         str(args.duration + 1.0)], stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout is not None
        line = client.stdout.readline()  # bounded: the client's own waits are bounded
        if json.loads(line or "{}").get("event") != "subscribed":
            raise RuntimeError(f"{label}: the client did not subscribe ({line!r})")
        time.sleep(0.5)  # the subscription reaches the server
        stop = threading.Event()
        sent = {THRUST: 0, COMPRESSED: 0}

        def log_loop() -> None:
            start = time.monotonic()
            k = 0
            while not stop.is_set():
                due = int((time.monotonic() - start) * 1000.0)  # 1 kHz samples due by now
                for _ in range(k, due):
                    server.log(THRUST, wrench, time.time_ns())
                sent[THRUST], k = due, due
                if args.jpeg_hz > 0 and sent[COMPRESSED] < (time.monotonic() - start) * \
                        args.jpeg_hz:
                    server.log(COMPRESSED, jpeg, time.time_ns())
                    sent[COMPRESSED] += 1
                time.sleep(args.batch)

        cpu0, wall0 = _cpu_s(), time.monotonic()
        logger = threading.Thread(target=log_loop, name="bench-log")
        logger.start()
        time.sleep(args.duration)
        stop.set()
        logger.join(10)
        cpu = (_cpu_s() - cpu0) / (time.monotonic() - wall0)
        out, _ = client.communicate(timeout=args.duration + 60)
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(10)
    done = json.loads(out.strip().splitlines()[-1])
    row: dict = {"phase": label, "subprotocol": done["subprotocol"], "cpu_percent": 100 * cpu,
                 "sent": sent}
    for topic, key in ((THRUST, "thrust"), (COMPRESSED, "jpeg")):
        delays = sorted(done["delays_ms"][topic])
        row[f"{key}_received_per_s"] = len(delays) / args.duration
        row[f"{key}_delay_median_ms"] = statistics.median(delays) if delays else None
        row[f"{key}_delay_p99_ms"] = delays[int(0.99 * (len(delays) - 1))] if delays else None
    progress(f"{label}: CPU {row['cpu_percent']:.1f} %, thrust {row['thrust_received_per_s']:.0f}"
             f"/s, delay median {row['thrust_delay_median_ms']:.2f} ms")
    return row


PHASES = (
    ("SDK alone", _SdkAlone, "foxglove.sdk.v1"),
    ("gate, foxglove.sdk.v1 client", _Gated, "foxglove.sdk.v1"),
    ("gate, foxglove.websocket.v1 client", _Gated, "foxglove.websocket.v1"),
)


def write_results(result: dict, folder: Path) -> None:
    """bench/results/foxglove_gate.{json,md,png}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "foxglove_gate.json").write_text(json.dumps(result, indent=2) + "\n")
    rows = result["rows"]
    lines = [
        "# Foxglove gate benchmark: the cost of accepting both subprotocol names",
        "",
        f"`python bench/foxglove_gate.py` (or `robochlam bench foxglove_gate`), {result['date']}, "
        f"commit {result['commit']}; {result['rounds']} rounds of the three phases interleaved, "
        f"{result['duration_s']:g} s each (the table: medians over the rounds); thrust 1 kHz "
        f"logged every {1000 * result['batch_s']:g} ms plus {result['jpeg_hz']:g} JPEG frames/s of "
        f"{result['jpeg_bytes'] // 1000} kB, one client in another process; load average "
        f"{result['load'][0]:.1f} at the start, {result['load'][1]:.1f} at the end on "
        f"{result['cpus']} cores (CPU figures are upper bounds on a shared machine).",
        "",
        "| phase | client got | server process CPU [% of a core] (range) | thrust received [/s] | "
        "thrust delay median [ms] | thrust delay p99 [ms] | JPEG received [/s] | "
        "JPEG delay median [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['phase']} | {r['subprotocol']} | {r['cpu_percent']:.1f} "
            f"({r['cpu_percent_range'][0]:.1f}-{r['cpu_percent_range'][1]:.1f}) | "
            f"{r['thrust_received_per_s']:.0f} | {r['thrust_delay_median_ms']:.2f} | "
            f"{r['thrust_delay_p99_ms']:.2f} | {r['jpeg_received_per_s']:.1f} | "
            f"{r['jpeg_delay_median_ms']:.2f} |")
    lines += ["", "CPU is this process's: the logging loop (the same in every phase), the SDK's "
              "threads and, behind the gate, its two copying threads. The delay is from `log` "
              "to the client's `recv` on the same host clock.", ""]
    (folder / "foxglove_gate.md").write_text("\n".join(lines))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    names = [r["phase"].replace(", ", "\n").replace(" client", "").replace("foxglove.", "")
             for r in rows]
    axes[0].bar(names, [r["cpu_percent"] for r in rows], color="tab:blue")
    axes[0].set_ylabel("server process CPU [% of a core]")
    axes[1].bar(names, [r["thrust_delay_median_ms"] for r in rows], color="tab:orange",
                label="median")
    axes[1].scatter(names, [r["thrust_delay_p99_ms"] for r in rows], color="k", marker="_",
                    s=400, label="p99")
    axes[1].set_ylabel("thrust delay log -> client [ms]")
    axes[1].legend()
    for ax in axes:
        ax.tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    fig.savefig(folder / "foxglove_gate.png", dpi=110)
    plt.close(fig)


def _commit() -> str:
    done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, timeout=10)
    return done.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--client"]:
        return client_main(argv[1], argv[2], float(argv[3]))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=12.0, help="per phase [s]")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of the three phases")
    parser.add_argument("--batch", type=float, default=0.01, help="logging period [s]")
    parser.add_argument("--jpeg-hz", type=float, default=15.0, help="JPEG frames per second")
    parser.add_argument("--jpeg-bytes", type=int, default=40_000, help="JPEG frame size [B]")
    parser.add_argument("--backlog", type=int, default=256, help="per-client backlog")
    parser.add_argument("--results", type=Path, default=RESULTS, help="output folder")
    args = parser.parse_args(argv)
    if not (1.0 <= args.duration <= 600.0 and 1 <= args.rounds <= 20 and 1e-3 <= args.batch <= 0.1
            and 0.0 <= args.jpeg_hz <= 60.0 and 0 <= args.jpeg_bytes <= 10_000_000):
        parser.error("--duration 1..600 s, --rounds 1..20, --batch 1..100 ms, --jpeg-hz 0..60, "
                     "--jpeg-bytes 0..10 MB")
    load = [os.getloadavg()[0]]
    runs = []
    for round_ in range(args.rounds):  # interleaved, so that the machine's load moves all alike
        for label, make, subprotocol in PHASES:
            server = make(args.backlog)
            try:
                runs.append({"round": round_, **phase(label, server, subprotocol, args)})
            finally:
                server.stop()
    load.append(os.getloadavg()[0])
    rows = []
    for label, _, _ in PHASES:
        mine = [r for r in runs if r["phase"] == label]
        row = {key: statistics.median(r[key] for r in mine) for key in mine[0]
               if key not in ("phase", "subprotocol", "sent", "round")}
        rows.append({"phase": label, "subprotocol": mine[0]["subprotocol"],
                     "cpu_percent_range": [min(r["cpu_percent"] for r in mine),
                                           max(r["cpu_percent"] for r in mine)], **row})
    result = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "commit": _commit(),
              "duration_s": args.duration, "rounds": args.rounds, "batch_s": args.batch,
              "jpeg_hz": args.jpeg_hz, "jpeg_bytes": args.jpeg_bytes, "load": load,
              "cpus": os.cpu_count(), "machine": platform.machine(), "rows": rows, "runs": runs}
    write_results(result, args.results)
    progress(f"wrote {args.results / 'foxglove_gate.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
