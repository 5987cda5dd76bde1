"""Fit the tail and the fluid from a bag: ``robochlam fit BAG --tail FILE [--calibration FILE]``.

Estimates the bending stiffness A and the normal drag xi_perp (xi_par at the nominal ratio
unless ``--fit xi_par``) with a constant gauge offset as nuisance parameter (kept at 0, the
tared gauge, when the bag holds one condition only, as the live estimator does: a bag of
``robochlam run --record``), from the steady
conditions of the bag (found as ``robochlam analyze`` finds them): the period-mean thrust of
thrust/measured and the first harmonic of the tail's shape along s (tail/shape/measured, or
camera/image_raw tracked with the calibration). Uncertainties are one standard deviation,
from each datum's own measured noise (``--scale-by-chi2`` inflates them by sqrt(chi^2 / dof)); the
output gives chi^2 / dof with its p-value and verdict, the A-xi_perp correlation, each
condition's pulls, and names the conditions that disagree.
Writes a figure of the fit (``--figure``, default ``BAG_fit.png`` beside the bag).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

FITTABLE = ("stiffness", "xi_perp", "xi_par")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the fit options to ``parser``."""
    parser.add_argument("bag", help="bag directory or .mcap/.db3 file")
    parser.add_argument("--tail", required=True, metavar="TAIL.yaml",
                        help="nominal tail description (its length is kept; A and xi start the "
                        "fit and set the xi_par / xi_perp ratio)")
    parser.add_argument("--calibration", metavar="CALIB.yaml",
                        help="tail calibration, to track camera/image_raw when the bag has no "
                        "tail/shape/measured")
    parser.add_argument("--fit", action="append", default=[], metavar="NAME",
                        help="also fit NAME (xi_par); stiffness and xi_perp are always fitted")
    parser.add_argument("--figure", metavar="PNG", help="figure path (default: BAG_fit.png)")
    parser.add_argument("--tolerance", type=float, default=1e-3,
                        help="relative model tolerance for auto (default 1e-3)")
    parser.add_argument("--settle-periods", type=float, default=2.0,
                        help="periods excluded as transients")
    parser.add_argument("--scale-by-chi2", action="store_true",
                        help="scale the covariance by chi^2 / dof (default: the data's own "
                        "uncertainties stand)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Run the fit; errors (BagError, FitError, ValueError) propagate to the caller."""
    from robochlam_nodes.analysis.tail import load_tail_description
    from robochlam_nodes.fit.data import read_bag
    from robochlam_nodes.fit.fitter import fit_data
    from robochlam_nodes.fit.plot import write_figure

    extra = [name for name in args.fit if name not in FITTABLE]
    if extra:
        raise ValueError(f"--fit accepts {', '.join(FITTABLE)}; got {', '.join(extra)}")
    tail = load_tail_description(args.tail)
    calibration = None
    if args.calibration:
        from robochlam_nodes.vision.calibration import load_calibration

        calibration = load_calibration(args.calibration)
    data = read_bag(args.bag, tail.filament.length_m, calibration, args.settle_periods)
    result = fit_data(data, tail, fit_xi_par="xi_par" in args.fit, tolerance=args.tolerance,
                      fit_offset=len(data.conditions) >= 2, scale_by_chi2=args.scale_by_chi2)
    bag = Path(args.bag)
    figure = Path(args.figure) if args.figure else bag.with_name(bag.name.rstrip("/") + "_fit.png")
    write_figure(result, figure)
    out = result.to_dict()
    out["figure"] = str(figure)
    if args.json:
        print(json.dumps(out))
    else:
        p = out["parameters"]
        for key in ("stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s", "gauge_offset_n"):
            print(f"{key:16s} {p[key]['value']:.6g} +- {p[key]['uncertainty']:.2g}")
        if result.zero is not None:
            print(f"{'gauge_zero_n':16s} {result.zero.value:.3g} +- {result.zero.uncertainty:.2g} "
                  f"(not measured: prior +-{result.zero_prior_n:.2g} at t = "
                  f"{result.zero_t_s:.2f} s)")
        for basis in result.zero_bases:
            print(f"zero: {basis}")
        print(f"method {out['method']}; {len(out['conditions'])} conditions; figure {figure}")
        print(result.goodness_text())
        rho = result.stiffness_xi_perp_correlation
        # Close to +-1 the digits that matter are those of 1 - |rho|.
        shown = (f"{'+' if rho > 0 else '-'}(1 - {1.0 - abs(rho):.2g})" if abs(rho) > 0.9999
                 else f"{rho:+.4f}")
        print(f"correlation of A and xi_perp: {shown}")
        for c in result.conditions:
            print(("DISAGREES " if c in result.disagreeing() else "condition ") + c.describe())
        for note in out["notes"]:
            print(f"note: {note}", file=sys.stderr)
    return 0
