"""The campaign's units of work: one bag analysed, one data set fitted (picklable, JSON results).

A bag is analysed by :func:`robochlam_nodes.analysis.analyze.analyze_bag`, exactly as
``robochlam analyze`` does (conditions, settled cycles, no-load correction from the rests,
period means, the model's prediction); only its per-condition results travel back (JSON-ready
dicts), never the time series. A data set is fitted by
:func:`robochlam_nodes.fit.fitter.fit_data` on the conditions :func:`robochlam_nodes.fit.data.
read_bag` reads from each of its bags, as ``robochlam fit`` does.

The task's key is a content hash: SHA-256 of the bag's files (names and bytes), the tail, the
analysis options and :data:`CACHE_VERSION`; a bag that changed, or an analysis asked
differently, is a new task, and the bag's path does not enter (a moved campaign stays cached).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robochlam_nodes.analysis.tail import TailDescription

#: Bumped when the analysis' results change meaning (old cache entries are then not used).
CACHE_VERSION = 1
_CHUNK = 1 << 20


@dataclass(frozen=True, slots=True)
class BagTask:
    """One bag of one data set, and how to analyse it.

    Attributes:
        dataset: Name of the data set.
        bag: Bag path, readable where the task runs (a shared path for a cluster).
        tail: The data set's nominal tail.
        key: Content hash (:func:`bag_key`).
        method: Model method of the prediction.
        settle_periods: Periods excluded as transients.
        allow_damaged: Analyse a salvaged copy of a damaged bag (its losses reported).
        calibration: Tail calibration file for camera frames, or None.
    """

    dataset: str
    bag: str
    tail: TailDescription
    key: str
    method: str = "auto"
    settle_periods: float = 2.0
    allow_damaged: bool = False
    calibration: str | None = None


@dataclass(frozen=True, slots=True)
class FitTask:
    """One data set's fit: its bags and nominal tail.

    Attributes:
        dataset: Name of the data set.
        bags: Its bag paths.
        tail: Nominal tail (length kept; A and xi start the fit and set xi_par / xi_perp).
        key: Content hash (the bags' keys and the options).
        settle_periods: Periods excluded as transients.
        calibration: Tail calibration file for camera frames, or None.
    """

    dataset: str
    bags: tuple[str, ...]
    tail: TailDescription
    key: str
    settle_periods: float = 2.0
    calibration: str | None = None


def _hash_path(h: Any, path: Path) -> None:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        h.update((f.relative_to(path).as_posix() if path.is_dir() else f.name).encode())
        h.update(b"\0")
        with f.open("rb") as fh:
            while chunk := fh.read(_CHUNK):
                h.update(chunk)
        h.update(b"\1")


def options_digest(tail: TailDescription, **options: Any) -> str:
    """A digest of the tail (without its source) and the options, for the keys."""
    data = {k: v for k, v in tail.to_dict().items() if k != "source"}
    text = json.dumps({"tail": data, "options": options, "version": CACHE_VERSION},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def bag_key(bag: Path, tail: TailDescription, method: str, settle_periods: float,
            allow_damaged: bool, calibration: Path | None) -> str:
    """The content hash of a bag task (module docstring)."""
    h = hashlib.sha256()
    _hash_path(h, bag)
    if calibration is not None:
        _hash_path(h, calibration)
    h.update(options_digest(tail, method=method, settle_periods=settle_periods,
                            allow_damaged=allow_damaged).encode())
    return h.hexdigest()[:32]


def analyse_bag(task: BagTask) -> dict[str, Any]:
    """Analyse one bag; returns a JSON-ready result (never raises for a bag's own fault).

    Returns:
        ``{"kind": "bag", "key", "dataset", "bag", "status": "ok" | "damaged" | "failed",
        "error", "conditions": [ConditionResult dicts], "notes", "integrity", "worker_s"}``.
    """
    from robochlam_nodes.analysis.analyze import analyze_bag
    from robochlam_nodes.bags.errors import BagDamagedError
    from robochlam_nodes.errors import RobochlamError

    started = time.perf_counter()
    out: dict[str, Any] = {"kind": "bag", "key": task.key, "dataset": task.dataset,
                           "bag": task.bag, "status": "ok", "error": None, "conditions": [],
                           "notes": [], "integrity": None}
    try:
        calibration = None
        if task.calibration is not None:
            from robochlam_nodes.analysis.images import read_calibration_file

            calibration = read_calibration_file(task.calibration)
        summary = analyze_bag(task.bag, method=task.method, tail=task.tail,
                              settle_periods=task.settle_periods, theory_curves=False,
                              calibration=calibration, allow_damaged=task.allow_damaged)
    except BagDamagedError as exc:
        out.update(status="damaged", error=str(exc))
    except (RobochlamError, ValueError, OSError) as exc:
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    else:
        out.update(conditions=[_plain(c.to_dict()) for c in summary.conditions],
                   notes=list(summary.notes), integrity=_plain(summary.integrity))
    out["worker_s"] = time.perf_counter() - started
    return out


def fit_dataset(task: FitTask) -> dict[str, Any]:
    """Fit A and xi_perp (and the gauge offset with two or more conditions) to a data set.

    Returns:
        ``{"kind": "fit", "key", "dataset", "status": "ok" | "failed", "error", "fit":
        FitResult.to_dict() or None, "worker_s"}``.
    """
    from robochlam_nodes.errors import RobochlamError
    from robochlam_nodes.fit.data import FitData, read_bag
    from robochlam_nodes.fit.fitter import fit_data

    started = time.perf_counter()
    out: dict[str, Any] = {"kind": "fit", "key": task.key, "dataset": task.dataset,
                           "status": "ok", "error": None, "fit": None}
    try:
        calibration = None
        if task.calibration is not None:
            from robochlam_nodes.vision.calibration import load_calibration

            calibration = load_calibration(task.calibration)
        parts = [read_bag(bag, task.tail.filament.length_m, calibration, task.settle_periods)
                 for bag in task.bags]
        data = FitData(
            conditions=tuple(c for p in parts for c in p.conditions),
            notes=tuple(n for p in parts for n in p.notes),
            shape_source=parts[0].shape_source,
            frames_total=sum(p.frames_total for p in parts),
            frames_valid=sum(p.frames_valid for p in parts),
        )
        result = fit_data(data, task.tail, fit_offset=len(data.conditions) >= 2)
    except (RobochlamError, ValueError, OSError) as exc:
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    else:
        out["fit"] = _plain(result.to_dict())
    out["worker_s"] = time.perf_counter() - started
    return out


def run_task(task: BagTask | FitTask) -> dict[str, Any]:
    """Run either kind of task (the one function the engines ship to their workers).

    With one BLAS thread: a multi-threaded BLAS sums in another order (results differ in the
    last bits, e.g. the shape differences by 1e-11), and a Dask worker runs single-threaded BLAS
    by default; so every engine gives the same table bit for bit, and a pool of one process
    per core does not oversubscribe the cores. The limit reaches only the BLAS libraries loaded
    when it is set: numpy's and scipy's are loaded first (a fresh worker has not loaded them).
    """
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS before the limit)
    from threadpoolctl import threadpool_limits

    import robochlam_nodes.analysis.analyze
    import robochlam_nodes.fit.fitter  # noqa: F401

    with threadpool_limits(limits=1, user_api="blas"):
        return analyse_bag(task) if isinstance(task, BagTask) else fit_dataset(task)


def _plain(data: Any) -> Any:
    """JSON round trip: numpy values become Python ones, so every engine returns the same."""
    from robochlam_nodes.analysis.jsonio import dumps

    return json.loads(dumps(data, indent=0))
