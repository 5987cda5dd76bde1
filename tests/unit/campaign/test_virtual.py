"""The paper's campaign on the virtual rig: its data sets, their folders and campaign file."""

import math

import pytest

from robochlam_nodes.campaign.errors import CampaignError
from robochlam_nodes.campaign.spec import load_campaign
from robochlam_nodes.campaign.virtual import (
    PAPER_OMEGA_RANGE,
    make_virtual_campaign,
    paper_datasets,
    wire_drag,
)
from robochlam_nodes.ehd.scene import omega_for_dimensionless_length, paper_scene

pytestmark = pytest.mark.slow  # each module builds campaigns of virtual sweeps


def test_the_paper_campaign_is_three_lengths_times_the_two_wires_with_six_frequencies():
    datasets = paper_datasets()
    assert len(datasets) == 6
    assert {(d.tail.filament.stiffness_n_m2, d.amplitude_rad) for d in datasets} == {
        (6.1e-4, 0.435), (1.3e-3, 0.814)}
    assert sorted({d.tail.filament.length_m for d in datasets}) == [0.18, 0.24, 0.30]
    pooled = []
    for d in datasets:
        assert len(d.ells) == 6
        assert list(d.ells) == sorted(d.ells)
        for ell in d.ells:
            omega = omega_for_dimensionless_length(ell, d.tail.filament, d.tail.drag)
            assert 1.0 <= ell <= 4.0
            assert PAPER_OMEGA_RANGE[0] * (1 - 1e-9) <= omega <= PAPER_OMEGA_RANGE[1] * (1 + 1e-9)
        pooled.extend(d.ells)
    # Together the data sets span the paper's Fig. 2 range, the peak region densely.
    assert min(pooled) < 1.3 and max(pooled) > 3.8
    assert sum(1 for e in pooled if 1.9 <= e <= 2.3) >= 5


def test_the_wire_drag_is_the_papers_for_its_wire_and_grows_slowly_with_the_diameter():
    paper = paper_scene().drag
    assert wire_drag(0.5e-3).xi_perp_pa_s == pytest.approx(paper.xi_perp_pa_s, rel=1e-12)
    thick = wire_drag(0.61e-3)
    # xi ~ 1 / ln(2 h / a): 22 % more diameter, 3.5 % more drag, same ratio.
    assert thick.xi_perp_pa_s / paper.xi_perp_pa_s == pytest.approx(
        math.log(0.09 / 0.25e-3) / math.log(0.09 / 0.305e-3))
    assert thick.xi_par_pa_s / thick.xi_perp_pa_s == pytest.approx(
        paper.xi_par_pa_s / paper.xi_perp_pa_s)


def test_a_virtual_campaign_is_one_sweep_folder_per_data_set_and_a_campaign_file(small_campaign):
    folder, path, calls = small_campaign
    assert path == folder / "campaign.yaml"
    assert [c[2] for c in calls] == ["L20_D0.50_a0.435", "L20_D0.61_a0.814"]
    campaign = load_campaign(folder)
    assert [d.name for d in campaign.datasets] == [c[2] for c in calls]
    for ds in campaign.datasets:
        assert len(ds.bags) == 1 and (ds.bags[0] / "metadata.yaml").is_file()
        assert (folder / ds.name / "sweep" / "sweep_state.json").is_file()
        # The rig's true tail is 3 % stiffer than the nominal description.
        assert ds.truth["stiffness_n_m2"] == pytest.approx(1.03 * ds.tail.filament.stiffness_n_m2)
        assert ds.truth["xi_perp_pa_s"] == pytest.approx(ds.tail.drag.xi_perp_pa_s)


def test_each_sweep_rests_three_relaxation_times_before_its_end_tare(small_campaign):
    # After the motor stops the tail relaxes (first clamped-free mode, xi_perp L^4 /
    # (A 1.8751^4)); an end tare 0.5 s after the ramp down read it as a 0.6-0.8 % low thrust.
    import json

    from robochlam_nodes.analysis.tail import relaxation_time_s

    folder, _, _ = small_campaign
    for ds in load_campaign(folder).datasets:
        tau = relaxation_time_s(ds.tail)
        f = ds.tail.filament
        assert tau == pytest.approx(ds.tail.drag.xi_perp_pa_s * f.length_m**4
                                    / (f.stiffness_n_m2 * 12.3624), rel=1e-4)
        plan = json.loads((folder / ds.name / "sweep" / "sweep_state.json").read_text())["plan"]
        assert plan["settings"]["rest_s"] == pytest.approx(max(0.5, 3.0 * tau))
        assert ds.stiffness_rel_uncertainty == pytest.approx(0.03)
        assert ds.drag_rel_uncertainty == 0.0


def test_a_made_campaign_run_again_measures_nothing_new(small_campaign):
    folder, _, _ = small_campaign
    from .conftest import SHORT, small_datasets

    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*.mcap")}
    make_virtual_campaign(folder, small_datasets(), SHORT)
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*.mcap")} == before


def test_a_folder_holding_other_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(CampaignError, match="other than a virtual campaign"):
        make_virtual_campaign(tmp_path, paper_datasets(lengths_m=(0.2,), frequencies=1))
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_a_tail_the_motor_cannot_bring_into_the_range_is_an_error():
    with pytest.raises(ValueError, match="reaches calL"):
        paper_datasets(lengths_m=(0.05,), ell_range=(3.0, 4.0))
