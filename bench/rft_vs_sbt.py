"""RFT's own model error: the RFT-vs-SBT map over L/a, L/h, calL and a0.

At every grid point (the paper's tail, L = 0.20 m and A = 6.1e-4 N m^2, in mu = 3.18 Pa s, with
a = L / (L/a), a wall at h = L / (L/h), omega from calL) it runs the non-local rung
(``ehd.sbt.predict``, Richardson-extrapolated) and converged nonlinear RFT with the project's
coefficients for that wire (near-wall formula, or Cox's without a wall), and records
|RFT - SBT| / |SBT|. ``auto`` reads the map through ``ehd.sbt.rft_model_error``.

Writes robochlam_nodes/robochlam_nodes/ehd/data/rft_vs_sbt.json (the table ``auto`` uses),
bench/results/rft_vs_sbt.{json,md,png}.

    OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/rft_vs_sbt.py [--quick] [--workers 2]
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
    "slenderness": [200.0, 800.0, 3200.0],
    "length_over_wall": [0.0, 1.0, 4.444, 20.0, 40.0],
    "dimensionless_lengths": [0.5, 0.8, 1.2, 1.73, 2.2, 3.11, 4.0, 8.0],
    "amplitudes_rad": [0.1, 0.814, 1.4],
}
QUICK = {
    "slenderness": [200.0, 3200.0],
    "length_over_wall": [0.0, 4.444],
    "dimensionless_lengths": [1.73, 3.11],
    "amplitudes_rad": [0.1, 0.814],
}


def progress(msg: str) -> None:
    print(f"[bench rft_vs_sbt {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def write_markdown(data: dict, path: Path) -> None:
    err = np.asarray(data["relative_error"])
    signed = np.asarray(data["signed_error"])
    lines = [
        "# RFT's model error against the non-local rung (SBT)",
        "",
        f"Measured {data['measured']} on {data['machine']} (load average at start "
        f"{data['load_average']}), {data['wall_time_s']:.0f} s. Command: "
        "`OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/rft_vs_sbt.py --workers 2`.",
        "",
        "Paper tail (L = 0.20 m, A = 6.1e-4 N m^2, mu = 3.18 Pa s); a = L / (L/a); wall at "
        "h = L / (L/h) parallel to the plane of motion (L/h = 0: no wall). RFT: converged "
        f"nonlinear eqs. 5-6 with {data['rft_coefficients']}. SBT: regularized Stokeslets with "
        "Blake's images, ends graded to eps/16, N and steps adaptive to "
        f"{data['sbt_resolution']['adaptive_tolerance']:g}, Richardson-extrapolated with the "
        f"measured order {data['sbt_resolution']['space_order']:g}. The near-wall RFT "
        "coefficients assume a << h << L: at L/h = 1 (h = L) and at h/a < 10 they are applied "
        "outside that range, which is part of the error measured here.",
        "",
        "Signed error (RFT - SBT) / SBT of the mean force, in %, per (L/a, L/h); rows a0, "
        "columns calL:",
        "",
    ]
    lens = data["dimensionless_lengths"]
    for i, la in enumerate(data["slenderness"]):
        for j, lh in enumerate(data["length_over_wall"]):
            wall = "no wall" if lh == 0.0 else f"L/h = {lh:g}"
            lines += [f"**L/a = {la:g}, {wall}**", "",
                      "| a0 \\ calL | " + " | ".join(f"{x:g}" for x in lens) + " |",
                      "|---" * (len(lens) + 1) + "|"]
            for m, a0 in enumerate(data["amplitudes_rad"]):
                cells = " | ".join(f"{100 * signed[i, j, k, m]:+.1f}" for k in range(len(lens)))
                lines.append(f"| {a0:g} | {cells} |")
            lines.append("")
    est = np.asarray(data["sbt_error_estimate"])
    lines += [
        f"Largest |RFT - SBT| / SBT: {100 * err.max():.1f} %; smallest: {100 * err.min():.2f} %. "
        f"SBT's own error estimate: at most {100 * est.max():.2f} % (median "
        f"{100 * float(np.median(est)):.2f} %).",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    signed = np.asarray(data["signed_error"])
    lens = data["dimensionless_lengths"]
    walls = data["length_over_wall"]
    fig, axes = plt.subplots(1, len(walls), figsize=(4 * len(walls), 3.6), sharey=True)
    for j, (ax, lh) in enumerate(zip(np.atleast_1d(axes), walls, strict=True)):
        for i, la in enumerate(data["slenderness"]):
            for m, a0 in enumerate(data["amplitudes_rad"]):
                ax.plot(lens, 100 * signed[i, j, :, m], marker="o", ms=3,
                        ls=["-", "--", ":"][m % 3], color=f"C{i}",
                        label=f"L/a={la:g}, a0={a0:g}")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title("no wall" if lh == 0.0 else f"L/h = {lh:g}")
        ax.set_xlabel("calL")
    np.atleast_1d(axes)[0].set_ylabel("(RFT - SBT) / SBT of <F>  [%]")
    np.atleast_1d(axes)[-1].legend(fontsize=6)
    fig.suptitle("RFT's own model error, measured against regularized Stokeslets with the wall")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 16-point grid (not committed)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    args = parser.parse_args(argv)
    grid = QUICK if args.quick else GRID
    load = os.getloadavg()[0]
    start = time.perf_counter()
    last = [0.0]

    def on_step(done: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] > 5.0 or done == total:
            last[0] = now
            progress(f"{done}/{total} points, {now - start:.0f} s")

    data = sbt.measure_rft_errors(
        grid["slenderness"], grid["length_over_wall"], grid["dimensionless_lengths"],
        grid["amplitudes_rad"], on_step=on_step, workers=args.workers,
    )
    data.update({
        "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
        "load_average": round(load, 1),
        "wall_time_s": time.perf_counter() - start,
    })
    RESULTS.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    (RESULTS / f"rft_vs_sbt{suffix}.json").write_text(json.dumps(data, indent=1) + "\n")
    write_markdown(data, RESULTS / f"rft_vs_sbt{suffix}.md")
    plot(data, RESULTS / f"rft_vs_sbt{suffix}.png")
    if not args.quick:
        sbt.MAP_FILE.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    progress(f"done in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
