"""``robochlam repair BAG``: rebuild a bag cut short by a kill or a power cut (like reindex).

Writes a new bag beside the input, ``BAG.repaired`` (``NAME.repaired.mcap`` for a single
file, or ``--output``), in which every storage file that was not closed (or is damaged) is
rebuilt from its intact chunks and ``metadata.yaml`` is written from what the files hold; the
input is never modified. When the bag has its digest sidecar (``robochlam_digests.tsv``,
written by the project's recorder), every message is checked and those that do not match are
dropped from the repaired bag and named. Prints one line: how many messages it recovered, what
it rebuilt and what was lost; a bag with neither chunk CRCs nor a sidecar is "unverifiable",
not "intact". Exit code 0 when the bag was intact or unverifiable (nothing written) or is
repaired, 1 for a file it cannot recognise or read, or an output that exists (one ``ERROR:``
line, nothing written).

``robochlam repair --seal BAG`` writes the digest sidecar of a bag the user trusts (one
recorded by another tool or before sidecars existed) from what it holds now; the storage files
are not touched. From then on analyze, fit, track, replay and repair find any changed byte.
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
    parser.add_argument(
        "--seal", action="store_true",
        help="write the digest sidecar of a bag you trust (its storage is not touched) instead "
        "of repairing it",
    )


def run(args: argparse.Namespace) -> int:
    """Repair the bag and print the report line; errors propagate as BagError (exit 1)."""
    import json

    from robochlam_nodes.bags.repair import repair_bag

    if args.seal:
        return _seal(args)
    report = repair_bag(args.bag, args.output)
    if args.json:
        print(json.dumps({
            "bag": str(report.path),
            "output": None if report.output is None else str(report.output),
            "was_intact": report.was_intact,
            "unverifiable": report.unverifiable,
            "dropped_messages": [
                {"topic": d.topic, "index": d.index, "bag_time_ns": d.t_ns}
                for d in report.dropped
            ],
            "recovered_messages": report.recovered,
            "lost_messages": report.lost,
            "rebuilt": report.rebuilt,
            "problems": report.problems,
        }, indent=2))
    else:
        print(report.summary_line())
    return 0


def _seal(args: argparse.Namespace) -> int:
    """Seal a bag: its integrity is checked first, then the sidecar is written."""
    from robochlam_nodes.bags.digests import seal_bag
    from robochlam_nodes.bags.errors import BagError
    from robochlam_nodes.bags.integrity import check_bag

    if args.output:
        raise BagError("--seal writes the sidecar into the bag itself: --output does not apply")
    integrity = check_bag(args.bag)
    if not integrity.ok:
        raise BagError(f"bag {args.bag} is damaged ({integrity.describe()}): repair it first "
                       "and seal the repaired bag; nothing was written")
    path, count = seal_bag(args.bag)
    print(f"sealed {args.bag}: {path.name} lists {count} messages on "
          f"{len(integrity.found)} topics; a changed byte is now found by every bag tool")
    return 0
