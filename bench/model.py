"""Model benchmark: cost vs error of every method, stability map, linear throughput.

For each method and resolution (N points, dt) it measures the cost of one prediction (median
wall time) and the relative error of the mean force against a converged nonlinear reference at
the paper scenes (a0 = 0.435, calL = 1.73 / 2.20 / 3.11) and at a0 = 0.814 and 1.2
(calL = 2.20); the stability (spectral radius, plus runs from rest) of the explicit and implicit
linear-fd schemes over (dt, ds); and the throughput / latency of the closed-form calF.

The PyElastica peer is included when bench/pyelastica_peer.py exists (function
``run_pyelastica(scene, n_elements, dt_s) -> (mean_force_n, compute_time_s)``).

Also measured: the periodic-orbit solver (:mod:`robochlam_nodes.ehd.periodic`) at every scene
and resolution (N nodes, K half-period samples), its goals (<= 5 ms for 1e-4 at the paper's
scenes, the Fig. 2 nonlinear curves of 200 calL points at a0 = 0.435 and 0.814 in <= 1 s,
>= 1000x PyElastica at equal error). ``--reuse-peer`` takes the PyElastica rows from the
committed bench/results/model.json instead of running PyElastica again (it needs numba and
takes minutes; its rows do not depend on our solvers).

Writes bench/results/model.{md,json,png} and bench/results/model_stability.png.

    taskset -c 1 python bench/model.py [--quick] [--reuse-peer]
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# One BLAS thread: the solvers' matrices are small, and threads only contend on a shared machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.ehd import linear, linear_fd, methods, nonlinear, periodic  # noqa: E402
from robochlam_nodes.ehd.errors import ConvergenceError  # noqa: E402
from robochlam_nodes.ehd.scene import Scene, paper_scene  # noqa: E402

RESULTS = ROOT / "bench" / "results"

SCENES = [
    ("paper a0=0.435 calL=1.73", 0.50, 0.435),
    ("paper a0=0.435 calL=2.20", 1.31, 0.435),
    ("paper a0=0.435 calL=3.11", 5.24, 0.435),
    ("a0=0.814 calL=2.20", 1.31, 0.814),
    ("a0=1.2 calL=2.20", 1.31, 1.2),
]
GOAL_SCENE = "a0=0.814 calL=2.20"
FULL = {
    "fd": [(20, 32), (40, 64), (80, 128), (160, 256)],
    "nonlinear": [(10, 12), (13, 16), (17, 24), (21, 24), (25, 32), (33, 48)],
    "periodic": [(11, 4), (13, 4), (15, 4), (17, 4), (19, 4), (21, 6), (25, 8), (33, 12)],
    "curve_resolution": (21, 4),
    "curve_points": 200,
    "curve_range": (0.5, 5.0),
    "reference": (41, 192),
    "check": (33, 128),
    "peer": [20],
    "peer_goal": [10, 20, 40],
    "peer_fallback_dt_s": 5e-5,
    "repeats": 5,
    "stab_points": [8, 12, 16, 24, 32, 48, 64],
    "stab_dts": np.logspace(-9, 1, 31),
    "throughput_size": 1_000_000,
}
QUICK = {
    **FULL,
    "fd": [(20, 32), (40, 64), (80, 128)],
    "nonlinear": [(10, 12), (17, 24), (25, 32)],
    "periodic": [(13, 4), (17, 4), (21, 6)],
    "reference": (33, 128),
    "check": (25, 96),
    "peer": [10],
    "peer_goal": [10, 20],
    "repeats": 3,
    "stab_points": [8, 16, 32],
    "stab_dts": np.logspace(-9, 1, 11),
    "throughput_size": 200_000,
}


def progress(msg: str) -> None:
    print(f"[bench model {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Cost of ``fn()``: the smallest CPU time over ``repeats`` calls, and the last result.

    CPU time, not wall time: the machine is shared, and other load inflates wall times by
    up to an order of magnitude (the load average is recorded with the results).
    """
    times = []
    out = None
    for _ in range(repeats):
        start = time.process_time()
        out = fn()
        times.append(time.process_time() - start)
    return min(times), out


def load_peer() -> tuple[Any, str]:
    """The peer module (with run_pyelastica) or None, and a note saying which."""
    path = ROOT / "bench" / "pyelastica_peer.py"
    if not path.exists():
        return None, "peer not available: bench/pyelastica_peer.py does not exist"
    spec = importlib.util.spec_from_file_location("pyelastica_peer", path)
    if spec is None or spec.loader is None:
        return None, "peer not available: cannot load bench/pyelastica_peer.py"
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError as exc:
        return None, f"peer not available: {exc}"
    if getattr(module, "run_pyelastica", None) is None:
        return None, "peer not available: no run_pyelastica in bench/pyelastica_peer.py"
    note = (
        "bench/pyelastica_peer.py run_pyelastica (explicit Cosserat rod with RFT forcing and a "
        "driven base angle, scaled inertia), dt from its stable_dt"
    )
    if "base" in inspect.signature(module.run_pyelastica).parameters:
        note += ", base='centred' (the peer bench's default)"
    return module, note


def peer_run(peer: Any, scene: Scene, n: int, dt: float) -> tuple[float, float]:
    if "base" in inspect.signature(peer.run_pyelastica).parameters:
        return peer.run_pyelastica(scene, n, dt, base="centred")
    return peer.run_pyelastica(scene, n, dt)


def peer_step(peer: Any, scene: Scene, n: int, cfg: dict) -> float:
    helper = getattr(peer, "stable_dt", None)
    return float(helper(scene, n)) if helper is not None else cfg["peer_fallback_dt_s"]


def rel(value: float, ref: float) -> float:
    return abs(value - ref) / abs(ref)


def bench_scene(name: str, scene: Scene, cfg: dict, peer: Any) -> dict:
    reps = cfg["repeats"]
    out: dict[str, Any] = {"scene": name, "calL": scene.dimensionless_length,
                           "a0": scene.actuation.amplitude_rad}
    n_ref, s_ref = cfg["reference"]
    progress(f"{name}: nonlinear reference N={n_ref}, S={s_ref}")
    t_ref, ref_sol = median_time(lambda: nonlinear.solve_periodic(
        scene, n_ref, s_ref, periodic_tolerance=1e-8, max_periods=200), 1)
    n_chk, s_chk = cfg["check"]
    chk = nonlinear.solve_periodic(scene, n_chk, s_chk, periodic_tolerance=1e-8, max_periods=200)
    ref = ref_sol.mean_force_n
    out["reference"] = {"n_points": n_ref, "steps_per_period": s_ref, "mean_force_n": ref,
                        "cost_s": t_ref, "check_resolution": [n_chk, s_chk],
                        "uncertainty": rel(chk.mean_force_n, ref)}
    rows = []
    lin_exact = linear.mean_thrust(scene)
    t_lin, pred = median_time(lambda: linear.solve(scene), max(reps, 50))
    rows.append({"method": "linear", "resolution": "closed form", "n_points": None, "dt_s": None,
                 "cost_s": t_lin, "mean_force_n": pred.mean_force_n,
                 "error": rel(pred.mean_force_n, ref), "discretization_error": 0.0})
    t_mean, _ = median_time(lambda: linear.mean_thrust(scene), 2000)
    rows.append({"method": "linear (mean only)", "resolution": "closed form", "n_points": None,
                 "dt_s": None, "cost_s": t_mean, "mean_force_n": lin_exact,
                 "error": rel(lin_exact, ref), "discretization_error": 0.0})
    period = 2 * np.pi / scene.actuation.angular_frequency_rad_s
    for scheme in ("crank-nicolson", "bdf2"):
        for n, k in cfg["fd"]:
            progress(f"{name}: linear-fd {scheme} N={n} K={k}")
            t, pred = median_time(
                lambda n=n, k=k, scheme=scheme: linear_fd.solve(scene, n, k, scheme), reps)
            rows.append({"method": f"linear-fd ({scheme})", "resolution": f"N={n}, K={k}",
                         "n_points": n, "dt_s": period / k, "cost_s": t,
                         "mean_force_n": pred.mean_force_n, "error": rel(pred.mean_force_n, ref),
                         "discretization_error": rel(pred.mean_force_n, lin_exact)})
    for n, k in cfg["nonlinear"]:
        progress(f"{name}: nonlinear N={n} S={k}")
        t, sol = median_time(lambda n=n, k=k: nonlinear.solve_periodic(scene, n, k), reps)
        rows.append({"method": "nonlinear", "resolution": f"N={n}, S={k}", "n_points": n,
                     "dt_s": period / k, "cost_s": t, "mean_force_n": sol.mean_force_n,
                     "error": rel(sol.mean_force_n, ref),
                     "discretization_error": rel(sol.mean_force_n, ref)})
    for n, k in cfg["periodic"]:
        progress(f"{name}: periodic N={n} K={k}")
        t, sol = median_time(lambda n=n, k=k: periodic.solve(scene, n, k), max(reps, 9))
        rows.append({"method": "periodic", "resolution": f"N={n}, K={k}", "n_points": n,
                     "dt_s": None, "cost_s": t, "mean_force_n": sol.mean_force_n,
                     "error": rel(sol.mean_force_n, ref),
                     "discretization_error": rel(sol.mean_force_n, ref)})
    for tol in (1e-4,):
        t_auto, pred = median_time(lambda tol=tol: methods.predict(scene, tolerance=tol), reps)
        rows.append({"method": f"auto -> {pred.method}",
                     "resolution": f"auto (tol {tol:g}, estimate {pred.error_estimate:.1e})",
                     "n_points": None, "dt_s": None, "cost_s": t_auto,
                     "mean_force_n": pred.mean_force_n, "error": rel(pred.mean_force_n, ref),
                     "discretization_error": None, "estimate": pred.error_estimate})
    t_auto, pred = median_time(lambda: methods.predict(scene), reps)
    rows.append({"method": f"auto -> {pred.method}",
                 "resolution": f"auto (tol 1 %, estimate {pred.error_estimate:.1e})",
                 "n_points": None, "dt_s": None, "cost_s": t_auto,
                 "mean_force_n": pred.mean_force_n, "error": rel(pred.mean_force_n, ref),
                 "discretization_error": None, "estimate": pred.error_estimate})
    if isinstance(peer, dict):
        rows.extend(dict(r, reused=True) for r in peer.get(name, []))
    elif peer is None:
        rows.append({"method": "PyElastica", "resolution": "peer not available",
                     "n_points": None, "dt_s": None, "cost_s": None, "mean_force_n": None,
                     "error": None, "discretization_error": None})
    else:
        for n in cfg["peer_goal"] if name == GOAL_SCENE else cfg["peer"]:
            dt = peer_step(peer, scene, n, cfg)
            progress(f"{name}: PyElastica n_elements={n} dt={dt:.3g} s")
            start = time.perf_counter()
            force, cost = peer_run(peer, scene, n, dt)
            wall = time.perf_counter() - start
            rows.append({"method": "PyElastica", "resolution": f"n={n}, dt={dt:.3g} s",
                         "n_points": n, "dt_s": dt, "cost_s": float(cost), "wall_s": wall,
                         "mean_force_n": float(force), "error": rel(float(force), ref),
                         "discretization_error": rel(float(force), ref)})
    out["rows"] = rows
    return out


def stability_map(cfg: dict) -> dict:
    scene = paper_scene(1.31)
    length = scene.filament.length_m
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    result: dict[str, Any] = {"n_points": cfg["stab_points"],
                              "ds_m": [length / (n - 1) for n in cfg["stab_points"]],
                              "dt_s": list(map(float, cfg["stab_dts"])), "schemes": {},
                              "explicit_limit_s": [], "explicit_runs": []}
    for n in cfg["stab_points"]:
        lim = linear_fd.explicit_stability_limit(scene, n)
        h = length / (n - 1)
        result["explicit_limit_s"].append({"n_points": n, "limit_s": lim,
                                           "h4_xi_over_8A_s": h**4 / (8 * k)})
        for factor in (0.9, 1.1):
            try:
                hist = linear_fd.simulate(scene, n, factor * lim, 3000, "explicit-euler")
                outcome = f"bounded (max abs y = {np.max(np.abs(hist.y_m)):.2e} m)"
                stable = True
            except ConvergenceError as exc:
                outcome = str(exc).split(";")[0].replace("|y|", "abs y")
                stable = False
            result["explicit_runs"].append({"n_points": n, "dt_over_limit": factor,
                                            "stable": stable, "outcome": outcome})
    for scheme in ("explicit-euler", "crank-nicolson", "bdf2"):
        progress(f"stability map: {scheme}")
        grid = []
        for n in cfg["stab_points"]:
            grid.append([linear_fd.amplification_radius(scene, n, float(dt), scheme)
                         for dt in cfg["stab_dts"]])
        result["schemes"][scheme] = grid
    return result


def throughput(cfg: dict) -> dict:
    size = cfg["throughput_size"]
    ell = np.linspace(0.5, 10.0, size)
    t_vec, _ = median_time(lambda: linear.universal_force(ell), 5)
    per_call = []
    for _ in range(15):
        start = time.perf_counter()
        for _ in range(2000):
            linear.universal_force(2.2)
        per_call.append((time.perf_counter() - start) / 2000)
    scene = paper_scene(1.31)
    per_mean = []
    for _ in range(15):
        start = time.perf_counter()
        for _ in range(1000):
            linear.mean_thrust(scene)
        per_mean.append((time.perf_counter() - start) / 1000)
    t_pred, _ = median_time(lambda: methods.predict(scene, method="linear"), 200)
    return {"vector_size": size, "vector_time_s": t_vec, "evaluations_per_s": size / t_vec,
            "scalar_calF_latency_s": statistics.median(per_call),
            "scene_mean_force_latency_s": statistics.median(per_mean),
            "full_linear_prediction_s": t_pred}


def nonlocal_reference(res: dict) -> float | None:
    """The converged non-local (SBT) mean force of a panel's scene, if bench/sbt.py measured it.

    The paper scenes at a0 = 0.435 are the paper's wire (D = 0.5 mm, mu = 3.18 Pa s, h = 4.5 cm),
    so the best reference there is the non-local rung's converged value (bench/results/sbt.json,
    cost study); elsewhere there is none and the nonlinear RFT reference is the best one.
    """
    path = RESULTS / "sbt.json"
    if not path.exists() or abs(res.get("a0", 0.435) - 0.435) > 1e-9:
        return None
    for scene in json.loads(path.read_text())["cost"]:
        if abs(scene["calL"] - res["calL"]) <= 0.01:
            return float(scene["reference"]["mean_force_n"])
    return None


def plot_cost_error(results: list[dict], path: Path) -> None:
    """Error of every method's mean force against the best reference of each scene, vs cost.

    Where the wire is known (the paper scenes at a0 = 0.435) the reference is the converged
    non-local rung, and RFT's model error (its converged nonlinear value against that
    reference) is drawn as the floor no RFT method can go below; elsewhere the reference is the
    converged nonlinear RFT value (its reference check dotted). The last panel is the
    discretization error alone, each method against its own limit.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    styles = {"linear": ("k", "*"), "linear-fd (crank-nicolson)": ("tab:blue", "o"),
              "linear-fd (bdf2)": ("tab:cyan", "s"), "nonlinear": ("tab:red", "D"),
              "periodic": ("tab:purple", "v"), "PyElastica": ("tab:green", "^")}
    for ax, res in zip(axes.flat, results, strict=False):
        best = nonlocal_reference(res)
        ref = res["reference"]["mean_force_n"] if best is None else best
        for method, (color, marker) in styles.items():
            rows = [r for r in res["rows"] if r["method"] == method and r["cost_s"] is not None
                    and r.get("mean_force_n") is not None]
            if not rows:
                continue
            errors = [abs(r["mean_force_n"] / ref - 1.0) for r in rows]
            ax.loglog([r["cost_s"] for r in rows], [max(e, 1e-9) for e in errors],
                      color=color, marker=marker, label=method)
        if best is None:
            ax.axhline(res["reference"]["uncertainty"] or 1e-9, color="gray", ls=":", lw=1)
            ax.set_ylabel("relative error of <F> vs nonlinear RFT ref.")
            ax.set_title(f"{res['scene']} (no non-local reference)")
        else:
            floor = abs(res["reference"]["mean_force_n"] / best - 1.0)
            ax.axhline(floor, color="tab:brown", ls="--", lw=1.2,
                       label=f"RFT model-error floor ({100 * floor:.1f} %)")
            plot_sbt_rung(ax, res, own_limit=True)
            ax.set_ylabel("relative error of <F> vs non-local (SBT) ref.")
            ax.set_title(f"{res['scene']}, paper wire, h = 4.5 cm")
        ax.set_xlabel("cost per prediction [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    ax = axes.flat[len(results)]
    res = next(r for r in results if r["scene"] == "paper a0=0.435 calL=2.20")
    for method, (color, marker) in styles.items():
        rows = [r for r in res["rows"] if r["method"] == method and r["cost_s"] is not None
                and method != "linear"]
        if rows:
            ax.loglog([r["cost_s"] for r in rows],
                      [max(r["discretization_error"], 1e-9) for r in rows],
                      color=color, marker=marker, label=method)
    plot_sbt_rung(ax, res, own_limit=True)
    ax.set_title("discretization error only (own limit), calL=2.20")
    ax.set_xlabel("cost per prediction [s]")
    ax.set_ylabel("relative error vs own converged limit")
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Mean-force error vs cost against the best reference of each scene "
                 "(non-local where the wire is known; RFT cannot go below its floor)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- The non-local rung (ehd.sbt), from bench/results/sbt.json (written by bench/sbt.py) ----


def plot_sbt_rung(ax: Any, res: dict, own_limit: bool) -> None:
    """Add the SBT curve (Richardson-extrapolated runs, CPU time) to one panel, if measured.

    Its error is against its own converged value (the cost study's reference), which is the
    panel's reference where the wire is known.
    """
    path = RESULTS / "sbt.json"
    if not path.exists() or abs(res.get("a0", 0.435) - 0.435) > 1e-9:
        return
    del own_limit
    for scene in json.loads(path.read_text())["cost"]:
        if abs(scene["calL"] - res["calL"]) > 0.01:
            continue
        rows = [r for r in scene["rows"] if r["richardson"]]
        ax.loglog([r["cost_s"] for r in rows], [max(r["error"], 1e-9) for r in rows],
                  color="tab:brown", marker="P", label="sbt")


def plot_stability(stab: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), sharey=True)
    ds = np.array(stab["ds_m"])
    dts = np.array(stab["dt_s"])
    lim = np.array([e["limit_s"] for e in stab["explicit_limit_s"]])
    for ax, (scheme, grid) in zip(axes, stab["schemes"].items(), strict=True):
        radius = np.array(grid)
        dd, tt = np.meshgrid(ds, dts, indexing="ij")
        ok = radius <= 1.0 + 1e-12
        ax.scatter(dd[ok], tt[ok], c="tab:green", marker="o", s=14, label="stable")
        ax.scatter(dd[~ok], tt[~ok], c="tab:red", marker="x", s=18, label="unstable")
        ax.loglog(ds, lim, "k--", lw=1, label="explicit limit 2/(K lambda_max) ~ ds^4 xi/(8A)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(f"{scheme}: spectral radius of the step")
        ax.set_xlabel("ds [m]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("dt [s]")
    axes[0].legend(fontsize=8, loc="upper left", framealpha=0.9)
    fig.suptitle("linear-fd stability map (paper scene, A = 6.1e-4 N m^2, xi_perp = 6.82 Pa s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt(value: float | None, spec: str = ".2e") -> str:
    return "—" if value is None else format(value, spec)


def write_markdown(report: dict, path: Path) -> None:
    lines = ["# Model benchmark", "",
             f"Run {report['started_utc']} UTC on {report['machine']}; affinity "
             f"{report['affinity']}; load average at start {report['load_average']}. "
             f"Total {report['total_s']:.0f} s. Cost = smallest CPU time of {report['repeats']} "
             "runs (closed form: 50+; periodic: 9+; PyElastica: one run), one BLAS thread.", "",
             "Error = |<F> - <F>_ref| / |<F>_ref| against the converged nonlinear solution "
             "(eqs. 5-6) of the same scene; 'discretization' = against the method's own "
             "converged limit (closed form for linear-fd, the reference for nonlinear). "
             f"PyElastica: {report['peer']}.", ""]
    tp = report["throughput"]
    lines += ["## Closed-form linear calF", "",
              "| quantity | measured | goal |", "|---|---|---|",
              f"| vectorized calF over {tp['vector_size']} calL | "
              f"{tp['evaluations_per_s']:.3g} evaluations/s | >= 1e6/s |",
              f"| one scene, calF(calL) | {tp['scalar_calF_latency_s'] * 1e6:.1f} us | <= 50 us |",
              f"| one scene, mean force from Scene | "
              f"{tp['scene_mean_force_latency_s'] * 1e6:.1f} us | |",
              f"| one full linear Prediction (64 phases x 101 points, shapes, thrust) | "
              f"{tp['full_linear_prediction_s'] * 1e6:.0f} us | |", ""]
    g = report["goals"]
    lines += ["## Goals", "", f"- nonlinear within 0.5 % at {GOAL_SCENE}: {g['nonlinear_goal']}",
              f"- PyElastica comparison: {g['peer_goal']}"]
    lines += ["- periodic within 1e-4 (goal <= 5 ms): " + "; ".join(g.get("periodic_goal", []))]
    lines += ["- periodic vs PyElastica at equal or better error (goal >= 1000x): "
              + ("; ".join(g.get("periodic_peer", [])) or "no PyElastica rows")]
    c = report.get("fig2")
    if c:
        errs = ", ".join(f"a0={a}: {v['max_relative_error']:.1e}" for a, v in c["curves"].items())
        lines += [f"- Fig. 2 nonlinear curves, {c['points']} calL points in "
                  f"[{c['range'][0]}, {c['range'][1]}] at a0 = 0.435 and 0.814 (periodic "
                  f"N={c['n_points']}, K={c['n_harmonics']}, continuation): {c['wall_s']:.2f} s "
                  f"wall, {c['cpu_s']:.2f} s CPU for both (goal <= 1 s); largest calF error vs "
                  f"N=33, K=16: {errs}"]
    lines += [""]
    for res in report["scenes"]:
        r = res["reference"]
        lines += [f"## {res['scene']} (calL = {res['calL']:.3f})", "",
                  f"Reference: nonlinear N={r['n_points']}, S={r['steps_per_period']}: "
                  f"<F> = {r['mean_force_n']:.6e} N ({r['cost_s']:.2f} s); check run "
                  f"N={r['check_resolution'][0]}, S={r['check_resolution'][1]} differs by "
                  f"{r['uncertainty']:.1e}.", "",
                  "| method | resolution | dt [s] | cost [s] | <F> [N] | error | "
                  "discretization |", "|---|---|---|---|---|---|---|"]
        for row in res["rows"]:
            lines.append(
                f"| {row['method']} | {row['resolution']} | {fmt(row['dt_s'], '.3g')} | "
                f"{fmt(row['cost_s'], '.3g')} | {fmt(row['mean_force_n'], '.5e')} | "
                f"{fmt(row['error'])} | {fmt(row['discretization_error'])} |")
        lines.append("")
    stab = report["stability"]
    lines += ["## Stability of linear-fd (paper scene)", "",
              "![stability](model_stability.png)", "",
              "| N | ds [m] | explicit limit [s] | ds^4 xi_perp/(8A) [s] | run at 0.9 limit | "
              "run at 1.1 limit |", "|---|---|---|---|---|---|"]
    for e, ds in zip(stab["explicit_limit_s"], stab["ds_m"], strict=True):
        runs = {r["dt_over_limit"]: r for r in stab["explicit_runs"]
                if r["n_points"] == e["n_points"]}
        lines.append(f"| {e['n_points']} | {ds:.4g} | {e['limit_s']:.3e} | "
                     f"{e['h4_xi_over_8A_s']:.3e} | {runs[0.9]['outcome']} | "
                     f"{runs[1.1]['outcome']} |")
    unstable = {s: int(np.sum(np.array(g) > 1.0 + 1e-12)) for s, g in stab["schemes"].items()}
    total = len(stab["n_points"]) * len(stab["dt_s"])
    lines += ["", f"Unstable (dt, ds) points out of {total} (dt from 1e-9 to 10 s): "
              + ", ".join(f"{s}: {u}" for s, u in unstable.items()) + ".", ""]
    lines += ["## Charts", "", "![error vs cost](model.png)", ""]
    if (RESULTS / "accuracy_map.png").exists():
        lines += ["Accuracy map of linear vs nonlinear (from bench/accuracy_map.py):", "",
                  "![accuracy map](accuracy_map.png)", ""]
    else:
        lines += ["Accuracy map: not present (bench/results/accuracy_map.png not generated).", ""]
    path.write_text("\n".join(lines))


def goals(results: list[dict]) -> dict:
    res = next(r for r in results if r["scene"] == GOAL_SCENE)
    nl = [r for r in res["rows"] if r["method"] == "nonlinear" and r["error"] <= 0.005]
    if nl:
        best = min(nl, key=lambda r: r["cost_s"])
        text = (f"cheapest {best['resolution']}: error {best['error']:.1e} in "
                f"{best['cost_s']:.3f} s (goal <= 0.1 s)")
    else:
        text = "no measured nonlinear resolution within 0.5 %"
    peers = [r for r in res["rows"] if r["method"] == "PyElastica" and r["cost_s"] is not None]
    if not peers:
        peer_text = "peer not available (no PyElastica run, no ratio reported)"
    else:
        parts = []
        for p in peers:
            ours = [r for r in res["rows"] if r["method"] == "nonlinear"
                    and r["error"] <= p["error"]]
            if ours:
                o = min(ours, key=lambda r: r["cost_s"])
                parts.append(f"PyElastica {p['resolution']}: error {p['error']:.1e} in "
                             f"{p['cost_s']:.2f} s; nonlinear {o['resolution']} reaches "
                             f"{o['error']:.1e} in {o['cost_s']:.3f} s: "
                             f"{p['cost_s'] / o['cost_s']:.0f}x faster")
            else:
                parts.append(f"PyElastica {p['resolution']}: error {p['error']:.1e} in "
                             f"{p['cost_s']:.2f} s (no nonlinear row as accurate)")
        peer_text = "; ".join(parts)
    return {"nonlinear_goal": text, "peer_goal": peer_text, **periodic_goals(results)}


def periodic_goals(results: list[dict]) -> dict:
    """The periodic solver's goals: 1e-4 in <= 5 ms per scene, >= 1000x PyElastica."""
    per_scene = []
    for res in results:
        ok = [r for r in res["rows"] if r["method"] == "periodic" and r["error"] <= 1e-4]
        if ok:
            best = min(ok, key=lambda r: r["cost_s"])
            per_scene.append(f"{res['scene']}: {best['resolution']}, error {best['error']:.1e} "
                             f"in {best['cost_s'] * 1e3:.2f} ms")
        else:
            per_scene.append(f"{res['scene']}: no periodic row within 1e-4")
    ratios = []
    for res in results:
        for p in (r for r in res["rows"] if r["method"] == "PyElastica" and r["cost_s"]):
            ours = [r for r in res["rows"] if r["method"] == "periodic"
                    and r["error"] <= p["error"]]
            if ours:
                o = min(ours, key=lambda r: r["cost_s"])
                ratios.append(f"{res['scene']}, PyElastica {p['resolution']} (error "
                              f"{p['error']:.1e}, {p['cost_s']:.2f} s) vs periodic "
                              f"{o['resolution']} (error {o['error']:.1e}, "
                              f"{o['cost_s'] * 1e3:.2f} ms): {p['cost_s'] / o['cost_s']:.0f}x")
    return {"periodic_goal": per_scene, "periodic_peer": ratios}


def fig2_curves(cfg: dict) -> dict:
    """Time the Fig. 2 nonlinear curves (200 calL points, a0 = 0.435 and 0.814) by continuation."""
    n, k = cfg.get("curve_resolution", (21, 4))
    points = cfg.get("curve_points", 200)
    lo, hi = cfg.get("curve_range", (0.5, 5.0))
    ells = np.linspace(lo, hi, points)
    out: dict[str, Any] = {"n_points": n, "n_harmonics": k, "points": points,
                           "range": [lo, hi], "curves": {}}
    wall = 0.0
    cpu = 0.0
    for a0 in (0.435, 0.814):
        scene = paper_scene(1.31, a0)
        progress(f"Fig. 2 curve a0={a0}: reference N=33, K=16")
        ref = periodic.dimensionless_force_curve(scene, ells, 33, 16)
        w0, c0 = time.perf_counter(), time.process_time()
        curve = periodic.dimensionless_force_curve(scene, ells, n, k)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        out["curves"][str(a0)] = {"max_relative_error": float(np.max(np.abs(curve / ref - 1))),
                                  "dimensionless_length": ells.tolist(),
                                  "dimensionless_force": curve.tolist()}
    out["wall_s"] = wall
    out["cpu_s"] = cpu
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robochlam bench model", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="coarser grids (about 1 min)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results directory")
    parser.add_argument("--reuse-peer", action="store_true",
                        help="take the PyElastica rows from the committed model.json")
    args = parser.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    started = time.time()
    args.out.mkdir(parents=True, exist_ok=True)
    peer: Any
    if args.reuse_peer:
        old = json.loads((args.out / "model.json").read_text())
        peer = {res["scene"]: [r for r in res["rows"] if r["method"] == "PyElastica"
                               and r["cost_s"] is not None] for res in old["scenes"]}
        peer_note = (f"{old['peer']}; rows reused from the run of {old['started_utc']} UTC "
                     "(not re-run)")
    else:
        peer, peer_note = load_peer()
    progress(peer_note)
    results = []
    for name, omega, a0 in SCENES:
        results.append(bench_scene(name, paper_scene(omega, a0), cfg, peer))
    progress("linear throughput")
    tp = throughput(cfg)
    stab = stability_map(cfg)
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "n/a"
    report = {
        "started_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(started)),
        "machine": f"{platform.machine()} {platform.python_version()} numpy {np.__version__}",
        "affinity": affinity,
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "repeats": cfg["repeats"],
        "quick": args.quick,
        "peer": peer_note,
        "scenes": results,
        "throughput": tp,
        "stability": stab,
        "goals": goals(results),
        "fig2": fig2_curves(cfg),
    }
    report["total_s"] = time.time() - started
    progress("writing results")
    (args.out / "model.json").write_text(json.dumps(report, indent=1, default=float))
    plot_cost_error(results, args.out / "model.png")
    plot_stability(stab, args.out / "model_stability.png")
    write_markdown(report, args.out / "model.md")
    progress(f"done in {report['total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
