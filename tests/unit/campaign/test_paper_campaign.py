"""The issue's done-when on the paper's virtual campaign (3 tails x 2 wires, 6 frequencies).

The virtual tails are 3 % stiffer than their nominal descriptions (the rig's default), which
the collapse, made with the nominal tails and no free parameter, keeps: calF is sqrt(1.03) =
1.5 % high at a calL 1.03^(1/4) = 0.74 % long, hundreds of sigma at the 0.1 % noise of
a0 = 0.814. The campaign file states that 3 % (``stiffness_rel_uncertainty``, what the virtual
lab knows) and chi^2 carries it as a systematic of each data set; nondimensionalized with the
true tails instead, the data are consistent with their noise alone (the virtual sweeps rest
and settle three tail relaxation times, so the end tares and averaged cycles see no transient).
"""

import json
import subprocess
import sys

import pytest
from cli_interrupt import interrupt_when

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
    # chi^2 per condition ~ 1 against the nonlinear theory once the stated 3 % uncertainty of
    # the nominal A is carried (the noise alone: chi^2 / n 25-1000, the stiffer tail's bias).
    for name, stats in chi2["per_dataset"].items():
        assert stats["conditions"] == 6
        assert stats["nondimensionalization"]["stiffness_rel_uncertainty"] == pytest.approx(0.03)
        assert stats["nonlinear"]["noise_chi2"] > 10 * stats["nonlinear"]["chi2"], (name, stats)
        if "a0.435" in name:
            assert stats["nonlinear"]["chi2_per_dof"] < 3.0, (name, stats)
    # Large amplitude: the nonlinear theory is 4x closer than the linear one.
    overall = chi2["overall"]
    assert overall["nonlinear"]["chi2"] < 0.25 * overall["linear"]["chi2"]
    assert overall["nonlinear"]["chi2_per_dof"] < 25.0
    # With the true tails the collapse is the noise alone, at both amplitudes.
    truth = summary["chi2_with_true_tails"]["per_dataset"]
    assert set(truth) == set(chi2["per_dataset"])
    for name, stats in truth.items():
        assert stats["p_value"] > 1e-3, (name, stats)


def test_the_peak_is_where_the_theory_puts_it_for_the_3_percent_stiffer_tail(paper):
    # The theory's maximum depends on a0 (and the drag ratio) only: 2.17 at a0 = 0.435 (inside
    # the paper's "about 2.1" +- 0.1), 2.20 at 0.814. Nondimensionalized with the nominal tail,
    # the data of a tail 3 % stiffer peak 1.03^(1/4) = 0.74 % further out (2.186, 2.216), not
    # at 2.1; the estimator's bias on the campaign's grid is < 0.03 (test_collapse.py).
    _, summary = paper
    theory = summary["theory_peaks"]
    assert abs(theory["nonlinear a0=0.435"] - 2.1) <= 0.1
    ds = {d["name"]: d for d in summary["datasets"]}
    for amp in ("0.435", "0.814"):
        peak = summary["peaks"][f"a0={amp}"]
        assert peak is not None
        shifts = {(fit["truth"]["stiffness_n_m2"] / fit["nominal"]["stiffness_n_m2"]
                   * fit["nominal"]["xi_perp_pa_s"] / fit["truth"]["xi_perp_pa_s"]) ** 0.25
                  for name, fit in summary["fits"].items() if ds[name]["amplitude_rad"] == float(
                      amp)}
        assert len(shifts) == 1
        expected = theory[f"nonlinear a0={amp}"] * shifts.pop()
        assert abs(peak["dimensionless_length"] - expected) <= 0.03 + 0.005 + 2 * peak[
            "uncertainty"], (amp, expected, peak)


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
    err = interrupt_when(proc, lambda: len(list((out / "cache").glob("*.json"))) >= 3, 300,
                         poll_s=0.2)
    assert proc.returncode == 130, err
    assert "campaign interrupted" in err
    finished = len(list((out / "cache").glob("*.json")))
    assert 3 <= finished < 12
    again = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert summary["tasks"] == {"ran": 12 - finished, "cached": finished}
    assert summary["chi2"] == first["chi2"]
