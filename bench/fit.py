"""Fit benchmark: the cost of fitting one bag, what it recovers, and how honest its sigmas are.

1. A virtual-rig bag (true tail 3 % stiffer than nominal, oil 5 % less viscous, a gauge tare
   off by 2e-5 N; three conditions at a0 = 0.435, 10 periods each, shapes at 15 Hz; the first
   SETTLE periods of each are its switch transient) is written once; then ``read_bag``
   (conditions, period means, shape harmonics) and ``fit_data`` (model
   chosen by ``auto`` at 1e-3, and with the linear closed form) are timed (CPU time, smallest of
   ``--repeats``), and the recovered parameters are compared with the truth.
2. Coverage: ``--coverage`` noise realisations of the synthetic data path (closed-form model,
   four conditions): the fraction of 1-sigma (2-sigma) intervals holding the truth (68 % and
   95 % expected).

Writes bench/results/fit.{md,json,png} (the PNG is the fit's own figure for the rig bag).

    python bench/fit.py [--repeats 3] [--coverage 200]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.analysis.tail import TailDescription, paper_tail  # noqa: E402
from robochlam_nodes.ehd.scene import Drag, Filament, paper_scene  # noqa: E402
from robochlam_nodes.fit.data import read_bag  # noqa: E402
from robochlam_nodes.fit.fitter import fit_data  # noqa: E402
from robochlam_nodes.fit.plot import write_figure  # noqa: E402
from robochlam_nodes.fit.synthetic import synthetic_data  # noqa: E402
from robochlam_nodes.fit.virtual_bag import write_rig_bag  # noqa: E402

RESULTS = ROOT / "bench" / "results"
CONDITIONS = [(0.435, 1.8), (0.435, 3.2), (0.435, 5.24)]
PERIODS = 10
#: The conditions switch frequency without a ramp: their thrust settles over about 5 periods.
SETTLE = 5.0


def progress(msg: str) -> None:
    print(f"[bench fit {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def cpu(fn, repeats: int):  # type: ignore[no-untyped-def]
    best, wall, out = float("inf"), 0.0, None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        best = min(best, time.process_time() - c0)
        wall = time.perf_counter() - w0
    return best, wall, out


def coverage(repeats: int) -> dict:
    nominal = paper_tail()
    truth = TailDescription(
        Filament(0.2, nominal.filament.stiffness_n_m2 * 1.03),
        Drag(nominal.drag.xi_perp_pa_s * 0.95, nominal.drag.xi_par_pa_s * 0.95), "truth")
    acts = [(0.435, w) for w in (0.8, 1.31, 2.6, 5.24)]
    rng = np.random.default_rng(7)
    z = {"stiffness": [], "xi_perp": []}
    for k in range(repeats):
        data = synthetic_data(truth, acts, rng, thrust_sigma_n=5e-6, shape_sigma_m=3e-4,
                              frames=30, offset_n=3e-5)
        res = fit_data(data, nominal, method="linear")
        z["stiffness"].append((res.stiffness.value - truth.filament.stiffness_n_m2)
                              / res.stiffness.uncertainty)
        z["xi_perp"].append((res.xi_perp.value - truth.drag.xi_perp_pa_s) / res.xi_perp.uncertainty)
        if (k + 1) % 50 == 0:
            progress(f"coverage {k + 1}/{repeats}")
    out = {"repeats": repeats}
    for key, values in z.items():
        arr = np.abs(np.array(values))
        out[key] = {"within_1_sigma": float(np.mean(arr <= 1.0)),
                    "within_2_sigma": float(np.mean(arr <= 2.0)),
                    "pull_std": float(np.std(values)), "pull_mean": float(np.mean(values))}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robochlam bench fit", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per step")
    parser.add_argument("--coverage", type=int, default=200, help="noise realisations")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results directory")
    args = parser.parse_args(argv)
    started = time.time()
    load = [round(x, 2) for x in os.getloadavg()]
    tmp = Path(tempfile.mkdtemp(prefix="robochlam-bench-fit-"))
    try:
        bag = tmp / "bag"
        progress("writing the virtual-rig bag (the rig's nonlinear tail stepped at 5 ms)")
        c0, w0 = time.process_time(), time.perf_counter()
        cfg = write_rig_bag(bag, paper_scene(), CONDITIONS, PERIODS, np.random.default_rng(1))
        bag_cpu, bag_wall = time.process_time() - c0, time.perf_counter() - w0
        size = sum(p.stat().st_size for p in bag.rglob("*") if p.is_file())
        nominal = paper_tail()
        progress("read_bag")
        read_cpu, read_wall, data = cpu(lambda: read_bag(bag, 0.2, settle_periods=SETTLE),
                                        args.repeats)
        progress("fit (auto)")
        fit_cpu, fit_wall, result = cpu(lambda: fit_data(data, nominal), args.repeats)
        progress("fit (linear)")
        lin_cpu, lin_wall, lin = cpu(lambda: fit_data(data, nominal, method="linear"),
                                     args.repeats)
        write_figure(result, args.out / "fit.png")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    truth = {"stiffness_n_m2": cfg.filament.stiffness_n_m2, "xi_perp_pa_s": cfg.drag.xi_perp_pa_s}
    rows = []
    for name, res in (("auto", result), ("linear", lin)):
        for key, est in (("stiffness_n_m2", res.stiffness), ("xi_perp_pa_s", res.xi_perp)):
            rows.append({"model": f"{name} -> {res.method}", "parameter": key,
                         "value": est.value, "uncertainty": est.uncertainty,
                         "truth": truth[key], "pull": (est.value - truth[key]) / est.uncertainty})
    progress("coverage")
    cov = coverage(args.coverage)
    report = {
        "started_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(started)),
        "machine": f"{platform.machine()} {platform.python_version()} numpy {np.__version__}",
        "load_average": load,
        "bag": {"conditions": CONDITIONS, "periods": PERIODS, "settle_periods": SETTLE,
                "bytes": size, "write_cpu_s": bag_cpu,
                "write_wall_s": bag_wall, "messages_note": "thrust 200 Hz, actuation 100 Hz, "
                "shapes 15 Hz"},
        "read_cpu_s": read_cpu, "read_wall_s": read_wall,
        "fit_auto": {"cpu_s": fit_cpu, "wall_s": fit_wall, "method": result.method,
                     "evaluations": result.evaluations, "chi2": result.chi2, "dof": result.dof},
        "fit_linear": {"cpu_s": lin_cpu, "wall_s": lin_wall, "method": lin.method,
                       "evaluations": lin.evaluations, "chi2": lin.chi2, "dof": lin.dof},
        "parameters": rows,
        "coverage": cov,
        "total_s": time.time() - started,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fit.json").write_text(json.dumps(report, indent=1))
    lines = [
        "# Fit benchmark", "",
        f"Run {report['started_utc']} UTC on {report['machine']}; load average at start "
        f"{load} (shared machine: CPU times are the smallest of {args.repeats} runs, one BLAS "
        f"thread). Total {report['total_s']:.0f} s.", "",
        "## Cost per bag", "",
        f"Virtual-rig bag: 3 conditions (a0 = 0.435, omega = 1.8 / 3.2 / 5.24 rad/s), {PERIODS} "
        f"periods each ({SETTLE:g} settled), {size / 1e6:.1f} MB; written in {bag_cpu:.1f} s "
        "CPU (the rig's tail stepped).",
        "",
        "| step | CPU [s] | wall [s] | model evaluations |", "|---|---|---|---|",
        f"| read_bag (conditions, period means, shape harmonics) | {read_cpu:.3f} | "
        f"{read_wall:.3f} | — |",
        f"| fit, auto -> {result.method} | {fit_cpu:.3f} | {fit_wall:.3f} | "
        f"{result.evaluations} |",
        f"| fit, linear | {lin_cpu:.3f} | {lin_wall:.3f} | {lin.evaluations} |", "",
        "## Recovered parameters (truth: A x 1.03, xi x 0.95)", "",
        "| model | parameter | fitted | 1 sigma | truth | (fit - truth) / sigma |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['model']} | {r['parameter']} | {r['value']:.6g} | "
                     f"{r['uncertainty']:.2g} | {r['truth']:.6g} | {r['pull']:+.2f} |")
    lines += [
        "", f"Goodness of fit: auto: {result.goodness_text()}; linear: {lin.goodness_text()}. "
        "The linear model's small-slope error shows as a poor fit that names its conditions "
        f"({len(lin.disagreeing())} of {len(lin.conditions)}); its sigmas are not scaled "
        "(robochlam fit --scale-by-chi2 would).", "",
        f"## Coverage ({cov['repeats']} noise realisations, synthetic path)", "",
        "| parameter | within 1 sigma | within 2 sigma | pull mean | pull std |",
        "|---|---|---|---|---|",
    ]
    for key in ("stiffness", "xi_perp"):
        c = cov[key]
        lines.append(f"| {key} | {c['within_1_sigma']:.2f} | {c['within_2_sigma']:.2f} | "
                     f"{c['pull_mean']:+.2f} | {c['pull_std']:.2f} |")
    lines += ["", "Expected: 0.68 and 0.95, pull std 1.", "", "## Figure (the rig bag's fit)",
              "", "![fit](fit.png)", ""]
    (args.out / "fit.md").write_text("\n".join(lines))
    progress(f"done in {report['total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
