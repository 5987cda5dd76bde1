"""Regenerate the small example bags of bags/ from the virtual rig, with the project's recorder.

    python bags/record_examples.py            (inside the project environment)

Brings the graph up (`robochlam run`, paper tail, omega = 5.24 rad/s so that whole cycles come
quickly: calL = 3.11, period 1.2 s) and records, from the tail at rest on:

- ``virtual_rig_calL3.11/``: actuator/actuation, actuator/joint_states, thrust/measured,
  tail/shape/measured (robochlam_msgs and standard messages; no images, to stay small);
- ``standard_topics_calL3.11/``: actuator/joint_states and thrust/measured only, as a bag from
  another rig without robochlam_msgs would hold (analyse it with ``--tail``).

Both recorders run beside the graph as separate processes; the bags are mcap. Then each bag is
analysed offline (``robochlam analyze BAG --tail bags/paper_tail.yaml``) into
``bags/reports/<bag>/`` (summary.json and the figures); ``--reports-only`` redoes just that.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
BAGS = {
    "virtual_rig_calL3.11": [
        "actuator/actuation",
        "actuator/joint_states",
        "thrust/measured",
        "tail/shape/measured",
    ],
    "standard_topics_calL3.11": ["actuator/joint_states", "thrust/measured"],
}
PARAMS = """\
/robochlam/actuator:
  ros__parameters:
    angular_frequency_rad_s: 5.24
/robochlam/strain_gauge:
  ros__parameters:
    reliable: true
"""


def main(argv: list[str] | None = None) -> int:
    """Record the example bags (replacing the old ones)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=16.0, help="recorded span [s]")
    parser.add_argument("--out", type=Path, default=HERE, help="folder of the bags")
    parser.add_argument("--reports-only", action="store_true", help="only redo the reports")
    args = parser.parse_args(argv)
    if not args.reports_only and record(args) != 0:
        return 1
    for name in BAGS:
        report = args.out / "reports" / name
        shutil.rmtree(report, ignore_errors=True)
        code = subprocess.call([*ROBOCHLAM, "analyze", str(args.out / name), "--out", str(report),
                                "--tail", str(HERE / "paper_tail.yaml")])
        if code:
            return code
    return 0


def record(args: argparse.Namespace) -> int:
    """Record the bags into ``args.out``."""
    with tempfile.TemporaryDirectory() as tmp:
        params = Path(tmp) / "params.yaml"
        params.write_text(PARAMS)
        recorders = []
        for name, topics in BAGS.items():
            target = Path(tmp) / name
            recorders.append(
                (
                    name,
                    target,
                    subprocess.Popen(
                        [
                            *ROBOCHLAM,
                            "record",
                            str(target),
                            "--duration",
                            str(args.duration),
                            "--topics",
                            *topics,
                        ]
                    ),
                )
            )
        graph = subprocess.Popen(
            [*ROBOCHLAM, "run", "--quiet", "--params", str(params)], env=os.environ.copy()
        )
        try:
            codes = [proc.wait(timeout=args.duration + 120) for _, _, proc in recorders]
        finally:
            graph.send_signal(signal.SIGINT)
            graph_code = graph.wait(timeout=60)
        if any(codes) or graph_code:
            print(f"ERROR: recorders exited {codes}, graph {graph_code}", file=sys.stderr)
            return 1
        for name, target, _ in recorders:
            final = args.out / name
            shutil.rmtree(final, ignore_errors=True)
            shutil.copytree(target, final)
            size = sum(f.stat().st_size for f in final.iterdir())
            print(f"{final}: {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
