"""Run one node on its own: ``robochlam node NAME [--ros-args ...]``.

NAME is one of robochlam_nodes.nodes.NODES (its executable ``lib/robochlam_nodes/NAME`` is what
``ros2 run robochlam_nodes NAME`` starts). The node lives under /robochlam unless remapped
(``--ros-args -r __ns:=/rigA``); hardware nodes configure and activate themselves
(``-p activate_at_start:=false`` leaves that to the lifecycle services). DDS is confined as
``robochlam --dds`` (or ``ROBOCHLAM_DDS``) says: loopback by default, like every other command.
"""

from __future__ import annotations

import argparse

from robochlam_nodes.nodes import NODES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam node``."""
    parser.add_argument("name", choices=sorted(NODES), help="the node to run")
    parser.add_argument(
        "--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
        help="ROS arguments (remaps, -p name:=value, --params-file FILE)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the node until a signal; 0 on a clean stop."""
    from robochlam_nodes.ros.node_process import run_alone

    return run_alone(NODES[args.name], list(args.ros_args), args.dds)
