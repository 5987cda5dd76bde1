"""The reference npm Foxglove client against the running virtual graph, under both protocol names.

``tests/js/foxglove_check.js`` runs @foxglove/ws-protocol's FoxgloveClient over the ``ws``
package, offering exactly one subprotocol (``foxglove.websocket.v1``, as the ws-protocol client,
Lichtblick up to late 2025 and roslibjs-foxglove do, or ``foxglove.sdk.v1``). It subscribes to
every advertised channel, decodes every message with @foxglove/rosmsg2-serialization from the
advertised schema, and prints JSON lines checked here. The npm packages (pinned in
``tests/js/package-lock.json``) are installed into ``tests/js/node_modules`` once (``npm ci``,
skipped while the lock file is unchanged); without node/npm or a reachable registry the tests
skip and say why.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from view_harness import view_graph

from robochlam_nodes.bags.messages import deserialize, stamp_seconds
from robochlam_nodes.view.layout import build_layout, layout_topics
from ros_harness import ROOT, ros_harness

JS = ROOT / "tests" / "js"
SCRIPT = JS / "foxglove_check.js"
NS = "/robochlam"
THRUST = f"{NS}/thrust/measured"
PREDICTED = f"{NS}/thrust/predicted"
WRENCH = "geometry_msgs/msg/WrenchStamped"
# Streams of the default graph each decoded at least once (the other channels publish on events).
STREAMS = sorted({*layout_topics(build_layout()), THRUST, PREDICTED, f"{NS}/actuator/joint_states",
                  f"{NS}/strain_gauge/reading", f"{NS}/model/prediction",
                  f"{NS}/camera/image_raw", f"{NS}/tail/shape/measured",
                  f"{NS}/tail/shape/predicted"})
SETTLE_S = 3.0
WINDOW_S = 10.0
#: The JS client must get at least this share of the thrust samples an rclpy subscriber of the
#: graph got over the same stamp interval (a bridge that throttled to any display rate, 100 Hz
#: bins or 60 frames/s, would deliver <= 10 % of a 1 kHz stream).
MIN_SHARE_OF_GRAPH = 0.9
#: Plausible measured thrust [N]: its median within this of the predicted range (the gauge's
#: offset before a tare is about 1 mN), and its 1st and 99th percentiles within +-THRUST_SCALE_N
#: (the paper's tail makes a few mN; on a loaded machine the virtual rig's samples spread to
#: -5..+9 mN). A unit error (N read as mN or the reverse) or a 10x scale error fails either.
THRUST_MEDIAN_MARGIN_N = 2e-3
THRUST_SCALE_N = 20e-3
INSTALL_TIMEOUT_S = 300
#: The JS client's bound: after its window it waits for a first message on each of STREAMS (the
#: camera can be slow on a loaded machine), at most until this.
RUN_TIMEOUT_S = 180


def _lock_digest() -> str:
    return hashlib.sha256((JS / "package-lock.json").read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def node_client() -> Path:
    """The installed JS client's script (``npm ci`` once per lock file); skips without npm."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for the reference Foxglove client (tests/js)")
    stamp = JS / "node_modules" / ".robochlam-lock-sha256"
    # one installer at a time (two test sessions in one checkout)
    with (JS / ".npm-install.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (stamp.is_file() and stamp.read_text() == _lock_digest()):
            _npm_ci(npm)
            stamp.write_text(_lock_digest())
    return SCRIPT


def _npm_ci(npm: str) -> None:
    """``npm ci`` into tests/js/node_modules; skips the test if it cannot."""
    try:
        done = subprocess.run([npm, "ci", "--prefix", str(JS), "--no-audit", "--no-fund"],
                              capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.skip(f"npm ci took over {INSTALL_TIMEOUT_S} s (is the registry reachable?)")
    if done.returncode != 0:
        errors = [line for line in done.stderr.splitlines() if line.startswith("npm error")]
        pytest.skip("npm ci failed (is the registry reachable?): "
                    + "; ".join(errors[:3] or done.stderr.splitlines()[-3:]))


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    with view_graph(tmp_path_factory.mktemp("view_js_graph")) as running:
        yield running


def _run_js(script: Path, url: str, subprotocol: str, tmp_path: Path) -> tuple[list[dict], list]:
    """Run the JS client while an rclpy subscriber of this process takes thrust/measured.

    Returns:
        The client's JSON lines and the raw CDR thrust messages the subscriber got.
    """
    out = tmp_path / "js.out"
    with ros_harness() as ros:
        raw: list = ros.collect(WrenchStamped, THRUST,
                                QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT),
                                raw=True)
        ros.spin_until(lambda: len(raw) > 0, 60, "thrust at the rclpy subscriber")
        with out.open("w") as stdout:
            proc = subprocess.Popen(
                ["node", str(script), "--url", url, "--subprotocol", subprotocol,
                 "--settle-s", str(SETTLE_S), "--window-s", str(WINDOW_S),
                 "--timeout-s", str(RUN_TIMEOUT_S - 10), "--stamp-topic", THRUST,
                 *(arg for topic in STREAMS for arg in ("--need-topic", topic))],
                stdout=stdout, stderr=subprocess.STDOUT, cwd=JS)
            try:
                ros.spin_until(lambda: proc.poll() is not None, RUN_TIMEOUT_S, "the JS client")
            finally:
                if proc.poll() is None:
                    proc.kill()
                proc.wait(10)
    text = out.read_text()
    lines = [json.loads(line) for line in text.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, text[-3000:]
    return lines, raw


@pytest.mark.graph
@pytest.mark.timeout(400)
@pytest.mark.parametrize("subprotocol", ["foxglove.websocket.v1", "foxglove.sdk.v1"])
def test_reference_client_decodes_every_channel_and_gets_thrust_at_the_graphs_rate(
        node_client, graph, subprotocol, tmp_path):
    _, url = graph
    lines, raw = _run_js(node_client, url, subprotocol, tmp_path)
    events = {}
    for line in lines:
        events.setdefault(line["event"], []).append(line)
    assert "error" not in events, events["error"]
    assert events["open"] == [{"event": "open", "protocol": subprotocol}]
    assert events["serverInfo"][0]["capabilities"] == ["services"]
    channels = {c["topic"]: c for c in events["channel"]}
    assert set(STREAMS) <= set(channels), sorted(set(STREAMS) - set(channels))
    # every advertised schema parsed (@foxglove/rosmsg, ros2) and the channel was subscribed
    assert [c for c in channels.values() if not c["subscribed"]] == []
    topics = events["summary"][0]["topics"]
    silent = [t for t in STREAMS if topics[t]["count"] == 0]
    assert silent == [], f"no messages on {silent}"
    # every message of every channel decoded from its advertised schema, nothing non-finite
    failed = {t: (s["decode_errors"], s["first_error"]) for t, s in topics.items()
              if s["decode_errors"]}
    assert failed == {}
    assert {t: s["non_finite"] for t, s in topics.items() if s["non_finite"]} == {}
    assert all(s["decoded"] == s["count"] for s in topics.values())

    # Full rate: the JS client's thrust samples against the rclpy subscriber's, over the same
    # interval of header stamps (the window's first and last sample at the JS client).
    thrust = topics[THRUST]
    first, last = thrust["window_stamp_first_s"], thrust["window_stamp_last_s"]
    assert last - first >= 1.0, thrust  # at least a second of 1 kHz samples in the window
    at_graph = [stamp_seconds(deserialize(bytes(m), WRENCH).header.stamp) for m in raw]
    in_range = sum(first <= t <= last for t in at_graph)
    at_js = thrust["window_count"]
    share = at_js / in_range
    assert share >= MIN_SHARE_OF_GRAPH, (
        f"JS client {at_js} thrust samples, the graph's rclpy subscriber {in_range}, over "
        f"{last - first:.2f} s of stamps ({share:.2f} < {MIN_SHARE_OF_GRAPH})")
    print(f"{subprotocol}: JS client {at_js} thrust samples over {last - first:.2f} s of stamps "
          f"({thrust['window_stamp_rate_hz']:.1f} Hz by stamps, {thrust['window_rate_hz']:.1f} "
          f"Hz by the wall clock over {WINDOW_S} s), the graph's rclpy subscriber {in_range} "
          f"(share {share:.3f})")

    # Plausible thrust [N], on the scale of the theory's prediction
    predicted = topics[PREDICTED]
    q = thrust["window_force_x_quantiles"]
    low = predicted["force_x_min"] - THRUST_MEDIAN_MARGIN_N
    high = predicted["force_x_max"] + THRUST_MEDIAN_MARGIN_N
    assert low <= q["p50"] <= high, (q, predicted)
    assert -THRUST_SCALE_N <= q["p01"] <= q["p99"] <= THRUST_SCALE_N, q
    assert q["p99"] - q["p01"] > 5e-4, q  # the tail beats: the force moves by > 0.5 mN
    print(f"{subprotocol}: thrust p01/p50/p99 {1e3 * q['p01']:.2f}/{1e3 * q['p50']:.2f}/"
          f"{1e3 * q['p99']:.2f} mN, predicted {1e3 * predicted['force_x_min']:.2f} to "
          f"{1e3 * predicted['force_x_max']:.2f} mN")
