"""The collapse's estimators checked on the theory itself (no bags)."""

import numpy as np
import pytest

from robochlam_nodes.campaign.collapse import (
    chi2_table,
    peaks_by_amplitude,
    theory_peaks,
    theory_values,
    truth_chi2,
)
from robochlam_nodes.campaign.spec import DataSet
from robochlam_nodes.campaign.virtual import paper_datasets
from robochlam_nodes.ehd.periodic import dimensionless_force_curve
from robochlam_nodes.ehd.scene import Actuation, Filament, Scene, omega_for_dimensionless_length

pytestmark = pytest.mark.slow  # each module builds campaigns of virtual sweeps


def _theory_rows():
    rows = []
    for vds in paper_datasets():
        ds = DataSet(vds.name, vds.tail, (), vds.amplitude_rad)
        group = [{"dataset": ds.name, "dimensionless_length": e,
                  "amplitude_rad": vds.amplitude_rad} for e in vds.ells]
        theory_values(ds, group)
        rows.extend(group)
    return rows


def test_the_peak_estimator_finds_the_nonlinear_theory_maximum_on_the_campaign_grid():
    rows = _theory_rows()
    for r in rows:
        r["measured_dimensionless_force"] = r["nonlinear_dimensionless_force"]
        r["measured_dimensionless_force_uncertainty"] = 0.01 * r["nonlinear_dimensionless_force"]
    peaks = peaks_by_amplitude(rows)
    tail = paper_datasets()[0]
    theory = theory_peaks([DataSet(tail.name, tail.tail, ())], [0.435, 0.814])
    assert theory["linear"] == pytest.approx(2.16, abs=0.01)
    assert theory["nonlinear a0=0.435"] == pytest.approx(2.17, abs=0.01)
    assert theory["nonlinear a0=0.814"] == pytest.approx(2.20, abs=0.01)
    for amp in ("0.435", "0.814"):
        peak = peaks[f"a0={amp}"]
        assert peak is not None and peak["points"] >= 8
        assert peak["dimensionless_length"] == pytest.approx(theory[f"nonlinear a0={amp}"],
                                                             abs=0.03)
        assert peak["uncertainty"] < 0.05


def test_data_on_the_theory_has_zero_chi2_and_one_sigma_off_has_chi2_n():
    rows = _theory_rows()
    for r in rows:
        r["measured_dimensionless_force_uncertainty"] = 0.01
        r["measured_dimensionless_force"] = r["nonlinear_dimensionless_force"] + 0.01
    datasets = [DataSet(v.name, v.tail, (), v.amplitude_rad) for v in paper_datasets()]
    table = chi2_table(rows, datasets)
    assert table["overall"]["nonlinear"]["chi2"] == pytest.approx(len(rows))
    assert table["overall"]["nonlinear"]["chi2_per_dof"] == pytest.approx(1.0)
    # The linear theory is a few percent above the nonlinear one at a0 = 0.814.
    big = [r for r in rows if r["amplitude_rad"] == 0.814]
    assert np.mean([r["linear_dimensionless_force"] / r["nonlinear_dimensionless_force"]
                    for r in big]) > 1.03


def _stiffer_tail_rows(factor, noise):
    """Exact nonlinear-theory data of a tail ``factor`` stiffer, nondimensionalized nominally."""
    vds = paper_datasets()[3]  # L18_D0.61_a0.814
    true = Filament(vds.tail.filament.length_m, vds.tail.filament.stiffness_n_m2 * factor)
    truth = {"stiffness_n_m2": true.stiffness_n_m2, "xi_perp_pa_s": vds.tail.drag.xi_perp_pa_s,
             "xi_par_pa_s": vds.tail.drag.xi_par_pa_s}
    forces = dimensionless_force_curve(vds.tail.scene(vds.amplitude_rad, 1.0), vds.ells)
    rows = []
    for ell, calf in zip(vds.ells, forces, strict=True):
        omega = omega_for_dimensionless_length(ell, true, vds.tail.drag)
        true_scale = Scene(true, vds.tail.drag, Actuation(vds.amplitude_rad, omega)).force_scale_n
        nominal = vds.tail.scene(vds.amplitude_rad, omega)
        force = float(calf) * true_scale
        rows.append({"dataset": vds.name, "amplitude_rad": vds.amplitude_rad,
                     "angular_frequency_rad_s": omega, "measured_mean_force_n": force,
                     "measured_mean_force_uncertainty_n": noise * force,
                     "dimensionless_length": nominal.dimensionless_length,
                     "measured_dimensionless_force": nominal.dimensionless_force(force),
                     "measured_dimensionless_force_uncertainty": noise * nominal
                     .dimensionless_force(force)})
    return vds, truth, rows


def test_a_stiffer_tail_is_inside_the_stated_stiffness_uncertainty_and_exact_with_its_truth():
    # Data exactly on the nonlinear theory of a 3 % stiffer tail at 0.1 % noise: made with the
    # nominal tail, calF is sqrt(1.03) = 1.5 % high at a calL 0.7 % long (hundreds of sigma).
    vds, truth, rows = _stiffer_tail_rows(1.03, 1e-3)
    exact = DataSet(vds.name, vds.tail, (), vds.amplitude_rad, truth=truth)
    stated = DataSet(vds.name, vds.tail, (), vds.amplitude_rad, truth=truth,
                     stiffness_rel_uncertainty=0.03)
    theory_values(exact, rows)
    blind = chi2_table(rows, [exact])["per_dataset"][vds.name]["nonlinear"]
    assert blind["chi2"] == pytest.approx(blind["noise_chi2"]) and blind["chi2"] > 100 * len(rows)
    known = chi2_table(rows, [stated])["per_dataset"][vds.name]["nonlinear"]
    assert known["noise_chi2"] == blind["noise_chi2"]
    # A 1-sigma shift of A costs chi^2 1 (the prior); the rest is the shift's linearization.
    assert known["chi2"] == pytest.approx(1.0, abs=0.3)
    # With the true tail the data are the theory (its ~1e-4 relative resolution: << 1 sigma).
    table = truth_chi2(rows, [stated])
    assert table is not None and table["per_dataset"][vds.name]["dof"] == len(rows)
    assert table["overall"]["chi2"] < 0.1
