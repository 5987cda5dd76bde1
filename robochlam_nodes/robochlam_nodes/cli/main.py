"""The ``robochlam`` command: one entry point, one module per subcommand.

Each subcommand module ``robochlam_nodes.cli.<name>`` (``-`` in a name is ``_`` in the
module's) exposes ``add_arguments(parser)`` and
``run(args) -> int``. Errors meant for the user (RobochlamError, ValueError, FileNotFoundError)
are printed as ``ERROR: ...`` with exit code 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from types import ModuleType

from robochlam_nodes import __version__
from robochlam_nodes.errors import RobochlamError

COMMANDS = {
    "run": "bring the whole graph up (default: the virtual rig)",
    "node": "run one node on its own",
    "record": "record topics to a rosbag2 bag (mcap by default)",
    "replay": "publish a bag into the graph with its original timing",
    "repair": "rebuild a bag cut short by a kill or a power cut (like ros2 bag reindex)",
    "analyze": "offline predictions, residuals and report of a bag (no DDS)",
    "model": "one model prediction for one scene",
    "track": "offline tail tracking of a video file or bag",
    "sweep": "the paper's experiment: a frequency sweep with tare, settle, average",
    "campaign": "the paper's Fig. 2 over many sweeps: collapse, chi^2, fits (pool or Dask)",
    "bench": "the benchmarks under bench/",
    "fit": "fit the tail's stiffness and the fluid's drag from a bag",
    "view": "see the rig live: Foxglove WebSocket bridge and dashboard page",
    "rig-sim": "the lab's devices in software: both firmwares in simavr, coupled by the tail",
}


def _command_module(name: str) -> ModuleType:
    return importlib.import_module(f"robochlam_nodes.cli.{name.replace('-', '_')}")


def _dds_mode(text: str) -> str:
    from robochlam_nodes.ros.dds import parse_dds_mode

    try:
        return str(parse_dds_mode(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def selected_command(argv: list[str]) -> str | None:
    """The subcommand named on the command line (after the global options), or None."""
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--dds":
            skip = True
        elif not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(
    only: str | None = None,
) -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    """The argument parser and the module of each subcommand.

    With ``only``, just that subcommand's module is imported and given its arguments (the
    others are listed by name): ``robochlam run`` then does not load the modules, and the
    memory, of the offline tools (scipy, OpenCV, the web view) into the process that
    supervises the graph.
    """
    parser = argparse.ArgumentParser(
        prog="robochlam",
        description="robochlam: the flexible-oar elastic-tail swimmer rig.",
    )
    parser.add_argument("--version", action="version", version=f"robochlam {__version__}")
    parser.add_argument(
        "--dds",
        type=_dds_mode,
        default=os.environ.get("ROBOCHLAM_DDS", "loopback"),
        help="where DDS may talk: loopback (default: this machine only), system (your "
        "environment as it is, e.g. your own FASTRTPS_DEFAULT_PROFILES_FILE), "
        "interface:NAME[,NAME] (those interfaces plus loopback) or peers:ADDR[,ADDR] (unicast "
        "discovery, no multicast); also ROBOCHLAM_DDS",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules: dict[str, ModuleType] = {}
    for name, help_text in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        module = _command_module(name)
        modules[name] = module
        p = sub.add_parser(name, help=help_text, description=module.__doc__)
        module.add_arguments(p)
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the subcommand; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser, modules = build_parser(only=selected_command(argv))
    args, extra = parser.parse_known_args(argv)
    module = modules[args.command]
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(module.run(args))
    except (RobochlamError, ValueError, FileNotFoundError) as error:
        print(f"ERROR: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
