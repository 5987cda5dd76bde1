"""The paper's experiment as one command: a frequency sweep with tare, settle and average.

``robochlam sweep --tail CONFIG (--omegas W1,W2,... | --calL-range A:B:N) --out DIR`` measures
each point (no-load tare, ramp up, settle, average whole periods, ramp down, end tare with the
drift correction), records everything to a bag per run segment under DIR/bags/, and writes
DIR/summary.json and the figures (Fig. 2, 3, 5 equivalents). Default backend: the virtual rig
in-process on a simulated clock (no DDS, about 100 times faster than real time). With
``--rig RIGCONFIG|graph`` it drives a running graph (``robochlam run [--rig RIGCONFIG]``) over
ROS in real time: actuator services, the strain-gauge tare service, corrected_trial. Ctrl-C
keeps the finished points; ``--resume`` continues the sweep in DIR.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, TextIO


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the sweep options to ``parser``."""
    from robochlam_nodes.ehd.methods import method_names  # the registry: the one list

    parser.add_argument(
        "--tail", metavar="CONFIG",
        help="tail description YAML (docs/formats.md: length_m; stiffness or Young's modulus + "
        "diameter; drag or viscosity + diameter [+ wall distance]); default: the paper's tail",
    )
    points = parser.add_mutually_exclusive_group(required=True)
    points.add_argument("--omegas", metavar="W1,W2,...",
                        help="angular frequencies [rad/s], comma-separated, run in this order")
    points.add_argument("--calL-range", dest="call_range", metavar="A:B:N",
                        help="N dimensionless lengths calL from A to B, converted to omegas "
                        "with the tail")
    parser.add_argument("--out", required=True, type=Path, help="sweep folder (new, or with "
                        "--resume the folder of an interrupted sweep)")
    parser.add_argument("--amplitude", type=float, default=0.435,
                        help="base-angle amplitude a0 [rad] (default 0.435)")
    parser.add_argument("--cycles", type=int, default=3, help="whole periods averaged per point")
    parser.add_argument("--settle-periods", type=float, default=2.0,
                        help="periods of settling after the ramp (default 2)")
    parser.add_argument("--ramp-periods", type=float, default=2.0,
                        help="ramp-up and ramp-down duration in periods (default 2)")
    parser.add_argument("--tare-s", type=float, default=1.0,
                        help="length of each no-load tare [s] (default 1)")
    parser.add_argument("--method", default="auto", choices=method_names(),
                        help="model method of the prediction and residual (default auto)")
    parser.add_argument("--rig", metavar="RIGCONFIG|graph",
                        help="drive a running robochlam graph over ROS instead of the "
                        "in-process virtual rig: start it first with 'robochlam run --rig "
                        "RIGCONFIG' (pass the same RIGCONFIG here, for the record) or 'robochlam "
                        "run' ('graph': whatever graph is running, e.g. the virtual rig in real "
                        "time)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the interrupted sweep in --out (same plan)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the virtual rig's noise")
    parser.add_argument("--no-figures", action="store_true",
                        help="write summary.json only (no bag analysis, no PNGs)")
    parser.add_argument("--json", action="store_true", help="print summary.json to stdout")


class ProgressBar:
    """One line on ``stream``: point k/n, calL, stage, running mean force."""

    def __init__(self, stream: TextIO, live: bool) -> None:
        self._stream = stream
        self._live = live
        self._last = ""

    def __call__(self, p: object) -> None:
        """Draw one progress report (a live line on a terminal, a line per point otherwise)."""
        from robochlam_nodes.sweep.protocol import Progress

        assert isinstance(p, Progress)
        total = max(p.points_total, 1)
        overall = (p.points_done + p.fraction) / total
        filled = int(25 * min(max(overall, 0.0), 1.0))
        mean = "" if p.running_mean_force_n is None else f" <F> {p.running_mean_force_n:+.4e} N"
        line = (f"[{'#' * filled}{'.' * (25 - filled)}] point {p.points_done + 1}/{total} "
                f"omega {p.point.angular_frequency_rad_s:.3g} calL "
                f"{p.point.dimensionless_length:.3f} {p.stage:9s}{mean}")
        if self._live:
            if line != self._last:
                self._stream.write("\r" + line.ljust(100)[:100])
                self._stream.flush()
        elif p.stage == "done":
            self._stream.write(line + "\n")
            self._stream.flush()
        self._last = line

    def finish(self) -> None:
        """End the line."""
        if self._live and self._last:
            self._stream.write("\n")
            self._stream.flush()
            self._last = ""


def _tail(path: str) -> Any:
    """The tail description of ``--tail``; a binary file is an error naming it."""
    from robochlam_nodes.analysis.tail import load_tail_description
    from robochlam_nodes.sweep.errors import SweepError

    try:
        return load_tail_description(path)
    except UnicodeDecodeError:
        raise SweepError(f"--tail {path} is not a text (YAML) file") from None


def _live_backend(rig: str, dds: str) -> tuple[Any, dict[str, Any]]:
    """The factory of the live-rig backend and its description (rclpy imported here only)."""
    info: dict[str, Any] = {"name": "live", "rig": rig}
    if rig != "graph":
        from robochlam_nodes.rig.config import load_rig_config

        load_rig_config(rig)  # a wrong file fails here, before the sweep folder is made
        info["rig"] = str(Path(rig).resolve())
    try:
        from robochlam_nodes.sweep.live import LiveSweepBackend
    except ImportError as exc:
        from robochlam_nodes.sweep.errors import BackendError

        raise BackendError(f"--rig needs the ROS 2 environment (rclpy): {exc}") from None

    def factory(recorder: Any, _t0_s: float, rest_s: float = 0.0) -> Any:
        backend = LiveSweepBackend(recorder, dds=dds)
        try:
            backend.idle(rest_s=rest_s)
        except BaseException:
            backend.close()
            raise
        return backend

    return factory, info


def _drives_a_yoke(rig: str | None, dds: str) -> bool:
    """Whether the sweep's rig turns the tail through a Scotch yoke (``sweep.plan.settled_for``).

    From the rig file, or for a running graph (``--rig graph``) from its actuator's parameters.
    """
    if rig is None:
        return False
    if rig == "graph":
        from robochlam_nodes.sweep.live import LiveSweepBackend

        probe = LiveSweepBackend(None, dds=dds)
        try:
            return probe.drives_a_yoke()
        finally:
            probe.close()
    from robochlam_nodes.rig.config import load_rig_config
    from robochlam_nodes.rig.drive import drives_a_yoke

    backend = load_rig_config(rig).actuator.backend
    return backend != "virtual" and drives_a_yoke(backend)


def run(args: argparse.Namespace) -> int:
    """Plan, measure, report; returns 0, or 130 when interrupted (finished points kept)."""
    from robochlam_nodes.analysis.tail import paper_tail
    from robochlam_nodes.bags.writer import StopFlag
    from robochlam_nodes.sweep.errors import SweepInterrupted
    from robochlam_nodes.sweep.plan import (
        SweepPlan,
        SweepSettings,
        parse_length_range,
        parse_omegas,
        settled_for,
    )
    from robochlam_nodes.sweep.report import summary_text
    from robochlam_nodes.sweep.runner import run_sweep
    from robochlam_nodes.sweep.virtual import VirtualBackendConfig

    factory, info = None, None
    if args.rig is not None:
        factory, info = _live_backend(args.rig, args.dds)
    tail = _tail(args.tail) if args.tail else paper_tail()
    if args.tail is None:
        print("note: no --tail given: the paper's tail is assumed", file=sys.stderr)
    asked = SweepSettings(
        amplitude_rad=args.amplitude, cycles=args.cycles, settle_periods=args.settle_periods,
        ramp_periods=args.ramp_periods, tare_s=args.tare_s, method=args.method,
    )
    if args.omegas is not None:
        plan = SweepPlan.from_omegas(tail, asked, parse_omegas(args.omegas))
    else:
        plan = SweepPlan.from_length_range(tail, asked, *parse_length_range(args.call_range))
    # The settling after each ramp and the rest before each end tare: long enough for this
    # tail's transient to die out (a transient left in the averaged cycles biased rig-sim's
    # means by +15 % at 1.45 relaxation times of settling, +5 % at 2.2).
    omega_max = max(p.angular_frequency_rad_s for p in plan.points)
    # Settling is raised for a yoke drive only: after an amplitude ramp 3 relaxation times at
    # the fastest point change the mean by 0.15 % (the campaign's), and the user's count holds.
    yoke = _drives_a_yoke(args.rig, args.dds)
    settings = settled_for(asked, tail, omega_max if yoke else None, yoke=yoke)
    drive = "a Scotch-yoke drive, " if yoke else ""
    if settings.settle_periods > asked.settle_periods:
        print(f"note: settling raised from {asked.settle_periods:g} to "
              f"{settings.settle_periods:.3g} periods ({drive}this tail's relaxation at the "
              f"fastest point, {omega_max:g} rad/s: sweep.plan.settled_for)", file=sys.stderr)
    if settings.rest_s > asked.rest_s:
        print(f"note: rest before each end tare {settings.rest_s:.3g} s ({drive}this tail's "
              "relaxation: sweep.plan.settled_for)", file=sys.stderr)
    plan = dataclasses.replace(plan, settings=settings)
    if factory is not None:  # each segment opens on a tail that has rested as long
        live = factory

        def factory(recorder: Any, t0_s: float) -> Any:
            return live(recorder, t0_s, settings.rest_s)
    bar = ProgressBar(sys.stderr, sys.stderr.isatty())
    started = time.perf_counter()
    with StopFlag() as flag:
        try:
            result = run_sweep(plan, args.out, resume=args.resume,
                               backend_config=VirtualBackendConfig(seed=args.seed),
                               backend_factory=factory, backend_info=info,
                               progress=bar, stop=lambda: bool(flag),
                               figures=not args.no_figures)
        except SweepInterrupted as exc:
            bar.finish()
            print(f"{exc}; the finished points are kept in {args.out}; continue with "
                  f"'robochlam sweep ... --out {args.out} --resume'", file=sys.stderr)
            return 130
    bar.finish()
    if args.json:
        import json

        print(json.dumps(result.summary, indent=2))
    else:
        print(summary_text(result.summary))
        print(f"sweep: {len(result.measured)} point(s) measured, {len(result.skipped)} "
              f"resumed, {time.perf_counter() - started:.1f} s wall; report in {args.out}")
    return 0
