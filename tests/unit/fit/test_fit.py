"""Fitting A and xi_perp: the virtual rig's bag, honest uncertainties, clear refusals."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from robochlam_nodes.analysis.tail import TailDescription, paper_tail
from robochlam_nodes.cli import main as cli
from robochlam_nodes.ehd.scene import Drag, Filament, paper_scene
from robochlam_nodes.fit.data import STATIONS, read_bag, shape_harmonics
from robochlam_nodes.fit.errors import UnderdeterminedError
from robochlam_nodes.fit.fitter import fit_data
from robochlam_nodes.fit.synthetic import synthetic_data, synthetic_record
from robochlam_nodes.fit.virtual_bag import write_rig_bag

RIG_CONDITIONS = [(0.435, 1.8), (0.435, 3.2), (0.435, 5.24)]
RIG_SETTLE = 5.0


@pytest.fixture(scope="module")
def rig_bag(tmp_path_factory):
    """Virtual rig: true tail 3 % stiffer, oil 5 % less viscous (drag 5 % lower), gauge offset.

    Ten periods per condition: the conditions switch frequency without a ramp, and the thrust's
    cycle means settle over about five periods (at omega 3.2: 2.61, 2.20, 2.12, 2.112, 2.109,
    2.101, 2.104 mN), beyond the samples' noise (~1e-6 N per cycle), so the fit reads the bag
    with RIG_SETTLE periods settled.
    """
    path = tmp_path_factory.mktemp("rig") / "bag"
    old = np.seterr(divide="raise", over="raise", invalid="raise", under="ignore")
    try:
        cfg = write_rig_bag(path, paper_scene(), RIG_CONDITIONS, 10, np.random.default_rng(1))
    finally:
        np.seterr(**old)
    return path, cfg


def _tail_yaml(path, tail: TailDescription):
    path.write_text(
        f"length_m: {tail.filament.length_m}\nstiffness_n_m2: {tail.filament.stiffness_n_m2}\n"
        f"xi_perp_pa_s: {tail.drag.xi_perp_pa_s}\nxi_par_pa_s: {tail.drag.xi_par_pa_s}\n"
    )
    return path


@pytest.mark.slow
def test_fit_recovers_the_virtual_rigs_stiffer_tail_and_thinner_oil(rig_bag):
    path, cfg = rig_bag
    nominal = paper_tail()
    data = read_bag(path, nominal.filament.length_m, settle_periods=RIG_SETTLE)
    assert len(data.conditions) == 3
    assert all(c.shapes is not None and c.cycles >= 4 for c in data.conditions)
    result = fit_data(data, nominal)
    assert not result.scaled_by_chi2 and result.uncertainty_inflation == 1.0
    assert result.verdict == "good" and not result.disagreeing()
    true_a, true_xi = cfg.filament.stiffness_n_m2, cfg.drag.xi_perp_pa_s
    a, xi = result.stiffness, result.xi_perp
    # Within the 1-sigma intervals' reach (2 sigma: a 1-sigma interval misses 32 % of the time),
    # with uncertainties well below the 3 % / 5 % offsets, which the fit therefore resolves.
    assert abs(a.value - true_a) < 2.0 * a.uncertainty
    assert abs(xi.value - true_xi) < 2.0 * xi.uncertainty
    assert a.uncertainty < 0.01 * true_a and xi.uncertainty < 0.01 * true_xi
    assert abs(a.value - nominal.filament.stiffness_n_m2) > 3.0 * a.uncertainty
    assert abs(xi.value - nominal.drag.xi_perp_pa_s) > 3.0 * xi.uncertainty
    assert result.xi_par.value == pytest.approx(
        xi.value * nominal.drag.xi_par_pa_s / nominal.drag.xi_perp_pa_s, rel=1e-12)
    assert result.method == "periodic"
    assert result.chi2 / result.dof < 3.0


@pytest.mark.slow
def test_fit_command_prints_the_design_json_and_writes_the_figure(rig_bag, tmp_path, capsys):
    path, _ = rig_bag
    tail = _tail_yaml(tmp_path / "tail.yaml", paper_tail())
    figure = tmp_path / "fit.png"
    code = cli.main(["fit", str(path), "--tail", str(tail), "--json", "--figure", str(figure),
                     "--settle-periods", str(RIG_SETTLE)])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s"):
        entry = out["parameters"][key]
        assert entry["value"] > 0 and entry["uncertainty"] > 0
    assert out["method"] == "periodic" and isinstance(out["notes"], list)
    assert [round(c["omega"], 3) for c in out["conditions"]] == [1.8, 3.2, 5.24]
    for c in out["conditions"]:
        assert {"omega", "a0", "fitted_calL", "residuals", "pulls", "p_value"} <= set(c)
        assert len(c["pulls"]["shape"]) == 2 * len(STATIONS)
    gof = out["goodness_of_fit"]
    assert gof["verdict"] == "good" and gof["covariance_scaled_by_chi2"] is False
    assert 0.0 < gof["p_value"] <= 1.0
    assert out["correlation_stiffness_xi_perp"] == out["correlation"]["matrix"][0][1]
    assert figure.stat().st_size > 10_000


@pytest.mark.slow
def test_fit_command_on_one_condition_keeps_the_gauge_offset_at_zero(tmp_path, capsys):
    # A bag of 'robochlam run --record': one frequency, a freshly tared gauge.
    path = tmp_path / "bag"
    old = np.seterr(divide="raise", over="raise", invalid="raise", under="ignore")
    try:
        cfg = write_rig_bag(path, paper_scene(), [(0.435, 3.2)], 6, np.random.default_rng(2),
                            tare_error_n=0.0)
    finally:
        np.seterr(**old)
    tail = _tail_yaml(tmp_path / "tail.yaml", paper_tail())
    code = cli.main(["fit", str(path), "--tail", str(tail), "--json", "--figure",
                     str(tmp_path / "fit.png")])
    assert code == 0, capsys.readouterr().err
    out = json.loads(capsys.readouterr().out)
    offset = out["parameters"]["gauge_offset_n"]
    assert (offset["value"], offset["uncertainty"]) == (0.0, 0.0)
    assert "gauge offset fixed at 0 (not fitted)" in out["notes"]
    assert len(out["conditions"]) == 1
    # The truth (3 % stiffer, 5 % less drag than nominal) within 1 % (seen: 0.2 % and 0.02 %).
    p = out["parameters"]
    assert p["stiffness_n_m2"]["value"] == pytest.approx(cfg.filament.stiffness_n_m2, rel=0.01)
    assert p["xi_perp_pa_s"]["value"] == pytest.approx(cfg.drag.xi_perp_pa_s, rel=0.01)


@pytest.mark.slow
def test_one_settled_cycle_fits_with_the_wider_error_bar_that_follows(rig_bag):
    path, cfg = rig_bag
    nominal = paper_tail()
    full = fit_data(read_bag(path, 0.2, settle_periods=RIG_SETTLE), nominal)
    # the ninth period (and, where the recorded phase shows the closing wrap, the tenth)
    data = read_bag(path, 0.2, settle_periods=8.0)
    assert len(data.conditions) == 3 and 1 in [c.cycles for c in data.conditions]
    assert all(c.cycles <= 2 for c in data.conditions)
    one = fit_data(data, nominal)
    assert one.stiffness.uncertainty > 1.2 * full.stiffness.uncertainty
    assert abs(one.stiffness.value - cfg.filament.stiffness_n_m2) < 3 * one.stiffness.uncertainty


def test_a_poor_fit_names_the_disagreeing_condition_with_its_pull(capsys):
    data, nominal = _data(3)
    bad = data.conditions[1]
    shifted = dataclasses.replace(bad, thrust_mean_n=bad.thrust_mean_n + 40 * bad.thrust_sigma_n)
    data = dataclasses.replace(data, conditions=(data.conditions[0], shifted,
                                                 data.conditions[2]))
    res = fit_data(data, nominal, method="linear")
    assert res.verdict == "poor" and res.p_value < 1e-3
    # the fit spreads the shifted thrust over the conditions (three thrusts, three thrust
    # parameters: A, xi_perp and the offset); the shifted one is named first, with the largest pull
    worst = res.disagreeing()[0]
    assert worst.data.angular_frequency_rad_s == 2.6
    assert abs(worst.thrust_pull) == max(abs(c.thrust_pull) for c in res.conditions) > 5
    assert "omega 2.6 rad/s" in worst.describe() and "thrust pull" in worst.describe()
    assert any(n.startswith("disagrees: omega 2.6") for n in res.notes)
    out = res.to_dict()
    assert out["goodness_of_fit"]["verdict"] == "poor"
    assert out["conditions"][1]["disagrees"] is True
    assert out["goodness_of_fit"]["disagreeing_conditions"][0].startswith("omega 2.6")
    # not inflated unless asked; asked, by sqrt(chi^2 / dof), and said so
    scaled = fit_data(data, nominal, method="linear", scale_by_chi2=True)
    factor = math.sqrt(scaled.chi2 / scaled.dof)
    assert scaled.uncertainty_inflation == pytest.approx(factor)
    assert scaled.stiffness.uncertainty == pytest.approx(factor * res.stiffness.uncertainty,
                                                         rel=1e-6)
    assert "inflated by sqrt(chi^2 / dof)" in scaled.goodness_text()
    assert "not scaled" in res.goodness_text()


@pytest.mark.slow
def test_one_sigma_intervals_cover_the_truth_about_68_percent_of_the_time():
    # 48 noise realisations of a cheap synthetic data path (closed-form model); the fraction
    # of 1-sigma intervals holding the truth must be in [0.50, 0.85] for both parameters.
    nominal = paper_tail()
    truth = TailDescription(
        Filament(0.2, nominal.filament.stiffness_n_m2 * 1.03),
        Drag(nominal.drag.xi_perp_pa_s * 0.95, nominal.drag.xi_par_pa_s * 0.95), "truth")
    acts = [(0.435, w) for w in (0.8, 1.31, 2.6, 5.24)]
    rng = np.random.default_rng(2024)
    hits = {"a": 0, "xi": 0}
    repeats = 48
    for _ in range(repeats):
        data = synthetic_data(truth, acts, rng, thrust_sigma_n=5e-6, shape_sigma_m=3e-4,
                              frames=30, offset_n=3e-5)
        res = fit_data(data, nominal, method="linear")
        hits["a"] += abs(res.stiffness.value - truth.filament.stiffness_n_m2) <= (
            res.stiffness.uncertainty)
        hits["xi"] += abs(res.xi_perp.value - truth.drag.xi_perp_pa_s) <= res.xi_perp.uncertainty
    for key, count in hits.items():
        assert 0.50 <= count / repeats <= 0.85, (key, count)


def test_shape_harmonics_recover_a_known_wave():
    length = 0.2
    s = np.linspace(0.0, length, 41)
    big_h = 0.01 * (s / length) ** 2 * np.exp(-3j * s / length)
    phases = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    frames = [(s, (big_h * np.exp(1j * p)).real + 0.002 * (s / length) * np.cos(3 * p) + 0.001)
              for p in phases]
    harm = shape_harmonics(phases, frames, length)
    assert harm is not None and harm.s_m.size == len(STATIONS)
    expected = np.interp(harm.s_m, s, big_h.real) + 1j * np.interp(harm.s_m, s, big_h.imag)
    assert np.max(np.abs(harm.value_m - expected)) < 1e-6 * length


def _data(n_conditions=3, shapes=True):
    nominal = paper_tail()
    acts = [(0.435, w) for w in (1.31, 2.6, 5.24)[:n_conditions]]
    data = synthetic_data(nominal, acts, np.random.default_rng(0))
    if not shapes:
        conds = tuple(dataclasses.replace(c, shapes=None) for c in data.conditions)
        data = dataclasses.replace(data, conditions=conds, shape_source="none")
    return data, nominal


def test_one_condition_only_is_refused():
    data, nominal = _data(1)
    with pytest.raises(UnderdeterminedError, match="one condition only"):
        fit_data(data, nominal, method="linear")


def test_thrust_without_shapes_is_refused():
    data, nominal = _data(3, shapes=False)
    with pytest.raises(UnderdeterminedError, match="no shapes"):
        fit_data(data, nominal, method="linear")


def test_tail_out_of_frame_is_refused():
    data, nominal = _data(3)
    data = dataclasses.replace(data, frames_total=100, frames_valid=20,
                               shape_source="camera/image_raw (tracked)")
    with pytest.raises(UnderdeterminedError, match="out of frame"):
        fit_data(data, nominal, method="linear")


def test_images_without_calibration_are_refused(tmp_path, capsys):
    from robochlam_nodes.bags.messages import header, make, serialize
    from robochlam_nodes.bags.writer import BagRecorder, qos_profile
    from robochlam_nodes.fit.virtual_bag import wrench

    frame = np.zeros((8, 8), dtype=np.uint8)
    bag = tmp_path / "bag"
    with BagRecorder(bag) as rec:
        rec.add_topic("/robochlam/camera/image_raw", "sensor_msgs/msg/Image", [qos_profile()])
        rec.add_topic("/robochlam/thrust/measured", "geometry_msgs/msg/WrenchStamped",
                      [qos_profile()])
        rec.add_topic("/robochlam/actuator/actuation", "robochlam_msgs/msg/Actuation",
                      [qos_profile()])
        for k in range(20):
            t = 1.0 + 0.1 * k
            rec.write("/robochlam/thrust/measured", round(t * 1e9), wrench(t, 1e-3))
            rec.write("/robochlam/actuator/actuation", round(t * 1e9), serialize(make(
                "robochlam_msgs/msg/Actuation", header=header(t, "tail_base"), amplitude=0.4,
                effective_amplitude=0.4, angular_frequency=2.0, phase=(2.0 * t) % 6.28,
                base_angle=0.0, base_angular_rate=0.0, state=2)))
            rec.write("/robochlam/camera/image_raw", round(t * 1e9), serialize(make(
                "sensor_msgs/msg/Image", header=header(t, "camera"), height=8, width=8,
                encoding="mono8", is_bigendian=0, step=8, data=frame.ravel())))
    tail = _tail_yaml(tmp_path / "tail.yaml", paper_tail())
    assert cli.main(["fit", str(bag), "--tail", str(tail)]) == 1
    assert "--calibration" in capsys.readouterr().err


def _drifting_record():
    """Nominal and true tail, three conditions and a gauge drifting 1e-6 N/s (synthetic_record)."""
    nominal = paper_tail()
    truth = TailDescription(
        Filament(0.2, nominal.filament.stiffness_n_m2 * 1.03),
        Drag(nominal.drag.xi_perp_pa_s * 0.95, nominal.drag.xi_par_pa_s * 0.95), "truth")
    acts = [(0.435, w) for w in (1.31, 2.6, 5.24)]
    kwargs = {"cycles": 2, "gauge_noise_n": 2e-5, "offset_n": 2e-5, "drift_n_per_s": 1e-6}
    return nominal, truth, acts, kwargs


def test_a_drifting_gauge_is_found_from_the_rests_and_corrected():
    # 1e-6 N/s of drift over a ~100 s record: ~1e-4 N at the end, 5-10 % of the thrust
    nominal, truth, acts, kwargs = _drifting_record()
    data = synthetic_record(truth, acts, np.random.default_rng(7), **kwargs)
    assert len(data.rests) == 4
    res = fit_data(data, nominal, method="linear")
    assert res.drift is not None
    assert abs(res.drift.value - 1e-6) < 4 * res.drift.uncertainty < 0.1e-6
    a = res.stiffness
    assert abs(a.value - truth.filament.stiffness_n_m2) < 4 * a.uncertainty
    assert res.to_dict()["parameters"]["gauge_drift_n_per_s"]["value"] == res.drift.value
    assert any("drift" in n and "rests" in n for n in res.notes)
    # without the rests the drift is not measured and biases A far beyond its uncertainty
    blind = synthetic_record(truth, acts, np.random.default_rng(7), rests=False, **kwargs)
    off = fit_data(blind, nominal, method="linear")
    assert off.drift is None
    assert abs(off.stiffness.value - truth.filament.stiffness_n_m2) > 5 * off.stiffness.uncertainty


def test_without_rests_the_stated_drift_is_carried_and_the_interval_holds_the_truth():
    # The record of the drift test above without its rests, its gauge stating 1e-6 N/s of
    # drift (the rate it drifts at: a 1-sigma zero shift, ~1e-4 N at the end).
    nominal, truth, acts, kwargs = _drifting_record()
    blind = synthetic_record(truth, acts, np.random.default_rng(7), rests=False,
                             drift_spec_n_per_s=1e-6, **kwargs)
    assert all(c.zero_sigma_n > 0.0 for c in blind.conditions)
    res = fit_data(blind, nominal, method="linear")
    assert "zero" in res.parameter_names and res.zero is not None
    for est, true in ((res.stiffness, truth.filament.stiffness_n_m2),
                      (res.xi_perp, truth.drag.xi_perp_pa_s)):
        assert abs(est.value - true) < 3 * est.uncertainty
    out = res.to_dict()
    zero = out["parameters"]["gauge_zero_n"]
    assert zero["prior_uncertainty_n"] == max(c.zero_sigma_n for c in blind.conditions)
    assert out["zero"] == ["start zero only, drift not measured"]
    assert any("gauge zero is not measured" in n for n in res.notes)


def test_one_provisional_condition_counts_its_zero_in_the_error_bars():
    # A bag of 'run --record': one condition, no rest, the offset held at 0; the zero's error
    # (here 2 % of the thrust) is what limits the thrust scale, and A's interval must hold.
    nominal = paper_tail()
    truth = TailDescription(Filament(0.2, nominal.filament.stiffness_n_m2 * 1.03),
                            nominal.drag, "truth")
    acts = [(0.435, 1.31)]
    kwargs = {"cycles": 4, "gauge_noise_n": 2e-5, "rest_s": 10.0}
    counted, blind = [], []
    for k in range(12):
        drift = 1e-6 * np.random.default_rng([5, k]).standard_normal()
        data = synthetic_record(truth, acts, np.random.default_rng([6, k]), rests=False,
                                drift_spec_n_per_s=1e-6, drift_n_per_s=drift, **kwargs)
        res = fit_data(data, nominal, method="linear", fit_offset=False)
        counted.append((res.stiffness.value - truth.filament.stiffness_n_m2)
                       / res.stiffness.uncertainty)
        uncounted = dataclasses.replace(data, conditions=tuple(
            dataclasses.replace(c, zero_sigma_n=0.0) for c in data.conditions))
        off = fit_data(uncounted, nominal, method="linear", fit_offset=False)
        blind.append((off.stiffness.value - truth.filament.stiffness_n_m2)
                     / off.stiffness.uncertainty)
        assert res.stiffness.uncertainty > 3 * off.stiffness.uncertainty
    assert max(abs(p) for p in counted) < 3.0
    assert max(abs(p) for p in blind) > 3.0  # the zero left out: intervals that miss


def test_rft_model_error_enters_the_thrust_uncertainty_when_the_wire_is_known():
    from robochlam_nodes.ehd.sbt import paper_wire, rft_model_error

    # a tared gauge (no offset): with a free offset as well, RFT's few-percent error leaves A
    # undetermined by three thrusts (and the fit says so)
    data, nominal = _data(3)
    plain = fit_data(data, nominal, method="linear", fit_offset=False)
    assert any("RFT's own model error" in n and "not counted" in n for n in plain.notes)
    wired = dataclasses.replace(nominal, wire=paper_wire())
    res = fit_data(data, wired, method="linear", fit_offset=False)
    assert any("RFT-vs-SBT map" in n for n in res.notes)
    for c, p in zip(res.conditions, plain.conditions, strict=True):
        rel = rft_model_error(nominal.scene(c.data.amplitude_rad,
                                            c.data.angular_frequency_rad_s), paper_wire())
        assert c.data.model_sigma_n == pytest.approx(rel * abs(c.data.thrust_mean_n))
        assert c.data.thrust_sigma_n == pytest.approx(
            math.hypot(p.data.thrust_sigma_n, c.data.model_sigma_n))
    assert res.stiffness.uncertainty > plain.stiffness.uncertainty
    assert res.to_dict()["conditions"][0]["model_error_n"] == res.conditions[0].data.model_sigma_n


def test_the_methods_own_resolution_enters_the_thrust_and_shape_uncertainties():
    # auto's estimated relative error of its chosen discretization, times the measured thrust,
    # in quadrature with the noise (no wire: no RFT term); the shapes get the periodic
    # resolution's measured error |H_chosen - H_reference| instead of that bound.
    from robochlam_nodes.ehd.methods import choose, entry, predict
    from robochlam_nodes.fit.data import prediction_harmonics

    data, nominal = _data(3)
    res = fit_data(data, nominal, method="auto", tolerance=1e-3)
    assert any("method's own resolution" in n for n in res.notes)
    assert any("shape error measured" in n for n in res.notes)
    for c, raw in zip(res.conditions, data.conditions, strict=True):
        scene = nominal.scene(raw.amplitude_rad, raw.angular_frequency_rad_s)
        name, options, error = choose(scene, 1e-3)
        assert name == "periodic" and 0.0 < error <= 1e-3
        assert c.data.model_sigma_n == pytest.approx(error * abs(raw.thrust_mean_n))
        assert c.data.thrust_sigma_n == pytest.approx(
            math.hypot(raw.thrust_sigma_n, c.data.model_sigma_n))
        assert c.data.shapes is not None and raw.shapes is not None
        s_m = raw.shapes.s_m
        ref = predict(scene, method="periodic", tolerance=1e-6)
        h_ref = prediction_harmonics(ref, s_m)
        dh = np.abs(prediction_harmonics(entry(name)(scene, **options), s_m) - h_ref)
        # measured, and well inside the bound (seen: 10-25x)
        assert np.all(dh < 0.3 * error * np.abs(raw.shapes.value_m))
        expected = np.maximum(dh, ref.error_estimate * np.abs(h_ref))
        for part in ("sigma_re_m", "sigma_im_m"):
            np.testing.assert_allclose(getattr(c.data.shapes, part), np.hypot(
                getattr(raw.shapes, part), expected), rtol=1e-9)
    # A method without an estimate asked by name adds nothing.
    plain = fit_data(data, nominal, method="linear")
    assert all(c.data.model_sigma_n == 0.0 for c in plain.conditions)


def test_a_tail_description_with_viscosity_and_diameter_knows_its_wire(tmp_path):
    from robochlam_nodes.analysis.tail import load_tail_description

    path = tmp_path / "tail.yaml"
    path.write_text("length_m: 0.2\nstiffness_n_m2: 6.1e-4\nviscosity_pa_s: 3.18\n"
                    "diameter_m: 5.0e-4\nwall_distance_m: 0.045\n")
    wire = load_tail_description(path).wire
    assert wire is not None and (wire.viscosity_pa_s, wire.diameter_m) == (3.18, 5e-4)
    assert wire.wall_distance_m == 0.045
    assert load_tail_description(_tail_yaml(tmp_path / "t2.yaml", paper_tail())).wire is None
