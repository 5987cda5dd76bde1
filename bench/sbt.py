"""The non-local rung (ehd.sbt): cost vs accuracy, Fig. 2 with the SBT curve, the paper's tails.

1. Cost: at the paper scene (L = 0.20 m, D = 0.5 mm, h = 4.5 cm, a0 = 0.435, calL = 1.73 /
   2.20 / 3.11) the SBT mean force for N segments (64 BDF4 steps per period), plain and
   Richardson-extrapolated (the default prediction), against a converged reference (N = 96,
   96 steps, extrapolated). Goal: within 1 % of the converged value in <= 2 s.
2. Fig. 2 of the paper: calF vs calL for the paper's wire, linear theory, nonlinear RFT with the
   paper's coefficients and SBT with the wall (bench/results/sbt_fig2.png).
3. The paper's own tails: RFT (the paper's coefficients, converged nonlinear) vs SBT.

Also redraws bench/results/model.png from model.json so that the speed-accuracy chart carries
the SBT rung (bench/model.py reads sbt.json).

Writes bench/results/sbt.{json,md}, sbt_fig2.png (and refreshes model.png).

    OPENBLAS_NUM_THREADS=1 python bench/sbt.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.ehd import accuracy, linear, nonlinear, sbt  # noqa: E402
from robochlam_nodes.ehd.errors import ModelError  # noqa: E402
from robochlam_nodes.ehd.scene import (  # noqa: E402
    Drag,
    Filament,
    Scene,
    paper_scene,
)

RESULTS = ROOT / "bench" / "results"
PAPER_OMEGAS = (0.50, 1.31, 5.24)
#: Tolerance of the adaptive SBT predictions of Fig. 2 and the paper's tails.
SBT_TOLERANCE = 0.003
FULL = {
    "segments": [8, 16, 24, 32, 48, 64],
    "reference": (96, 96),
    "repeats": 3,
    "fig2_lengths": [0.8, 1.2, 1.5, 1.73, 2.0, 2.2, 2.6, 3.11, 3.6, 4.2],
    "tails": True,
}
QUICK = {
    "segments": [8, 16, 32],
    "reference": (64, 64),
    "repeats": 1,
    "fig2_lengths": [1.2, 2.2, 3.11],
    "tails": False,
}


def progress(msg: str) -> None:
    print(f"[bench sbt {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


WALL: dict[int, float] = {}


def timed(fn: Any, repeats: int) -> tuple[float, Any]:
    """Smallest CPU time of ``fn()`` over ``repeats`` calls, and its last result.

    CPU time, not wall time: the machine is shared (load average in the report), and wall time
    there measures the other jobs. The median wall time is kept in WALL[id(result)].
    """
    cpu, wall, out = [], [], None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    WALL[id(out)] = statistics.median(wall)
    return min(cpu), out


def cost_study(cfg: dict) -> list[dict]:
    out = []
    wire = sbt.paper_wire()
    for omega in PAPER_OMEGAS:
        scene = paper_scene(omega, 0.435)
        n_ref, s_ref = cfg["reference"]
        progress(f"omega {omega}: reference N = {n_ref}, S = {s_ref}")
        t_ref, ref = timed(lambda scene=scene, n_ref=n_ref, s_ref=s_ref: sbt.predict(
            scene, wire=wire, n_segments=n_ref, steps_per_period=s_ref,
            periodic_tolerance=1e-6), 1)
        rows = []
        for n in cfg["segments"]:
            for check in (False, True):
                if check and n < 8:
                    continue
                reps = cfg["repeats"] if n <= 32 else 1
                cost, pred = timed(lambda n=n, check=check, scene=scene: sbt.predict(
                    scene, wire=wire, n_segments=n, error_check=check), reps)
                rows.append({
                    "n_segments": n, "steps_per_period": sbt.DEFAULT_STEPS,
                    "richardson": check, "cost_s": cost, "wall_s": WALL[id(pred)],
                    "mean_force_n": pred.mean_force_n,
                    "error": abs(pred.mean_force_n / ref.mean_force_n - 1.0),
                    "error_estimate": pred.error_estimate,
                })
                progress(f"omega {omega}: N = {n}{' (Richardson)' if check else ''}: "
                         f"{cost:.2f} s, error {rows[-1]['error']:.1e}")
        out.append({
            "omega_rad_s": omega, "calL": scene.dimensionless_length,
            "reference": {"n_segments": n_ref, "steps_per_period": s_ref, "cost_s": t_ref,
                          "mean_force_n": ref.mean_force_n,
                          "error_estimate": ref.error_estimate},
            "rows": rows,
        })
    return out


def rft_mean(scene: Scene) -> float:
    n_ref, s_ref = accuracy.reference_resolution(scene.dimensionless_length)
    return nonlinear.solve_periodic(scene, n_ref, s_ref, periodic_tolerance=1e-6,
                                    max_periods=200).mean_force_n


def fig2(cfg: dict) -> dict:
    base = paper_scene()
    wire = sbt.paper_wire()
    rows = []
    for ell in cfg["fig2_lengths"]:
        scene = accuracy.scene_at(0.435, ell, base)
        t0 = time.process_time()
        pred = sbt.predict(scene, wire=wire, tolerance=SBT_TOLERANCE)
        cost = time.process_time() - t0
        rft = rft_mean(scene)
        rows.append({"calL": ell, "omega_rad_s": scene.actuation.angular_frequency_rad_s,
                     "calF_linear": float(linear.universal_force(ell)),
                     "calF_rft": scene.dimensionless_force(rft),
                     "calF_sbt": pred.dimensionless_force,
                     "sbt_error_estimate": pred.error_estimate, "sbt_cost_s": cost})
        progress(f"fig2 calL {ell}: RFT calF {rows[-1]['calF_rft']:.4f}, SBT "
                 f"{rows[-1]['calF_sbt']:.4f} ({cost:.1f} s CPU)")
    return {"amplitude_rad": 0.435, "wire": dataclasses.asdict(wire), "rows": rows}


def paper_tails() -> list[dict]:
    """RFT vs SBT for the tails of the paper's Fig. 2 (h = 4.5 cm for all)."""
    thin = paper_scene()
    thick_drag = Drag.near_wall(3.18, 0.61e-3, 0.045)
    tails = [(f"L = {length:.2f} m, D = 0.5 mm, a0 = 0.435", Scene(
        Filament(length, 6.1e-4), thin.drag, thin.actuation), sbt.Wire(3.18, 0.5e-3, 0.045))
        for length in (0.18, 0.20, 0.25, 0.30)]
    tails.append(("L = 0.18 m, D = 0.61 mm, a0 = 0.814", Scene(
        Filament(0.18, 1.3e-3), thick_drag, thin.actuation.__class__(0.814, 1.0)),
        sbt.Wire(3.18, 0.61e-3, 0.045)))
    rows = []
    for name, tail, wire in tails:
        for omega in PAPER_OMEGAS:
            scene = tail.with_actuation(angular_frequency_rad_s=omega)
            pred = sbt.predict(scene, wire=wire, tolerance=SBT_TOLERANCE)
            rft = rft_mean(scene)
            rows.append({"tail": name, "omega_rad_s": omega,
                         "calL": scene.dimensionless_length, "rft_mean_force_n": rft,
                         "sbt_mean_force_n": pred.mean_force_n,
                         "sbt_error_estimate": pred.error_estimate,
                         "rft_minus_sbt": rft / pred.mean_force_n - 1.0,
                         "map_estimate": map_estimate(scene, wire)})
            progress(f"{name}, omega {omega}: RFT - SBT {100 * rows[-1]['rft_minus_sbt']:+.1f} %")
    return rows


def map_estimate(scene: Scene, wire: sbt.Wire) -> float | None:
    """The RFT-vs-SBT map's estimate, None while the map is not built yet."""
    try:
        return sbt.rft_model_error(scene, wire)
    except ModelError:
        return None


def plot_fig2(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = data["rows"]
    ells = np.linspace(0.5, 4.5, 200)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(ells, linear.universal_force(ells), "k-", lw=1, label="linear theory (eq. 7)")
    ax.plot([r["calL"] for r in rows], [r["calF_rft"] for r in rows], "s--", color="tab:red",
            ms=4, label="nonlinear RFT, paper's xi (eqs. 5-6)")
    ax.errorbar([r["calL"] for r in rows], [r["calF_sbt"] for r in rows],
                yerr=[abs(r["calF_sbt"]) * r["sbt_error_estimate"] for r in rows],
                fmt="o-", color="tab:blue", ms=4,
                label="SBT: regularized Stokeslets + wall, a = 0.25 mm, h = 4.5 cm")
    ax.set_xlabel(r"$\mathcal{L}$")
    ax.set_ylabel(r"$\langle\mathcal{F}\rangle$ (scale: paper's $\xi_\perp - \xi_\parallel$)")
    ax.set_title("Paper Fig. 2 scene (L = 0.20 m, a0 = 0.435): the non-local rung")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def refresh_model_chart() -> str:
    """Redraw bench/results/model.png from model.json (bench/model.py adds the SBT rung)."""
    path = ROOT / "bench" / "model.py"
    data_path = RESULTS / "model.json"
    if not (path.exists() and data_path.exists()):
        return "model.png not refreshed (bench/model.py or model.json missing)"
    spec = importlib.util.spec_from_file_location("robochlam_bench_model", path)
    if spec is None or spec.loader is None:
        return "model.png not refreshed (cannot load bench/model.py)"
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenes = json.loads(data_path.read_text())["scenes"]
    module.plot_cost_error(scenes, RESULTS / "model.png")
    return "model.png redrawn from model.json with the SBT rung"


def goal(cost: list[dict]) -> dict:
    """Cheapest configuration within 1 % of the converged value, per scene, and the default."""
    out = []
    for scene in cost:
        ok = [r for r in scene["rows"] if r["error"] <= 0.01]
        best = min(ok, key=lambda r: r["cost_s"]) if ok else None
        default = next(r for r in scene["rows"]
                       if r["n_segments"] == sbt.DEFAULT_SEGMENTS and r["richardson"])
        out.append({"calL": scene["calL"], "cheapest_within_1pct": best, "default": default})
    return {"per_scene": out,
            "met": all(g["default"]["error"] <= 0.01 and g["default"]["cost_s"] <= 2.0
                       for g in out)}


def write_markdown(report: dict, path: Path) -> None:
    lines = [
        "# The non-local rung (ehd.sbt): cost, accuracy and RFT's model error",
        "",
        f"Measured {report['started_utc']} UTC on {report['machine']}, load average "
        f"{report['load_average']} (2 cores shared with other jobs, so costs are CPU times of "
        "the process, the smallest of 3 runs up to N = 32; wall times are in sbt.json), "
        f"`OPENBLAS_NUM_THREADS=1 python bench/sbt.py`, total {report['total_s']:.0f} s.",
        "",
        "## Cost: paper scene (L = 0.20 m, a = 0.25 mm, h = 4.5 cm, a0 = 0.435)",
        "",
        "Goal: an SBT mean force within 1 % of its own converged value in <= 2 s. "
        f"**{'met' if report['goal']['met'] else 'NOT met'}** with the default prediction "
        f"(N = {sbt.DEFAULT_SEGMENTS}, {sbt.DEFAULT_STEPS} BDF4 steps per period, "
        "Richardson-extrapolated from N/2, which also gives its error estimate):",
        "",
        "| calL | default: CPU [s] | error vs converged | its estimate | cheapest within 1 % |",
        "|---|---|---|---|---|",
    ]
    for g in report["goal"]["per_scene"]:
        d, b = g["default"], g["cheapest_within_1pct"]
        cheapest = "none" if b is None else (
            f"N = {b['n_segments']}{' + Richardson' if b['richardson'] else ''}: "
            f"{b['cost_s']:.2f} s ({100 * b['error']:.2f} %)")
        lines.append(f"| {g['calL']:.2f} | {d['cost_s']:.2f} | {100 * d['error']:.3f} % | "
                     f"{100 * d['error_estimate']:.2f} % | {cheapest} |")
    lines += ["", "All runs (error against the reference N = 96, 96 steps, extrapolated):", "",
              "| calL | N | Richardson | CPU [s] | error | estimate |",
              "|---|---|---|---|---|---|"]
    for scene in report["cost"]:
        for r in scene["rows"]:
            lines.append(f"| {scene['calL']:.2f} | {r['n_segments']} | "
                         f"{'yes' if r['richardson'] else 'no'} | {r['cost_s']:.3f} | "
                         f"{r['error']:.1e} | {r['error_estimate']:.1e} |")
    lines += ["", "## Fig. 2 with the SBT curve", "", "![Fig. 2](sbt_fig2.png)", "",
              "| calL | calF linear | calF nonlinear RFT | calF SBT | SBT - RFT |",
              "|---|---|---|---|---|"]
    for r in report["fig2"]["rows"]:
        lines.append(f"| {r['calL']:.2f} | {r['calF_linear']:.4f} | {r['calF_rft']:.4f} | "
                     f"{r['calF_sbt']:.4f} | "
                     f"{100 * (r['calF_sbt'] / r['calF_rft'] - 1):+.1f} % |")
    if report["tails"]:
        lines += ["", "## RFT vs SBT for the paper's own tails (wall at h = 4.5 cm)", "",
                  "RFT: converged nonlinear eqs. 5-6 with the paper's coefficients (6.82 / 3.47 "
                  "Pa s for the 0.5 mm wire; the near-wall formula for the 0.61 mm one). "
                  "Map: the RFT-vs-SBT map's conservative estimate used by `auto`.", "",
                  "| tail | omega [rad/s] | calL | RFT <F> [N] | SBT <F> [N] | (RFT - SBT) / SBT "
                  "| map |", "|---|---|---|---|---|---|---|"]
        for r in report["tails"]:
            lines.append(f"| {r['tail']} | {r['omega_rad_s']:.2f} | {r['calL']:.2f} | "
                         f"{r['rft_mean_force_n']:.3e} | {r['sbt_mean_force_n']:.3e} | "
                         f"{100 * r['rft_minus_sbt']:+.1f} % | "
                         + ("n/a" if r["map_estimate"] is None else
                            f"{100 * r['map_estimate']:.1f} %") + " |")
    lines += ["", report["model_chart"], ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robochlam bench sbt", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a few points (not committed)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results directory")
    args = parser.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    started = time.time()
    load = [round(x, 1) for x in os.getloadavg()]
    cost = cost_study(cfg)
    fig = fig2(cfg)
    tails = paper_tails() if cfg["tails"] else []
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    report = {
        "started_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(started)),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, numpy {np.__version__}",
        "load_average": load,
        "cost": cost,
        "goal": goal(cost),
        "fig2": fig,
        "tails": tails,
    }
    report["total_s"] = time.time() - started
    (args.out / f"sbt{suffix}.json").write_text(json.dumps(report, indent=1, default=float))
    plot_fig2(fig, args.out / f"sbt_fig2{suffix}.png")
    report["model_chart"] = "model.png not refreshed (quick run)" if args.quick else (
        refresh_model_chart())
    write_markdown(report, args.out / f"sbt{suffix}.md")
    progress(f"done in {report['total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
