"""First solve vs warm solve of every model method, in fresh processes, before and after.

Each case is one method at one of the common resolutions (its default or the one ``auto`` picks
at the paper scene a0 = 0.435, calL = 2.20). A fresh Python process imports
``robochlam_nodes.ehd.methods``, times its first ``predict`` and then ``--warm`` more; the warm
figure is the median of those. Each case runs in ``--processes`` fresh processes per tree
(median reported). Also timed: the wall time of ``robochlam model --method M --json`` (the
dispatcher ``robochlam_nodes.cli.main``, started with ``python -c``: import time counts).

Two source trees are measured in the same sitting, their processes interleaved so that a change
of the machine's load hits both: ``--before REV`` (``git archive`` of robochlam_nodes/ at REV
into a temporary directory; default: the merge base with main) and this checkout. Bytecode is
compiled once per tree into a temporary ``PYTHONPYCACHEPREFIX`` before measuring (an installed
package has its .pyc files; PYTHONDONTWRITEBYTECODE is removed from the children's environment).

Writes bench/results/first_solve.{md,json,png}.

    python bench/first_solve.py [--before REV] [--processes 7] [--quick] [--tables-only]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"

#: (label, method, options): the defaults and the resolutions ``auto`` picks.
CASES: list[tuple[str, str, dict[str, Any]]] = [
    ("linear (101 points, 64 phases)", "linear", {}),
    ("linear-fd (N = 100, 256 steps)", "linear-fd", {}),
    ("nonlinear (auto's N = 17, 24 steps)", "nonlinear", {}),
    ("nonlinear (N = 21, 24 steps)", "nonlinear", {"n_points": 21, "steps_per_period": 24}),
    ("periodic (auto's N = 11, K = 4)", "periodic", {}),
    ("periodic (N = 21, K = 6)", "periodic", {"n_points": 21, "n_phases": 6}),
    ("periodic (N = 33, K = 12)", "periodic", {"n_points": 33, "n_phases": 12}),
    ("sbt (N = 32, 64 steps)", "sbt", {}),
    ("auto (tolerance 0.01)", "auto", {}),
]
CLI_METHODS = ["auto", "linear", "periodic", "nonlinear"]

CHILD = """
import json, statistics, sys, time
t0 = time.perf_counter()
from robochlam_nodes.ehd import methods
from robochlam_nodes.ehd.scene import paper_scene
t1 = time.perf_counter()
method, options, warm = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
scene = paper_scene(1.31, 0.435)
times = []
for _ in range(warm + 1):
    a = time.perf_counter()
    pred = methods.predict(scene, method=method, **options)
    times.append(time.perf_counter() - a)
print(json.dumps({"import_ms": (t1 - t0) * 1e3, "first_ms": times[0] * 1e3,
                  "warm_ms": statistics.median(times[1:]) * 1e3,
                  "force_n": pred.mean_force_n, "method": pred.method}))
"""
CLI = "import sys; from robochlam_nodes.cli.main import main; sys.exit(main())"


def progress(msg: str) -> None:
    print(f"[first_solve] {msg}", file=sys.stderr, flush=True)


def child_env(tree: Path, pycache: Path) -> dict[str, str]:
    """Environment of a measured process: only ``tree`` on the path, bytecode cached."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = str(tree)
    env["PYTHONPYCACHEPREFIX"] = str(pycache)
    return env


def run_case(env: dict[str, str], method: str, options: dict[str, Any], warm: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, method, json.dumps(options), str(warm)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    if out.returncode != 0:
        raise RuntimeError(f"{method} {options}: exit {out.returncode}\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_cli(env: dict[str, str], method: str) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", CLI, "model", "--method", method, "--json"],
        env=env, capture_output=True, text=True, timeout=300, check=True,
    )
    return (time.perf_counter() - start) * 1e3


def export_tree(rev: str, dest: Path) -> Path:
    """robochlam_nodes/ (the Python package's parent) of ``rev`` unpacked under ``dest``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "robochlam_nodes"],
        capture_output=True, check=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest / "robochlam_nodes"


def median_of(runs: list[dict], key: str) -> float:
    return float(statistics.median(r[key] for r in runs))


def main(argv: list[str] | None = None) -> int:
    """Measure and write bench/results/first_solve.*."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=None, help="git revision of the 'before' tree")
    parser.add_argument("--processes", type=int, default=7, help="fresh processes per case")
    parser.add_argument("--warm", type=int, default=5, help="warm solves per process (>= 1)")
    parser.add_argument("--quick", action="store_true", help="3 processes, no sbt")
    parser.add_argument("--tables-only", action="store_true",
                        help="write the tables and the chart again from first_solve.json")
    args = parser.parse_args(argv)
    if args.tables_only:
        write_tables(json.loads((RESULTS / "first_solve.json").read_text()))
        return 0
    if args.warm < 1:
        parser.error("--warm must be >= 1")
    before = args.before or subprocess.run(
        ["git", "-C", str(ROOT), "merge-base", "HEAD", "main"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    before = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", before],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    after = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    dirty = subprocess.run(
        ["git", "-C", str(ROOT), "status", "--porcelain", "robochlam_nodes"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    after_label = f"{after}{' + working tree' if dirty else ''}"
    processes = 3 if args.quick else args.processes
    cases = [c for c in CASES if not (args.quick and c[1] == "sbt")]
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="first_solve_") as tmp:
        tmp_path = Path(tmp)
        trees = {
            "before": export_tree(before, tmp_path),
            "after": ROOT / "robochlam_nodes",
        }
        envs = {k: child_env(tree, tmp_path / f"pyc-{k}") for k, tree in trees.items()}
        progress("compiling bytecode (one unmeasured run of each case and tree)")
        for env in envs.values():
            for _, method, options in cases:
                run_case(env, method, options, 1)
            run_cli(env, "linear")
        runs: dict[str, dict[str, list[dict]]] = {k: {c[0]: [] for c in cases} for k in trees}
        cli: dict[str, dict[str, list[float]]] = {k: {m: [] for m in CLI_METHODS} for k in trees}
        for p in range(processes):
            progress(f"round {p + 1}/{processes}, load {os.getloadavg()[0]:.2f}")
            for label, method, options in cases:
                for k in trees:
                    runs[k][label].append(run_case(envs[k], method, options, args.warm))
            for method in CLI_METHODS:
                for k in trees:
                    cli[k][method].append(run_cli(envs[k], method))
    load_end = os.getloadavg()
    rows = []
    for label, method, options in cases:
        row: dict[str, Any] = {"case": label, "method": method, "options": options}
        for k in trees:
            rs = runs[k][label]
            row[k] = {
                "import_ms": median_of(rs, "import_ms"),
                "first_ms": median_of(rs, "first_ms"),
                "warm_ms": median_of(rs, "warm_ms"),
                "ratio": float(statistics.median(r["first_ms"] / r["warm_ms"] for r in rs)),
                "force_n": rs[0]["force_n"],
                "runs": rs,
            }
        rows.append(row)
    cli_rows = [
        {"method": m, **{k: {"median_ms": float(statistics.median(cli[k][m])),
                             "runs_ms": cli[k][m]} for k in trees}}
        for m in CLI_METHODS
    ]
    data = {
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "before": before,
        "after": after_label, "processes": processes, "warm_solves": args.warm,
        "load_average_start": load_start, "load_average_end": load_end, "cases": rows,
        "cli": cli_rows,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "first_solve.json").write_text(json.dumps(data, indent=2))
    write_tables(data)
    print((RESULTS / "first_solve.md").read_text())
    return 0


def same_force(row: dict) -> bool:
    """Whether every process of both trees gave the same mean force, bit for bit."""
    forces = {r["force_n"] for k in ("before", "after") for r in row[k]["runs"]}
    return len(forces) == 1


def write_tables(data: dict) -> None:
    """bench/results/first_solve.{md,png} from the measured ``data`` (first_solve.json)."""
    rows, cli_rows = data["cases"], data["cli"]
    date, before, after_label = data["date_utc"], data["before"], data["after"]
    processes, warm = data["processes"], data["warm_solves"]
    load_start, load_end = data["load_average_start"], data["load_average_end"]
    lines = [
        "# First solve vs warm solve, fresh processes",
        "",
        f"{date} UTC; before = {before}, after = {after_label}; median of {processes} fresh "
        f"processes per case and tree (interleaved), warm = median of {warm} solves after "
        f"the first in the same process; load average {load_start[0]:.2f} at the start, "
        f"{load_end[0]:.2f} at the end (2 cores, shared). Scene: paper tail, a0 = 0.435 rad, "
        "omega = 1.31 rad/s (calL = 2.20). Command: `python bench/first_solve.py`. "
        "Goal: first <= 2x warm. *Same force*: every process of both trees gave the same mean "
        "force, bit for bit.",
        "",
        "| case | before: import [ms] | first [ms] | warm [ms] | first/warm | "
        "after: import [ms] | first [ms] | warm [ms] | first/warm | same force |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        b, a = r["before"], r["after"]
        lines.append(
            f"| {r['case']} | {b['import_ms']:.0f} | {b['first_ms']:.1f} | {b['warm_ms']:.1f} | "
            f"{b['ratio']:.1f} | {a['import_ms']:.0f} | {a['first_ms']:.1f} | "
            f"{a['warm_ms']:.1f} | {a['ratio']:.1f} | {'yes' if same_force(r) else '**no**'} |"
        )
    lines += [
        "",
        "`robochlam model --method M --json` wall time (process start to exit, median "
        f"of {processes}):",
        "",
        "| method | before [ms] | after [ms] |",
        "|---|---:|---:|",
    ]
    for c in cli_rows:
        lines.append(f"| {c['method']} | {c['before']['median_ms']:.0f} | "
                     f"{c['after']['median_ms']:.0f} |")
    (RESULTS / "first_solve.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    ys = range(len(rows))
    ax1.barh([y + 0.2 for y in ys], [r["before"]["ratio"] for r in rows], height=0.4,
             label=f"before ({before})", color="tab:gray")
    ax1.barh([y - 0.2 for y in ys], [r["after"]["ratio"] for r in rows], height=0.4,
             label=f"after ({after_label})", color="tab:green")
    ax1.axvline(2.0, color="r", lw=1, label="goal: 2x")
    ax1.set_yticks(list(ys), [r["case"] for r in rows], fontsize=8)
    ax1.invert_yaxis()
    ax1.set_xscale("log")
    ax1.set_xlabel("first solve / warm solve in a fresh process (median, log)")
    ax1.legend(fontsize=8)
    xs = range(len(cli_rows))
    ax2.bar([x - 0.2 for x in xs], [c["before"]["median_ms"] for c in cli_rows], width=0.4,
            color="tab:gray", label="before")
    ax2.bar([x + 0.2 for x in xs], [c["after"]["median_ms"] for c in cli_rows], width=0.4,
            color="tab:green", label="after")
    ax2.set_xticks(list(xs), [c["method"] for c in cli_rows])
    ax2.set_ylabel("robochlam model wall time [ms]")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "first_solve.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
