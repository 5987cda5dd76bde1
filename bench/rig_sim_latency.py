"""Closed-loop latency on the firmware in simavr (robochlam rig-sim's devices), two paths:

* **motor**: ``actuator/start`` called -> the motor firmware's PWM on (duty != 0, read by its
  harness from the Timer1 registers) -> the first encoder count -> the first
  actuator/joint_states off the rest angle. The actuator node runs in its own process on the
  motor harness's pty (rig-sim's rig file, ``ramp_time_s: 0``); each cycle is a start, the
  crank turning, an ``actuator/emergency_stop`` and a second at rest.
* **gauge**: a bridge-voltage step written to the gauge harness's input -> the reception of
  the first thrust/measured past the step's middle (the harness reads its input every 0.5 ms
  of simulated time, the firmware samples at 1 kHz and sends at 500000 baud, the node
  publishes each sample as it reads it). The strain-gauge node runs in its own process on the
  gauge harness's pty; steps of 10 mN every 0.2 s. (The sample's header stamp is no measure
  here: it is the firmware's clock mapped by the node's smallest-offset rule, which a harness
  that gave up lag leaves behind the host clock by that lag.)

Harness records carry simulated time; they are put on the host clock by the smallest
(receive - simulated) offset of the harness's standard output (1 ms records), which is at most
the pipe's delay late. Every time is the host's system clock (the ROS clock, DDS reception
stamps). Results: bench/results/rig_sim_latency.{json,md}; a run replaces the rows of its
``--label``.

    python bench/rig_sim_latency.py [--label after] [--cycles 15] [--steps 50]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
RESULTS = ROOT / "bench" / "results"


def progress(msg: str) -> None:
    print(f"[bench rig_sim_latency {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr,
          flush=True)


class Harness:
    """A harness process whose standard output lines are kept with their reception time [ns]."""

    def __init__(self, argv: list[str], stdin: bool = False, trace_ms: float = 1.0) -> None:
        self.trace_ms = trace_ms
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      stdin=subprocess.PIPE if stdin else subprocess.DEVNULL)
        self.lines: list[tuple[int, str]] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 30
        while not any(line.startswith("pty ") for _, line in list(self.lines)):
            if time.monotonic() > deadline or self.popen.poll() is not None:
                raise RuntimeError(f"harness {argv[0]} did not start: {self.lines}")
            time.sleep(0.02)

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for raw in self.popen.stdout:
            self.lines.append((time.time_ns(), raw.decode(errors="replace")))

    def shaft(self) -> np.ndarray:
        """Shaft records on the host clock: columns host_ns, speed, duty, counts."""
        from robochlam_nodes.devices.rig_sim import parse_shaft

        rows = [(ns, r) for ns, line in list(self.lines) if (r := parse_shaft(line)) is not None]
        recv = np.array([ns for ns, _ in rows], dtype=np.int64)
        sim = np.array([round(r[0] * 1e9) for _, r in rows], dtype=np.int64)
        # A harness that falls behind gives the lag up, so the offset only grows: the smallest
        # offset of the next 0.2 s of records is at least the true one and at most the
        # smallest pipe delay among them late.
        offset = recv - sim
        window = max(1, int(0.2 / (1e-3 * self.trace_ms)))
        ahead = np.lib.stride_tricks.sliding_window_view(
            np.concatenate([offset, np.full(window - 1, offset[-1])]), window)
        host = sim + ahead.min(axis=1)
        return np.column_stack([host, [r[2] for _, r in rows], [r[3] for _, r in rows],
                                [r[4] for _, r in rows]])

    def stop(self) -> None:
        self.popen.terminate()
        try:
            self.popen.wait(10)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(10)
        self._thread.join(5)


class Poller:
    """Takes raw messages of some subscriptions as they arrive: (reception ns, raw bytes)."""

    def __init__(self, subscriptions: dict) -> None:
        self.subs = subscriptions
        self.got: dict[str, list[tuple[int, bytes]]] = {name: [] for name in subscriptions}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for name, sub in self.subs.items():
                with sub.handle:
                    while (item := sub.handle.take_message(sub.msg_type, True)) is not None:
                        self.got[name].append((int(item[1]["received_timestamp"]), item[0]))
            time.sleep(0.0005)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def _node(module: str, params: list[Path], env: dict) -> subprocess.Popen:
    argv = [sys.executable, "-m", "robochlam_nodes.ros.node_process", module, "--ros-args"]
    for p in params:
        argv += ["--params-file", str(p)]
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop_node(proc: subprocess.Popen) -> None:
    proc.send_signal(2)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms, dtype=float)
    return {"n": int(a.size), "median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def measure(cycles: int, steps: int) -> dict:
    """The latencies [ms] of both paths, one fresh pair of harnesses."""
    import rclpy
    import yaml
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from robochlam_nodes.cli.run import rig_parameters
    from robochlam_nodes.devices import rig_sim
    from robochlam_nodes.paths import config_file
    from robochlam_nodes.rig.config import load_rig_config
    from robochlam_nodes.ros.dds import dds_environment

    rig_sim.build_firmware(ROOT / "firmware")
    build = ROOT / "firmware" / "build"
    work = Path(tempfile.mkdtemp(prefix="rig_sim_latency_"))
    config = rig_sim.RigSimConfig(step_ms=1.0)
    rig_file = rig_sim.write_rig_files(config, work)
    commands = rig_sim.firmware_commands(config, build, work)
    values = rig_parameters(load_rig_config(rig_file))
    values["actuator"]["ramp_time_s"] = 0.0
    params = work / "params.yaml"
    params.write_text(yaml.safe_dump({f"/robochlam/{node}": {"ros__parameters": v}
                                      for node, v in values.items()
                                      if node in ("actuator", "strain_gauge")}))
    env = {**os.environ, **dds_environment("loopback")}
    os.environ.update(dds_environment("loopback"))
    motor = Harness(commands["motor"])
    gauge = Harness(commands["gauge"], stdin=True)
    assert gauge.popen.stdin is not None
    gauge.popen.stdin.write(f"{config.bridge_offset_uv}\n".encode())
    gauge.popen.stdin.flush()
    defaults = config_file("robochlam.yaml")
    nodes = [_node("robochlam_nodes.nodes.actuator_node", [defaults, params], env),
             _node("robochlam_nodes.nodes.strain_gauge_node", [defaults, params], env)]
    context = rclpy.Context()
    rclpy.init(context=context)
    meter = rclpy.create_node("bench_rig_sim_latency", context=context)
    clients = rclpy.create_node("bench_rig_sim_clients", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(clients)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.BEST_EFFORT)
    poller = Poller({
        "thrust": meter.create_subscription(WrenchStamped, "/robochlam/thrust/measured",
                                            lambda _m: None, qos, raw=True),
        "joints": meter.create_subscription(JointState, "/robochlam/actuator/joint_states",
                                            lambda _m: None, qos, raw=True),
    })
    start = clients.create_client(Trigger, "/robochlam/actuator/start")
    estop = clients.create_client(Trigger, "/robochlam/actuator/emergency_stop")
    out: dict[str, list[float]] = {"pwm": [], "encoder": [], "joint_states": [], "thrust": []}

    def call(client) -> None:
        deadline = time.monotonic() + 30
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise RuntimeError("the actuator's services did not appear")
            time.sleep(0.05)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError("no reply from the actuator")
            time.sleep(0.001)

    def wait_until(condition, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise RuntimeError(f"{what} did not happen within {timeout_s} s")
            time.sleep(0.002)

    try:
        wait_until(lambda: len(poller.got["thrust"]) > 2000 and poller.got["joints"], 120,
                   "the nodes streaming")
        progress(f"motor: {cycles} start / emergency-stop cycles")
        for _ in range(cycles):
            rest = deserialize_message(poller.got["joints"][-1][1], JointState).position[0]
            n_joints = len(poller.got["joints"])
            t0 = time.time_ns()
            call(start)

            def moved(n: int = n_joints, rest: float = rest) -> bool:
                return any(abs(deserialize_message(raw, JointState).position[0] - rest) > 1e-4
                           for _, raw in poller.got["joints"][n:])

            wait_until(moved, 10, "the joint states moving")
            time.sleep(0.3)
            shaft = motor.shaft()
            after = shaft[shaft[:, 0] > t0]
            if not np.any(after[:, 2] != 0.0):
                raise RuntimeError(f"no PWM after the start: {after.shape} records, t0 {t0}, "
                                   f"last {shaft[-3:].tolist()}")
            t_pwm = after[after[:, 2] != 0.0][0, 0]
            t_enc = after[after[:, 3] != after[0, 3]][0, 0]
            t_js = next(ns for ns, raw in poller.got["joints"][n_joints:]
                        if abs(deserialize_message(raw, JointState).position[0] - rest) > 1e-4)
            out["pwm"].append((t_pwm - t0) * 1e-6)
            out["encoder"].append((t_enc - t0) * 1e-6)
            out["joint_states"].append((t_js - t0) * 1e-6)
            call(estop)
            time.sleep(1.5)  # the crank coasts to rest
        progress(f"gauge: {steps} bridge steps of 10 mN")
        level = [config.bridge_offset_uv, config.bridge_offset_uv + 1e3]  # +1 mV: 10 mN
        cal = config.gauge_calibration
        mid_n = 0.5 * (level[0] + level[1]) * 1e-6 * config.amplifier_gain * cal.gain_n_per_v \
            + (1e-3 * config.reference_mv - cal.offset_v) * cal.gain_n_per_v
        for k in range(steps):
            up = k % 2 == 0
            n = len(poller.got["thrust"])
            t0 = time.time_ns()
            gauge.popen.stdin.write(f"{level[1] if up else level[0]}\n".encode())
            gauge.popen.stdin.flush()

            def crossed(n: int = n, up: bool = up, t0: int = t0) -> int | None:
                for ns, raw in poller.got["thrust"][n:]:
                    msg = deserialize_message(raw, WrenchStamped)
                    if (msg.wrench.force.x > mid_n) == up and ns > t0:
                        return ns
                return None

            wait_until(lambda: crossed() is not None, 10, "the step on thrust/measured")
            got = crossed()
            assert got is not None
            out["thrust"].append((got - t0) * 1e-6)
            time.sleep(0.2)
    finally:
        poller.stop()
        for proc in nodes:
            _stop_node(proc)
        executor.shutdown()
        meter.destroy_node()
        clients.destroy_node()
        rclpy.try_shutdown(context=context)
        gauge.stop()
        motor.stop()
        shutil.rmtree(work, ignore_errors=True)
    slips = [line.strip() for h in (motor, gauge) for _, line in h.lines
             if line.startswith("stopped")]
    return {name: _stats(ms) for name, ms in out.items()} | {"harnesses": slips}


def write_results(rows: list[dict], results: Path) -> None:
    results.mkdir(parents=True, exist_ok=True)
    (results / "rig_sim_latency.json").write_text(json.dumps({"rows": rows}, indent=1))
    lines = [
        "# Closed-loop latency on the firmware in simavr (rig-sim's devices)",
        "",
        "`python bench/rig_sim_latency.py` (bench/rig_sim_latency.py). Each time is from the "
        "host's action (actuator/start called; a bridge-voltage step written to the gauge "
        "harness) to the event on the host clock [ms], median / p99 (n). Harness records are put "
        "on the host clock by their smallest receive - simulated offset.",
        "",
        "| label | date, commit | start -> firmware PWM | -> first encoder count | -> "
        "joint_states moved | bridge step -> thrust/measured received | load avg before -> "
        "after |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [f"{r[k]['median']:.1f} / {r[k]['p99']:.1f} ({r[k]['n']})"
                 for k in ("pwm", "encoder", "joint_states", "thrust")]
        lines.append(f"| {r['label']} | {r['date']}, {r['commit']} | {' | '.join(cells)} | "
                     f"{r['load'][0]:.2f} -> {r['load'][1]:.2f} |")
    lines += ["", "The simulators at the end of each run (motor; gauge): a speed below 1 is a "
              "machine short of CPU (the harness gave the lag up), and the times above then "
              "hold that starvation as well as the firmware's and the host's own delays.", ""]
    for r in rows:
        lines += [f"- {r['label']}: " + "; ".join(r["harnesses"])]
    lines += ["", "The start -> PWM time includes the service call and the actuator's 100 Hz "
              "command timer; the encoder's first count is mechanical (the crank overcoming "
              "its friction).",
              "", f"Machine: {os.cpu_count()} CPUs, Python {platform.python_version()}.", ""]
    (results / "rig_sim_latency.md").write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--label", default="after")
    parser.add_argument("--cycles", type=int, default=15)
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True, check=False).stdout.strip()
    load0 = os.getloadavg()[0]
    result = measure(args.cycles, args.steps)
    row = {"label": args.label, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "commit": commit, "load": [load0, os.getloadavg()[0]], **result}
    path = RESULTS / "rig_sim_latency.json"
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    rows = [r for r in rows if r["label"] != args.label] + [row]
    write_results(rows, RESULTS)
    progress(json.dumps({k: v for k, v in row.items() if k != "harnesses"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
