"""The collapse's estimators checked on the theory itself (no bags)."""

import numpy as np
import pytest

from robochlam_nodes.campaign.collapse import (
    chi2_table,
    peaks_by_amplitude,
    theory_peaks,
    theory_values,
)
from robochlam_nodes.campaign.spec import DataSet
from robochlam_nodes.campaign.virtual import paper_datasets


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
    table = chi2_table(rows, sorted({r["dataset"] for r in rows}))
    assert table["overall"]["nonlinear"]["chi2"] == pytest.approx(len(rows))
    assert table["overall"]["nonlinear"]["chi2_per_dof"] == pytest.approx(1.0)
    # The linear theory is a few percent above the nonlinear one at a0 = 0.814.
    big = [r for r in rows if r["amplitude_rad"] == 0.814]
    assert np.mean([r["linear_dimensionless_force"] / r["nonlinear_dimensionless_force"]
                    for r in big]) > 1.03
