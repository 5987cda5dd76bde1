"""The dashboard in a real browser (headless Chromium) beside the running virtual graph.

Skipped, saying why, when no Chromium is installed (``.ci/run`` installs Debian's package). The
screenshot goes to the test's folder; with ``ROBOCHLAM_UPDATE_SCREENSHOT=1`` it also replaces
``docs/dashboard.png`` (the picture of docs/view.md).
"""

import os
import shutil
from pathlib import Path

import pytest
from browser import Chromium, find_chromium
from view_harness import ROBOCHLAM, view_ports

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no Chromium on PATH: install Debian's 'chromium' package (.ci/run does) to run the "
    "dashboard browser test",
)
DOCS_SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "dashboard.png"

LATEST = "document.getElementById('thrust-latest').dataset"
FRAME = "Number(document.getElementById('frame-info').dataset.seq)"
ACTUATION = "document.getElementById('actuation').dataset"
LAG = "document.getElementById('thrust-lag')"


@pytest.mark.graph
@pytest.mark.timeout(300)
def test_dashboard_shows_the_live_graph_and_its_controls_change_the_actuation(procs, tmp_path):
    run = procs.start("run", [*ROBOCHLAM, "run", "--quiet", "--view", "--view-port", "0",
                              "--web-port", "0"])
    _, web_port = view_ports(run)
    profile = tmp_path / "profile"
    profile.mkdir()
    with Chromium(CHROMIUM, profile) as browser:
        browser.goto(f"http://127.0.0.1:{web_port}/")
        # the thrust plot's newest value moves
        first = browser.wait_for(f"{LATEST}.t && [{LATEST}.t, {LATEST}.measured]", 90,
                                 "a first thrust sample")
        browser.wait_for(f"{LATEST}.t !== {first[0]!r} && {LATEST}.measured !== {first[1]!r}",
                         30, "a newer thrust sample")
        browser.wait_for("view.measured.t.length > 100", 30, "a second of the thrust trace")
        # the camera frame updates, with both centrelines over it
        seq = browser.wait_for(FRAME, 60, "a first camera frame")
        browser.wait_for(f"{FRAME} > {seq}", 30, "a newer camera frame")
        browser.wait_for("view.frameShapes.measured && view.frameShapes.measured.pixels"
                         " && view.frameShapes.predicted.pixels.length > 2", 60,
                         "measured and predicted centrelines of a frame's time, in pixels")
        # the live Fig. 2: a settled period mean over the theory curves
        browser.wait_for("view.latest.points.length > 0 && Object.keys(view.theory).length > 0",
                         120, "a period mean and the theory curves")
        assert browser.evaluate("view.controls") is True
        browser.screenshot(tmp_path / "dashboard.png")
        # a control changes the actuation
        browser.wait_for("!document.getElementById('btn-set').disabled", 30,
                         "the set-actuation control enabled")
        browser.evaluate("document.getElementById('omega').value = '2.2';"
                         "document.getElementById('amplitude').value = '0.4';"
                         "document.getElementById('btn-set').click(); true")
        browser.wait_for("document.getElementById('control-status').dataset.ok === '1'", 30,
                         "the service's answer")
        browser.wait_for(f"Number({ACTUATION}.omega) === 2.2 && Number({ACTUATION}.amplitude)"
                         " === 0.4", 30, "the new actuation on the page")
        # How far the measured thrust is behind the clock is on the page; a second or less is
        # on time (no badge).
        behind, hidden = browser.wait_for(
            f"{LAG}.dataset.behind !== '' && [Number({LAG}.dataset.behind), {LAG}.hidden]", 30,
            "the lag of the measured thrust")
        assert hidden is (behind <= 1.0)
        # A rig 31 s behind real time (the page's own update handler, one update): the badge
        # says so and the measured trace stays, drawn on its own time axis.
        lagging = browser.evaluate(
            "onUpdate({type: 'update', reset: true, window_s: 20, measured_behind_s: 31.0,"
            " measured: {t: [100, 105, 110], f: [1e-3, 2e-3, 1e-3]},"
            " predicted: {t: [130, 135, 141], f: [1e-3, 2e-3, 1e-3]}});"
            f"[{LAG}.hidden, {LAG}.textContent, view.measured.t.length]")
        assert lagging == [False, "measured thrust 31.0 s behind real time: drawn on its own "
                                  "time axis", 3]
        assert not [line for line in browser.console if line.startswith("exception")]
    if os.environ.get("ROBOCHLAM_UPDATE_SCREENSHOT") == "1":
        shutil.copyfile(tmp_path / "dashboard.png", DOCS_SCREENSHOT)
    assert (tmp_path / "dashboard.png").stat().st_size > 10_000
    assert run.stop() == 0, run.output()[-3000:]
