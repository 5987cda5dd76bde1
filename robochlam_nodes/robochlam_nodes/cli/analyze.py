"""Offline analysis of a bag without DDS: ``robochlam analyze BAG --out DIR [--json]``.

Finds the steady actuation conditions, recomputes the model's predictions, compares period
means over the settled whole cycles and writes summary.json plus figures into DIR. Any lab's
bag: ``--thrust-topic``, ``--angle-topic`` with ``--joint``, ``--image-topic`` and
``--thrust-axis`` name what it holds; the rests between conditions give the paper's no-load
correction (``--no-tare`` to skip it); ``--calibration FILE`` tracks its camera frames
(``--every N`` for a subset); ROS 1 ``.bag`` files are read too. The bag is checked first
(chunk CRCs, counts against metadata.yaml): a damaged bag is an error unless
``--allow-damaged``, which analyses what is intact and reports every loss.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the analyze options to ``parser``."""
    from robochlam_nodes.ehd.methods import method_names  # the registry: the one list

    parser.add_argument("bag", help="bag directory or .mcap/.db3 file")
    parser.add_argument("--out", required=True, help="report directory (summary.json + PNGs)")
    parser.add_argument("--json", action="store_true", help="print the summary JSON to stdout")
    parser.add_argument(
        "--tail",
        metavar="FILE",
        help="tail description YAML (length_m; stiffness or Young's modulus + diameter; drag "
        "or viscosity + diameter [+ wall distance]); default: the paper's tail",
    )
    parser.add_argument("--method", default="auto", choices=method_names(), help="model method")
    parser.add_argument(
        "--settle-periods", type=float, default=2.0, help="periods excluded as transients"
    )
    parser.add_argument(
        "--no-theory-curves", action="store_true", help="skip the Fig. 2 theory curves"
    )
    parser.add_argument("--no-tare", action="store_true",
                        help="no no-load correction from the bag's rest segments")
    parser.add_argument("--calibration", metavar="FILE",
                        help="tail calibration YAML: track the bag's camera frames")
    parser.add_argument("--every", type=int, default=1, metavar="N",
                        help="track one camera frame in N (default 1)")
    parser.add_argument("--thrust-topic", metavar="TOPIC",
                        help="geometry_msgs/WrenchStamped topic of the measured thrust")
    parser.add_argument("--angle-topic", metavar="TOPIC",
                        help="sensor_msgs/JointState topic of the base angle")
    parser.add_argument("--joint", metavar="NAME", help="joint of the base angle (tail_base)")
    parser.add_argument("--image-topic", metavar="TOPIC",
                        help="sensor_msgs/Image topic of the camera")
    parser.add_argument("--thrust-axis", default="x", choices=("x", "-x", "y", "-y", "z", "-z"),
                        help="sensor axis along the swimmer's +x (default x; write a negative one "
                        "as --thrust-axis=-z)")
    parser.add_argument("--allow-damaged", action="store_true",
                        help="analyse what is intact in a damaged bag, reporting every loss")


class _Bar:
    """A one-line progress bar on stderr."""

    def __init__(self) -> None:
        self._last = -1

    def __call__(self, fraction: float, message: str) -> None:
        percent = int(100 * min(max(fraction, 0.0), 1.0))
        if percent == self._last:
            return
        self._last = percent
        filled = percent // 4
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (25 - filled)}] {percent:3d}% {message:40.40}")
        if percent == 100:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    """Run the analysis; errors propagate (BagError, AnalysisError, ValueError) to the caller."""
    # Imported here so that building the robochlam parser stays cheap.
    from robochlam_nodes.analysis.analyze import (
        TopicChoice,
        analyze_bag,
        summary_json,
        write_report,
    )
    from robochlam_nodes.analysis.images import read_calibration_file
    from robochlam_nodes.analysis.tail import load_tail_description

    if not 1 <= args.every <= 1_000_000:
        raise ValueError(f"--every must be in [1, 1000000], got {args.every}")
    if not (0.0 <= args.settle_periods <= 1000.0):
        raise ValueError(f"--settle-periods must be in [0, 1000], got {args.settle_periods}")
    tail = load_tail_description(args.tail) if args.tail else None
    calibration = read_calibration_file(args.calibration) if args.calibration else None
    progress = _Bar() if sys.stderr.isatty() else None
    summary = analyze_bag(
        args.bag,
        method=args.method,
        tail=tail,
        progress=progress,
        settle_periods=args.settle_periods,
        theory_curves=not args.no_theory_curves,
        topics=TopicChoice(thrust=args.thrust_topic, angle=args.angle_topic, joint=args.joint,
                           image=args.image_topic, thrust_axis=args.thrust_axis),
        tare=not args.no_tare,
        calibration=calibration,
        every=args.every,
        allow_damaged=args.allow_damaged,
    )
    files = write_report(summary, args.out)
    if args.json:
        print(summary_json(summary))
    else:
        for cond in summary.conditions:
            rel = cond.relative_mean_residual
            print(
                f"condition {cond.index}: omega {cond.angular_frequency_rad_s:.4g} rad/s, "
                f"a0 {cond.amplitude_rad:.4g} rad, calL {cond.dimensionless_length:.3f}, "
                f"{cond.cycles} cycles: measured {cond.measured_mean_force_n:.4g} +- "
                f"{cond.measured_mean_force_uncertainty_n:.2g} N, predicted ({cond.method}) "
                f"{cond.predicted_mean_force_n:.4g} N"
                + ("" if rel is None else f", relative residual {rel:+.1%}")
                + f" [thrust: {cond.thrust_source}]"
            )
            if cond.zero:
                print(f"  zero: {cond.zero}")
            if cond.no_load is not None:
                drift = cond.no_load["drift_n_per_s"]
                print(
                    f"  no-load correction from {len(cond.no_load['rests'])} rest(s): offset "
                    f"{cond.no_load['offset_n']:.3g} N"
                    + ("" if drift is None else f", drift {drift:.3g} N/s")
                    + f", zero uncertainty {cond.no_load['zero_uncertainty_n']:.2g} N"
                )
        if summary.integrity is not None and not summary.integrity["ok"]:
            lost = summary.integrity["lost_messages"]
            print("DAMAGED BAG: " + "; ".join(summary.integrity["problems"])
                  + (f"; lost: {lost}" if lost else ""))
        for note in summary.notes:
            print(f"note: {note}")
        print(f"report: {', '.join(str(f) for f in files)}")
    return 0
