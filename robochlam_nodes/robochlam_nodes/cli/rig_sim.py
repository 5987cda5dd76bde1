"""``robochlam rig-sim``: the lab's devices in software, to try ``run --rig`` without a rig.

Starts the project's motor and gauge firmware in simavr (firmware/, built here with make if
out of date), each on a pseudo-terminal behind a stable symlink in ``--dir`` (``motor``,
``gauge``), couples them through the virtual rig's tail (the motor's shaft drives the tail's
base through the Scotch yoke, the tail's thrust is the bridge voltage the gauge's ADC samples,
with the virtual rig's noise and drift), and writes ``rig.yaml`` with its calibration files and
a rendered video of the tail for the camera (robochlam_nodes.devices.rig_sim). Prints the paths
and the command that runs the graph on them, then runs until SIGINT/SIGTERM and stops both
simulators (the links are removed). Exit code 0 after a signal, 1 if a simulator stopped by
itself or could not start. ``--files-only`` writes the rig file, calibrations and video and
exits (the example video of docs/rig.md).

A cable pull is rehearsed through the FIFO ``DIR/control``: ``echo unplug motor > DIR/control``
stops that device's simulator (its pty closes, its link goes: an Uno on USB loses power with
its cable), ``echo plug motor > DIR/control`` starts its firmware afresh on a new pty behind the
same link; the same for ``gauge``. Each change is printed (``motor unplugged``, ``motor plugged
in: ...``); a line that is not a command is reported and ignored.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from robochlam_nodes.devices.rig_sim import RigSim


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam rig-sim``."""
    parser.add_argument("--dir", default="rig-sim", type=Path,
                        help="folder of the device links, rig file, calibrations, video and "
                        "logs (default ./rig-sim; created)")
    parser.add_argument("--files-only", action="store_true",
                        help="write the rig file, calibrations and video, start nothing")
    parser.add_argument("--angular-frequency", type=float, default=1.31, metavar="RAD_S",
                        help="omega of the rendered tail video [rad/s] (default 1.31, the "
                        "actuator's default)")
    parser.add_argument("--stiffness-factor", type=float, default=1.03,
                        help="true tail stiffness / the model's (default 1.03, as the virtual "
                        "rig)")
    parser.add_argument("--noise-n", type=float, default=5e-5,
                        help="sensor noise per 1 kHz sample [N] (default 5e-5, the virtual rig's)")
    parser.add_argument("--drift-n-per-s", type=float, default=1e-6,
                        help="thermal drift [N/s] (default 1e-6, the virtual rig's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")


def _say(text: str) -> None:
    print(f"[rig-sim] {text}", flush=True)


def _control(sim: RigSim, line: str, directory: Path) -> None:
    """Carry out one line of the control FIFO (``unplug motor``, ``plug gauge``, ...)."""
    from robochlam_nodes.devices import rig_sim

    words = line.split()
    if not words:
        return
    if len(words) != 2 or words[0] not in ("unplug", "plug"):
        print(f"ERROR: control: {line.strip()!r} is not a command (unplug|plug motor|gauge)",
              file=sys.stderr, flush=True)
        return
    action, name = words
    link = directory / (rig_sim.MOTOR_LINK if name == "motor" else rig_sim.GAUGE_LINK)
    try:
        if action == "unplug":
            sim.unplug(name)
            _say(f"{name} unplugged ({link} removed)")
        else:
            port = sim.plug(name)
            _say(f"{name} plugged in: {link} -> {port} (its firmware started afresh)")
    except (ValueError, RuntimeError) as error:
        print(f"ERROR: control: {error}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Write the files, start the simulators and couple them until a signal."""
    from robochlam_nodes.devices import rig_sim
    from robochlam_nodes.paths import repo_root

    config = rig_sim.RigSimConfig(
        angular_frequency_rad_s=args.angular_frequency, stiffness_factor=args.stiffness_factor,
        noise_n=args.noise_n, drift_n_per_s=args.drift_n_per_s, seed=args.seed)
    directory = Path(args.dir).resolve()
    rig_file = rig_sim.write_rig_files(config, directory)
    _say(f"camera: {directory / rig_sim.VIDEO} (one period of the tail at omega = "
         f"{config.angular_frequency_rad_s:g} rad/s through the yoke, pre-rendered, looped)")
    _say(f"rig file: {rig_file}")
    if args.files_only:
        return 0

    root = repo_root()
    if root is None or not (root / "firmware" / "Makefile").is_file():
        raise FileNotFoundError("rig-sim runs the firmware of a source checkout (firmware/); "
                                "this installed copy has none")
    rig_sim.build_firmware(root / "firmware")
    build = root / "firmware" / "build"
    missing = rig_sim.missing_tools(build)
    if missing:
        raise FileNotFoundError(f"the firmware build lacks {', '.join(missing)}")

    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sim = rig_sim.RigSim(config, build, directory)
    control_path = directory / rig_sim.CONTROL
    control_path.unlink(missing_ok=True)
    os.mkfifo(control_path)
    # Read and write: a writer's close is then no end of file, and opening never blocks.
    control_fd = os.open(control_path, os.O_RDWR | os.O_NONBLOCK)
    pending = b""
    try:
        ports = sim.start()
        _say(f"motor controller: {directory / rig_sim.MOTOR_LINK} -> {ports['motor']} "
             f"(firmware/motor in simavr, {rig_sim.MOTOR_BAUD} baud; shaft log "
             f"{directory / rig_sim.MOTOR_LOG})")
        _say(f"strain-gauge ADC: {directory / rig_sim.GAUGE_LINK} -> {ports['gauge']} "
             f"(firmware/gauge in simavr, {rig_sim.GAUGE_BAUD} baud, "
             f"{config.volts_per_newton:g} V/N at A0)")
        _say(f"next: robochlam run --rig {rig_file} --start    (Ctrl-C here stops the devices)")
        control = directory / rig_sim.CONTROL
        _say(f"cable pulls: echo unplug motor > {control}   (then plug motor; the same for gauge)")
        exited = None
        while not stop.is_set():
            ready, _, _ = select.select([control_fd], [], [], 0.2)
            if ready:
                pending += os.read(control_fd, 4096)
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    _control(sim, line.decode(errors="replace"), directory)
            exited = sim.exited()
            if exited is not None:
                break
    finally:
        codes = sim.stop()
        os.close(control_fd)
        control_path.unlink(missing_ok=True)
        for s, handler in previous.items():
            signal.signal(s, handler)
    stats = sim.stats
    _say(f"stopped: {stats.records} shaft records coupled at {stats.realtime_factor:.3f} x real "
         f"time, {sim.coupling.resets} tail restarts; harness exit codes {codes}")
    if exited is not None:
        print(f"ERROR: the {exited} simulator stopped by itself (its log: "
              f"{directory / (rig_sim.MOTOR_LOG if exited == 'motor' else rig_sim.GAUGE_LOG)})",
              file=sys.stderr)
        return 1
    return 0
