"""``robochlam replay BAG``: publish a bag into the graph with its original relative timing.

Options: ``[--rate R] [--loop] [--clock] [--start-offset S] [--topics ...]
[--wait-for-subscribers S]``.

The serialized messages go out as recorded (no deserialization), with the QoS recorded in the
bag. ``--clock`` also publishes /clock from the bag time, so nodes started with
``use_sim_time:=true`` follow it. Ends by itself at the end of the bag (exit code 0) unless
``--loop``; Ctrl-C or SIGTERM stop it at any time (exit code 0).

The bag is checked before anything is published (mcap chunk CRCs, message counts against
metadata.yaml): a damaged or cut-short bag is an error naming the damage (``robochlam
repair`` fixes a cut-short one); ``--allow-damaged`` replays what is intact and says what was
lost.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam replay``."""
    parser.add_argument("bag", help="bag directory or .mcap/.db3 file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback rate factor (2 = 2x)")
    parser.add_argument("--loop", action="store_true", help="start over at the end, forever")
    parser.add_argument("--clock", action="store_true", help="publish /clock from the bag time")
    parser.add_argument(
        "--start-offset", type=float, default=0.0, metavar="S", help="skip this much bag time [s]"
    )
    parser.add_argument(
        "--topics", nargs="+", default=[], metavar="TOPIC", help="replay only these topics"
    )
    parser.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for a subscriber on every topic before starting",
    )
    parser.add_argument("--allow-damaged", action="store_true",
                        help="replay what is intact in a damaged bag, reporting the losses")


def run(args: argparse.Namespace) -> int:
    """Replay the bag; 0 at its end or on a signal, 1 if the replay failed."""
    from robochlam_nodes.bags.integrity import readable_bag

    with readable_bag(args.bag, args.allow_damaged) as (path, integrity):
        if integrity.salvaged:
            print(f"WARNING: replaying a salvaged copy: {integrity.describe()}", file=sys.stderr)
        return _replay(args, str(path))


def _replay(args: argparse.Namespace, bag: str) -> int:
    from robochlam_nodes.nodes.player_node import PlayerNode, player_overrides
    from robochlam_nodes.ros.compose import spin_nodes

    overrides = player_overrides(
        bag,
        rate=args.rate,
        loop=args.loop,
        clock=args.clock,
        start_offset_s=args.start_offset,
        topics=args.topics,
        wait_for_subscribers_s=args.wait_for_subscribers,
    )
    nodes: list[PlayerNode] = []

    def factory() -> PlayerNode:
        node = PlayerNode(parameter_overrides=overrides)
        nodes.append(node)
        return node

    code = spin_nodes(
        [factory],
        args=["robochlam"],
        dds=args.dds,
        on_spin=lambda: not (nodes and nodes[0].finished.is_set()),
    )
    if nodes:
        player = nodes[0]
        if player.error is not None:
            print(f"ERROR: replay failed: {player.error}", file=sys.stderr)
            return 1
        print(f"replayed {player.published} messages from {args.bag}", flush=True)
    return code
