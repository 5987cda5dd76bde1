"""Bring the robochlam graph up: by default one process per node, on the virtual rig.

Stops cleanly on Ctrl-C or SIGTERM (exit code 0), or after ``--duration`` seconds.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from robochlam_nodes.cli import view
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.paths import config_file
from robochlam_nodes.ros.dds import dds_environment

if TYPE_CHECKING:
    from robochlam_nodes.rig.config import RigConfig

VIRTUAL_RIG = "robochlam_nodes.nodes.virtual_rig_node"
MONITOR = "robochlam_nodes.nodes.monitor_node"
CAMERA = "robochlam_nodes.nodes.camera_node"
RECORDER = "robochlam_nodes.nodes.recorder_node"
#: Node modules of the graph, in start order (each exposes ``NODE``, its Node class).
GRAPH = (
    "robochlam_nodes.nodes.actuator_node",
    "robochlam_nodes.nodes.virtual_rig_node",
    "robochlam_nodes.nodes.strain_gauge_node",
    "robochlam_nodes.nodes.tracker_node",
    "robochlam_nodes.nodes.model_node",
    "robochlam_nodes.nodes.comparator_node",
    "robochlam_nodes.nodes.monitor_node",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam run``."""
    parser.add_argument("--rig", type=Path, help="rig configuration YAML (default: virtual rig)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--record", type=Path, help="also record the graph to this bag folder")
    parser.add_argument(
        "--single-process",
        action="store_true",
        help="compose every node in one process and one executor (default: one process per "
        "node, which spreads the 1 kHz streams over the cores)",
    )
    parser.add_argument(
        "--params", type=Path, action="append", default=[], help="extra ROS params file(s)"
    )
    parser.add_argument("--quiet", action="store_true", help="no live terminal view")
    parser.add_argument("--view", action="store_true",
                        help="also start the Foxglove bridge and the dashboard (robochlam view)")
    view.add_view_arguments(parser)


def rig_parameters(rig: RigConfig) -> dict[str, dict[str, object]]:
    """Node parameters (by node) that select the backends of a rig configuration."""
    out: dict[str, dict[str, object]] = {}
    a = rig.actuator
    if a.backend == "serial":
        out["actuator"] = {
            "motor_port": a.port,
            "motor_baudrate": a.baudrate,
            "crank_radius_m": a.crank_radius_m,
            "lever_length_m": a.lever_length_m,
            "counts_per_rev": a.counts_per_rev,
            "amplitude_rad": float(a.yoke().amplitude_rad),
        }
    g = rig.strain_gauge
    if g.backend == "serial":
        out["strain_gauge"] = {"port": g.port, "baudrate": g.baudrate}
        if g.calibration_file:
            out["strain_gauge"]["calibration_file"] = g.calibration_file
    c = rig.camera
    if c.backend != "virtual":
        out["camera"] = {
            "source": c.device if c.backend == "v4l2" else c.path,
            "mono": c.mono,
            "loop": c.loop,
        }
        out["virtual_rig"] = {"frame_rate_hz": 0.0}
    return out


def _graph(rig: RigConfig | None) -> list[str]:
    modules = list(GRAPH)
    if rig is not None:
        if not rig.needs_virtual_rig:
            modules.remove(VIRTUAL_RIG)
        if rig.camera.backend != "virtual":
            modules.insert(modules.index(MONITOR), CAMERA)
    return modules


def _ros_args(args: argparse.Namespace, rig: RigConfig | None, workdir: Path) -> list[str]:
    files = [config_file("robochlam.yaml"), *args.params]
    values = rig_parameters(rig) if rig is not None else {}
    if args.record is not None:
        # A recorded stream must lose nothing: the strain gauge publishes reliably.
        values.setdefault("strain_gauge", {})["reliable"] = True
    if values:
        overrides = {
            f"{NAMESPACE}/{node}": {"ros__parameters": node_values}
            for node, node_values in values.items()
        }
        path = workdir / "graph_parameters.yaml"
        path.write_text(yaml.safe_dump(overrides, sort_keys=False))
        files.insert(1, path)
    out: list[str] = []
    for f in files:
        out += ["--params-file", str(f)]
    return out


def _modules(args: argparse.Namespace, rig: RigConfig | None) -> list[str]:
    modules = _graph(rig)
    if args.quiet:
        modules.remove(MONITOR)
    return modules


def run(args: argparse.Namespace) -> int:
    """Run the graph until a signal or the duration; 0 on a clean stop."""
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if args.rig is not None:
        from robochlam_nodes.rig.config import load_rig_config

        rig = load_rig_config(args.rig)
    else:
        rig = None
    with tempfile.TemporaryDirectory(prefix="robochlam-run-") as workdir:
        modules = _modules(args, rig)
        ros_args = _ros_args(args, rig, Path(workdir))
        if args.single_process:
            return _run_in_process(args, modules, ros_args)
        return _run_processes(args, modules, ros_args)


def _run_in_process(args: argparse.Namespace, modules: list[str], ros_args: list[str]) -> int:
    import importlib

    from robochlam_nodes.ros.compose import spin_nodes

    node_types = [importlib.import_module(m).NODE for m in modules]
    if args.record is not None:
        from robochlam_nodes.nodes.recorder_node import recorder_factory

        node_types.insert(0, recorder_factory(bag_path=args.record))
    if args.view:
        view.warn_if_wide(args)
        node_types.append(view.view_factory(args))
    deadline = None if args.duration is None else time.monotonic() + args.duration
    return spin_nodes(
        node_types,
        args=["robochlam", "--ros-args", *ros_args],
        dds=args.dds,
        on_spin=None if deadline is None else (lambda: time.monotonic() < deadline),
    )


def _run_processes(args: argparse.Namespace, modules: list[str], ros_args: list[str]) -> int:
    from robochlam_nodes.ros.compose import start_node_processes, stop_processes

    env = dds_environment(args.dds)
    stop = {"now": False}

    def _on_signal(signum: int, _frame: object) -> None:
        stop["now"] = True

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children = []
    if args.record is not None:
        recorder = ["-p", f"bag_path:={args.record.resolve()}"]
        children += start_node_processes([RECORDER], [*ros_args, *recorder], env=env)
    children += start_node_processes(modules, ros_args, env=env)
    if args.view:
        view.warn_if_wide(args)
        children += start_node_processes([view.VIEW], [*ros_args, *view.view_ros_arguments(args)],
                                         env=view.view_environment(args, env))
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
