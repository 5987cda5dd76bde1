"""Bring the robochlam graph up: by default on the virtual rig, a process per device node.

The analysis nodes are composed in one process (``PROCESS_GROUPS``; ``--process-per-node``
gives each its own, ``--single-process`` puts every node in one).

Stops cleanly on Ctrl-C or SIGTERM (exit code 0), or after ``--duration`` seconds.

``--rig CONFIG`` selects the hardware backends (every key of the file reaches its node:
``rig_parameters``). The file is checked whole before anything starts
(``rig.config.validate_rig_file``: every section, key, calibration, the video, the device
paths unless ``--wait-for-devices``); a file with errors is refused with one ``ERROR:`` line
per error and exit code 2. The hardware nodes are lifecycle nodes that configure and activate
by themselves (``activate_at_start``); a real motor then waits for ``actuator/start``, or
starts at once with ``--start``. ``--namespace NS`` moves every topic, service and params-file
entry from /robochlam to NS (a ``__ns`` remap and rewritten params files); everything after
``--ros-args`` goes to every node.
"""

from __future__ import annotations

import argparse
import itertools
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from robochlam_nodes.cli import view
from robochlam_nodes.cli.record import add_split_arguments, split_options, split_ros_args
from robochlam_nodes.nodes import NODES
from robochlam_nodes.paths import config_file
from robochlam_nodes.ros.dds import dds_environment, describe_environment
from robochlam_nodes.ros.params import load_params_file, load_params_value, resolve_node_parameters
from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE as NAMESPACE

if TYPE_CHECKING:
    from robochlam_nodes.bags.parts import RecordingParts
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
    "robochlam_nodes.nodes.estimator_node",
    "robochlam_nodes.nodes.monitor_node",
)
#: Short node names (``--nodes``) of the node modules.
NODE_NAMES = {name: module for name, module in NODES.items() if module in (*GRAPH, CAMERA)}
#: ``--roles`` shorthands: the rig computer holds the devices, the analysis computer the rest
#: (the recorder joins whichever side is given ``--record``).
ROLES = {
    "rig": ("actuator", "virtual_rig", "strain_gauge", "camera", "tail_tracker"),
    "analysis": ("model", "comparator", "estimator", "monitor"),
}
#: Nodes composed in one process by default (``--process-per-node`` gives each its own). The
#: analysis nodes read the same 1 kHz stream: in one process, DDS delivers each sample to the
#: process once, and they share one interpreter (bench/results/graph.md: less CPU and memory).
#: They exit and restart together; a restart talks UDPv4 (``_run_processes``), without which the
#: restarted process heard no best-effort stream again. The device nodes stay apart, so that a
#: fault in one never stops the motor or the gauge.
PROCESS_GROUPS = {"analysis": ("model", "comparator", "estimator", "monitor")}
#: How often the launcher looks at its node processes and lets its /diagnostics node spin [s]:
#: each look costs the single-threaded executor's wait about half a millisecond, so at 20 a
#: second the launcher alone took 1-2 % of a core.
SUPERVISE_PERIOD_S = 0.2
#: Nodes that only work on one host: the strain gauge reads the virtual rig's pseudo-terminal.
SAME_HOST = (("virtual_rig", "strain_gauge"),)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam run``."""
    parser.add_argument("--rig", type=Path, help="rig configuration YAML (default: virtual rig)")
    parser.add_argument(
        "--wait-for-devices",
        action="store_true",
        help="with --rig: start although a device is not plugged in yet (its node keeps "
        "trying); by default a missing device refuses the run",
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--record", type=Path, help="also record the graph to this bag folder")
    add_split_arguments(parser, " (with --record)")
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument(
        "--single-process",
        action="store_true",
        help="compose every node in one process and one executor (default: a process per "
        "device node, which spreads the 1 kHz stream and the camera over the cores, and one for "
        "the analysis nodes)",
    )
    layout.add_argument(
        "--process-per-node",
        action="store_true",
        help="every node in a process of its own (default: the analysis nodes "
        f"{', '.join(PROCESS_GROUPS['analysis'])} share one supervised process, restarted "
        "together)",
    )
    layout.add_argument(
        "--compose-analysis",
        action="store_true",
        help="the analysis nodes in one process: the default now, accepted as before",
    )
    parser.add_argument(
        "--params", type=Path, action="append", default=[], help="extra ROS params file(s)"
    )
    parser.add_argument("--quiet", action="store_true", help="no live terminal view")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--nodes",
        type=_node_list,
        help=f"start only these nodes (comma-separated: {', '.join(NODE_NAMES)})",
    )
    which.add_argument(
        "--roles",
        type=_role_list,
        help="start only the nodes of these roles (comma-separated): rig = "
        f"{', '.join(ROLES['rig'])}; analysis = {', '.join(ROLES['analysis'])}",
    )
    parser.add_argument(
        "--namespace",
        default=NAMESPACE,
        help=f"namespace of every topic, service and parameter entry (default {NAMESPACE})",
    )
    parser.add_argument(
        "--start",
        action="store_true",
        help="with a real motor: start the actuation once the graph is up (never by default)",
    )
    parser.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        help="everything after it goes to every node (remaps, -p name:=value, ...)",
    )
    parser.add_argument(
        "--no-respawn",
        action="store_true",
        help="leave a node that exits stopped (default: restart it with backoff, at most 5 "
        "times a minute); the rest keeps running either way",
    )
    parser.add_argument("--view", action="store_true",
                        help="also start the Foxglove bridge and the dashboard (robochlam view)")
    view.add_view_arguments(parser)


def _node_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in NODE_NAMES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown node {', '.join(unknown) or '(none)'}; nodes: {', '.join(NODE_NAMES)}"
        )
    return names


def _role_list(text: str) -> tuple[str, ...]:
    roles = tuple(r.strip() for r in text.split(",") if r.strip())
    unknown = [r for r in roles if r not in ROLES]
    if unknown or not roles:
        raise argparse.ArgumentTypeError(
            f"unknown role {', '.join(unknown) or '(none)'}; roles: {', '.join(ROLES)}"
        )
    return roles


def select_nodes(modules: list[str], args: argparse.Namespace) -> list[str]:
    """The graph's modules restricted by ``--nodes`` / ``--roles`` (graph order kept).

    Raises:
        ValueError: when the selection splits nodes that must share a host, or selects nothing
            that this graph runs.
    """
    wanted: set[str] | None = None
    if getattr(args, "nodes", None):
        wanted = set(args.nodes)
    elif getattr(args, "roles", None):
        wanted = {name for role in args.roles for name in ROLES[role]}
    if wanted is None:
        return modules
    present = {name for name, module in NODE_NAMES.items() if module in modules}
    for pair in SAME_HOST:
        chosen = [n for n in pair if n in wanted and n in present]
        if len(chosen) == 1 and all(n in present for n in pair):
            other = next(n for n in pair if n not in chosen)
            raise ValueError(
                f"{chosen[0]} and {other} must run on one host (the strain gauge reads the "
                f"virtual rig's pseudo-terminal): select both, or neither"
            )
    selected = [m for m in modules if any(NODE_NAMES[n] == m for n in wanted)]
    if not selected and getattr(args, "record", None) is None:
        raise ValueError(
            f"the selection ({', '.join(sorted(wanted))}) holds no node of this graph "
            f"({', '.join(sorted(present))})"
        )
    return selected


def rig_parameters(rig: RigConfig) -> dict[str, dict[str, object]]:
    """Node parameters (by node) that select the backends of a rig configuration.

    Every key of a non-virtual section reaches its node under the parameter name of its
    device's settings (``robochlam_nodes.settings.parameter_names``: the rig file, the backend
    and the node share one dataclass per device); a virtual section leaves its device to the
    virtual rig.
    """
    from dataclasses import asdict

    from robochlam_nodes.rig.config import SECTIONS
    from robochlam_nodes.rig.drive import drives_a_yoke
    from robochlam_nodes.settings import parameter_names

    out: dict[str, dict[str, object]] = {}
    for section in SECTIONS:
        settings = getattr(rig, section)
        if settings.backend == "virtual":
            continue
        names = parameter_names(type(settings))
        values = {names[key]: value for key, value in asdict(settings).items()}
        if section == "strain_gauge" and not settings.calibration_file:
            del values["calibration_file"]  # empty: the node's default calibration
        out[section] = values
    if rig.actuator.has_motor and drives_a_yoke(rig.actuator.backend):
        out["actuator"]["amplitude_rad"] = float(rig.actuator.yoke().amplitude_rad)
    if rig.camera.backend != "virtual":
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


def namespaced_params(data: dict[str, Any], namespace: str) -> dict[str, Any]:
    """A params-file mapping with its ``/robochlam/...`` node entries moved under ``namespace``."""
    if namespace == NAMESPACE:
        return data
    return {
        (namespace + str(key)[len(NAMESPACE):] if str(key).startswith(NAMESPACE + "/") else key):
        value
        for key, value in data.items()
    }


def namespaced_params_file(source: Path, namespace: str, target: Path) -> Path:
    """``source`` with its ``/robochlam/...`` node entries moved under ``namespace``.

    Returns ``source`` itself when nothing moves (the default namespace, or wildcard keys).
    """
    if namespace == NAMESPACE:
        return source
    moved = namespaced_params(load_params_file(source), namespace)
    target.write_text(yaml.safe_dump(moved, sort_keys=False), encoding="utf-8")
    return target


#: ``--ros-args`` options that set parameters (rcl's spellings).
_PARAM_OPTIONS = ("-p", "--param")
_PARAMS_FILE_OPTIONS = ("--params-file",)


def split_parameter_arguments(
    ros_args: list[str],
) -> tuple[list[Path], dict[str, Any], list[str]]:
    """``--ros-args`` split into its params files, its ``-p`` values and everything else.

    Returns:
        The ``--params-file`` paths and the ``-p name:=value`` values (typed as rcl types
        them), both in command-line order, and the other arguments (remaps, log levels, ...).

    Raises:
        ValueError: For ``-p`` without ``name:=value`` or ``--params-file`` without a path.
    """
    files: list[Path] = []
    values: dict[str, Any] = {}
    rest: list[str] = []
    it = iter(ros_args)
    for arg in it:
        if arg in _PARAM_OPTIONS:
            rule = next(it, None)
            name, sep, value = (rule or "").partition(":=")
            if not sep or not name:
                raise ValueError(f"--ros-args {arg} needs name:=value, got {rule!r}")
            values[name] = load_params_value(value)
        elif arg in _PARAMS_FILE_OPTIONS:
            path = next(it, None)
            if not path:
                raise ValueError(f"--ros-args {arg} needs a file")
            files.append(Path(path))
        else:
            rest.append(arg)
    return files, values, rest


def node_names(namespace: str) -> list[str]:
    """Fully qualified names of every robochlam node under ``namespace``."""
    return [f"{namespace}/{name}" for name in NODES]


def write_node_parameters(
    parameters: dict[str, dict[str, Any]], path: Path
) -> list[str]:
    """``--params-file PATH`` for ``{node name: {parameter: value}}``, each under its own key."""
    body = {node: {"ros__parameters": values} for node, values in parameters.items()}
    path.write_text(yaml.safe_dump(body, sort_keys=False), encoding="utf-8")
    return ["--params-file", str(path)]


def _ros_args(args: argparse.Namespace, rig: RigConfig | None, workdir: Path) -> list[str]:
    """The ROS arguments of every node: one params file resolved from every source.

    In order of precedence, lowest first: the defaults (config/robochlam.yaml), the rig
    file's and the run options' values, ``--params`` files, then ``--ros-args --params-file``
    files and ``--ros-args -p`` values. rcl applies a node's keys in the order they first
    appear, so the default file's own entry of a node beat a later ``-p``
    (``resolve_node_parameters``): resolved here, the command line wins for every node.
    """
    from robochlam_nodes.ros.preflight import check_params_file
    from robochlam_nodes.ros.topics import namespace_of

    namespace = namespace_of(args.namespace)
    user_files, user_values, rest = split_parameter_arguments(list(args.ros_args))
    for path in user_files:
        check_params_file(path)
    values = rig_parameters(rig) if rig is not None else {}
    if args.record is not None:
        # A recorded stream must lose nothing: the strain gauge publishes reliably.
        values.setdefault("strain_gauge", {})["reliable"] = True
    if args.start:
        values.setdefault("actuator", {})["start_motor"] = True
    layers: list[dict[str, Any]] = [load_params_file(config_file("robochlam.yaml"))]
    layers.append({
        f"{NAMESPACE}/{node}": {"ros__parameters": node_values}
        for node, node_values in values.items()
    })
    layers += [load_params_file(Path(f)) for f in (*args.params, *user_files)]
    layers.append({"/**": {"ros__parameters": user_values}})
    resolved = resolve_node_parameters(
        [namespaced_params(layer, namespace) for layer in layers], node_names(namespace)
    )
    out = write_node_parameters(resolved, workdir / "graph_parameters.yaml")
    if namespace != NAMESPACE:
        out += ["-r", f"__ns:={namespace}"]
    return [*out, *rest]


def process_units(modules: list[str], grouped: bool = True) -> list[str | tuple[str, ...]]:
    """The processes to start: a module each, or a tuple for the members of a group.

    The selected members of a ``PROCESS_GROUPS`` entry share one process (at the place of the
    first) when there are two or more of them.
    """
    if not grouped:
        return list(modules)
    group_of = {NODES[name]: key for key, names in PROCESS_GROUPS.items() for name in names}
    members: dict[str, list[str]] = {}
    for module in modules:
        if module in group_of:
            members.setdefault(group_of[module], []).append(module)
    units: list[str | tuple[str, ...]] = []
    for module in modules:
        key = group_of.get(module)
        if key is None or len(members[key]) < 2:
            units.append(module)
        elif members[key][0] == module:
            units.append(tuple(members[key]))
    return units


def _modules(args: argparse.Namespace, rig: RigConfig | None) -> list[str]:
    modules = select_nodes(_graph(rig), args)
    if args.quiet and MONITOR in modules:
        modules.remove(MONITOR)
    return modules


def run(args: argparse.Namespace) -> int:
    """Run the graph until a signal or the duration; 0 on a clean stop."""
    from robochlam_nodes.ros.preflight import check_run

    check_run(args.params, args.record, args.duration)
    if args.ros_args and args.ros_args[0] == "--ros-args":
        args.ros_args = args.ros_args[1:]
    rig = None
    if args.rig is not None:
        from robochlam_nodes.rig.config import validate_rig_file

        rig, errors = validate_rig_file(args.rig, wait_for_devices=args.wait_for_devices)
        for error in errors:
            print(f"ERROR: {error}", file=sys.stderr, flush=True)
        if rig is None:
            print(f"[robochlam] {args.rig}: {len(errors)} error(s); nothing was started",
                  file=sys.stderr, flush=True)
            return 2
    with tempfile.TemporaryDirectory(prefix="robochlam-run-") as workdir:
        modules = _modules(args, rig)
        ros_args = _ros_args(args, rig, Path(workdir))
        print(f"[robochlam] {describe_environment(args.dds, dds_environment(args.dds))}",
              file=sys.stderr, flush=True)
        if args.single_process:
            return _run_in_process(args, modules, ros_args)
        return _run_processes(args, modules, ros_args, Path(workdir))


def _run_in_process(args: argparse.Namespace, modules: list[str], ros_args: list[str]) -> int:
    import importlib

    from robochlam_nodes.ros.compose import spin_nodes

    node_types = [importlib.import_module(m).NODE for m in modules]
    if args.record is not None:
        from robochlam_nodes.nodes.recorder_node import recorder_factory

        node_types.insert(0, recorder_factory(bag_path=args.record, **split_options(args)))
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


def _finish_parts(parts: RecordingParts) -> None:
    """Repair the parts whose recorder died and print the gaps between the parts."""
    from robochlam_nodes.bags.errors import BagError
    from robochlam_nodes.bags.parts import measured_gap
    from robochlam_nodes.bags.repair import read_metadata, repair_bag, storage_files

    readable: list[Path] = []
    for part in parts.parts:
        try:
            metadata = read_metadata(part)
            cut = metadata is None or any(not f.listed for f in storage_files(part, metadata))
            if cut:
                report = repair_bag(part)
                print(f"[robochlam] {report.summary_line()}", file=sys.stderr, flush=True)
                part = report.output or part
        except (BagError, OSError) as exc:
            print(f"[robochlam] {part} cannot be repaired: {exc}", file=sys.stderr, flush=True)
        readable.append(part)
    names = ", ".join(str(p) for p in readable)
    print(f"[robochlam] the recording is in {len(readable)} parts: {names}", file=sys.stderr,
          flush=True)
    for before, after in itertools.pairwise(readable):
        if (gap := measured_gap(before, after)) is not None:
            print(f"[robochlam] {gap.describe()}", file=sys.stderr, flush=True)


def _run_processes(
    args: argparse.Namespace, modules: list[str], ros_args: list[str], workdir: Path
) -> int:
    from robochlam_nodes.ros.compose import start_node_process
    from robochlam_nodes.ros.supervise import (
        CONFIG_EXIT,
        RestartPolicy,
        Supervisor,
        SupervisorDiagnostics,
        Unit,
        unit_modules,
    )
    from robochlam_nodes.ros.topics import namespace_of

    env = dds_environment(args.dds)
    stop = {"now": False}

    def _on_signal(signum: int, _frame: object) -> None:
        stop["now"] = True

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    from robochlam_nodes.bags.parts import RecordingParts

    extra: dict[str, list[str]] = {}
    parts = RecordingParts(args.record.resolve()) if args.record is not None else None
    if parts is not None:
        modules = [RECORDER, *modules]
    if args.view:
        view.warn_if_wide(args)
        extra[view.VIEW] = view.view_ros_arguments(args)
        modules = [*modules, view.VIEW]
    view_env = view.view_environment(args, env) if args.view else env

    started: set[str] = set()
    namespace = namespace_of(args.namespace)
    restart_params = workdir / "restart_parameters.yaml"

    def spawn(unit: Unit) -> subprocess.Popen:
        members = unit_modules(unit)
        if parts is not None and RECORDER in members:
            # A restarted recorder cannot append to the bag it was cut off from: a new part.
            path = parts.start()
            extra[RECORDER] = ["-p", f"bag_path:={path}", *split_ros_args(args)]
            if len(parts.parts) > 1:
                print(f"[robochlam] recording continues in {path} ({parts.parts[-2].name} was "
                      "cut when its recorder died; it is repaired at the end of the run)",
                      file=sys.stderr, flush=True)
        args_ = [*ros_args, *(a for m in members for a in extra.get(m, []))]
        if NODES["actuator"] in members and NODES["actuator"] in started:
            # A restarted actuator comes back stopped, even after `run --start` (`--start` is
            # the run's first start only): its own key, in a file after the graph's, replaces
            # the graph's start_motor in the same entry.
            args_ += write_node_parameters(
                {f"{namespace}/actuator": {"start_motor": False, "restarted": True}},
                restart_params,
            )
        restart = any(m in started for m in members)
        started.update(members)
        env_ = view_env if view.VIEW in members else env
        if restart:
            # Fast DDS 2.14 leaves the successor of a killed process deaf to best-effort
            # samples over shared memory: a restart talks UDPv4 (dds_environment).
            env_ = dds_environment(args.dds, env_, shared_memory=False)
        return start_node_process(members, args_, env=env_)

    policy = RestartPolicy(respawn=not getattr(args, "no_respawn", False))
    units = process_units(modules, grouped=not getattr(args, "process_per_node", False))
    supervisor = Supervisor(units, spawn, policy)
    recorder_lost = False
    supervisor.start()
    diagnostics: SupervisorDiagnostics | None = None
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        diagnostics = SupervisorDiagnostics(supervisor, args.dds)
        while not stop["now"] and (deadline is None or time.monotonic() < deadline):
            events = supervisor.poll()
            for event in events:
                if event.code != CONFIG_EXIT:  # the node printed its one ERROR line itself
                    print(f"[robochlam] {event.message}", file=sys.stderr, flush=True)
            diagnostics.update(events)
            if supervisor.config_errors:
                break  # a node cannot start as configured: the graph is incomplete
            if parts is not None:
                if (gap := parts.poll()) is not None:
                    text = (f"{gap.describe()}; at least that: the exact length once "
                            f"{gap.before.name} is repaired at the end of the run")
                    print(f"[robochlam] {text}", file=sys.stderr, flush=True)
                    diagnostics.set_recording(text, gap.length_s)
                if any(name == "recorder" and state == "stopped"
                       for name, state, _ in supervisor.states()):
                    recorder_lost = True
                    print("[robochlam] the run stops: the recorder exited and is not restarted "
                          "(--no-respawn, or its restart budget is used up), so nothing more "
                          "would be recorded", file=sys.stderr, flush=True)
                    break
            if not any(state != "stopped" for _, state, _ in supervisor.states()):
                break  # every node is down for good
            diagnostics.spin_once(SUPERVISE_PERIOD_S)
    finally:
        supervisor.stop()
        for note in supervisor.stop_notes:
            print(f"[robochlam] WARN: {note}", file=sys.stderr, flush=True)
        if diagnostics is not None:
            diagnostics.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if supervisor.config_errors:
        names = ", ".join(supervisor.config_errors)
        print(f"[robochlam] graph stopped: {names} cannot start as configured", file=sys.stderr)
        return 2
    if parts is not None and (len(parts.parts) > 1 or recorder_lost):
        _finish_parts(parts)
    summary = supervisor.summary()
    if summary:
        print(f"ERROR: {summary}", file=sys.stderr)
        return 1
    return 0
