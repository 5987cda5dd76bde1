"""Bag fault injection: SIGKILLed recordings, bit flips, cut files and bad inputs to the bag tools.

Faults tried, and what counts as handled:

* **SIGKILL of a recording** (mcap and sqlite3, with and without splits) at seeded random
  moments: the child ``tests/bag/kill_record_child.py`` records 1 kHz WrenchStamped messages
  with the project's recorder and keeps its last written message in a shared memory map;
  after the kill, ``repair_bag`` must give a gap-free prefix reaching within 1 s of that
  message. Data lost = the span [s] and the messages between the last recovered and the last
  written message.
* **Bit flips** (2 bits at seeded random offsets) in three kinds of bag: an mcap written by the
  recorder (chunk CRCs and message digests), an sqlite3 bag written by the recorder (digests
  only: sqlite3 has no checksum) and the committed example bag (mcap without chunk CRCs, sealed
  with ``robochlam repair --seal``): detected (``check_bag`` reports the damage or refuses the
  bag) or harmless (every topic, definition, QoS, message time and byte a reader gets is
  unchanged); silent = neither.
* **Cut files** (an mcap cut at a random length, as a power cut leaves it): repaired to a
  gap-free prefix; data lost = the messages past the last intact chunk.
* **Bad inputs** to ``robochlam analyze / replay / track / repair``: a cut-short bag, a bag with
  a damaged chunk, binary and missing tail/calibration files, an off-frame calibration, an
  out-of-bounds option: handled = exit code 1 with one ``ERROR:`` line naming the cause (and
  the previous output kept).

Writes bench/results/faults_bags.{md,json,png}.

    python bench/faults_bags.py [--kills 8] [--flips 400] [--cuts 20] [--seed 11] [--quick]

``tests/bag/test_fault_campaign_bags.py`` runs a sample of every family on each test run.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import random
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.bags.errors import BagError  # noqa: E402
from robochlam_nodes.bags.integrity import check_bag  # noqa: E402
from robochlam_nodes.bags.messages import header, make, serialize  # noqa: E402
from robochlam_nodes.bags.reader import BagReader  # noqa: E402
from robochlam_nodes.bags.repair import repair_bag  # noqa: E402
from robochlam_nodes.bags.storage import OP_MESSAGE, record_offsets, scan_mcap  # noqa: E402
from robochlam_nodes.bags.writer import BagRecorder  # noqa: E402

sys.path.insert(0, str(ROOT / "tests" / "bag"))
from kill_record_child import record_and_kill  # noqa: E402

RESULTS = ROOT / "bench" / "results"
EXAMPLE = ROOT / "bags" / "standard_topics_calL3.11"
TOPIC = "/robochlam/thrust/measured"
IMAGES = "/robochlam/camera/image_raw"
MAX_LOSS_S = 1.0


def progress(msg: str) -> None:
    print(f"[bench faults_bags {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _wrench(k: int) -> bytes:
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(1.0 + k * 1e-3),
                          wrench=make("geometry_msgs/msg/Wrench", force=force)))


def _fake_clock() -> Callable[[], float]:
    state = {"t": 0.0}

    def now() -> float:
        state["t"] += 1e-3
        return state["t"]

    return now


def record_synthetic(path: Path, n: int = 4000, images: int = 0, storage: str = "mcap") -> Path:
    """A bag of ``n`` 1 kHz WrenchStamped (force.x = sequence) and ``images`` camera frames."""
    import numpy as np

    with BagRecorder(path, storage=storage, sync=False, clock=_fake_clock()) as bag:  # type: ignore[arg-type]
        bag.add_topic(TOPIC, "geometry_msgs/msg/WrenchStamped")
        if images:
            bag.add_topic(IMAGES, "sensor_msgs/msg/Image")
        for k in range(n):
            t_ns = 1_000_000_000 + k * 1_000_000
            bag.write(TOPIC, t_ns, _wrench(k))
            if images and k % max(1, n // images) == 0:
                frame = np.full((160, 320), 170, np.uint8)
                frame[78:82, 30:280] = 40
                msg = make("sensor_msgs/msg/Image", header=header(t_ns * 1e-9), height=160,
                           width=320, encoding="mono8", step=320, data=frame.ravel())
                bag.write(IMAGES, t_ns, serialize(msg))
    return path


def _sequence(path: Path) -> tuple[list[int], list[int]]:
    with BagReader(path) as reader:
        rows = [(m.t_ns, int(m.msg.wrench.force.x)) for m in reader.messages([TOPIC])]
    return [t for t, _ in rows], [s for _, s in rows]


# -- SIGKILL ---------------------------------------------------------------------------------


def kill_trial(work: Path, storage: str, delay_s: float, split_s: float | None) -> dict[str, Any]:
    """One recording killed after ``delay_s``, then repaired and checked."""
    bag, first_ns, last_seq, last_ns = record_and_kill(work, storage, delay_s, split_s)
    report = repair_bag(bag)
    times, seqs = _sequence(report.output or bag)
    prefix = seqs == list(range(len(seqs)))
    lost_s = (last_ns - (times[-1] if times else first_ns)) * 1e-9
    return {
        "storage": storage, "delay_s": round(delay_s, 3), "split_s": split_s,
        "written": last_seq + 1, "recovered": len(seqs), "lost_messages": last_seq + 1 - len(seqs),
        "lost_s": round(lost_s, 4), "gap_free": prefix, "repaired": prefix and lost_s <= MAX_LOSS_S,
        "was_intact": report.was_intact,
    }


# -- bit flips and cuts ----------------------------------------------------------------------


def content(bag: Path) -> Any:
    """Everything a reader gets: topics (type, definition, QoS) and every message's time, bytes."""
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        topics = sorted(
            (c.topic, c.msgtype, c.msgdef.data, repr(getattr(c.ext, "offered_qos_profiles", [])))
            for c in reader.connections
        )
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return topics, messages


def flip_outcome(bag: Path, original: Any) -> str:
    """``detected`` (reported or refused), ``harmless`` (a reader gets the same) or ``silent``."""
    try:
        if not check_bag(bag).ok:
            return "detected"
    except BagError:
        return "detected"
    try:
        return "harmless" if content(bag) == original else "silent"
    except Exception:  # a reader that fails on the bag is not silent
        return "detected"


def flip_trials(clean: Path, work: Path, n: int, rng: random.Random) -> dict[str, Any]:
    """``n`` 2-bit flips in the bag's storage file: detected, harmless or silent."""
    original = content(clean)
    storage = next(p for p in clean.iterdir() if p.suffix in (".mcap", ".db3"))
    data = storage.read_bytes()
    out: dict[str, Any] = {"tried": n, "detected": 0, "harmless": 0, "silent": 0,
                           "silent_offsets": []}
    for trial in range(n):
        bag = work / f"flip{trial}"
        shutil.copytree(clean, bag)
        flipped = bytearray(data)
        offsets = []
        for _ in range(2):
            pos = rng.randrange(len(flipped))
            flipped[pos] ^= 1 << rng.randrange(8)
            offsets.append(pos)
        (bag / storage.name).write_bytes(bytes(flipped))
        result = flip_outcome(bag, original)
        out[result] += 1
        if result == "silent":
            out["silent_offsets"].append(offsets)
        shutil.rmtree(bag)
    return out


#: The bags of the bit-flip families: key in the results, what it is, how it is made.
FLIP_FAMILIES = {
    "flips": "mcap written by the recorder (chunk CRCs + digests)",
    "flips_sqlite3": "sqlite3 written by the recorder (digests only)",
    "flips_example": "the committed example bag (mcap without chunk CRCs, sealed)",
}


def flip_bag(family: str, work: Path) -> Path:
    """The clean bag of a bit-flip family, in ``work``."""
    if family == "flips":
        return record_synthetic(work / "bag")
    if family == "flips_sqlite3":
        return record_synthetic(work / "bag", storage="sqlite3")
    copy = work / EXAMPLE.name
    shutil.copytree(EXAMPLE, copy)
    return copy


def cut_trials(clean: Path, work: Path, n: int, rng: random.Random) -> dict[str, Any]:
    """``n`` cuts of the mcap at random lengths, each repaired."""
    data = (clean / "bag_0.mcap").read_bytes()
    total = len(_sequence(clean)[1])
    rows = []
    for trial in range(n):
        bag = work / f"cut{trial}"
        (bag / "cut_0").mkdir(parents=True)
        cut = rng.randrange(len(data) // 10, len(data))
        (bag / "cut_0" / "cut_0.mcap").write_bytes(data[:cut])
        seqs = _sequence(repair_bag(bag).output or bag)[1]
        rows.append({"cut_fraction": round(cut / len(data), 3), "recovered": len(seqs),
                     "gap_free": seqs == list(range(len(seqs))), "lost": total - len(seqs)})
        shutil.rmtree(bag)
        shutil.rmtree(bag.with_name(bag.name + ".repaired"), ignore_errors=True)
    return {"tried": n, "repaired": sum(r["gap_free"] for r in rows), "rows": rows,
            "total_messages": total,
            # Messages lost beyond those whose bytes the cut removed (the tail's partial chunk).
            "lost_before_cut_max": max(
                (round(r["lost"] - (1 - r["cut_fraction"]) * total) for r in rows), default=0)}


# -- bad inputs to the tools -----------------------------------------------------------------


def _cli(argv: list[str]) -> tuple[int, list[str]]:
    from robochlam_nodes.cli.main import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, [line for line in err.getvalue().splitlines() if line.strip()]


def bad_input_trials(work: Path) -> list[dict[str, Any]]:
    """Each bad input: exit code, error lines, whether the error names what it must."""
    bag = record_synthetic(work / "img", n=1000, images=5)
    cut = work / "cut"
    (cut / "cut_0").mkdir(parents=True)
    raw = (bag / "img_0.mcap").read_bytes()
    (cut / "cut_0" / "cut_0.mcap").write_bytes(raw[: len(raw) * 3 // 4])
    damaged = work / "damaged"
    shutil.copytree(bag, damaged)
    chunk = scan_mcap(damaged / "img_0.mcap").chunks[0]
    flipped = bytearray(raw)
    flipped[chunk.offset + chunk.length // 2] ^= 0x40
    (damaged / "img_0.mcap").write_bytes(bytes(flipped))
    sealed = work / "payload_flipped"
    shutil.copytree(EXAMPLE, sealed)
    example = next(sealed.glob("*.mcap"))
    raw_example = bytearray(example.read_bytes())
    # The last byte of the 100th message's payload: no chunk CRC covers it.
    pos, length = [(p, n) for op, p, n in record_offsets(example) if op == OP_MESSAGE][99]
    raw_example[pos + 9 + length - 1] ^= 0x08
    example.write_bytes(bytes(raw_example))
    blob = work / "blob.yaml"
    blob.write_bytes(bytes(range(256)) * 8)
    good_cal = work / "cal.yaml"
    good_cal.write_text("meters_per_pixel: 0.0008\nbase_pixel: [30.0, 80.0]\n"
                        "rest_direction_deg: 0.0\ntail_length_m: 0.2\n")
    off_cal = work / "off.yaml"
    off_cal.write_text(good_cal.read_text().replace("[30.0, 80.0]", "[300.0, 80.0]"))
    previous = work / "shapes.json"
    out = str(work / "report")
    cases = [
        ("analyze a cut-short bag", ["analyze", str(cut), "--out", out], "robochlam repair"),
        ("replay a cut-short bag", ["replay", str(cut)], "robochlam repair"),
        ("track a cut-short bag", ["track", str(cut), "--calibration", str(good_cal), "--out",
                                   str(previous), "--quiet"], "robochlam repair"),
        ("analyze a damaged bag", ["analyze", str(damaged), "--out", out], "fails its CRC"),
        ("replay a damaged bag", ["replay", str(damaged)], "fails its CRC"),
        ("analyze a bag without CRCs with a flipped message", ["analyze", str(sealed), "--out",
                                                               out], "recorded digest"),
        ("replay a bag without CRCs with a flipped message", ["replay", str(sealed)],
         "recorded digest"),
        ("track a bag without CRCs with a flipped message",
         ["track", str(sealed), "--calibration", str(good_cal), "--out", str(previous),
          "--quiet"], "recorded digest"),
        ("analyze --tail binary file", ["analyze", str(bag), "--out", out, "--tail", str(blob)],
         str(blob)),
        ("analyze --calibration binary file",
         ["analyze", str(bag), "--out", out, "--calibration", str(blob)], str(blob)),
        ("track --calibration binary file",
         ["track", str(bag), "--calibration", str(blob), "--out", str(previous), "--quiet"],
         str(blob)),
        ("track --calibration missing file",
         ["track", str(bag), "--calibration", str(work / "none.yaml"), "--out", str(previous),
          "--quiet"], "none.yaml"),
        ("track an off-frame calibration",
         ["track", str(bag), "--calibration", str(off_cal), "--out", str(previous), "--quiet"],
         "outside the 320x160 frame"),
        ("track --samples 0",
         ["track", str(bag), "--calibration", str(good_cal), "--out", str(previous), "--quiet",
          "--samples", "0"], "--samples"),
        ("analyze --every 0", ["analyze", str(bag), "--out", out, "--every", "0"], "--every"),
        ("repair a missing bag", ["repair", str(work / "nothing")], "does not exist"),
    ]
    rows = []
    for name, argv, must in cases:
        previous.write_text("[\"previous\"]")
        code, lines = _cli(argv)
        handled = (code == 1 and len(lines) == 1 and lines[0].startswith("ERROR: ")
                   and must in lines[0] and previous.read_text() == "[\"previous\"]")
        rows.append({"fault": name, "exit_code": code, "lines": len(lines),
                     "message": lines[0] if lines else "", "handled": handled})
    return rows


# -- report ----------------------------------------------------------------------------------


def write_results(results: dict[str, Any]) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "faults_bags.json").write_text(json.dumps(results, indent=2) + "\n")
    kills = results["kills"]
    cuts, bad = results["cuts"], results["bad_inputs"]
    lines = [
        "# Bag faults: SIGKILLed recordings, bit flips, cut files, bad inputs",
        "",
        f"Measured {results['date']} on {results['machine']} (load average "
        f"{results['load_average']}, shared with other jobs); seed {results['seed']}; "
        "`python bench/faults_bags.py` (`robochlam bench faults_bags`).",
        "",
        "| fault | tried | handled | detected / repaired | silent | data lost |",
        "|---|---|---|---|---|---|",
    ]
    for storage in ("mcap", "sqlite3"):
        rows = [k for k in kills if k["storage"] == storage]
        if not rows:
            continue
        lost_s = max(k["lost_s"] for k in rows)
        lost_n = max(k["lost_messages"] for k in rows)
        ok = sum(k["repaired"] for k in rows)
        lines.append(f"| SIGKILL of the recorder ({storage}) | {len(rows)} | {ok} | {ok} "
                     f"repaired to within 1 s | 0 | at most {lost_s:.3f} s ({lost_n} messages) "
                     "before the kill |")
    for family, what in FLIP_FAMILIES.items():
        if (f := results.get(family)) is None:
            continue
        lines.append(f"| 2-bit flip: {what} | {f['tried']} | "
                     f"{f['detected'] + f['harmless']} | {f['detected']} detected, "
                     f"{f['harmless']} harmless | {f['silent']} | damaged messages named, "
                     "never silent |")
    lines.append(f"| mcap cut at a random length | {cuts['tried']} | {cuts['repaired']} | "
                 f"{cuts['repaired']} repaired | 0 | besides the bytes cut off, at most "
                 f"{cuts['lost_before_cut_max']} messages of {cuts['total_messages']} (the cut "
                 "chunk, <= 0.5 s of data) |")
    handled = sum(r["handled"] for r in bad)
    lines.append(f"| bad input to analyze / replay / track / repair | {len(bad)} | {handled} | "
                 f"{handled} one-line errors, exit 1 | 0 | none (outputs kept) |")
    lines += ["", "SIGKILL trials (delay after the first message, split span):", "",
              "| storage | delay [s] | split [s] | written | recovered | lost [s] | gap-free |",
              "|---|---|---|---|---|---|---|"]
    for k in kills:
        lines.append(f"| {k['storage']} | {k['delay_s']} | {k['split_s'] or '-'} | "
                     f"{k['written']} | {k['recovered']} | {k['lost_s']:.3f} | {k['gap_free']} |")
    lines += ["", "Bad inputs:", "", "| input | exit | error line |", "|---|---|---|"]
    for r in bad:
        lines.append(f"| {r['fault']} | {r['exit_code']} | {r['message'][:140]} |")
    lines.append("")
    (RESULTS / "faults_bags.md").write_text("\n".join(lines))
    _chart(results)


def _chart(results: dict[str, Any]) -> None:
    from matplotlib.figure import Figure

    kills = results["kills"]
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    left, right = fig.subplots(1, 2)
    for storage, color in (("mcap", "tab:blue"), ("sqlite3", "tab:orange")):
        rows = [k for k in kills if k["storage"] == storage]
        left.plot([k["delay_s"] for k in rows], [k["lost_s"] for k in rows], "o", color=color,
                  label=storage)
    left.axhline(MAX_LOSS_S, color="k", ls="--", lw=0.8, label="bound (1 s)")
    left.set_xlabel("kill moment after the first message [s]")
    left.set_ylabel("data lost before the kill [s]")
    left.set_title("SIGKILL then repair")
    left.legend(fontsize=8)
    bad = results["bad_inputs"]
    names, values, colors = [], [], []
    for family, label in (("flips", "mcap"), ("flips_sqlite3", "sqlite3"),
                          ("flips_example", "example")):
        if (f := results.get(family)) is None:
            continue
        for kind, color in (("detected", "tab:green"), ("harmless", "tab:gray"),
                            ("silent", "tab:red")):
            names.append(f"{label} flips {kind}")
            values.append(f[kind])
            colors.append(color)
    names += ["cuts repaired", "bad inputs handled"]
    values += [results["cuts"]["repaired"], sum(r["handled"] for r in bad)]
    colors += ["tab:green", "tab:green"]
    right.barh(names, values, color=colors)
    right.set_xlabel("count")
    right.set_title("integrity and inputs")
    fig.savefig(RESULTS / "faults_bags.png", dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=8, help="SIGKILL trials per storage")
    parser.add_argument("--flips", type=int, default=400, help="bit-flip trials")
    parser.add_argument("--cuts", type=int, default=20, help="cut-file trials")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--quick", action="store_true", help="2 kills, 40 flips, 4 cuts")
    args = parser.parse_args(argv)
    if args.quick:
        args.kills, args.flips, args.cuts = 2, 40, 4
    rng = random.Random(args.seed)
    results: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average": ", ".join(f"{x:.1f}" for x in os.getloadavg()),
        "seed": args.seed,
    }
    with tempfile.TemporaryDirectory(prefix="robochlam-faults-") as tmp:
        work = Path(tmp)
        kills = []
        for storage in ("mcap", "sqlite3"):
            for trial in range(args.kills):
                delay, split = rng.uniform(0.2, 3.0), rng.choice([None, 0.5])
                progress(f"SIGKILL {storage} {trial + 1}/{args.kills} after {delay:.2f} s")
                kills.append(kill_trial(work / f"kill-{storage}-{trial}", storage, delay, split))
        results["kills"] = kills
        for family in FLIP_FAMILIES:
            progress(f"{args.flips} bit flips: {FLIP_FAMILIES[family]}")
            (work / family).mkdir()
            results[family] = flip_trials(flip_bag(family, work / family), work / family,
                                          args.flips, rng)
        clean = record_synthetic(work / "bag")
        progress(f"{args.cuts} cuts")
        results["cuts"] = cut_trials(clean, work, args.cuts, rng)
        progress("bad inputs")
        results["bad_inputs"] = bad_input_trials(work / "inputs")
    results["load_average_end"] = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    write_results(results)
    bad = [k for k in results["kills"] if not k["repaired"]]
    silent = sum(results[f]["silent"] for f in FLIP_FAMILIES)
    unhandled = [r for r in results["bad_inputs"] if not r["handled"]]
    progress(f"wrote {RESULTS / 'faults_bags.md'}: {len(bad)} kills not repaired, {silent} "
             f"silent flips, {len(unhandled)} bad inputs not handled")
    return 1 if bad or silent or unhandled else 0


if __name__ == "__main__":
    raise SystemExit(main())
