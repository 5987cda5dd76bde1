"""robochlam campaign's science: each bag as analyze does it, the collapse, the cache, resume."""

import csv
import json
import shutil

import numpy as np
import pytest

from robochlam_nodes.analysis.analyze import analyze_bag
from robochlam_nodes.bags.storage import scan_mcap
from robochlam_nodes.campaign.errors import CampaignError, CampaignInterrupted
from robochlam_nodes.campaign.runner import COLUMNS, Engine, Options, run_campaign
from robochlam_nodes.campaign.spec import load_campaign
from robochlam_nodes.ehd import linear

pytestmark = pytest.mark.slow  # each module builds campaigns of virtual sweeps

SERIAL = Engine("serial")


@pytest.fixture(scope="module")
def analysed(small_campaign, tmp_path_factory):
    folder, _, _ = small_campaign
    out = tmp_path_factory.mktemp("campaign_out") / "out"
    progress = []
    result = run_campaign(load_campaign(folder), out, SERIAL, progress=progress.append)
    return folder, out, result, progress


def test_every_condition_is_the_one_analyze_finds_nondimensionalized_with_its_own_tail(analysed):
    folder, _, result, _ = analysed
    campaign = load_campaign(folder)
    for ds in campaign.datasets:
        summary = analyze_bag(ds.bags[0], tail=ds.tail, theory_curves=False)
        rows = [r for r in result.rows if r["dataset"] == ds.name]
        assert len(rows) == len(summary.conditions) == 4
        for row, cond in zip(rows, summary.conditions, strict=True):
            assert row["measured_dimensionless_force"] == cond.measured_dimensionless_force
            assert row["measured_mean_force_n"] == cond.measured_mean_force_n
            scene = ds.tail.scene(cond.amplitude_rad, cond.angular_frequency_rad_s)
            assert row["dimensionless_length"] == pytest.approx(scene.dimensionless_length)
            assert row["measured_dimensionless_force"] == pytest.approx(
                cond.measured_mean_force_n / scene.force_scale_n)
            assert row["linear_dimensionless_force"] == pytest.approx(
                linear.universal_force(row["dimensionless_length"]))


def test_chi2_profiles_the_nominal_tails_uncertainty_and_noise_chi2_is_the_sum_of_squares(
        analysed):
    # chi2 = r^T (S + u_A^2 g_A g_A^T + u_xi^2 g_xi g_xi^T)^-1 r equals the minimum over the
    # nuisances d_A, d_xi (ln A, ln xi shifts) of sum ((r + g d) / sigma)^2 + (d / u)^2:
    # checked against that minimum, found by least squares here.
    _, _, result, _ = analysed
    chi2 = result.summary["chi2"]
    for theory in ("linear", "nonlinear"):
        total = noise_total = 0.0
        for name, stats in chi2["per_dataset"].items():
            rows = [r for r in result.rows if r["dataset"] == name]
            u = stats["nondimensionalization"]
            assert u == {"stiffness_rel_uncertainty": pytest.approx(0.03),
                         "drag_rel_uncertainty": 0.0}
            sigma = np.array([r["measured_dimensionless_force_uncertainty"] for r in rows])
            resid = np.array([r["measured_dimensionless_force"]
                              - r[f"{theory}_dimensionless_force"] for r in rows])
            f = np.array([r["measured_dimensionless_force"] for r in rows])
            lever = np.array([r[f"{theory}_dimensionless_force_slope"]
                              * r["dimensionless_length"] for r in rows]) / 4
            design = np.vstack([(-0.5 * f + lever)[:, None] / sigma[:, None],
                                [[1.0 / u["stiffness_rel_uncertainty"]]]])
            target = np.concatenate([resid / sigma, [0.0]])
            d, *_ = np.linalg.lstsq(design, target, rcond=None)
            profiled = float(np.sum((target - design @ d) ** 2))
            assert stats[theory]["chi2"] == pytest.approx(profiled, rel=1e-9)
            assert stats[theory]["noise_chi2"] == pytest.approx(
                float(np.sum(np.square(resid / sigma))))
            assert stats[theory]["chi2"] <= stats[theory]["noise_chi2"]
            assert stats[theory]["dof"] == len(rows)
            total += stats[theory]["chi2"]
            noise_total += stats[theory]["noise_chi2"]
        assert chi2["overall"][theory]["chi2"] == pytest.approx(total)
        assert chi2["overall"][theory]["noise_chi2"] == pytest.approx(noise_total)


def test_at_the_large_amplitude_the_nonlinear_theory_fits_the_virtual_data_far_better(analysed):
    # The virtual rig simulates the nonlinear eqs. 5-6: at a0 = 0.814 rad the small-slope
    # theory is off by several percent, the nonlinear one only by the 3 % stiffer true tail.
    _, _, result, _ = analysed
    big = result.summary["chi2"]["per_dataset"]["L20_D0.61_a0.814"]
    assert big["nonlinear"]["chi2"] < 0.3 * big["linear"]["chi2"]
    for row in result.rows:
        # Within the 1-sigma noise (4 sigma) plus the 3 % stiffer tail's bias.
        measured, nonlinear = (row["measured_dimensionless_force"],
                               row["nonlinear_dimensionless_force"])
        assert abs(measured - nonlinear) < (
            4 * row["measured_dimensionless_force_uncertainty"] + 0.03 * nonlinear)


def test_the_table_figure_and_summary_are_written(analysed):
    _, out, result, _ = analysed
    with (out / "conditions.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(result.rows) == 8
    assert list(table[0]) == list(COLUMNS)
    assert float(table[0]["measured_dimensionless_force"]) == result.rows[0][
        "measured_dimensionless_force"]
    assert json.loads((out / "conditions.json").read_text()) == list(result.rows)
    summary = json.loads((out / "campaign_summary.json").read_text())
    assert summary["conditions"] == 8 and summary["skipped"] == []
    assert (out / "fig2_collapse.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The virtual sweeps record tail shapes: Fig. 5's differences per condition, and its figure.
    assert all(r["shape_frames"] > 0 and 0 < r["shape_E_nonlinear"] < 0.01 for r in result.rows)
    assert (out / "fig5_shape_differences.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_progress_reports_bags_conditions_and_time_left(analysed):
    _, _, _, progress = analysed
    last = progress[-1]
    assert (last.bags_done, last.bags_total, last.conditions) == (2, 2, 8)
    assert last.fits_done == last.fits_total == 2
    assert last.remaining_s == 0.0
    assert [p.bags_done for p in progress] == sorted(p.bags_done for p in progress)


def test_fits_beside_the_nominal_values_recover_the_true_tail_within_three_sigma(analysed):
    _, _, result, _ = analysed
    fits = result.summary["fits"]
    fitted = [f for f in fits.values() if "fitted" in f]
    assert fitted, fits
    for fit in fitted:
        assert set(fit["nominal"]) == {"stiffness_n_m2", "xi_perp_pa_s"}
        for key, sigmas in fit["truth_sigmas"].items():
            assert abs(sigmas) < 3.0, (key, fit)
    for fit in fits.values():
        assert "fitted" in fit or fit["error"]  # an undetermined fit says why


def test_a_run_again_redoes_nothing_and_an_interrupted_one_only_the_unfinished(
        small_campaign, analysed, tmp_path):
    folder, out, first, _ = analysed
    again = run_campaign(load_campaign(folder), out, SERIAL)
    assert again.ran == () and set(again.cached) == set(first.ran)
    assert again.rows == first.rows

    fresh = tmp_path / "out"
    seen = []

    def stop():
        return len(seen) >= 2

    with pytest.raises(CampaignInterrupted):
        run_campaign(load_campaign(folder), fresh, SERIAL, progress=seen.append, stop=stop)
    finished = {p.stem for p in (fresh / "cache").glob("*.json")}
    assert len(finished) == 1  # the first task (a fit), then the stop
    resumed = run_campaign(load_campaign(folder), fresh, SERIAL)
    assert set(resumed.cached) == finished
    assert set(resumed.ran) == set(first.ran) - finished
    assert resumed.rows == first.rows


def test_a_damaged_bag_is_reported_and_skipped_or_with_allow_damaged_analysed(
        small_campaign, tmp_path):
    folder, _, _ = small_campaign
    copy = tmp_path / "virtual"
    shutil.copytree(folder, copy)
    bag = copy / "L20_D0.61_a0.814" / "sweep" / "bags" / "segment_000"
    mcap = next(bag.glob("*.mcap"))
    chunk = scan_mcap(mcap).chunks[1]
    raw = bytearray(mcap.read_bytes())
    raw[chunk.offset + chunk.length // 2] ^= 0x10
    mcap.write_bytes(bytes(raw))
    result = run_campaign(load_campaign(copy), tmp_path / "out", SERIAL, Options(fit=False))
    (skipped,) = result.summary["skipped"]
    assert skipped["status"] == "damaged" and "CRC" in skipped["error"]
    assert {r["dataset"] for r in result.rows} == {"L20_D0.50_a0.435"}
    salvaged = run_campaign(load_campaign(copy), tmp_path / "out2", SERIAL,
                            Options(fit=False, allow_damaged=True))
    assert salvaged.summary["skipped"] == []
    assert {r["dataset"] for r in salvaged.rows} == {"L20_D0.50_a0.435", "L20_D0.61_a0.814"}


def test_an_output_folder_of_something_else_is_refused(small_campaign, tmp_path):
    folder, _, _ = small_campaign
    (tmp_path / "paper.tex").write_text("x")
    with pytest.raises(CampaignError, match="not a campaign output folder"):
        run_campaign(load_campaign(folder), tmp_path, SERIAL)
