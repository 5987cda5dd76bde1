"""Virtual rig benchmark: CPU of the virtual rig node's process, per thread, in a minimal graph.

Runs the actuator, the virtual rig and the strain gauge (which reads the rig's ADC pty) as node
processes, as ``robochlam run`` does, on a private domain confined to loopback; after
``--warmup`` seconds it reads the rig process's utime + stime, per thread (/proc/PID/task), over
``--window`` seconds and prints the share of one core of each thread (the Python threads are all
"python": the main one runs the executor, another the ADC transmit thread) and of the process.
``--repo PATH`` runs the nodes from another
checkout (a "before" measured in the same session).

``--science S`` measures instead, in this process and without ROS, the CPU time [% of a core per
simulated second] of the rig node's work over S simulated seconds of 100 Hz commands at
omega 1.31 rad/s: the integration (``VirtualRig.advance`` on the node's steps), the ADC lines,
the centrelines and the 30 fps frames; the machine's load inflates it less than wall-clock
shares.

``--jump S`` measures how long the rig's joint-state callback takes when its clock (a manual
/clock, ``use_sim_time``) runs S seconds ahead of the simulation, as a starved CPU makes it: a
rig that integrates the whole span in one callback cannot stop meanwhile (``--repo``: that
checkout's rig).

    python bench/virtual_rig.py [--window 20] [--warmup 8] [--repo PATH] [--science 10]
    python bench/virtual_rig.py --jump 20 [--repo PATH]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
NODES = ("actuator", "virtual_rig", "strain_gauge")


def _thread_ticks(pid: int) -> dict[str, int]:
    """utime + stime [clock ticks] of each thread of ``pid`` ("main", else "name tid")."""
    out: dict[str, int] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        key = "main" if int(task.name) == pid else f"{name} {task.name}"
        out[key] = int(fields[11]) + int(fields[12])
    return out


def _innermost(pid: int) -> int:
    """The process that runs the node (the wheels re-execute Python once: a child, if any)."""
    for _ in range(3):
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        if not children:
            return pid
        pid = int(children[0])
    return pid


def science(duration_s: float) -> dict[str, float]:
    """CPU [% of a core per simulated second] of each part of the rig node's work."""
    import math

    import cv2
    import numpy as np

    from robochlam_nodes.nodes.virtual_rig_node import (
        VirtualRigParams,
        lead_target,
        path_steps,
    )
    from robochlam_nodes.rig.adc_serial import format_adc_sample
    from robochlam_nodes.rig.virtual import VirtualRig

    cv2.setNumThreads(1)
    params = VirtualRigParams()
    rig = VirtualRig(params.config(), t0_s=0.0)
    omega, a0 = 1.31, 0.435

    def command(t: float) -> tuple[float, float, float]:
        return t, a0 * math.sin(omega * t), a0 * omega * math.cos(omega * t)

    cpu = dict.fromkeys(("integration", "adc lines", "centrelines", "frames"), 0.0)
    previous = last = command(0.0)
    frame, next_frame = 0, 0.0
    x = y = np.zeros(2)
    for k in range(1, round(duration_s * 100) + 1):
        now = command(0.01 * k)
        target = lead_target(previous, now, params.lead_s)
        previous = now
        steps = path_steps(last, target)  # none for every other command, as in the node
        if steps:
            last = target
        for t_k, angle_k in steps:
            c0 = time.process_time()
            block = rig.advance(t_k, angle_k)
            c1 = time.process_time()
            list(map(format_adc_sample, (block.index % 2**32).tolist(),
                             np.rint(block.t_s * 1e6).astype(np.int64).tolist(),
                             np.rint(block.voltage_v * 1e6).astype(np.int64).tolist()))
            c2 = time.process_time()
            _, x, y = rig.shape()
            c3 = time.process_time()
            cpu["integration"] += c1 - c0
            cpu["adc lines"] += c2 - c1
            cpu["centrelines"] += c3 - c2
        while next_frame <= now[0]:
            c0 = time.process_time()
            rig.render_frame(frame, centreline=(x, y))
            cpu["frames"] += time.process_time() - c0
            frame, next_frame = frame + 1, next_frame + 1.0 / params.frame_rate_hz
    return {k: 100.0 * v / duration_s for k, v in cpu.items()}


def jump(ahead_s: float) -> tuple[float, float]:
    """Wall time [s] of a joint-state callback on time, and with the clock ``ahead_s`` ahead."""
    import math

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from robochlam_nodes.nodes.virtual_rig_node import VirtualRigNode
    from robochlam_nodes.ros.dds import dds_environment
    from robochlam_nodes.ros.qos import STATE

    os.environ.update(dds_environment("loopback", dict(os.environ)))
    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    rclpy.init()
    rig = VirtualRigNode(parameter_overrides=[Parameter("use_sim_time", value=True),
                                              Parameter("frame_rate_hz", value=0.0)])
    probe = rclpy.create_node("virtual_rig_bench")
    clock_pub = probe.create_publisher(Clock, "/clock", 10)
    joints = probe.create_publisher(JointState, "/robochlam/actuator/joint_states", STATE)
    executor = SingleThreadedExecutor()
    executor.add_node(rig)
    executor.add_node(probe)
    durations: list[float] = []
    sub = next(s for s in rig.subscriptions if s.topic_name.endswith("joint_states"))
    callback = sub.callback

    def timed(msg: JointState) -> None:
        t0 = time.monotonic()
        callback(msg)
        durations.append(time.monotonic() - t0)

    sub.callback = timed

    def spin_until(condition, timeout_s: float = 120.0) -> None:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)

    def at(t: float) -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = int(t), round((t % 1) * 1e9)
        clock_pub.publish(clock)
        spin_until(lambda: abs(rig.get_clock().now().nanoseconds * 1e-9 - t) < 1e-6, 10.0)
        msg = JointState(name=["tail_base"], position=[0.3 * math.sin(t)],
                         velocity=[0.3 * math.cos(t)])
        msg.header.stamp = clock.clock
        n = len(durations)
        joints.publish(msg)
        spin_until(lambda: len(durations) > n)

    try:
        spin_until(lambda: joints.get_subscription_count() > 0, 10.0)
        for k in range(10):
            at(100.0 + 0.01 * k)
        at(100.09 + ahead_s)
        return sum(durations[1:10]) / 9, durations[-1]
    finally:
        rig.destroy_node()
        probe.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Measure; print one table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=20.0, help="measuring window [s]")
    parser.add_argument("--warmup", type=float, default=8.0, help="wait before measuring [s]")
    parser.add_argument("--repo", type=Path, default=ROOT, help="checkout to run")
    parser.add_argument("--science", type=float, default=0.0,
                        help="measure the rig's work without ROS over this simulated time [s]")
    parser.add_argument("--jump", type=float, default=0.0,
                        help="time a callback with the clock this far ahead of the rig [s]")
    args = parser.parse_args(argv)
    if args.jump > 0 or args.science > 0:  # in this process: that checkout's modules first
        sys.path.insert(0, str(args.repo.resolve() / "robochlam_nodes"))
    if args.jump > 0:
        on_time, behind = jump(args.jump)
        print(f"joint-state callback of the virtual rig: {on_time * 1e3:.1f} ms on time, "
              f"{behind:.2f} s with its clock {args.jump:g} s ahead")
        return 0
    if args.science > 0:
        shares = science(args.science)
        print(f"virtual rig work per simulated second ({args.science:g} s, load average "
              f"{os.getloadavg()[0]:.1f}): {sum(shares.values()):.1f} % of a core")
        print("| part | % of a core |\n|---|---:|")
        for name, value in shares.items():
            print(f"| {name} | {value:.1f} |")
        return 0
    from robochlam_nodes.ros.dds import dds_environment

    env = dds_environment("loopback", dict(os.environ))
    env["PYTHONPATH"] = os.pathsep.join(
        [str(args.repo.resolve() / "robochlam_nodes"), *filter(None, [env.get("PYTHONPATH")])])
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    procs = [subprocess.Popen([sys.executable, "-m", "robochlam_nodes.cli.main", "node", name],
                              env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.STDOUT, start_new_session=True, cwd=args.repo)
             for name in NODES]
    try:
        time.sleep(args.warmup)
        rig = _innermost(procs[1].pid)
        t0, before = time.monotonic(), _thread_ticks(rig)
        time.sleep(args.window)
        t1, after = time.monotonic(), _thread_ticks(rig)
        rss_kb = next(int(line.split()[1]) for line in Path(f"/proc/{rig}/status").open()
                      if line.startswith("VmRSS"))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
    hz = os.sysconf("SC_CLK_TCK")
    share = {k: 100.0 * (after[k] - before.get(k, 0)) / hz / (t1 - t0) for k in after}
    load = os.getloadavg()[0]
    print(f"virtual rig process ({args.repo}): {sum(share.values()):.1f} % of a core over "
          f"{t1 - t0:.0f} s, RSS {rss_kb / 1024:.0f} MB, load average {load:.1f}")
    print("| thread | % of a core |\n|---|---:|")
    for name, value in sorted(share.items(), key=lambda kv: -kv[1]):
        if value >= 0.05:
            print(f"| {name} | {value:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
