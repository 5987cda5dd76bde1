"""Run a campaign into an output folder: the tasks, the cache, the table, chi^2 and Fig. 2.

Output folder::

    OUT/cache/<key>.json         one finished task's result (bag analysis or data-set fit),
                                 written as soon as it arrives; its key is the task's content
                                 hash (:mod:`.tasks`), so a finished bag is never redone and an
                                 interrupted campaign continues with the unfinished ones
    OUT/conditions.csv, .json    one row per condition of every bag of every data set
    OUT/campaign_summary.json    data sets, chi^2 per data set and overall, the peak, the fits,
                                 the bags skipped (damaged, failed) and why, the engine, timings
    OUT/fig2_collapse.png        Fig. 2
    OUT/fig5_shape_differences.png  Fig. 5 per data set (when the bags hold tail shapes)

A damaged bag is skipped and reported (``allow_damaged``: analysed from a salvaged copy, its
losses in the notes), a bag that fails is reported; neither is cached, so a later run tries
again.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robochlam_nodes.analysis.jsonio import write_json
from robochlam_nodes.campaign import collapse
from robochlam_nodes.campaign.engines import (
    DASK_CONNECT_TIMEOUT_S,
    Task,
    run_dask,
    run_pool,
    run_serial,
)
from robochlam_nodes.campaign.errors import CampaignError
from robochlam_nodes.campaign.spec import Campaign, DataSet
from robochlam_nodes.campaign.tasks import BagTask, FitTask, bag_key, options_digest

CACHE_DIR = "cache"
TABLE = "conditions"
SUMMARY = "campaign_summary.json"
FIGURE = "fig2_collapse.png"
SHAPE_FIGURE = "fig5_shape_differences.png"
#: Columns of the condition table, in order (analysis fields, the theories, the data set's tail).
COLUMNS = (
    "dataset", "bag", "index", "amplitude_rad", "angular_frequency_rad_s",
    "dimensionless_length", "cycles", "measured_mean_force_n",
    "measured_mean_force_uncertainty_n", "predicted_mean_force_n", "method",
    "measured_dimensionless_force", "measured_dimensionless_force_uncertainty",
    "predicted_dimensionless_force", "linear_dimensionless_force",
    "linear_dimensionless_force_slope", "nonlinear_dimensionless_force",
    "nonlinear_dimensionless_force_slope", "t_start_s", "t_end_s", "shape_frames",
    "shape_E_linear", "shape_E_nonlinear", "shape_linear_nonlinear", "length_m",
    "stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s",
)


@dataclass(frozen=True, slots=True)
class Engine:
    """Where the tasks run: ``serial``, ``pool`` (with ``jobs``) or ``dask`` (``scheduler``).

    ``connect_timeout_s`` bounds the wait for a Dask scheduler that does not answer [s].
    """

    name: str = "pool"
    jobs: int = 1
    scheduler: Any = None
    connect_timeout_s: float = DASK_CONNECT_TIMEOUT_S

    def run(self, tasks: Sequence[Task], stop: Callable[[], bool] | None) -> Any:
        """The engine's iterator of (task, result)."""
        if self.name == "serial":
            return run_serial(tasks, stop)
        if self.name == "pool":
            return run_pool(tasks, self.jobs, stop)
        if self.name == "dask":
            return run_dask(tasks, self.scheduler, stop, self.connect_timeout_s)
        raise ValueError(f"unknown engine {self.name!r}: serial, pool or dask")

    def describe(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"name": self.name, "jobs": self.jobs if self.name == "pool" else None,
                "scheduler": str(self.scheduler) if self.name == "dask" else None}


@dataclass(frozen=True, slots=True)
class Progress:
    """Where a campaign is (for a progress line).

    Attributes:
        bags_total: Bags of the campaign.
        bags_done: Bags finished (cached ones included).
        bags_cached: Of those, taken from the cache.
        fits_total: Data-set fits asked for.
        fits_done: Fits finished (cached included).
        conditions: Conditions found so far.
        elapsed_s: Wall time of this run so far [s].
        remaining_s: Estimated wall time left [s] (None before a first task of this run ends).
        last: What just finished ("<dataset>: <bag> (n conditions)", or a problem).
    """

    bags_total: int
    bags_done: int
    bags_cached: int
    fits_total: int
    fits_done: int
    conditions: int
    elapsed_s: float
    remaining_s: float | None
    last: str


@dataclass(frozen=True, slots=True)
class CampaignResult:
    """What :func:`run_campaign` did: the summary, the rows, and what ran / came from the cache."""

    summary: dict[str, Any]
    rows: tuple[dict[str, Any], ...]
    ran: tuple[str, ...]
    cached: tuple[str, ...]
    files: tuple[Path, ...]


@dataclass(frozen=True, slots=True)
class Options:
    """How every bag is analysed (as ``robochlam analyze``) and whether data sets are fitted."""

    method: str = "auto"
    settle_periods: float = 2.0
    allow_damaged: bool = False
    fit: bool = True


def _prepare_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or (any(out.iterdir())
                                              and not (out / CACHE_DIR).is_dir())):
        raise CampaignError(f"--out {out} exists and is not a campaign output folder (no "
                            f"{CACHE_DIR}/): choose a new --out")
    (out / CACHE_DIR).mkdir(parents=True, exist_ok=True)


def _tasks(campaign: Campaign, options: Options) -> tuple[list[BagTask], list[FitTask]]:
    bags, fits = [], []
    for ds in campaign.datasets:
        keys = []
        for bag in ds.bags:
            key = bag_key(bag, ds.tail, options.method, options.settle_periods,
                          options.allow_damaged, ds.calibration)
            keys.append(key)
            bags.append(BagTask(ds.name, str(bag), ds.tail, key, options.method,
                                options.settle_periods, options.allow_damaged,
                                None if ds.calibration is None else str(ds.calibration)))
        if options.fit:
            digest = hashlib.sha256(("fit" + "".join(keys) + options_digest(
                ds.tail, settle_periods=options.settle_periods)).encode()).hexdigest()[:32]
            fits.append(FitTask(ds.name, tuple(str(b) for b in ds.bags), ds.tail, digest,
                                options.settle_periods,
                                None if ds.calibration is None else str(ds.calibration)))
    return bags, fits


def _cached(out: Path, key: str) -> dict[str, Any] | None:
    path = out / CACHE_DIR / f"{key}.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # missing, or cut short by a kill: run it again
    return data if isinstance(data, dict) and data.get("key") == key else None


def run_campaign(
    campaign: Campaign,
    out: str | Path,
    engine: Engine | None = None,
    options: Options | None = None,
    progress: Callable[[Progress], None] | None = None,
    stop: Callable[[], bool] | None = None,
    figure: bool = True,
) -> CampaignResult:
    """Analyse (and fit) every data set of ``campaign`` into ``out`` (module docstring).

    Raises:
        CampaignInterrupted: When ``stop()`` turned true; every finished task is cached.
        CampaignError: For an output folder that is not a campaign's, or no condition at all.
    """
    out = Path(out)
    engine = engine or Engine()
    options = options or Options()
    _prepare_out(out)
    started = time.perf_counter()
    bag_tasks, fit_tasks = _tasks(campaign, options)
    results: dict[str, dict[str, Any]] = {}
    cached: list[str] = []
    every: list[Task] = [*fit_tasks, *bag_tasks]
    for task in every:
        hit = _cached(out, task.key)
        if hit is not None:
            results[task.key] = hit
            cached.append(task.key)
    todo = [t for t in every if t.key not in results]
    tracker = _Tracker(bag_tasks, fit_tasks, results, len(cached), started, progress)
    ran: list[str] = []
    for task, result in engine.run(todo, stop):
        if result["status"] == "ok":
            write_json(out / CACHE_DIR / f"{task.key}.json", result, indent=0)
        results[task.key] = result
        ran.append(task.key)
        tracker.update(task, result, len(todo))
    rows, skipped = _rows(campaign, bag_tasks, results)
    if not rows:
        raise CampaignError("no condition in any bag of the campaign; " + "; ".join(
            f"{s['bag']}: {s['error']}" for s in skipped))
    summary = _summary(campaign, rows, skipped, fit_tasks, results, engine, options)
    summary["wall_time_s"] = time.perf_counter() - started
    summary["tasks"] = {"ran": len(ran), "cached": len(cached)}
    files = _write_outputs(out, campaign, rows, summary, figure)
    return CampaignResult(summary, tuple(rows), tuple(ran), tuple(cached), tuple(files))


class _Tracker:
    """Counts for the progress hook; the remaining time from this run's mean task time."""

    def __init__(self, bags: list[BagTask], fits: list[FitTask], results: dict[str, Any],
                 cached: int, started: float, hook: Callable[[Progress], None] | None) -> None:
        self.hook, self.started = hook, started
        self.bags_total, self.fits_total = len(bags), len(fits)
        self.bags_cached = sum(1 for t in bags if t.key in results)
        self.bags_done = self.bags_cached
        self.fits_done = sum(1 for t in fits if t.key in results)
        self.conditions = sum(len(results[t.key]["conditions"]) for t in bags
                              if t.key in results)
        self.ran = 0
        if hook is not None:
            hook(self._progress(None, "cache: "
                                f"{cached} finished task(s) reused" if cached else "starting"))

    def _progress(self, remaining: float | None, last: str) -> Progress:
        return Progress(self.bags_total, self.bags_done, self.bags_cached, self.fits_total,
                        self.fits_done, self.conditions, time.perf_counter() - self.started,
                        remaining, last)

    def update(self, task: Task, result: dict[str, Any], todo: int) -> None:
        self.ran += 1
        if isinstance(task, BagTask):
            self.bags_done += 1
            self.conditions += len(result["conditions"])
            what = f"{len(result['conditions'])} condition(s)"
        else:
            self.fits_done += 1
            what = "fit"
        if result["status"] != "ok":
            what = f"{result['status'].upper()}: {result['error']}"
        if self.hook is not None:
            elapsed = time.perf_counter() - self.started
            remaining = elapsed / self.ran * (todo - self.ran)
            self.hook(self._progress(remaining, f"{task.dataset}: {Path(_bag(task)).name} "
                                                f"{what}"))


def _bag(task: Task) -> str:
    return task.bag if isinstance(task, BagTask) else "fit"


def _row(ds: DataSet, bag: str, cond: dict[str, Any]) -> dict[str, Any]:
    row = {k: cond[k] for k in COLUMNS if k in cond}
    shapes = cond.get("shape_differences") or {}
    row.update(dataset=ds.name, bag=bag, shape_E_linear=shapes.get("E-linear"),
               shape_E_nonlinear=shapes.get("E-nonlinear"),
               shape_linear_nonlinear=shapes.get("linear-nonlinear"),
               length_m=ds.tail.filament.length_m, stiffness_n_m2=ds.tail.filament.stiffness_n_m2,
               xi_perp_pa_s=ds.tail.drag.xi_perp_pa_s, xi_par_pa_s=ds.tail.drag.xi_par_pa_s)
    return row


def _rows(campaign: Campaign, tasks: list[BagTask], results: dict[str, dict[str, Any]]
          ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The table in campaign order (data set, bag, condition) and the skipped bags."""
    rows: list[dict[str, Any]] = []
    skipped = []
    by_ds = {ds.name: ds for ds in campaign.datasets}
    root = campaign.source.parent if campaign.source.is_file() else campaign.source
    for task in tasks:
        result = results[task.key]
        bag = os.path.relpath(task.bag, root)
        if result["status"] != "ok":
            skipped.append({"dataset": task.dataset, "bag": bag, "status": result["status"],
                            "error": result["error"]})
            continue
        ds = by_ds[task.dataset]
        group = [_row(ds, bag, c) for c in result["conditions"]]
        collapse.theory_values(ds, group)
        group.sort(key=lambda r: r["t_start_s"])
        rows.extend({k: r.get(k) for k in COLUMNS} for r in group)
    return rows, skipped


def _fit_entry(ds: DataSet, result: dict[str, Any] | None) -> dict[str, Any]:
    entry: dict[str, Any] = {"nominal": {"stiffness_n_m2": ds.tail.filament.stiffness_n_m2,
                                         "xi_perp_pa_s": ds.tail.drag.xi_perp_pa_s},
                             "truth": ds.truth or None}
    if result is None:
        return entry
    if result["status"] != "ok":
        entry["error"] = result["error"]
        return entry
    fit = result["fit"]
    params = fit["parameters"]
    entry["fitted"] = {k: params[k] for k in ("stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s",
                                              "gauge_offset_n")}
    entry.update(chi2=fit["chi2"], dof=fit["dof"], method=fit["method"])
    if ds.truth:
        entry["truth_sigmas"] = {
            k: (params[k]["value"] - ds.truth[k]) / params[k]["uncertainty"]
            for k in ("stiffness_n_m2", "xi_perp_pa_s") if k in ds.truth
            and params[k]["uncertainty"] > 0}
    return entry


def _summary(campaign: Campaign, rows: list[dict[str, Any]], skipped: list[dict[str, Any]],
             fits: list[FitTask], results: dict[str, dict[str, Any]], engine: Engine,
             options: Options) -> dict[str, Any]:
    fit_by_ds = {t.dataset: results.get(t.key) for t in fits}
    notes = []
    for ds in campaign.datasets:
        if ds.amplitude_rad is None:
            continue
        off = [r for r in rows if r["dataset"] == ds.name
               and abs(r["amplitude_rad"] / ds.amplitude_rad - 1.0) > 0.02]
        if off:
            notes.append(f"{ds.name}: {len(off)} condition(s) at an amplitude more than 2 % from "
                         f"the nominal {ds.amplitude_rad:g} rad")
    return {
        "campaign": campaign.name, "source": str(campaign.source),
        "datasets": [{"name": ds.name, "tail": ds.tail.to_dict(),
                      "amplitude_rad": ds.amplitude_rad, "bags": len(ds.bags),
                      "conditions": sum(1 for r in rows if r["dataset"] == ds.name)}
                     for ds in campaign.datasets],
        "conditions": len(rows),
        "chi2": collapse.chi2_table(rows, campaign.datasets),
        "chi2_with_true_tails": collapse.truth_chi2(rows, campaign.datasets),
        "peaks": collapse.peaks_by_amplitude(rows),
        "theory_peaks": collapse.theory_peaks(campaign.datasets,
                                              [r["amplitude_rad"] for r in rows]),
        "fits": {ds.name: _fit_entry(ds, fit_by_ds.get(ds.name)) for ds in campaign.datasets}
        if options.fit else {},
        "skipped": skipped, "notes": notes, "engine": engine.describe(),
        "options": {"method": options.method, "settle_periods": options.settle_periods,
                    "allow_damaged": options.allow_damaged, "fit": options.fit},
    }


def table_csv(rows: Sequence[dict[str, Any]]) -> str:
    """The condition table as CSV text (floats as repr: exact)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(COLUMNS), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row[k] is None else row[k] for k in COLUMNS})
    return buffer.getvalue()


def _write_outputs(out: Path, campaign: Campaign, rows: list[dict[str, Any]],
                   summary: dict[str, Any], figure: bool) -> list[Path]:
    fd, tmp = tempfile.mkstemp(prefix=f".{TABLE}.", suffix=".csv", dir=out)
    with os.fdopen(fd, "w") as fh:
        fh.write(table_csv(rows))
    os.replace(tmp, out / f"{TABLE}.csv")
    files = [out / f"{TABLE}.csv", write_json(out / f"{TABLE}.json", rows),
             write_json(out / SUMMARY, summary)]
    if figure:
        files.append(collapse.write_figure(rows, campaign.datasets, summary["chi2"],
                                           summary["peaks"], out / FIGURE))
        shapes = collapse.write_shape_figure(rows, campaign.datasets, out / SHAPE_FIGURE)
        if shapes is not None:
            files.append(shapes)
    return files
