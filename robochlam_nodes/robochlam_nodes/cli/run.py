"""Bring the robochlam graph up: by default every node in one process, on the virtual rig.

Stops cleanly on Ctrl-C or SIGTERM (exit code 0), or after ``--duration`` seconds.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from robochlam_nodes.paths import config_file
from robochlam_nodes.ros.dds import dds_environment

#: Node modules of the graph, in start order (each exposes ``NODE``, its Node class).
GRAPH = (
    "robochlam_nodes.nodes.actuator_node",
    "robochlam_nodes.nodes.virtual_rig_node",
    "robochlam_nodes.nodes.strain_gauge_node",
    "robochlam_nodes.nodes.model_node",
    "robochlam_nodes.nodes.monitor_node",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam run``."""
    parser.add_argument("--rig", type=Path, help="rig configuration YAML (default: virtual rig)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--record", type=Path, help="also record the graph to this bag folder")
    parser.add_argument(
        "--processes", action="store_true", help="one process per node instead of one executor"
    )
    parser.add_argument(
        "--params", type=Path, action="append", default=[], help="extra ROS params file(s)"
    )
    parser.add_argument("--quiet", action="store_true", help="no live terminal view")


def _ros_args(args: argparse.Namespace) -> list[str]:
    files = [config_file("robochlam.yaml"), *args.params]
    out: list[str] = []
    for f in files:
        out += ["--params-file", str(f)]
    return out


def _modules(args: argparse.Namespace) -> list[str]:
    modules = list(GRAPH)
    if args.quiet:
        modules.remove("robochlam_nodes.nodes.monitor_node")
    return modules


def run(args: argparse.Namespace) -> int:
    """Run the graph until a signal or the duration; 0 on a clean stop."""
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if args.rig is not None:
        raise ValueError("--rig: hardware rig configurations are not available in this version")
    if args.record is not None:
        raise ValueError("--record: recording is not available in this version")
    if args.processes:
        return _run_processes(args)
    return _run_in_process(args)


def _run_in_process(args: argparse.Namespace) -> int:
    import importlib

    from robochlam_nodes.ros.compose import spin_nodes

    node_types = [importlib.import_module(m).NODE for m in _modules(args)]
    deadline = None if args.duration is None else time.monotonic() + args.duration
    return spin_nodes(
        node_types,
        args=["robochlam", "--ros-args", *_ros_args(args)],
        dds=args.dds,
        on_spin=None if deadline is None else (lambda: time.monotonic() < deadline),
    )


def _run_processes(args: argparse.Namespace) -> int:
    from robochlam_nodes.ros.compose import start_node_processes, stop_processes

    env = dds_environment(args.dds)
    stop = {"now": False}

    def _on_signal(signum: int, _frame: object) -> None:
        stop["now"] = True

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children = start_node_processes(_modules(args), _ros_args(args), env=env)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop["now"] and (deadline is None or time.monotonic() < deadline):
            if any(c.process.poll() is not None for c in children):
                break
            time.sleep(0.05)
    finally:
        codes = stop_processes(children)
        for s, handler in old.items():
            signal.signal(s, handler)
    failed = [f"{c.name} exited {code}" for c, code in zip(children, codes, strict=True) if code]
    if failed:
        print("ERROR: " + "; ".join(failed), file=sys.stderr)
        return 1
    return 0
