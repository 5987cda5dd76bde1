"""Sweep benchmark and example: the paper's tails swept on the virtual rig (`robochlam sweep`).

Tails (Yu, Lauga & Hosoi 2006, Fig. 2): the 0.5 mm steel wire (A = 6.1e-4 N m^2, xi_perp = 6.82,
xi_par = 3.47 Pa s) at L = 18, 20, 24, 30 cm with a0 = 0.435 rad, and the 0.61 mm wire
(A = 1.3e-3 N m^2, near-wall drag of 3.18 Pa s oil at 45 mm) at L = 18 cm with a0 = 0.814 rad.
Each tail is swept over ``--points`` calL values spread evenly over what omega in [0.4, 5] rad/s
reaches, with the default protocol (1 s tares, two-period ramps, two settle periods, three
averaged periods). The virtual rig's true tail is 3 % stiffer than the nominal description.

Measured: wall time of every sweep (measuring loop and report), simulated time / wall time,
a 10-point sweep of the paper's tail end to end (the command's own path, report and figures
included), the calF maximum of each tail (parabola through the top three points) and of the
pooled a0 = 0.435 points (least-squares parabola over calL within 0.35 of the largest calF),
against the linear and nonlinear theory maxima and the paper's calL ~ 2.1.

Writes bench/results/sweep_paper.{md,json,png} and bench/results/sweep_paper/<tail>/
(summary.json; Fig. 2/3/5 PNGs of the 20 cm tail, Fig. 2/5 of the 0.61 mm one). The bags stay in a
temporary folder (tens of MB) unless ``--keep DIR``.

    python bench/sweep_paper.py [--points 9] [--keep DIR] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

RESULTS = ROOT / "bench" / "results"
OMEGA_RANGE = (0.4, 5.0)
#: Half-width of the calL window, centred on the largest pooled calF, of the pooled parabola.
POOL_HALF_WIDTH = 0.35
TAILS = {
    "wire050_L18": ({"length_m": 0.18, "stiffness_n_m2": 6.1e-4, "xi_perp_pa_s": 6.82,
                     "xi_par_pa_s": 3.47}, 0.435),
    "wire050_L20": ({"length_m": 0.20, "stiffness_n_m2": 6.1e-4, "xi_perp_pa_s": 6.82,
                     "xi_par_pa_s": 3.47}, 0.435),
    "wire050_L24": ({"length_m": 0.24, "stiffness_n_m2": 6.1e-4, "xi_perp_pa_s": 6.82,
                     "xi_par_pa_s": 3.47}, 0.435),
    "wire050_L30": ({"length_m": 0.30, "stiffness_n_m2": 6.1e-4, "xi_perp_pa_s": 6.82,
                     "xi_par_pa_s": 3.47}, 0.435),
    "wire061_L18": ({"length_m": 0.18, "stiffness_n_m2": 1.3e-3, "viscosity_pa_s": 3.18,
                     "diameter_m": 0.61e-3, "wall_distance_m": 0.045}, 0.814),
}
#: Figures copied into bench/results/sweep_paper/<tail>/ (Fig. 3 of nine points is ~0.36 MB).
FIGURE_TAILS = {
    "wire050_L20": ("mean_force_vs_L.png", "tail_shapes.png", "shape_differences.png"),
    "wire061_L18": ("mean_force_vs_L.png", "shape_differences.png"),
}


def progress(msg: str) -> None:
    print(f"[bench sweep_paper {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _pooled_maximum(ells: np.ndarray, cal_f: np.ndarray) -> dict | None:
    centre = float(ells[int(np.argmax(cal_f))])
    sel = np.abs(ells - centre) <= POOL_HALF_WIDTH
    if np.count_nonzero(sel) < 4:
        return None
    coef = np.polyfit(ells[sel], cal_f[sel], 2)
    if not coef[0] < 0:
        return None
    x = -coef[1] / (2 * coef[0])
    return {"dimensionless_length": float(x), "dimensionless_force": float(np.polyval(coef, x)),
            "points": int(np.count_nonzero(sel)),
            "window": [centre - POOL_HALF_WIDTH, centre + POOL_HALF_WIDTH]}


def _chart(results: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    from robochlam_nodes.ehd import linear

    fig = Figure(figsize=(7.5, 5), layout="constrained")
    ax = fig.add_subplot()
    grid = np.linspace(1.0, 4.8, 200)
    ax.plot(grid, linear.universal_force(grid), "k-", lw=1.2, label="linear theory")
    drawn = set()
    for name, res in results["tails"].items():
        s = res["summary"]
        a0 = s["plan"]["settings"]["amplitude_rad"]
        curves = s.get("theory_curves_nonlinear")
        if curves and a0 not in drawn:
            ax.plot(curves["dimensionless_length"], curves["dimensionless_force"], "--",
                    lw=1.0, label=f"nonlinear theory a0={a0:g}")
            drawn.add(a0)
        pts = s["points"]
        ax.errorbar([p["dimensionless_length"] for p in pts],
                    [p["measured_dimensionless_force"] for p in pts],
                    yerr=[p["measured_dimensionless_force_uncertainty"] for p in pts],
                    fmt="o", ms=4, capsize=2, label=f"{name} (a0={a0:g})")
    pooled = results["pooled_maximum_a0_0.435"]
    if pooled is not None:
        ax.axvline(pooled["dimensionless_length"], color="tab:gray", lw=0.8, ls=":",
                   label=f"pooled max calL={pooled['dimensionless_length']:.2f}")
    ax.axvline(2.1, color="tab:red", lw=0.8, ls="-.", label="paper calL ~ 2.1")
    ax.set_xlabel(r"dimensionless length $\mathcal{L}$")
    ax.set_ylabel(r"dimensionless mean force $\mathcal{F}$")
    ax.set_title("virtual-rig sweeps of the paper's tails (Fig. 2 equivalent)")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=9, help="points per tail")
    parser.add_argument("--keep", type=Path, help="keep the sweep folders (bags) here")
    parser.add_argument("--quick", action="store_true",
                        help="3 points per tail, no 10-point timing run, results not written")
    args = parser.parse_args(argv)
    if args.quick:
        args.points = 3

    from robochlam_nodes.analysis.tail import tail_from_mapping
    from robochlam_nodes.cli.main import main as robochlam
    from robochlam_nodes.sweep.plan import SweepPlan, SweepSettings
    from robochlam_nodes.sweep.report import load_summary, parabola_vertex, theory_curves
    from robochlam_nodes.sweep.runner import run_sweep

    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "python": platform.python_version(), "cpus": os.cpu_count(),
            "load_before": os.getloadavg()[0], "points_per_tail": args.points}
    work = Path(tempfile.mkdtemp(prefix="sweep_paper."))
    base = args.keep if args.keep is not None else work
    results: dict = {"meta": meta, "tails": {}}
    started = time.perf_counter()
    try:
        for name, (spec, a0) in TAILS.items():
            tail = tail_from_mapping(spec, name)
            settings = SweepSettings(amplitude_rad=a0)
            lo = tail.scene(a0, OMEGA_RANGE[0]).dimensionless_length
            hi = tail.scene(a0, OMEGA_RANGE[1]).dimensionless_length
            # Strictly inside the omega range, so that the conversion's rounding stays in it.
            plan = SweepPlan.from_length_range(tail, settings, lo * 1.0005, hi * 0.9995,
                                               args.points)
            folder = base / name
            if folder.exists():
                shutil.rmtree(folder)
            progress(f"{name}: {args.points} points, calL {lo:.2f}-{hi:.2f}, a0 {a0}")
            point_walls: list[float] = []
            last = [time.perf_counter()]

            def on_point(m, walls=point_walls, last=last, name=name):
                now = time.perf_counter()
                walls.append(now - last[0])
                last[0] = now
                progress(f"  {name} point {m.point.index + 1}: calL "
                         f"{m.point.dimensionless_length:.3f} <F> {m.mean_force_n:.4e} N")

            t0 = time.perf_counter()
            res = run_sweep(plan, folder, on_point=on_point)
            total = time.perf_counter() - t0
            summary = res.summary
            sim_s = sum(p["measurement"]["t_end_s"] - p["measurement"]["t_start_s"]
                        for p in summary["points"])
            nl = theory_curves(tail, a0, [p["dimensionless_length"] for p in summary["points"]],
                               settings.tolerance, nonlinear_points=24)
            summary["theory_curves_nonlinear"] = nl[f"nonlinear a0={a0:g}"]
            ells = np.array([p["dimensionless_length"] for p in summary["points"]])
            cal_f = np.array([p["measured_dimensionless_force"] for p in summary["points"]])
            rel = [abs(p["relative_residual"]) for p in summary["points"]]
            results["tails"][name] = {
                "tail": spec, "amplitude_rad": a0,
                "calL_range": [float(ells.min()), float(ells.max())],
                "measure_wall_s": res.wall_time_s, "total_wall_s": total,
                "report_wall_s": total - res.wall_time_s,
                "median_point_wall_s": statistics.median(point_walls),
                "simulated_s": sim_s, "speedup_vs_real_time": sim_s / res.wall_time_s,
                "maximum": summary["maximum"],
                "median_abs_relative_residual": statistics.median(rel),
                "max_abs_relative_residual": max(rel),
                "parabola_check": parabola_vertex(ells, cal_f),
                "summary": summary,
            }
            progress(f"{name}: {res.wall_time_s:.1f} s measuring + "
                     f"{total - res.wall_time_s:.1f} s report; max "
                     f"{summary['maximum']['measured_parabola']}")
        pooled_l, pooled_f = [], []
        for res in results["tails"].values():
            if res["amplitude_rad"] == 0.435:
                pooled_l += [p["dimensionless_length"] for p in res["summary"]["points"]]
                pooled_f += [p["measured_dimensionless_force"] for p in res["summary"]["points"]]
        results["pooled_maximum_a0_0.435"] = _pooled_maximum(np.array(pooled_l),
                                                            np.array(pooled_f))
        if not args.quick:
            progress("10-point sweep of the paper's tail through 'robochlam sweep'")
            ten = base / "ten_points"
            if ten.exists():
                shutil.rmtree(ten)
            t0 = time.perf_counter()
            code = robochlam(["sweep", "--calL-range", "1.5:3.2:10", "--out", str(ten)])
            results["ten_point_sweep"] = {
                "exit_code": code, "wall_s": time.perf_counter() - t0,
                "measure_wall_s": load_summary(ten)["wall_time_s"],
                "command": "robochlam sweep --calL-range 1.5:3.2:10 --out DIR",
            }
        results["total_wall_s"] = time.perf_counter() - started
        meta["load_after"] = os.getloadavg()[0]
        if not args.quick:
            _write(results, base)
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    progress(f"done in {results['total_wall_s']:.0f} s")
    return 0


def _write(results: dict, base: Path) -> None:
    out = RESULTS / "sweep_paper"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name, res in results["tails"].items():
        (out / name).mkdir()
        (out / name / "summary.json").write_text(json.dumps(res["summary"], indent=2) + "\n")
        if name in FIGURE_TAILS:
            for fig in FIGURE_TAILS[name]:
                if (base / name / fig).exists():
                    shutil.copy(base / name / fig, out / name / fig)
    slim = {**results, "tails": {n: {k: v for k, v in r.items() if k != "summary"}
                                 for n, r in results["tails"].items()}}
    (RESULTS / "sweep_paper.json").write_text(json.dumps(slim, indent=2) + "\n")
    _chart(results, RESULTS / "sweep_paper.png")
    (RESULTS / "sweep_paper.md").write_text(_markdown(results))


def _fmt(entry: dict | None, key: str = "dimensionless_length") -> str:
    return "not bracketed" if entry is None else f"{entry[key]:.3f}"


def _markdown(results: dict) -> str:
    m = results["meta"]
    lines = [
        "# Sweep benchmark: the paper's tails on the virtual rig",
        "",
        f"Run {m['date']}, Python {m['python']}, {m['cpus']} CPUs, load "
        f"{m['load_before']:.2f} -> {m.get('load_after', float('nan')):.2f} (shared machine). "
        f"Command: `python bench/sweep_paper.py` ({m['points_per_tail']} points per tail, "
        "default protocol: 1 s tares, 2-period ramps, 2 settle periods, 3 averaged periods; "
        "simulated clock, true tail 3 % stiffer than the nominal one).",
        "",
        "| tail | a0 [rad] | calL range | measuring wall [s] | report wall [s] | median point "
        "[s] | sim/wall | calF max, measured (parabola) | nonlinear theory max | linear theory "
        "max | median abs residual |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results["tails"].items():
        mx = r["maximum"]
        lines.append(
            f"| {name} | {r['amplitude_rad']} | {r['calL_range'][0]:.2f}-{r['calL_range'][1]:.2f}"
            f" | {r['measure_wall_s']:.1f} | {r['report_wall_s']:.1f} | "
            f"{r['median_point_wall_s']:.2f} | {r['speedup_vs_real_time']:.0f}x | "
            f"{_fmt(mx['measured_parabola'])} | {_fmt(mx['nonlinear_theory'])} | "
            f"{_fmt(mx['linear_theory'])} | {r['median_abs_relative_residual']:.1%} |"
        )
    pooled = results["pooled_maximum_a0_0.435"]
    lines += [
        "",
        "Pooled a0 = 0.435 points (least-squares parabola over calL within "
        f"+-{POOL_HALF_WIDTH} of the largest calF): calF maximum at calL = {_fmt(pooled)}"
        + ("" if pooled is None else f" ({pooled['points']} points, calF "
           f"{pooled['dimensionless_force']:.4f})")
        + "; the paper's maximum: calL ~ 2.1.",
    ]
    ten = results.get("ten_point_sweep")
    if ten:
        lines += ["", f"10-point sweep end to end (`{ten['command']}`, report and figures "
                  f"included): {ten['wall_s']:.1f} s wall ({ten['measure_wall_s']:.1f} s "
                  f"measuring), exit code {ten['exit_code']}."]
    lines += [
        "",
        f"Total benchmark wall time: {results['total_wall_s']:.0f} s. Residuals are against the "
        "nominal tail's prediction (auto method), so they show the 3 % stiffness difference of "
        "the virtual rig's true tail, not zero. Per-tail summaries: "
        "`bench/results/sweep_paper/<tail>/summary.json`; figures: "
        + "; ".join(f"{n}: {', '.join(figs)}" for n, figs in FIGURE_TAILS.items())
        + ". Chart: `sweep_paper.png`.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
