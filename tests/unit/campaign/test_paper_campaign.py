"""The issue's done-when on the paper's virtual campaign (3 tails x 2 wires, 6 frequencies).

The virtual tails are 3 % stiffer than their nominal descriptions (the rig's default), which
the collapse, made with the nominal tails and no free parameter, keeps: the a0 = 0.814 data
(0.1 % noise) sit 1-2 % above the nonlinear curve and their chi^2 says so; the fits recover the
true tails.
"""

import json
import signal
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    from robochlam_nodes.cli import main as cli

    root = tmp_path_factory.mktemp("paper")
    assert cli.main(["campaign", "--make-virtual", str(root / "virtual"), "--jobs", "1"]) == 0
    assert cli.main(["campaign", str(root / "virtual"), "--out", str(root / "out"),
                     "--jobs", "2"]) == 0
    summary = json.loads((root / "out" / "campaign_summary.json").read_text())
    return root, summary


def test_the_paper_campaign_collapses_onto_the_nonlinear_curve_within_its_chi2(paper):
    _, summary = paper
    assert summary["conditions"] == 36 and summary["skipped"] == []
    chi2 = summary["chi2"]
    # The small-amplitude data: chi^2 per condition ~ 1 against the nonlinear theory.
    for name, stats in chi2["per_dataset"].items():
        assert stats["conditions"] == 6
        if "a0.435" in name:
            assert stats["nonlinear"]["chi2_per_dof"] < 3.0, (name, stats)
    # Large amplitude: the nonlinear theory is 4x closer than the linear one, and the rest is
    # the 3 % stiffer true tail (chi^2 / n < 25 at 0.1 % noise).
    overall = chi2["overall"]
    assert overall["nonlinear"]["chi2"] < 0.25 * overall["linear"]["chi2"]
    assert overall["nonlinear"]["chi2_per_dof"] < 25.0


def test_the_peak_is_at_calL_2_1_within_0_1_and_at_its_theory_maximum(paper):
    _, summary = paper
    small, large = summary["peaks"]["a0=0.435"], summary["peaks"]["a0=0.814"]
    assert small is not None and large is not None
    assert abs(small["dimensionless_length"] - 2.1) <= 0.1, small
    # At a0 = 0.814 the nonlinear theory itself peaks at 2.20 (the paper's 2.1 +- 0.1 edge);
    # the data follow it: +0.7 % from the stiffer true tail, +0.02 the estimator's bias.
    theory = summary["theory_peaks"]
    for peak, amp in ((small, "0.435"), (large, "0.814")):
        assert abs(peak["dimensionless_length"] - theory[f"nonlinear a0={amp}"]) <= (
            0.05 + 2 * peak["uncertainty"]), (amp, peak)


def test_each_fit_recovers_its_virtual_tail_within_three_sigma(paper):
    _, summary = paper
    for name, fit in summary["fits"].items():
        assert "fitted" in fit, (name, fit)
        for key in ("stiffness_n_m2", "xi_perp_pa_s"):
            assert abs(fit["truth_sigmas"][key]) < 3.0, (name, key, fit)


def test_a_campaign_killed_midway_redoes_only_the_unfinished_bags(paper):
    root, first = paper
    out = root / "killed"
    cmd = [sys.executable, "-m", "robochlam_nodes.cli.main", "campaign", str(root / "virtual"),
           "--out", str(out), "--jobs", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "cache").glob("*.json"))) >= 3:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 130, err
    assert "campaign interrupted" in err
    finished = len(list((out / "cache").glob("*.json")))
    assert 3 <= finished < 12
    again = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert summary["tasks"] == {"ran": 12 - finished, "cached": finished}
    assert summary["chi2"] == first["chi2"]
