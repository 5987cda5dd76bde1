"""Two-computer benchmark: the rig and the analysis roles over a network with delay and loss.

Two network namespaces joined by a veth pair stand for the rig computer and the analysis computer
(tests/netns_harness.py). The rig role (actuator, virtual rig, strain gauge, tracker) runs in one
with a recorder of its own (what the rig side published), the analysis role (model, comparator,
monitor) with ``--record`` in the other, over ``--dds interface:...``. ``tc netem`` on both ends
of the link sets the delay (each direction) and the loss (each direction). At the start and the
end of each run the analysis host calls the rig's ``strain_gauge/tare`` (the end one publishes
the corrected trial), so services cross the link too.

Measured per setting, from the two bags (messages matched by header stamp inside the window both
recorders were running):
- delivered fraction of the best-effort streams (thrust/measured 1 kHz, camera/image_raw 30 fps
  720x480 mono8, tail/shape/measured) and completeness of the reliable ones (actuation, joint
  states, corrected trial from the rig; residuals from the analysis side to the rig side);
- latency from header stamp to receipt by the remote recorder (median, p99) [ms];
- the period means of `robochlam analyze` on both bags and their difference in units of the
  combined uncertainty.

Settings: delay 0 / 5 ms x loss 0 / 1 / 5 %, with the generated profile (4 MB socket buffers); at
0 ms / 1 % also the same profile with the kernel's default socket buffers and Fast DDS's builtin
LARGE_DATA transports (``--dds system`` with FASTDDS_BUILTIN_TRANSPORTS=LARGE_DATA), which is
how the transport choice was made.

Writes bench/results/two_hosts.{md,json,png}. Needs root (network namespaces).

    python bench/two_hosts.py [--duration 25] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))
sys.path.insert(0, str(ROOT / "tests"))

from netns_harness import NetemUnavailable, netns_lab, why_unavailable  # noqa: E402

RESULTS = ROOT / "bench" / "results"
NS = "/robochlam"
ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
#: (topic, source side, QoS kind) of the streams measured.
STREAMS = (
    ("thrust/measured", "rig", "best effort"),
    ("camera/image_raw", "rig", "best effort"),
    ("tail/shape/measured", "rig", "best effort"),
    ("actuator/actuation", "rig", "reliable"),
    ("actuator/joint_states", "rig", "reliable"),
    ("strain_gauge/corrected_trial", "rig", "reliable"),
    ("comparator/residuals", "analysis", "reliable"),
)
TARE = """
import sys, rclpy
from robochlam_msgs.srv import Tare
rclpy.init()
node = rclpy.create_node("bench_tare")
client = node.create_client(Tare, "/robochlam/strain_gauge/tare")
if not client.wait_for_service(timeout_sec=20.0):
    print("tare: no service"); sys.exit(1)
future = client.call_async(Tare.Request(duration=0.5, end_of_trial=sys.argv[1] == "end"))
rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
print("tare:", future.result().message if future.result() else "no reply")
"""


@dataclass(frozen=True)
class Setting:
    """One network condition and transport."""

    delay_ms: float
    loss_percent: float
    transport: str = "profile"  # profile | default-buffers | large-data
    link: str = ""  # "": the run's link; "veth": a plain veth pair (the emulator's reference)

    @property
    def label(self) -> str:
        via = ", plain veth" if self.link == "veth" else ""
        return f"{self.delay_ms:g} ms / {self.loss_percent:g} % ({self.transport}{via})"


def progress(msg: str) -> None:
    print(f"[bench two_hosts {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _dds_args(setting: Setting, host, workdir: Path) -> tuple[list[str], dict[str, str]]:
    """The ``--dds`` option and environment of one host for a transport."""
    from robochlam_nodes.ros.dds import PROFILE_ENV, fastdds_profile

    env = os.environ.copy()
    if setting.transport == "profile":
        return ["--dds", f"interface:{host.interface}"], env
    if setting.transport == "large-data":
        env.pop(PROFILE_ENV, None)
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "LARGE_DATA"
        return ["--dds", "system"], env
    text = fastdds_profile([host.address], socket_buffer_bytes=None)
    path = workdir / f"{host.netns}-default-buffers.xml"
    path.write_text(text)
    env[PROFILE_ENV] = str(path)
    return ["--dds", "system"], env


def _start(argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(argv, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def _stop(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(2)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        return proc.wait(timeout=10)


def _stamps(bag: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per topic: header stamps [s] and receipt (bag) times [s]."""
    from robochlam_nodes.bags.reader import BagReader

    out: dict[str, tuple[list[float], list[float]]] = {}
    wanted = [f"{NS}/{topic}" for topic, _, _ in STREAMS]
    with BagReader(bag) as reader:
        present = [t for t in wanted if t in reader.topics()]
        for item in reader.messages(present):
            stamp = item.msg.header.stamp
            entry = out.setdefault(item.topic, ([], []))
            entry[0].append(stamp.sec + stamp.nanosec * 1e-9)
            entry[1].append(item.t_ns * 1e-9)
    return {k: (np.array(v[0]), np.array(v[1])) for k, v in out.items()}


def _period_means(bag: Path) -> list[tuple[float, float]]:
    from robochlam_nodes.analysis.analyze import analyze_bag

    summary = analyze_bag(bag, theory_curves=False)
    return [(c.measured_mean_force_n, c.measured_mean_force_uncertainty_n)
            for c in summary.conditions]


def measure(rig_bag: Path, analysis_bag: Path) -> dict[str, object]:
    """Delivered fractions, latencies and period-mean agreement of one run."""
    sides = {"rig": _stamps(rig_bag), "analysis": _stamps(analysis_bag)}
    # The window both recorders covered: from the later first message to the earlier last.
    firsts = [min(v[1][0] for v in s.values() if v[1].size) for s in sides.values()]
    lasts = [max(v[1][-1] for v in s.values() if v[1].size) for s in sides.values()]
    lo, hi = max(firsts) + 1.0, min(lasts) - 1.0
    streams = {}
    for topic, source, qos in STREAMS:
        name = f"{NS}/{topic}"
        remote = "analysis" if source == "rig" else "rig"
        sent = sides[source].get(name, (np.array([]), np.array([])))[0]
        got, received = sides[remote].get(name, (np.array([]), np.array([])))
        if topic == "strain_gauge/corrected_trial":
            window_sent, window_got = sent, got  # published once, at the end tare
        else:
            window_sent = sent[(sent >= lo) & (sent <= hi)]
            window_got = got[(got >= lo) & (got <= hi)]
        matched = np.intersect1d(np.round(window_sent, 9), np.round(window_got, 9)).size
        latency = (received - got) * 1e3 if got.size else np.array([])
        streams[topic] = {
            "qos": qos,
            "source": source,
            "sent": int(window_sent.size),
            "received": int(matched),
            "fraction": matched / window_sent.size if window_sent.size else None,
            "latency_median_ms": float(np.median(latency)) if latency.size else None,
            "latency_p99_ms": float(np.percentile(latency, 99)) if latency.size else None,
        }
    from robochlam_nodes.errors import RobochlamError

    agreement: list[float] = []
    means_rig: list[tuple[float, float]] = []
    means_remote: list[tuple[float, float]] = []
    analysis_error = None
    try:
        means_rig, means_remote = _period_means(rig_bag), _period_means(analysis_bag)
    except RobochlamError as error:
        analysis_error = str(error)
    for (f_r, u_r), (f_a, u_a) in zip(means_rig, means_remote, strict=False):
        agreement.append(abs(f_a - f_r) / max(np.hypot(u_r, u_a), 1e-15))
    return {"window_s": hi - lo, "streams": streams, "period_means_rig": means_rig,
            "period_means_analysis": means_remote, "mean_difference_sigma": agreement,
            "analysis_error": analysis_error}


def link_kind() -> str:
    """``veth`` (with tc netem) where the kernel has netem, else ``emulated`` (TUN + user space)."""
    with netns_lab("veth") as lab:
        try:
            lab.netem(1.0, 0.0)
        except NetemUnavailable:
            return "emulated"
    return "veth"


def run_setting(setting: Setting, duration_s: float, workdir: Path, link: str) -> dict[str, object]:
    """One run: both roles, both recorders, the impairment on the link."""
    rig_bag, analysis_bag = workdir / "rig_bag", workdir / "analysis_bag"
    with netns_lab(setting.link or link) as lab:
        if setting.delay_ms or setting.loss_percent or lab.emulator is not None:
            lab.netem(setting.delay_ms, setting.loss_percent)
        dds_rig, env_rig = _dds_args(setting, lab.rig, workdir)
        dds_an, env_an = _dds_args(setting, lab.analysis, workdir)
        procs = []
        try:
            rig = _start(lab.rig.argv([*ROBOCHLAM, *dds_rig, "run", "--roles", "rig", "--quiet"]),
                         env_rig, workdir / "rig.log")
            procs.append(rig)
            rec = _start(lab.rig.argv([*ROBOCHLAM, *dds_rig, "record", str(rig_bag)]),
                         env_rig, workdir / "rig_record.log")
            procs.append(rec)
            analysis = _start(lab.analysis.argv(
                [*ROBOCHLAM, *dds_an, "run", "--roles", "analysis", "--quiet",
                 "--record", str(analysis_bag)]), env_an, workdir / "analysis.log")
            procs.append(analysis)
            tare = lab.analysis.argv([sys.executable, "-c", TARE])
            time.sleep(8.0)  # start-up of both roles (the window excludes it anyway)
            out = subprocess.run([*tare, "start"], env=env_an, capture_output=True, text=True,
                                 timeout=60)
            progress(f"  {out.stdout.strip() or out.stderr.strip()[-200:]}")
            time.sleep(duration_s)
            out = subprocess.run([*tare, "end"], env=env_an, capture_output=True, text=True,
                                 timeout=60)
            progress(f"  {out.stdout.strip() or out.stderr.strip()[-200:]}")
            time.sleep(2.0)
        finally:
            codes = [_stop(p) for p in (procs[2:] + procs[:2])[::-1]] if procs else []
    if any(codes):
        raise RuntimeError(f"a process of the run exited {codes}; logs in {workdir}")
    result = measure(rig_bag, analysis_bag)
    result["setting"] = setting.__dict__
    result["link"] = setting.link or link
    if lab.emulator is not None:
        result["emulator"] = {"forwarded": lab.emulator.forwarded, "dropped": lab.emulator.dropped}
    return result


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def write_results(results: list[dict], load: tuple[float, float, float]) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "two_hosts.json").write_text(json.dumps(results, indent=1))
    lines = [
        "# Two computers: rig and analysis over a network with delay and loss",
        "",
        "`python bench/two_hosts.py` (bench/two_hosts.py): the rig role and the analysis role in "
        "two network namespaces joined by a link with delay and loss each direction (below), "
        "`--dds interface:...`. Fractions: messages received by the remote "
        "recorder / messages the source-side recorder got, matched by header stamp, inside the "
        "window both recorded. Latency: remote receipt - header stamp (one machine, one clock). "
        "Period means: `robochlam analyze` of both bags; difference in units of the combined "
        "uncertainty.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, load average at start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}. Link: {results[-1]['link']}"
        + (" (this kernel has no tc netem: two TUN devices bridged by a user-space emulator, "
           "tests/netns_harness.py::LinkEmulator; constant delay, independent random loss each "
           "direction, MTU 65000)" if results[-1]["link"] == "emulated" else " with tc netem")
        + ".",
        "",
        "| delay / loss (transport) | thrust 1 kHz | images 30 fps | shapes | actuation | "
        "joint states | corrected trial | residuals | thrust latency p50 / p99 [ms] | "
        "image latency p50 / p99 [ms] | period means, max diff [sigma] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if "error" in r:
            lines.append(f"| {Setting(**r['setting']).label} | failed: {r['error']} |"
                         + " |" * 9)
            continue
        s = r["streams"]
        cells = [Setting(**r["setting"]).label]
        for topic in ("thrust/measured", "camera/image_raw", "tail/shape/measured",
                      "actuator/actuation", "actuator/joint_states",
                      "strain_gauge/corrected_trial", "comparator/residuals"):
            st = s[topic]
            cells.append(f"{_fmt(st['fraction'], '.1%')} ({st['received']}/{st['sent']})")
        for topic in ("thrust/measured", "camera/image_raw"):
            st = s[topic]
            cells.append(f"{_fmt(st['latency_median_ms'], '.2f')} / "
                         f"{_fmt(st['latency_p99_ms'], '.1f')}")
        diffs = r["mean_difference_sigma"]
        if r.get("analysis_error"):
            cells.append(f"not analyzed: {r['analysis_error'][:80]}")
        else:
            cells.append(f"{max(diffs):.2f} ({len(diffs)} condition(s))" if diffs else "-")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "![delivery under delay and loss](two_hosts.png)", ""]
    (RESULTS / "two_hosts.md").write_text("\n".join(lines))
    _chart(results)


def _chart(results: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = [r for r in results if "error" not in r]
    labels = [Setting(**r["setting"]).label.replace(" (", "\n(") for r in results]
    x = np.arange(len(results))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for k, (topic, name) in enumerate((("thrust/measured", "thrust 1 kHz"),
                                       ("camera/image_raw", "images 30 fps"),
                                       ("actuator/joint_states", "joint states (reliable)"),
                                       ("comparator/residuals", "residuals (reliable)"))):
        values = [100 * (r["streams"][topic]["fraction"] or 0.0) for r in results]
        ax1.bar(x + (k - 1.5) * 0.2, values, 0.2, label=name)
    ax1.set_ylabel("delivered [%]")
    ax1.set_ylim(0, 105)
    ax1.legend(loc="lower left", fontsize=8)
    for topic, name, marker in (("thrust/measured", "thrust", "o"),
                                ("camera/image_raw", "images", "s")):
        p50 = [r["streams"][topic]["latency_median_ms"] or np.nan for r in results]
        p99 = [r["streams"][topic]["latency_p99_ms"] or np.nan for r in results]
        ax2.plot(x, p50, marker, label=f"{name} median")
        ax2.plot(x, p99, marker, mfc="none", label=f"{name} p99")
    ax2.set_yscale("log")
    ax2.set_ylabel("stamp to receipt [ms]")
    ax2.set_xticks(x, labels, fontsize=7)
    ax2.legend(fontsize=8)
    link = results[-1]["link"] if results else "veth"
    how = "tc netem on a veth pair" if link == "veth" else "a user-space link emulator (TUN)"
    fig.suptitle(f"rig -> analysis computer, delay and loss by {how}")
    fig.tight_layout()
    fig.savefig(RESULTS / "two_hosts.png", dpi=110)
    plt.close(fig)


def settings(quick: bool, link: str) -> list[Setting]:
    grid = [Setting(d, loss) for d in (0.0, 5.0) for loss in (0.0, 1.0, 5.0)]
    grid += [Setting(0.0, 1.0, "default-buffers"), Setting(0.0, 1.0, "large-data")]
    if link == "emulated":
        grid.insert(0, Setting(0.0, 0.0, link="veth"))
    return grid[:2] if quick else grid


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=25.0,
                        help="steady seconds per setting (default 25)")
    parser.add_argument("--quick", action="store_true", help="two settings, 10 s each")
    args = parser.parse_args(argv)
    why = why_unavailable()
    if why is not None:
        print(f"ERROR: {why}", file=sys.stderr)
        return 1
    if not 5.0 <= args.duration <= 600.0:
        print("ERROR: --duration must be within 5..600 s", file=sys.stderr)
        return 1
    duration = 10.0 if args.quick else args.duration
    load = os.getloadavg()
    link = link_kind()
    progress(f"link: {link}" + (" (this kernel has no tc netem: user-space link emulator on "
                                "TUN devices)" if link == "emulated" else " with tc netem"))
    results = []
    grid = settings(args.quick, link)
    for k, setting in enumerate(grid, 1):
        progress(f"[{k}/{len(grid)}] {setting.label}")
        workdir = Path(tempfile.mkdtemp(prefix="robochlam-two-hosts-"))
        try:
            result = run_setting(setting, duration, workdir, link)
        except (RuntimeError, subprocess.TimeoutExpired) as error:
            progress(f"  failed: {error}"[:300])
            results.append({"setting": setting.__dict__, "link": setting.link or link,
                            "error": str(error).splitlines()[0][:200]})
            shutil.rmtree(workdir, ignore_errors=True)
            continue
        results.append(result)
        s = result["streams"]
        progress(f"  thrust {_fmt(s['thrust/measured']['fraction'], '.1%')}, images "
                 f"{_fmt(s['camera/image_raw']['fraction'], '.1%')}, residuals "
                 f"{_fmt(s['comparator/residuals']['fraction'], '.1%')}")
        shutil.rmtree(workdir, ignore_errors=True)
    write_results(results, load)
    progress(f"wrote {RESULTS / 'two_hosts.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
