"""Resolution and cost table of the adaptive non-local rung (ehd.sbt), the one ``auto`` reads.

On a (calL, L/h) grid (the paper's tail and wire, L/a = 800, a0 = 0.435; no wall and walls at
h = 20, 4.5 and 1 cm) it runs ``ehd.sbt.solve_periodic`` at N = 8, 16, 32, 64 (and N = 8 at half
the steps) and records the space-error estimate of the first adaptive level, the time-error
estimate, the observed order of the successive differences and the CPU time of every run, with
the cost model fitted to them (``ehd.sbt.measure_resolution``).

Writes robochlam_nodes/robochlam_nodes/ehd/data/sbt_resolution.json and
bench/results/sbt_resolution.md.

    OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/sbt_resolution.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.ehd import sbt  # noqa: E402

RESULTS = ROOT / "bench" / "results"
GRID = {
    "dimensionless_lengths": [0.5, 0.8, 1.2, 1.73, 2.2, 3.11, 4.0, 6.0, 8.0],
    "length_over_wall": [0.0, 1.0, 4.444, 20.0],
}
QUICK = {"dimensionless_lengths": [0.8, 2.2], "length_over_wall": [0.0, 4.444]}


def grid_table(title: str, ells: list, walls: list, cells: list[list[str]]) -> list[str]:
    """A markdown table: rows calL, columns L/h."""
    lines = ["", title, "", "| calL | " + " | ".join(f"L/h {w:g}" for w in walls) + " |",
             "|---|" + "---|" * len(walls)]
    for ell, row in zip(ells, cells, strict=True):
        lines.append(f"| {ell:g} | " + " | ".join(row) + " |")
    return lines


def report(data: dict, seconds: float, command: str) -> str:
    ells, walls = data["dimensionless_lengths"], data["length_over_wall"]
    orders = [o for row in data["observed_orders"] for cell in row for o in cell
              if np.isfinite(o)]
    cm = data["cost_model"]
    lines = [
        "# sbt: resolution, observed order and cost (the table `auto` reads)",
        "",
        f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
        f"{platform.machine()} {os.cpu_count()} cores, load average "
        f"{[round(v, 1) for v in os.getloadavg()]}, `{command}`, total {seconds:.0f} s. "
        f"Paper tail and wire (L/a = {data['slenderness']:g}), a0 = {data['amplitude_rad']}, "
        f"64 BDF4 steps per period, ends resolved to {data['end_finest_per_eps']:g} eps.",
        "",
        f"Observed order of the space error (log2 of successive differences, N = 8-16-32-64): "
        f"median {np.median(orders):.2f}, range {min(orders):.2f}-{max(orders):.2f} over "
        f"{len(orders)} pairs; the extrapolation uses p = {data['space_order']}.",
    ]
    lines += grid_table("Space-error estimate of N = 16 (relative; rows calL, columns L/h):",
                        ells, walls, [[f"{v:.1e}" for v in row] for row in data["space16"]])
    lines += grid_table("Observed orders per point (N 8-16-32 and 16-32-64):", ells, walls,
                        [[" / ".join(f"{v:.2f}" for v in cell) for cell in row]
                         for row in data["observed_orders"]])
    lines += [
        "",
        f"Cost model (CPU per run = periods x steps x (c1 Q + c2 Q^2), Q elements): "
        f"c1 = {cm['c1_s']:.2e} s, c2 = {cm['c2_s']:.2e} s; measured / model: median "
        f"{cm['median_ratio']:.2f}, range {cm['min_ratio']:.2f}-{cm['max_ratio']:.2f} over "
        f"{len(data['runs'])} runs.",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two calL, two walls")
    args = parser.parse_args()
    grid = QUICK if args.quick else GRID
    start = time.perf_counter()
    data = sbt.measure_resolution(
        grid["dimensionless_lengths"], grid["length_over_wall"],
        on_step=lambda d, t: print(f"[bench sbt_resolution] {d}/{t}", file=sys.stderr,
                                   flush=True),
    )
    seconds = time.perf_counter() - start
    command = "OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/sbt_resolution.py" + (
        " --quick" if args.quick else "")
    if not args.quick:
        sbt.RESOLUTION_FILE.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sbt_resolution.md").write_text(report(data, seconds, command), encoding="utf-8")
    print((RESULTS / "sbt_resolution.md").read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
