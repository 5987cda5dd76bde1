"""``robochlam model``: one elastohydrodynamic prediction for one scene.

Scene options (SI units) follow docs/formats.md; anything not given comes from the paper scene
(L = 0.20 m, A = 6.1e-4 N m^2, xi_perp = 6.82 Pa s, xi_par = 3.47 Pa s, a0 = 0.435 rad,
omega = 1.31 rad/s). Errors are raised as ModelError / ValueError for the dispatcher to print.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from robochlam_nodes.ehd import scene as scn
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.methods import (
    DEFAULT_TIME_BUDGET_S,
    DEFAULT_TOLERANCE,
    method_names,
    predict,
)
from robochlam_nodes.ehd.prediction import Prediction


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the ``robochlam model`` options on ``parser``."""
    tail = parser.add_argument_group("tail")
    tail.add_argument("--length", type=float, metavar="M", help="tail length [m] (0.20)")
    tail.add_argument(
        "--stiffness", type=float, metavar="NM2", help="bending stiffness A [N m^2] (6.1e-4)"
    )
    tail.add_argument(
        "--youngs-modulus", type=float, metavar="PA", help="Young's modulus [Pa] (needs --diameter)"
    )
    tail.add_argument("--diameter", type=float, metavar="M", help="wire diameter [m]")
    fluid = parser.add_argument_group("drag")
    fluid.add_argument("--xi-perp", type=float, metavar="PAS", help="normal drag [Pa s] (6.82)")
    fluid.add_argument("--xi-par", type=float, metavar="PAS", help="tangential drag [Pa s] (3.47)")
    fluid.add_argument(
        "--viscosity",
        type=float,
        metavar="PAS",
        help="viscosity [Pa s]: drag from --diameter (Cox free space, or near a wall)",
    )
    fluid.add_argument(
        "--wall-distance",
        type=float,
        metavar="M",
        help="distance to a plane wall [m] (near-wall drag 4 pi mu / ln(2h/a), valid for "
        "a << h << L; with --viscosity)",
    )
    fluid.add_argument(
        "--allow-xi-par-ge-xi-perp",
        action="store_true",
        help="accept xi_par >= xi_perp (no or reversed thrust) deliberately",
    )
    act = parser.add_argument_group("actuation")
    act.add_argument("--amplitude", type=float, metavar="RAD", help="base amplitude a0 (0.435)")
    act.add_argument("--omega", type=float, metavar="RAD_S", help="angular frequency (1.31)")
    parser.add_argument(
        "--method",
        choices=method_names(),
        default="auto",
        help="model method (auto: cheapest within --tolerance)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=DEFAULT_TOLERANCE,
        metavar="REL",
        help=f"relative error of the mean force for auto (default {DEFAULT_TOLERANCE})",
    )
    parser.add_argument(
        "--time-budget",
        type=float,
        default=DEFAULT_TIME_BUDGET_S,
        metavar="S",
        help=f"wall time the method may take [s] (default {DEFAULT_TIME_BUDGET_S:g})",
    )
    parser.add_argument(
        "--allow-unconverged",
        action="store_true",
        help="print a prediction that did not converge (the fallback) and exit 0",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _given(args: argparse.Namespace, *names: str) -> list[str]:
    return [name for name in names if getattr(args, name, None) is not None]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def scene_from_args(args: argparse.Namespace) -> scn.Scene:
    """Build the scene from parsed options (paper scene for anything not given).

    Raises:
        ModelError: For conflicting or incomplete option combinations.
        ValueError: For non-physical values (from the scene records).
    """
    length = scn.PAPER_LENGTH_M if args.length is None else args.length
    if args.stiffness is not None and args.youngs_modulus is not None:
        raise ModelError("give either --stiffness or --youngs-modulus with --diameter, not both")
    if args.youngs_modulus is not None:
        if args.diameter is None:
            raise ModelError("--youngs-modulus needs --diameter")
        filament = scn.Filament.from_youngs_modulus(length, args.youngs_modulus, args.diameter)
    else:
        stiffness = scn.PAPER_STIFFNESS_N_M2 if args.stiffness is None else args.stiffness
        filament = scn.Filament(length, stiffness)

    direct = _given(args, "xi_perp", "xi_par")
    geometric = _given(args, "viscosity", "wall_distance")
    if direct and geometric:
        raise ModelError(
            "give either --xi-perp and --xi-par or --viscosity (with --diameter and optional "
            f"--wall-distance), not both ({', '.join(_flag(n) for n in direct + geometric)})"
        )
    if direct:
        if len(direct) != 2:
            raise ModelError("--xi-perp and --xi-par must be given together")
        drag = scn.Drag(args.xi_perp, args.xi_par, args.allow_xi_par_ge_xi_perp)
    elif geometric:
        if args.viscosity is None:
            raise ModelError("--wall-distance needs --viscosity and --diameter")
        if args.diameter is None:
            raise ModelError("--viscosity needs --diameter")
        if args.wall_distance is not None:
            drag = scn.Drag.near_wall(args.viscosity, args.diameter, args.wall_distance)
        else:
            drag = scn.Drag.free_space(args.viscosity, args.diameter, length)
    else:
        drag = scn.Drag(scn.PAPER_XI_PERP_PA_S, scn.PAPER_XI_PAR_PA_S)
    actuation = scn.Actuation(
        0.435 if args.amplitude is None else args.amplitude,
        1.31 if args.omega is None else args.omega,
    )
    return scn.Scene(filament, drag, actuation)


def wire_from_args(args: argparse.Namespace) -> Any:
    """The wire geometry for the non-local rung: from --viscosity and --diameter, else None.

    With it, ``sbt`` uses this wire (without: the paper's, mu = 3.18 Pa s, D = 0.5 mm,
    h = 4.5 cm) and ``auto`` and the RFT methods count RFT's own model error.
    """
    if args.viscosity is None or args.diameter is None:
        return None
    from robochlam_nodes.ehd.sbt import Wire

    return Wire(args.viscosity, args.diameter, args.wall_distance)


def prediction_summary(scene: scn.Scene, pred: Prediction) -> dict[str, Any]:
    """The JSON object printed by ``robochlam model --json``."""
    return {
        "method": pred.method,
        "dimensionless_length": pred.dimensionless_length,
        "dimensionless_force": pred.dimensionless_force,
        "mean_force_n": pred.mean_force_n,
        "compute_time_s": pred.compute_time_s,
        "error_estimate": pred.error_estimate,
        "converged": pred.converged,
        "message": pred.message,
        "scene": {
            "length_m": scene.filament.length_m,
            "stiffness_n_m2": scene.filament.stiffness_n_m2,
            "xi_perp_pa_s": scene.drag.xi_perp_pa_s,
            "xi_par_pa_s": scene.drag.xi_par_pa_s,
            "amplitude_rad": scene.actuation.amplitude_rad,
            "angular_frequency_rad_s": scene.actuation.angular_frequency_rad_s,
            "penetration_length_m": scene.penetration_length_m,
            "force_scale_n": scene.force_scale_n,
        },
        "peak_thrust_n": float(pred.force_n.max()),
        "min_thrust_n": float(pred.force_n.min()),
    }


def _progress(done: int, total: int) -> None:
    print(f"\rmodel: step {done}/{total}", end="", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Execute ``robochlam model`` with parsed options; prints the result.

    Returns:
        0; 1 (with one line on stderr) when the prediction did not converge (a failure, a
        result refused as not credible, or the time budget ran out), unless
        ``--allow-unconverged``, which prints the fallback prediction.
    """
    scene = scene_from_args(args)
    hook = _progress if sys.stderr.isatty() and not args.json else None
    wire = wire_from_args(args)
    extra = {} if wire is None else {"wire": wire}
    pred = predict(
        scene,
        method=args.method,
        tolerance=args.tolerance,
        on_step=hook,
        time_budget_s=args.time_budget,
        **extra,
    )
    if hook is not None:
        print(file=sys.stderr)
    if not pred.converged and not args.allow_unconverged:
        print(
            f"ERROR: no converged prediction (--allow-unconverged prints the fallback): "
            f"{pred.message}",
            file=sys.stderr,
        )
        return 1
    summary = prediction_summary(scene, pred)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"method                {pred.method}{'' if pred.converged else ' (FALLBACK)'}")
    print(f"calL                  {pred.dimensionless_length:.4f}")
    print(f"calF                  {pred.dimensionless_force:.5f}")
    print(f"mean thrust           {pred.mean_force_n:.6e} N")
    print(
        f"thrust range          {summary['min_thrust_n']:.6e} .. {summary['peak_thrust_n']:.6e} N"
    )
    print(f"error estimate        {pred.error_estimate:.2e} (relative)")
    print(f"compute time          {pred.compute_time_s * 1e3:.3f} ms")
    print(f"message               {pred.message}")
    return 0
