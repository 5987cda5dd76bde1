"""Tracker benchmark: frames per second on one core at 720x480 and accuracy per condition.

Frames come from the independent ground-truth renderer of the tracker tests
(tests/unit/vision/wire_scenes.py): known tail shapes with exact arc length under the
conditions of issue 5 (clean, realistic = gradient + vignetting + shadow + body + motion blur +
noise + JPEG, low contrast, dust and bubbles, inverted polarity, MJPG artefacts, tip occlusion)
plus a mid-tail occluder, a large-amplitude fast tail and a stress scene combining everything
with a thinner, fainter wire. Each sequence is tracked frame by frame by one `TailTracker`
(temporal continuity on, so from the third frame of a run of valid ones the fast path along the
predicted shape is tried first; the table gives the share of frames it served), OpenCV on one
thread and the process pinned to one core. Timing: the
sequence is tracked ``--repeats`` times; per frame the wall time and the thread CPU time are
recorded; the table quotes medians (and the 95th percentile) over all frames of a condition.

Writes bench/results/tracker.{md,json,png}.

    python bench/tracker.py [--frames 60] [--repeats 3] [--cpu 1] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
sys.path.insert(0, str(ROOT / "tests"))

from robochlam_nodes.vision import TailCalibration, TailTracker  # noqa: E402
from unit.vision.wire_scenes import (  # noqa: E402
    CONDITIONS,
    HEIGHT,
    WIDTH,
    evaluate,
    render_sequence,
    scene_calibration_values,
)

RESULTS = ROOT / "bench" / "results"
ORDER = [
    "clean", "realistic", "low_contrast", "dust_bubbles", "inverted", "mjpg", "occlusion",
    "occlusion_middle", "large_amplitude", "hard",
]
# lateral RMS goal [mm] per condition (issue 5); None: no stated goal (stress scene)
LATERAL_GOAL_MM = {
    "clean": 0.05, "realistic": 0.05, "mjpg": 0.05, "inverted": 0.05, "large_amplitude": 0.05,
    "occlusion": 0.05, "occlusion_middle": 0.05, "low_contrast": 0.2, "dust_bubbles": 0.2,
    "hard": None,
}
TIP_GOAL_MM = 0.5
FPS_GOAL = 300.0


def progress(msg: str) -> None:
    print(f"[bench tracker {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def bench_condition(name: str, n_frames: int, repeats: int, seed: int):
    scene = CONDITIONS[name]
    frames = render_sequence(scene, n_frames, seed=seed)
    cal = TailCalibration(*scene_calibration_values(scene))
    TailTracker(cal).track(frames[0][1], frames[0][0])  # warm-up (caches, lazy imports), untimed
    wall: list[float] = []
    cpu: list[float] = []
    stats = None
    fast: list[bool] = []
    for rep in range(repeats):
        tracker = TailTracker(cal)
        t_wall: list[float] = []
        t_cpu: list[float] = []
        fast.clear()

        def track(frame, t, tracker=tracker, t_wall=t_wall, t_cpu=t_cpu):
            w0, c0 = time.perf_counter(), time.thread_time()
            result = tracker.track(frame, t)
            t_cpu.append(time.thread_time() - c0)
            t_wall.append(time.perf_counter() - w0)
            fast.append(result.fast_path)
            return result.shape

        run_stats = evaluate(scene, frames, track)
        if rep == 0:
            stats = run_stats
        wall.extend(t_wall)
        cpu.extend(t_cpu)
    assert stats is not None
    wall_a = np.asarray(wall)
    cpu_a = np.asarray(cpu)
    mm = 1e3
    return {
        "condition": name,
        "frames": stats.frames,
        "visible_tip_frames": stats.visible,
        "valid_visible_fraction": stats.valid_fraction,
        "hidden_tip_frames": stats.hidden,
        "hidden_flagged": stats.hidden_flagged,
        "hidden_wrong_over_3mm": stats.hidden_wrong,
        "lateral_rms_mm": stats.lateral_rms_m * mm,
        "lateral_max_mm": stats.lateral_max_m * mm,
        "tip_rms_mm": stats.tip_rms_m * mm,
        "tip_max_mm": stats.tip_max_m * mm,
        "median_wall_ms": float(np.median(wall_a)) * 1e3,
        "p95_wall_ms": float(np.percentile(wall_a, 95)) * 1e3,
        "median_cpu_ms": float(np.median(cpu_a)) * 1e3,
        "max_wall_ms": float(wall_a.max()) * 1e3,
        "max_cpu_ms": float(cpu_a.max()) * 1e3,
        "fps_wall": 1.0 / float(np.median(wall_a)),
        "fps_cpu": 1.0 / float(np.median(cpu_a)),
        "fast_path_fraction": float(np.mean(fast)),
        "lateral_goal_mm": LATERAL_GOAL_MM[name],
    }, wall_a, cpu_a


def _fmt(x: float, digits: int = 3) -> str:
    return "inf" if not np.isfinite(x) else f"{x:.{digits}f}"


def write_markdown(rows: list[dict], meta: dict, path: Path) -> None:
    pinned = f"process pinned to CPU {meta['cpu']}" if meta["cpu"] >= 0 else "process not pinned"
    lines = [
        "# Tail tracker benchmark",
        "",
        f"Frames {WIDTH}x{HEIGHT} mono8 from the ground-truth renderer of the tracker tests, "
        f"{meta['frames']} frames per condition, tracked {meta['repeats']}x; OpenCV on one "
        f"thread, {pinned}. Machine: {meta['machine']}, load average "
        f"{meta['load_before']} before and {meta['load_after']} after (the machine is shared, "
        "so wall times include other processes' load; CPU time is this thread's).",
        "",
        "Goals (issue 5): lateral RMS <= 0.05 mm clean/realistic, <= 0.2 mm with dust, bubbles, "
        "low contrast; tip RMS <= 0.5 mm; >= 95 % of visible-tip frames valid; a hidden tip "
        "flagged or within 3 mm; >= 300 frames/s on one core. Errors are over valid frames "
        "with a visible tip, in tail_base (0.4 mm/px, 0.65 mm/px for large_amplitude).",
        "",
        "| condition | valid (visible tip) | hidden: flagged / wrong | lateral RMS mm | "
        "lateral max mm | tip RMS mm | tip max mm | median ms (wall) | p95 ms | median CPU ms "
        "| max CPU ms | frames/s (wall) | frames/s (CPU) | fast path |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {100 * r['valid_visible_fraction']:.0f} % of "
            f"{r['visible_tip_frames']} | {r['hidden_flagged']} / {r['hidden_wrong_over_3mm']} "
            f"of {r['hidden_tip_frames']} | {_fmt(r['lateral_rms_mm'], 4)} | "
            f"{_fmt(r['lateral_max_mm'])} | {_fmt(r['tip_rms_mm'])} | {_fmt(r['tip_max_mm'])} | "
            f"{r['median_wall_ms']:.2f} | {r['p95_wall_ms']:.2f} | {r['median_cpu_ms']:.2f} | "
            f"{r['max_cpu_ms']:.2f} | "
            f"{r['fps_wall']:.0f} | {r['fps_cpu']:.0f} | "
            f"{100 * r['fast_path_fraction']:.0f} % |"
        )
    s = meta["summary"]
    lines += [
        "",
        f"All frames: median {s['median_wall_ms']:.2f} ms wall ({s['fps_wall']:.0f} frames/s, "
        f"{s['fps_wall'] / FPS_GOAL:.2f}x the goal), median {s['median_cpu_ms']:.2f} ms CPU "
        f"({s['fps_cpu']:.0f} frames/s, {s['fps_cpu'] / FPS_GOAL:.2f}x the goal); slowest "
        f"frame {s['max_cpu_ms']:.1f} ms CPU, {s['max_wall_ms']:.1f} ms wall (frame period "
        "33 ms; wall spikes beyond the CPU time are preemption by other processes).",
        "",
        "`hard` is a stress scene beyond the stated conditions (wire 1.2 px wide at 35 grey "
        "levels of contrast, noise 3.5, JPEG 75, dense dust and bubbles, shadow, body, motion "
        "blur together); it has no goal and shows where the tracker stops being reliable.",
        "",
        "Fast path: the share of frames measured along the shape extrapolated from the last "
        "frames (no start scan, no march); the others ran the full pipeline (the first two "
        "frames of a sequence and of every run of valid frames, frames whose prediction failed "
        "its checks: a hidden tip, a distractor, a lost tip).",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


def write_png(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["condition"] for r in rows]
    x = np.arange(len(names))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    lat = [r["lateral_rms_mm"] for r in rows]
    tip = [r["tip_rms_mm"] for r in rows]
    ax1.bar(x - 0.2, lat, 0.4, label="lateral RMS")
    ax1.bar(x + 0.2, tip, 0.4, label="tip RMS")
    ax1.axhline(0.05, color="C0", ls="--", lw=1, label="lateral goal 0.05 mm (0.2 hard cases)")
    ax1.axhline(TIP_GOAL_MM, color="C1", ls="--", lw=1, label="tip goal 0.5 mm")
    ax1.set_yscale("log")
    ax1.set_ylabel("error [mm]")
    ax1.legend(fontsize=8)
    ax1.set_title("Tail tracker accuracy and speed per condition (720x480, one core)")
    ax2.bar(x - 0.2, [r["fps_wall"] for r in rows], 0.4, label="frames/s (wall, median)")
    ax2.bar(x + 0.2, [r["fps_cpu"] for r in rows], 0.4, label="frames/s (CPU, median)")
    ax2.axhline(FPS_GOAL, color="k", ls="--", lw=1, label="goal 300 frames/s")
    ax2.set_ylabel("frames / s")
    ax2.set_xticks(x, names, rotation=30, ha="right")
    ax2.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robochlam bench tracker", description=__doc__)
    parser.add_argument("--frames", type=int, default=60, help="frames per condition")
    parser.add_argument("--repeats", type=int, default=3, help="timing passes per condition")
    parser.add_argument("--cpu", type=int, default=1, help="core to pin to (-1: no pinning)")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="12 frames, 1 pass (smoke run)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results folder")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.repeats = 12, 1
    cv2.setNumThreads(1)
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    rows = []
    walls, cpus = [], []
    for i, name in enumerate(ORDER):
        progress(f"[{i + 1}/{len(ORDER)}] {name}: rendering and tracking {args.frames} frames")
        row, wall, cpu = bench_condition(name, args.frames, args.repeats, args.seed)
        walls.append(wall)
        cpus.append(cpu)
        progress(
            f"    valid {100 * row['valid_visible_fraction']:.0f} %, lateral RMS "
            f"{row['lateral_rms_mm']:.4f} mm, tip RMS {row['tip_rms_mm']:.3f} mm, "
            f"{row['median_wall_ms']:.2f} ms/frame"
        )
        rows.append(row)
    allw = np.concatenate(walls) * 1e3
    allc = np.concatenate(cpus) * 1e3
    summary = {
        "median_wall_ms": float(np.median(allw)),
        "median_cpu_ms": float(np.median(allc)),
        "fps_wall": 1e3 / float(np.median(allw)),
        "fps_cpu": 1e3 / float(np.median(allc)),
        "frames_timed": int(allw.size),
        "max_wall_ms": max(r["max_wall_ms"] for r in rows),
        "max_cpu_ms": max(r["max_cpu_ms"] for r in rows),
    }
    meta = {
        "frames": args.frames,
        "repeats": args.repeats,
        "cpu": args.cpu,
        "seed": args.seed,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}",
        "load_before": load_before,
        "load_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "summary": summary,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    clean_rows = [
        {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
        for r in rows
    ]
    (args.out / "tracker.json").write_text(
        json.dumps({"meta": meta, "conditions": clean_rows}, indent=2), encoding="utf-8"
    )
    write_markdown(rows, meta, args.out / "tracker.md")
    write_png(rows, args.out / "tracker.png")
    progress(f"wrote {args.out / 'tracker.md'} (+ .json, .png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
