"""See the rig live: a Foxglove WebSocket bridge and the dashboard page.

Runs beside a running graph or a replay (``robochlam run --view`` starts the same as one more
process of the graph).

Both listen on 127.0.0.1 by default; ``--view-host`` opens them wider (with a warning: the
Foxglove protocol has no authentication, so its service calls are then off, and the dashboard's
controls need ``--token``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any

VIEW = "robochlam_nodes.nodes.view_bridge_node"
TOKEN_ENV = "ROBOCHLAM_VIEW_TOKEN"


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """The options shared by ``robochlam view`` and ``robochlam run --view``."""
    parser.add_argument("--view-host", default="127.0.0.1",
                        help="address of the Foxglove and dashboard servers (default 127.0.0.1; "
                        "anything wider lets others on that network watch)")
    parser.add_argument("--view-port", type=int, default=8765,
                        help="Foxglove WebSocket port (default 8765)")
    parser.add_argument("--web-port", type=int, default=8080,
                        help="dashboard page port (default 8080)")
    parser.add_argument("--token", default=os.environ.get(TOKEN_ENV),
                        help="secret the dashboard's controls need (open the page with "
                        f"?token=...; default: ${TOKEN_ENV}); without it the controls work on "
                        "a loopback binding only")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam view``."""
    add_view_arguments(parser)
    parser.add_argument("--tail", help="tail description YAML for the theory curves "
                        "(default: the paper's tail)")
    parser.add_argument("--params", action="append", default=[],
                        help="extra ROS params file(s) for the view node")


def view_parameters(args: argparse.Namespace) -> dict[str, Any]:
    """Node parameters of the options (validated: ports in range)."""
    for name in ("view_port", "web_port"):
        value = getattr(args, name)
        if not 0 <= value <= 65535:
            raise ValueError(f"--{name.replace('_', '-')} must be in [0, 65535], got {value}")
    if args.token is not None and len(args.token) < 8:
        raise ValueError("--token must have at least 8 characters")
    values: dict[str, Any] = {"view_host": args.view_host, "view_port": args.view_port,
                              "web_port": args.web_port}
    if getattr(args, "tail", None):
        values["tail_file"] = str(args.tail)
    return values


def warn_if_wide(args: argparse.Namespace) -> None:
    """Say on stderr what a binding beyond loopback means."""
    from robochlam_nodes.view.web import is_loopback  # the web view's modules load only here

    if not is_loopback(args.view_host):
        controls = "need the token" if args.token else "are off (no --token)"
        print(f"WARNING: the view listens on {args.view_host}: anyone who reaches that address "
              f"can watch the rig; Foxglove service calls are off and the dashboard controls "
              f"{controls}", file=sys.stderr)


def view_ros_arguments(args: argparse.Namespace) -> list[str]:
    """``-p name:=value`` arguments for a view node process (the token goes by environment)."""
    out: list[str] = []
    for name, value in view_parameters(args).items():
        out += ["-p", f"{name}:={value}"]
    return out


def view_environment(args: argparse.Namespace, env: dict[str, str]) -> dict[str, str]:
    """The environment of a view node process: ``env`` with the token, if any."""
    out = dict(env)
    if args.token:
        out[TOKEN_ENV] = args.token
    else:
        out.pop(TOKEN_ENV, None)
    return out


def view_factory(args: argparse.Namespace) -> Callable[[], Any]:
    """A factory for ``spin_nodes`` creating the view node with the options' parameters."""
    from rclpy.parameter import Parameter

    from robochlam_nodes.nodes.view_bridge_node import ViewBridgeNode

    overrides = [Parameter(k, value=v) for k, v in view_parameters(args).items()]
    return lambda: ViewBridgeNode(token=args.token or None, parameter_overrides=overrides)


def run(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C or SIGTERM (exit code 0)."""
    from robochlam_nodes.paths import config_file
    from robochlam_nodes.ros.compose import spin_nodes

    view_parameters(args)
    warn_if_wide(args)
    ros_args = ["--params-file", str(config_file("robochlam.yaml"))]
    for extra in args.params:
        ros_args += ["--params-file", str(extra)]
    return spin_nodes([view_factory(args)], args=["robochlam", "--ros-args", *ros_args],
                      dds=args.dds)
