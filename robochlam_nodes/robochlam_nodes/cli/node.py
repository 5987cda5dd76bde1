"""Run one node on its own: ``robochlam node NAME [--ros-args ...]``.

NAME is one of robochlam_nodes.nodes.NODES (also ``ros2 run robochlam_nodes NAME`` on a full
ROS install). The node lives under /robochlam unless remapped (``--ros-args -r __ns:=/rigA``);
hardware nodes configure and activate themselves (``-p activate_at_start:=false`` leaves that
to the lifecycle services).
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
    from robochlam_nodes.ros.node_process import main

    return main(["robochlam-node", NODES[args.name], "--ros-args", *args.ros_args])
