"""The paper's Fig. 2 from many sweeps: ``robochlam campaign FILE|DIR --out OUT``.

Every bag of every data set of a campaign (a campaign file, docs/formats.md, or a folder of
sweep folders) is analysed as ``robochlam analyze`` does, its conditions nondimensionalized
with the data set's own tail, and the collapse reported: OUT/fig2_collapse.png (calF vs calL,
every data set, both theories), OUT/conditions.csv and .json (every condition),
OUT/campaign_summary.json (chi^2 of the data against each theory per data set and overall, the
peak, the per-data-set fit of A and xi_perp). Bags run on a process pool (``--jobs``, default
the number of cores) or on a Dask cluster (``--scheduler ADDRESS``). Finished bags are cached
in OUT by content hash: an interrupted campaign, run again, redoes only the unfinished ones. A
damaged bag is reported and skipped (``--allow-damaged``: analysed from a salvaged copy).

``robochlam campaign --make-virtual DIR`` first makes the paper's campaign on the virtual rig
(3 tail lengths x the paper's two wires and amplitudes, 6 frequencies each, over calL 1-4 as
far as the motor's 0.4-5 rad/s reaches) as sweep folders plus DIR/campaign.yaml; with
``--out`` it is then analysed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}"
                                         ) from None
    return values


def _range(text: str) -> tuple[float, float]:
    values = _floats(text.replace(":", ","))
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected LO:HI, got {text!r}")
    return values[0], values[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the campaign options to ``parser``."""
    parser.add_argument("source", nargs="?", metavar="FILE|DIR",
                        help="campaign file (YAML, docs/formats.md), a folder holding "
                        "campaign.yaml, or a folder of sweep folders")
    parser.add_argument("--out", type=Path, help="output folder (new, or the folder of an "
                        "earlier run of the same campaign: finished bags are reused)")
    parser.add_argument("--jobs", type=int, default=_cores(),
                        help=f"worker processes (default: the number of cores, {_cores()}; 1: "
                        "serially in this process)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the bags on a Dask distributed cluster (e.g. "
                        "tcp://127.0.0.1:8786; needs requirements/cluster.txt); the workers "
                        "must reach the bags at the same paths")
    parser.add_argument("--no-fit", action="store_true",
                        help="skip the per-data-set fit of A and xi_perp")
    parser.add_argument("--allow-damaged", action="store_true",
                        help="analyse what is intact in a damaged bag, reporting every loss "
                        "(default: report and skip it)")
    parser.add_argument("--method", default="auto",
                        choices=("auto", "linear", "linear-fd", "nonlinear"),
                        help="model method of each condition's prediction (as analyze)")
    parser.add_argument("--settle-periods", type=float, default=2.0,
                        help="periods excluded as transients (as analyze)")
    parser.add_argument("--no-figure", action="store_true", help="tables and summary only")
    parser.add_argument("--json", action="store_true", help="print the summary JSON to stdout")
    virtual = parser.add_argument_group("virtual campaign (--make-virtual)")
    virtual.add_argument("--make-virtual", metavar="DIR", type=Path,
                         help="make the paper's campaign on the virtual rig into DIR (sweep "
                         "folders + campaign.yaml; an interrupted one continues)")
    virtual.add_argument("--lengths", type=_floats, default=(0.18, 0.24, 0.30),
                         metavar="L1,L2,...", help="tail lengths [m] (default 0.18,0.24,0.30)")
    virtual.add_argument("--frequencies", type=int, default=6,
                         help="frequencies per data set (default 6)")
    virtual.add_argument("--calL-range", dest="call_range", type=_range, default=(1.0, 4.0),
                         metavar="LO:HI", help="calL span of each data set (default 1:4)")
    virtual.add_argument("--omega-range", type=_range, default=(0.4, 5.0), metavar="LO:HI",
                         help="what the motor reaches [rad/s] (default the paper's 0.4:5)")
    virtual.add_argument("--wires", default="both", choices=("both", "D0.50", "D0.61"),
                         help="the paper's wires: D0.50 at a0 0.435, D0.61 at a0 0.814")
    virtual.add_argument("--cycles", type=int, default=3, help="averaged periods per point")
    virtual.add_argument("--stiffness-factor", type=float, default=1.03,
                         help="true / nominal stiffness of the virtual tails (default 1.03)")
    virtual.add_argument("--seed", type=int, default=0, help="seed of the virtual rig's noise")


class ProgressLine:
    """Bags done, conditions found and time left, on one line (a line per task off a tty)."""

    def __init__(self, stream: TextIO, live: bool) -> None:
        self._stream, self._live, self._drawn = stream, live, False

    def __call__(self, p: Any) -> None:
        """Draw one :class:`~robochlam_nodes.campaign.runner.Progress`."""
        left = "" if p.remaining_s is None else f", ~{p.remaining_s:.0f} s left"
        fits = f", fits {p.fits_done}/{p.fits_total}" if p.fits_total else ""
        line = (f"bags {p.bags_done}/{p.bags_total} ({p.bags_cached} cached){fits}, "
                f"{p.conditions} conditions, {p.elapsed_s:.0f} s{left}: {p.last}")
        if self._live:
            self._stream.write("\r" + line[:110].ljust(110))
            self._drawn = True
        else:
            self._stream.write(line + "\n")
        self._stream.flush()

    def finish(self) -> None:
        """End the live line."""
        if self._drawn:
            self._stream.write("\n")
            self._stream.flush()
            self._drawn = False


def _make_virtual(args: argparse.Namespace, stop: Any) -> Path:
    from robochlam_nodes.campaign.virtual import PAPER_WIRES, make_virtual_campaign, paper_datasets
    from robochlam_nodes.sweep.plan import SweepSettings
    from robochlam_nodes.sweep.virtual import VirtualBackendConfig

    wires = [w for w in PAPER_WIRES if args.wires in ("both", w[0])]
    datasets = paper_datasets(args.lengths, args.frequencies, args.call_range, args.omega_range,
                              wires)
    settings = SweepSettings(cycles=args.cycles, settle_periods=2.0, ramp_periods=1.0,
                             tare_s=0.5, rest_s=0.5)
    config = VirtualBackendConfig(stiffness_factor=args.stiffness_factor, seed=args.seed)
    points = sum(len(d.ells) for d in datasets)
    state = {"done": 0, "started": time.perf_counter()}

    def on_point(p: Any) -> None:
        if p.stage == "done":
            state["done"] += 1
            elapsed = time.perf_counter() - state["started"]
            left = elapsed / state["done"] * (points - state["done"])
            print(f"virtual campaign: point {state['done']}/{points} (calL "
                  f"{p.point.dimensionless_length:.2f}), {elapsed:.0f} s, ~{left:.0f} s left",
                  file=sys.stderr)

    def on_dataset(k: int, n: int, name: str) -> None:
        print(f"virtual campaign: data set {k + 1}/{n} {name}", file=sys.stderr)

    path = make_virtual_campaign(args.make_virtual, datasets, settings, config,
                                 on_dataset=on_dataset, progress=on_point, stop=stop)
    print(f"virtual campaign: {len(datasets)} data sets, {points} points in {path}")
    return path


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    chi2 = summary["chi2"]
    for name, stats in chi2["per_dataset"].items():
        u = stats["nondimensionalization"]
        print(f"{name}: {stats['conditions']} conditions, chi2/n nonlinear "
              f"{_fmt(stats['nonlinear']['chi2_per_dof'])}, linear "
              f"{_fmt(stats['linear']['chi2_per_dof'])} (noise and the nominal tail's A +- "
              f"{u['stiffness_rel_uncertainty']:.1%}, xi +- {u['drag_rel_uncertainty']:.1%}; "
              f"noise alone: nonlinear "
              f"{_fmt(stats['nonlinear']['noise_chi2'] / max(stats['conditions'], 1))})")
        fit = summary["fits"].get(name)
        if fit and "fitted" in fit:
            f = fit["fitted"]
            print(f"  fit: A {f['stiffness_n_m2']['value']:.4g} +- "
                  f"{f['stiffness_n_m2']['uncertainty']:.2g} N m^2 (nominal "
                  f"{fit['nominal']['stiffness_n_m2']:.4g}), xi_perp "
                  f"{f['xi_perp_pa_s']['value']:.4g} +- {f['xi_perp_pa_s']['uncertainty']:.2g} "
                  f"Pa s (nominal {fit['nominal']['xi_perp_pa_s']:.4g})")
        elif fit and "error" in fit:
            print(f"  fit: not determined: {fit['error']}")
    o = chi2["overall"]
    print(f"overall: {o['conditions']} conditions, chi2/n nonlinear "
          f"{_fmt(o['nonlinear']['chi2_per_dof'])}, linear {_fmt(o['linear']['chi2_per_dof'])}")
    if (truth := summary.get("chi2_with_true_tails")) is not None:
        print("with the true tails (noise alone): chi2/n nonlinear " + ", ".join(
            f"{name} {_fmt(t['chi2_per_dof'])}" for name, t in truth["per_dataset"].items()))
    for amp, peak in summary["peaks"].items():
        if peak is not None:
            print(f"peak of calF ({amp}) at calL {peak['dimensionless_length']:.3f} +- "
                  f"{peak['uncertainty']:.3f} (paper {peak['paper']}; theory "
                  + ", ".join(f"{k} {v:.2f}" for k, v in summary["theory_peaks"].items()) + ")")
    for item in summary["skipped"]:
        print(f"SKIPPED {item['status'].upper()} bag {item['bag']} ({item['dataset']}): "
              f"{item['error']}")
    for note in summary["notes"]:
        print(f"note: {note}")
    print(f"campaign: {summary['tasks']['ran']} task(s) run, {summary['tasks']['cached']} from "
          f"the cache, {summary['wall_time_s']:.1f} s wall; report in {out}")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def run(args: argparse.Namespace) -> int:
    """Make (optionally) and run the campaign; 130 when interrupted (finished bags kept)."""
    from robochlam_nodes.bags.writer import StopFlag
    from robochlam_nodes.campaign.errors import CampaignInterrupted
    from robochlam_nodes.campaign.runner import Engine, Options, run_campaign
    from robochlam_nodes.campaign.spec import load_campaign
    from robochlam_nodes.sweep.errors import SweepInterrupted

    if args.make_virtual is None and args.source is None:
        raise ValueError("give a campaign FILE|DIR, or --make-virtual DIR")
    if args.make_virtual is not None and args.source is not None:
        raise ValueError("give either a campaign FILE|DIR or --make-virtual DIR, not both")
    if args.source is not None and args.out is None:
        raise ValueError("--out is required to analyse a campaign")
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    with StopFlag() as flag:
        try:
            source = args.source
            if args.make_virtual is not None:
                source = _make_virtual(args, lambda: bool(flag))
                if args.out is None:
                    return 0
        except SweepInterrupted:
            print(f"virtual campaign interrupted; run the same command again to continue in "
                  f"{args.make_virtual}", file=sys.stderr)
            return 130
        campaign = load_campaign(source)
        engine = (Engine("dask", scheduler=args.scheduler) if args.scheduler
                  else Engine("pool", jobs=args.jobs))
        options = Options(args.method, args.settle_periods, args.allow_damaged, not args.no_fit)
        bar = ProgressLine(sys.stderr, sys.stderr.isatty())
        try:
            result = run_campaign(campaign, args.out, engine, options, progress=bar,
                                  stop=lambda: bool(flag), figure=not args.no_figure)
        except CampaignInterrupted:
            bar.finish()
            print(f"campaign interrupted; the finished bags are cached in {args.out}: run the "
                  "same command again to continue", file=sys.stderr)
            return 130
        bar.finish()
    if args.json:
        from robochlam_nodes.analysis.jsonio import dumps

        print(dumps(result.summary))
    else:
        _print_summary(result.summary, args.out)
    return 0
