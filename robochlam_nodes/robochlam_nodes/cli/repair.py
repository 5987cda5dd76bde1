"""``robochlam repair BAG``: rebuild a bag cut short by a kill or a power cut (like reindex).

Rebuilds the footer and summary of every storage file that was not closed (or is damaged) from
its intact chunks, moves unfinished files into place and rewrites ``metadata.yaml`` from what
the files hold. Prints one line: how many messages it recovered, what it rebuilt and what was
lost. Exit code 0 when the bag is readable afterwards (intact already or repaired), 1 if it
cannot be repaired.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam repair``."""
    parser.add_argument("bag", help="bag directory (or a single .mcap file)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    """Repair the bag and print the report line; errors propagate as BagError (exit 1)."""
    import json

    from robochlam_nodes.bags.repair import repair_bag

    report = repair_bag(args.bag)
    if args.json:
        print(json.dumps({
            "bag": str(report.path),
            "was_intact": report.was_intact,
            "recovered_messages": report.recovered,
            "lost_messages": report.lost,
            "rebuilt": report.rebuilt,
            "problems": report.problems,
        }, indent=2))
    else:
        print(report.summary_line())
    return 0
