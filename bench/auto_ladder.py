"""Does ``auto`` keep its word on the ladder? auto --tolerance 0.01 with the wire vs a reference.

Scenes: the paper tail (L = 0.20 m, A = 6.1e-4 N m^2, a0 = 0.435) and the paper wire
(mu = 3.18 Pa s, D = 0.5 mm) at calL 0.8-4, with walls at h = 1, 4.5 and 20 cm and without a
wall, plus Fig. 2's further calL at the paper tank (h = 4.5 cm). RFT coefficients: the
near-wall formula (Cox's without a wall), as ``robochlam model --viscosity --diameter
--wall-distance`` uses them.

Reference: the non-local rung at a tight tolerance (``sbt.predict(tolerance=REF_TOLERANCE)``,
its own estimate listed); the reference rung is also compared with the independent
regularized-Stokeslet chain of issue 24 (6.9162e-4 N; that scene takes calL from the paper's
coefficients, 6.82 / 3.47 Pa s). For each scene: the method auto chose,
|auto / reference - 1| and auto's own estimate. Goal: within 1 % and never beyond 1.5x the
estimate.

Writes bench/results/auto_ladder.{json,md}.

    OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/auto_ladder.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.ehd import methods, sbt  # noqa: E402
from robochlam_nodes.ehd.scene import Actuation, Filament, Scene, paper_scene  # noqa: E402

RESULTS = ROOT / "bench" / "results"
TOLERANCE = 0.01
REF_TOLERANCE = 0.002
CHAIN_1_73 = 6.9162e-4  # N, issue 24's independent chain, paper wire, h = 4.5 cm
FULL = {
    "lengths": [0.8, 1.2, 1.73, 2.2, 3.11, 4.0],
    "walls_m": [0.01, 0.045, 0.2, None],
    "extra_paper_lengths": [1.5, 2.0, 2.6, 3.6],
}
QUICK = {"lengths": [1.73, 3.11], "walls_m": [0.01, None], "extra_paper_lengths": []}


def scene_for(ell: float, wall_m: float | None) -> tuple[Scene, sbt.Wire]:
    wire = sbt.Wire(3.18, 0.5e-3, wall_m)
    drag = sbt.rft_drag_for(wire, 0.2)
    base = Scene(Filament(0.2, 6.1e-4), drag, Actuation(0.435, 1.0))
    return base.at_dimensionless_length(ell, 0.435), wire


def run(grid: dict) -> list[dict]:
    cases = [(ell, h) for h in grid["walls_m"] for ell in grid["lengths"]]
    cases += [(ell, 0.045) for ell in grid["extra_paper_lengths"]]
    rows = []
    for ell, h in cases:
        scene, wire = scene_for(ell, h)
        c0 = time.process_time()
        ref = sbt.predict(scene, wire=wire, tolerance=REF_TOLERANCE)
        c1 = time.process_time()
        pred = methods.predict(scene, tolerance=TOLERANCE, wire=wire, time_budget_s=None)
        c2 = time.process_time()
        error = abs(pred.mean_force_n / ref.mean_force_n - 1.0)
        row = {
            "calL": ell, "wall_m": h, "method": pred.method, "converged": pred.converged,
            "auto_mean_force_n": pred.mean_force_n, "auto_estimate": pred.error_estimate,
            "reference_mean_force_n": ref.mean_force_n, "reference_estimate": ref.error_estimate,
            "error": error, "ratio_to_estimate": error / max(pred.error_estimate, 1e-300),
            "auto_cpu_s": c2 - c1, "reference_cpu_s": c1 - c0, "message": pred.message,
        }
        rows.append(row)
        print(f"[bench auto_ladder] calL {ell} h {h}: {pred.method} error {error:.2e} "
              f"estimate {pred.error_estimate:.2e}", file=sys.stderr, flush=True)
    return rows


def chain_check() -> dict:
    """The reference rung at the chain's scene: the paper's coefficients (6.82 / 3.47 Pa s)
    set calL = 1.73, paper wire, h = 4.5 cm."""
    scene = paper_scene().at_dimensionless_length(1.73, 0.435)
    ref = sbt.predict(scene, wire=sbt.paper_wire(), tolerance=REF_TOLERANCE)
    return {"mean_force_n": ref.mean_force_n, "estimate": ref.error_estimate,
            "chain_mean_force_n": CHAIN_1_73, "relative": ref.mean_force_n / CHAIN_1_73 - 1.0}


def report(rows: list[dict], seconds: float, command: str, chain: dict | None) -> str:
    worst = max(r["error"] for r in rows)
    worst_ratio = max(r["ratio_to_estimate"] for r in rows)
    ok = worst <= TOLERANCE and worst_ratio <= 1.5 and all(r["converged"] for r in rows)
    lines = [
        "# auto on the ladder: tolerance 0.01 with the wire, against the non-local reference",
        "",
        f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {platform.machine()} "
        f"{os.cpu_count()} cores, load average {[round(v, 1) for v in os.getloadavg()]}, "
        f"`{command}`, {seconds:.0f} s. Reference: sbt at tolerance {REF_TOLERANCE} (its own "
        "estimate in the last column).",
        "",
        "Goal: within 1 % and never beyond 1.5x auto's own estimate: "
        f"**{'met' if ok else 'NOT met'}** (largest error {100 * worst:.2f} %, "
        f"largest error / estimate {worst_ratio:.2f}).",
        "",
        "| calL | wall h [m] | auto chose | error vs reference | auto's estimate "
        "| error / estimate | auto CPU [s] | reference estimate |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['calL']:g} | {r['wall_m'] if r['wall_m'] is not None else 'none'} | "
            f"{r['method']}{'' if r['converged'] else ' (not converged)'} | "
            f"{100 * r['error']:.3f} % | {100 * r['auto_estimate']:.3f} % | "
            f"{r['ratio_to_estimate']:.2f} | {r['auto_cpu_s']:.2f} | "
            f"{100 * r['reference_estimate']:.3f} % |"
        )
    climbed = sum(r["method"] == "sbt" for r in rows)
    lines += ["", f"auto climbed to sbt in {climbed} of {len(rows)} scenes (RFT's measured model "
                  "error plus the map's SBT uncertainty exceeds the tolerance there), so these "
                  "rows check the non-local rung's error bars; the RFT rungs' error bars against "
                  "the non-local reference are the RFT-vs-SBT map itself."]
    if chain is not None:
        lines += ["", "The reference rung against the independent regularized-Stokeslet chain of "
                      "issue 24 (paper's coefficients, calL 1.73, h = 4.5 cm): "
                      f"{100 * chain['relative']:+.3f} % (its estimate "
                      f"{100 * chain['estimate']:.3f} %)."]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="four scenes (not committed)")
    args = parser.parse_args()
    start = time.perf_counter()
    rows = run(QUICK if args.quick else FULL)
    chain = None if args.quick else chain_check()
    seconds = time.perf_counter() - start
    command = "OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/auto_ladder.py" + (
        " --quick" if args.quick else "")
    suffix = "_quick" if args.quick else ""
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"auto_ladder{suffix}.json").write_text(
        json.dumps({"rows": rows, "chain": chain}, indent=1) + "\n")
    text = report(rows, seconds, command, chain)
    (RESULTS / f"auto_ladder{suffix}.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
