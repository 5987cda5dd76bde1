"""Offline analysis benchmark: `robochlam analyze` (and `robochlam track`) speed vs real time.

Two synthetic bags written with the project's recorder core, from the linear model of the paper
tail at omega = 2.62 rad/s (calL = 2.6) plus seeded noise:

- force-only: actuator/actuation and actuator/joint_states at 100 Hz, thrust/measured at 1 kHz;
- with images: the same plus camera/image_raw, 720x480 mono8 at 30 fps, rendered from the
  predicted shapes by the virtual rig's renderer.

Measured (median of ``--repeats`` runs, one process): the analysis (``analyze_bag`` then
``write_report``, without and with the theory curves of Fig. 2) and the offline tracking of the
images (the tracker over every frame of the bag), each as a multiple of the bag's duration.

Writes bench/results/analysis.{md,json,png}.

    python bench/analysis.py [--duration 60] [--image-duration 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.analysis import analyze_bag, paper_tail, write_report  # noqa: E402
from robochlam_nodes.bags.messages import header, make, serialize  # noqa: E402
from robochlam_nodes.bags.writer import BagRecorder, qos_profile  # noqa: E402
from robochlam_nodes.cli.track import bag_frames, track_frames  # noqa: E402
from robochlam_nodes.ehd.methods import predict  # noqa: E402
from robochlam_nodes.ehd.scene import paper_scene  # noqa: E402
from robochlam_nodes.rig.render import RenderConfig, TailRenderer  # noqa: E402
from robochlam_nodes.vision.calibration import TailCalibration  # noqa: E402

RESULTS = ROOT / "bench" / "results"
NS = "/robochlam"
OMEGA = 2.62
A0 = 0.435
T0 = 1000.0


def progress(msg: str) -> None:
    print(f"[bench analysis {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def write_bag(path: Path, duration_s: float, images: bool, seed: int = 7) -> dict:
    """Write one synthetic bag; returns its description."""
    rng = np.random.default_rng(seed)
    pred = predict(paper_scene(OMEGA, A0), method="linear")
    cal = TailCalibration(0.2 / 480.0, (150.0, 240.0), 0.0, 0.2)
    renderer = TailRenderer(cal, RenderConfig(), seed)
    counts = {"actuation": 0, "joint_states": 0, "thrust": 0, "images": 0}
    with BagRecorder(path) as bag:
        bag.add_topic(f"{NS}/actuator/actuation", "robochlam_msgs/msg/Actuation", [qos_profile()])
        bag.add_topic(f"{NS}/actuator/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        bag.add_topic(f"{NS}/thrust/measured", "geometry_msgs/msg/WrenchStamped",
                      [qos_profile("best_effort")])
        if images:
            bag.add_topic(f"{NS}/camera/image_raw", "sensor_msgs/msg/Image",
                          [qos_profile("best_effort")])
        n_ms = round(duration_s * 1000)
        for k in range(n_ms):
            t = T0 + k / 1000.0
            phase = OMEGA * (t - T0)
            force = pred.force_at(phase % (2 * math.pi)) + rng.normal(0, 2e-5)
            vec = make("geometry_msgs/msg/Vector3", x=float(force))
            wrench = make("geometry_msgs/msg/WrenchStamped", header=header(t, "swimmer_body"),
                          wrench=make("geometry_msgs/msg/Wrench", force=vec))
            bag.write(f"{NS}/thrust/measured", round(t * 1e9), serialize(wrench))
            counts["thrust"] += 1
            if k % 10 == 0:
                angle = A0 * math.sin(phase)
                act = make("robochlam_msgs/msg/Actuation", header=header(t, "tail_base"),
                           amplitude=A0, effective_amplitude=A0, angular_frequency=OMEGA,
                           phase=phase % (2 * math.pi), base_angle=angle,
                           base_angular_rate=A0 * OMEGA * math.cos(phase), state=2)
                bag.write(f"{NS}/actuator/actuation", round(t * 1e9), serialize(act))
                joint = make("sensor_msgs/msg/JointState", header=header(t), name=["tail_base"],
                             position=np.array([angle]),
                             velocity=np.array([A0 * OMEGA * math.cos(phase)]),
                             effort=np.zeros(0))
                bag.write(f"{NS}/actuator/joint_states", round(t * 1e9), serialize(joint))
                counts["actuation"] += 1
                counts["joint_states"] += 1
            if images and k % 1000 in {round(j * 1000 / 30) for j in range(30)}:
                _, x, y = pred.shape_at(phase % (2 * math.pi))
                frame = renderer.render(x, y, counts["images"])
                image = make("sensor_msgs/msg/Image", header=header(t, "camera"),
                             height=frame.shape[0], width=frame.shape[1], encoding="mono8",
                             is_bigendian=0, step=frame.shape[1], data=frame.ravel())
                bag.write(f"{NS}/camera/image_raw", round(t * 1e9), serialize(image))
                counts["images"] += 1
    size = sum(f.stat().st_size for f in path.iterdir())
    return {"duration_s": duration_s, "counts": counts, "size_mb": size / 1e6,
            "calibration": cal}


def time_analysis(bag: Path, out: Path, theory: bool, repeats: int) -> dict:
    walls = []
    summary = None
    for r in range(repeats):
        start = time.perf_counter()
        summary = analyze_bag(bag, method="linear", tail=paper_tail(), theory_curves=theory)
        write_report(summary, out / f"report_{theory}_{r}")
        walls.append(time.perf_counter() - start)
    assert summary is not None
    return {"median_s": statistics.median(walls), "runs_s": walls,
            "cycles": summary.conditions[0].cycles}


def time_tracking(bag: Path, cal: TailCalibration, repeats: int) -> dict:
    walls = []
    valid = 0
    for _ in range(repeats):
        frames, _count = bag_frames(bag)
        start = time.perf_counter()
        shapes = track_frames(frames, cal)
        walls.append(time.perf_counter() - start)
        valid = sum(s.valid for s in shapes)
    return {"median_s": statistics.median(walls), "runs_s": walls, "frames": len(shapes),
            "valid": valid}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write bench/results/analysis.*."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="force-only bag span [s]")
    parser.add_argument("--image-duration", type=float, default=20.0,
                        help="span of the bag with images [s]")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    rows = []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name, duration, images in (("force-only", args.duration, False),
                                       ("with images", args.image_duration, True)):
            progress(f"writing the {name} bag ({duration:g} s)")
            info = write_bag(work / name.replace(" ", "_"), duration, images)
            bag = work / name.replace(" ", "_")
            for theory in (False, True):
                progress(f"analysing the {name} bag (theory curves: {theory})")
                t = time_analysis(bag, work, theory, args.repeats)
                rows.append({"bag": name, "task": "analyze" + (" + theory curves" if theory
                                                               else ""),
                             "bag_s": duration, "size_mb": info["size_mb"],
                             "median_s": t["median_s"], "x_real_time": duration / t["median_s"],
                             "detail": f"{t['cycles']} cycles"})
            if images:
                progress(f"tracking the {info['counts']['images']} frames of the {name} bag")
                t = time_tracking(bag, info["calibration"], args.repeats)
                rows.append({"bag": name, "task": "track (every frame)", "bag_s": duration,
                             "size_mb": info["size_mb"], "median_s": t["median_s"],
                             "x_real_time": duration / t["median_s"],
                             "detail": f"{t['valid']}/{t['frames']} frames valid"})
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "load_average": load,
            "cpus": os.cpu_count(), "python": platform.python_version(),
            "repeats": args.repeats}
    (RESULTS / "analysis.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    lines = [
        "# Offline analysis speed",
        "",
        f"Synthetic bags of the paper tail at omega = {OMEGA} rad/s (1 kHz thrust, 100 Hz "
        f"actuation and joint states; the image bag adds 720x480 mono8 frames at 30 fps). "
        f"Median of {args.repeats} runs in one process, {meta['date_utc']} UTC, load average "
        f"{load:.2f} on {meta['cpus']} CPUs. Command: `python bench/analysis.py`.",
        "",
        "| bag | task | bag span [s] | bag [MB] | wall time [s] | x real time | result |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(f"| {r['bag']} | {r['task']} | {r['bag_s']:.0f} | {r['size_mb']:.1f} | "
                     f"{r['median_s']:.2f} | {r['x_real_time']:.1f} | {r['detail']} |")
    (RESULTS / "analysis.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    labels = [f"{r['bag']}\n{r['task']}" for r in rows]
    ax.barh(labels, [r["x_real_time"] for r in rows], color="tab:blue")
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("speed [x real time] (log)")
    ax.set_title("robochlam analyze / track: offline speed")
    fig.tight_layout()
    fig.savefig(RESULTS / "analysis.png", dpi=110)
    progress(f"wrote {RESULTS / 'analysis.md'}")
    print((RESULTS / "analysis.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
