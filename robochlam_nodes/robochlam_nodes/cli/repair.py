"""``robochlam repair BAG``: rebuild a bag cut short by a kill or a power cut (like reindex).

Writes a new bag beside the input, ``BAG.repaired`` (``NAME.repaired.mcap`` for a single
file, or ``--output``), in which every storage file that was not closed (or is damaged) is
rebuilt from its intact chunks and ``metadata.yaml`` is written from what the files hold; the
input is never modified. Prints one line: how many messages it recovered, what it rebuilt and
what was lost. Exit code 0 when the bag was intact (nothing written) or is repaired, 1 for a
file it cannot recognise or read, or an output that exists (one ``ERROR:`` line, nothing
written).
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam repair``."""
    parser.add_argument("bag", help="bag directory (or a single .mcap file)")
    parser.add_argument(
        "--output", help="where the repaired bag goes (default BAG.repaired beside it; must "
        "not exist)"
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    """Repair the bag and print the report line; errors propagate as BagError (exit 1)."""
    import json

    from robochlam_nodes.bags.repair import repair_bag

    report = repair_bag(args.bag, args.output)
    if args.json:
        print(json.dumps({
            "bag": str(report.path),
            "output": None if report.output is None else str(report.output),
            "was_intact": report.was_intact,
            "recovered_messages": report.recovered,
            "lost_messages": report.lost,
            "rebuilt": report.rebuilt,
            "problems": report.problems,
        }, indent=2))
    else:
        print(report.summary_line())
    return 0
