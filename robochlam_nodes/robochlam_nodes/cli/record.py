"""``robochlam record DIR``: record topics to a rosbag2 bag.

Options: ``[--topics ...] [--storage mcap|sqlite3] [--split-size B] [--split-duration S]
[--duration S]``.

Records the serialized messages as they arrive (no deserialization), with the message
definitions embedded (robochlam_msgs included) and each topic's offered QoS. Default topics:
everything under /robochlam plus /diagnostics and /clock, including topics that appear later.
Ctrl-C or SIGTERM (or the end of ``--duration``) closes the bag and prints one summary line:
``recorded N messages on K topics to DIR (...)``. Bag time is the receive time.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

# Kept here (not imported from the node) so that building the parser does not import rclpy.
STORAGES = ("mcap", "sqlite3")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam record``."""
    parser.add_argument("bag", help="bag directory to create (must not exist)")
    parser.add_argument(
        "--topics",
        nargs="+",
        default=[],
        metavar="TOPIC",
        help="topics to record (relative names are under /robochlam); default: every /robochlam "
        "topic plus /diagnostics and /clock",
    )
    parser.add_argument("--storage", choices=STORAGES, default="mcap", help="storage format")
    add_split_arguments(parser)
    parser.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds")


def add_split_arguments(parser: argparse.ArgumentParser, what: str = "") -> None:
    """The split options (``record`` and ``run --record`` share them)."""
    parser.add_argument(
        "--split-size", type=int, metavar="BYTES",
        help=f"start a new file at about this size{what}",
    )
    parser.add_argument(
        "--split-duration", type=float, metavar="S",
        help=f"start a new file after this span [s]{what}",
    )


def split_options(args: argparse.Namespace) -> dict[str, Any]:
    """``split_size_bytes`` / ``split_duration_s`` of the parsed split options, checked.

    Raises:
        ValueError: For a size or span that is not > 0.
    """
    if args.split_size is not None and args.split_size <= 0:
        raise ValueError(f"--split-size must be > 0 B, got {args.split_size}")
    if args.split_duration is not None and not (
        math.isfinite(args.split_duration) and args.split_duration > 0
    ):
        raise ValueError(f"--split-duration must be > 0 s, got {args.split_duration}")
    return {"split_size_bytes": args.split_size, "split_duration_s": args.split_duration}


def split_ros_args(args: argparse.Namespace) -> list[str]:
    """The split options as ``-p name:=value`` arguments of a recorder node process."""
    out: list[str] = []
    for name, value in split_options(args).items():
        if value is not None:
            out += ["-p", f"{name}:={value}"]
    return out


def run(args: argparse.Namespace) -> int:
    """Record until a signal or the duration; prints the summary line; 0 on a clean stop."""
    from pathlib import Path

    from robochlam_nodes.nodes.recorder_node import RecorderNode, recorder_overrides
    from robochlam_nodes.ros.compose import spin_nodes

    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    split = split_options(args)
    if Path(args.bag).exists():
        raise ValueError(f"{args.bag} exists already; record creates a new bag directory")
    overrides = recorder_overrides(
        args.bag,
        topics=args.topics,
        storage=args.storage,
        **split,
    )
    nodes: list[RecorderNode] = []

    def factory() -> RecorderNode:
        node = RecorderNode(parameter_overrides=overrides)
        nodes.append(node)
        return node

    deadline = None if args.duration is None else time.monotonic() + args.duration
    code = spin_nodes(
        [factory],
        args=["robochlam"],
        dds=args.dds,
        on_spin=None if deadline is None else (lambda: time.monotonic() < deadline),
    )
    if nodes:
        print(nodes[0].close(), flush=True)
    return code
