"""Campaign benchmark: ``robochlam campaign`` serially, on a 2-process pool, on a 2-worker Dask
LocalCluster, for 3 campaign sizes, in one run.

The campaign: the paper's virtual campaign (``robochlam campaign --make-virtual``: tails of 18,
24, 30 cm x the 0.50 mm wire at a0 = 0.435 and the 0.61 mm wire at a0 = 0.814), ``--frequencies``
points per data set, made once; the sizes are its first 2, 4 and 6 data sets (one bag each).
Each engine analyses each size into a fresh output folder (no cache), the per-data-set fits
left out (``--no-fit``: the cost per bag is the analysis' alone).

Measured per engine and size: wall time of :func:`run_campaign` (engine start-up included: the
pool's processes, not the Dask cluster's, which is started once and timed apart), the speed-up
over serial, the summed in-task time (``worker_s`` of the cached results) and the per-bag
overhead ``(wall x workers - sum of in-task times) / bags`` (time a worker slot spends outside
the task: start-up, imports, scheduling, transfer); and per engine a straight line
``wall = fixed + per_bag x bags`` fitted over the sizes (how the cost grows). The tables are
checked to be identical across engines.

Writes bench/results/campaign.{md,json,png}.

    python bench/campaign.py [--frequencies 6] [--quick]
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

RESULTS = ROOT / "bench" / "results"
SIZES = (2, 4, 6)
WORKERS = 2


def progress(msg: str) -> None:
    """One line on stderr."""
    print(msg, file=sys.stderr, flush=True)


def _worker_seconds(out: Path) -> float:
    return sum(json.loads(p.read_text())["worker_s"] for p in (out / "cache").glob("*.json"))


def _run(campaign, engine, out: Path) -> dict:
    from robochlam_nodes.campaign.runner import Options, run_campaign, table_csv

    started = time.perf_counter()
    result = run_campaign(campaign, out, engine, Options(fit=False), figure=False)
    wall = time.perf_counter() - started
    return {"wall_s": wall, "worker_s": _worker_seconds(out), "table": table_csv(result.rows),
            "conditions": len(result.rows)}


def _chart(results: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for name, runs in results["engines"].items():
        bags = [r["bags"] for r in runs]
        ax.plot(bags, [r["wall_s"] for r in runs], "o-", label=name)
        line = results["growth"][name]
        x = np.array([min(bags), max(bags)])
        ax.plot(x, line["fixed_s"] + line["per_bag_s"] * x, ":", color="grey")
    ax.set_xlabel("bags (data sets of 6 conditions)")
    ax.set_ylabel("campaign wall time [s]")
    ax.set_title(f"robochlam campaign, load {results['load_before']:.1f} on "
                 f"{results['cpus']} CPUs")
    ax.legend()
    fig.savefig(path, dpi=110)


def _growth(runs: list[dict]) -> dict:
    bags = np.array([r["bags"] for r in runs], dtype=float)
    wall = np.array([r["wall_s"] for r in runs])
    per_bag, fixed = np.polyfit(bags, wall, 1)
    return {"fixed_s": float(fixed), "per_bag_s": float(per_bag)}


def _markdown(results: dict) -> str:
    lines = [
        "# Campaign benchmark: serial, process pool, Dask LocalCluster",
        "",
        f"Run {results['date']}, Python {results['python']}, {results['cpus']} CPUs, load "
        f"average {results['load_before']:.1f} -> {results['load_after']:.1f} (a shared, "
        "loaded machine: absolute times and speed-ups are those of this load). Command: "
        f"`python bench/campaign.py{' --quick' if results['quick'] else ''}`. The paper's "
        f"virtual campaign, {results['frequencies']} frequencies per data set (one bag each; "
        f"made in {results['make_s']:.0f} s), analysed without the fits into a fresh folder "
        f"per run. Dask: LocalCluster of {WORKERS} worker processes, 1 thread each, started in "
        f"{results['cluster_start_s']:.1f} s (not in the walls below); pool: {WORKERS} "
        "processes (forkserver), started inside each run.",
        "",
        "| engine | bags | conditions | wall [s] | speed-up vs serial | in-task sum [s] | "
        "per-bag overhead [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    serial = {r["bags"]: r["wall_s"] for r in results["engines"]["serial"]}
    for name, runs in results["engines"].items():
        for r in runs:
            lines.append(f"| {name} | {r['bags']} | {r['conditions']} | {r['wall_s']:.1f} | "
                         f"{serial[r['bags']] / r['wall_s']:.2f}x | {r['worker_s']:.1f} | "
                         f"{r['overhead_per_bag_s']:.2f} |")
    lines += ["", "Growth with the number of bags (least-squares line over the 3 sizes):", "",
              "| engine | fixed [s] | per bag [s] |", "|---|---|---|"]
    for name, g in results["growth"].items():
        lines.append(f"| {name} | {g['fixed_s']:.1f} | {g['per_bag_s']:.2f} |")
    lines += ["", f"Tables identical across the engines (CSV text): "
              f"{'yes' if results['identical'] else 'NO'}. Per-bag overhead = (wall x workers "
              "- summed in-task time) / bags: what a worker slot spends outside the analysis "
              "(process start, imports, scheduling, result transfer); serial has one slot. "
              f"Total benchmark wall time: {results['total_s']:.0f} s. Chart: `campaign.png`."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frequencies", type=int, default=6)
    parser.add_argument("--quick", action="store_true", help="3 frequencies per data set")
    args = parser.parse_args(argv)
    freqs = 3 if args.quick else args.frequencies

    from distributed import LocalCluster

    from robochlam_nodes.campaign.runner import Engine
    from robochlam_nodes.campaign.spec import Campaign, load_campaign
    from robochlam_nodes.campaign.virtual import make_virtual_campaign, paper_datasets
    from robochlam_nodes.sweep.plan import SweepSettings

    t_total = time.perf_counter()
    results: dict = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                     "python": platform.python_version(), "cpus": os.cpu_count(),
                     "load_before": os.getloadavg()[0], "frequencies": freqs,
                     "quick": args.quick, "engines": {}}
    tmp = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    try:
        started = time.perf_counter()
        progress("making the virtual campaign")
        make_virtual_campaign(tmp / "virtual", paper_datasets(frequencies=freqs),
                              SweepSettings(cycles=3, settle_periods=2.0, ramp_periods=1.0,
                                            tare_s=0.5, rest_s=0.5))
        results["make_s"] = time.perf_counter() - started
        full = load_campaign(tmp / "virtual")
        started = time.perf_counter()
        with LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster:
            results["cluster_start_s"] = time.perf_counter() - started
            engines = {"serial": (Engine("serial"), 1),
                       f"pool {WORKERS}": (Engine("pool", jobs=WORKERS), WORKERS),
                       f"dask {WORKERS} workers": (Engine("dask",
                                                          scheduler=cluster.scheduler_address),
                                                   WORKERS)}
            tables: dict[int, set[str]] = {}
            for size in SIZES:
                campaign = Campaign(full.source, full.name, full.datasets[:size])
                for name, (engine, workers) in engines.items():
                    out = tmp / f"out_{name.replace(' ', '_')}_{size}"
                    run = _run(campaign, engine, out)
                    shutil.rmtree(out)
                    tables.setdefault(size, set()).add(run.pop("table"))
                    run.update(bags=size, overhead_per_bag_s=(
                        run["wall_s"] * workers - run["worker_s"]) / size)
                    results["engines"].setdefault(name, []).append(run)
                    progress(f"{name}: {size} bags in {run['wall_s']:.1f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results["identical"] = all(len(t) == 1 for t in tables.values())
    results["growth"] = {name: _growth(runs) for name, runs in results["engines"].items()}
    results["load_after"] = os.getloadavg()[0]
    results["total_s"] = time.perf_counter() - t_total
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "campaign.json").write_text(json.dumps(results, indent=1) + "\n")
    (RESULTS / "campaign.md").write_text(_markdown(results))
    _chart(results, RESULTS / "campaign.png")
    print(_markdown(results))
    return 0 if results["identical"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
