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
from robochlam_nodes.fit.synthetic import synthetic_data
from robochlam_nodes.fit.virtual_bag import write_rig_bag

RIG_CONDITIONS = [(0.435, 1.8), (0.435, 3.2), (0.435, 5.24)]


@pytest.fixture(scope="module")
def rig_bag(tmp_path_factory):
    """Virtual rig: true tail 3 % stiffer, oil 5 % less viscous (drag 5 % lower), gauge offset."""
    path = tmp_path_factory.mktemp("rig") / "bag"
    old = np.seterr(divide="raise", over="raise", invalid="raise", under="ignore")
    try:
        cfg = write_rig_bag(path, paper_scene(), RIG_CONDITIONS, 6, np.random.default_rng(1))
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
    data = read_bag(path, nominal.filament.length_m)
    assert len(data.conditions) == 3
    assert all(c.shapes is not None and c.cycles >= 2 for c in data.conditions)
    result = fit_data(data, nominal)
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
    code = cli.main(["fit", str(path), "--tail", str(tail), "--json", "--figure", str(figure)])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s"):
        entry = out["parameters"][key]
        assert entry["value"] > 0 and entry["uncertainty"] > 0
    assert out["method"] == "periodic" and isinstance(out["notes"], list)
    assert [round(c["omega"], 3) for c in out["conditions"]] == [1.8, 3.2, 5.24]
    for c in out["conditions"]:
        assert {"omega", "a0", "fitted_calL", "residuals"} <= set(c)
    assert figure.stat().st_size > 10_000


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
    assert out["parameters"]["gauge_offset_n"] == {"value": 0.0, "uncertainty": 0.0}
    assert "gauge offset fixed at 0 (not fitted)" in out["notes"]
    assert len(out["conditions"]) == 1
    # The truth (3 % stiffer, 5 % less drag than nominal) within 1 % (seen: 0.2 % and 0.02 %).
    p = out["parameters"]
    assert p["stiffness_n_m2"]["value"] == pytest.approx(cfg.filament.stiffness_n_m2, rel=0.01)
    assert p["xi_perp_pa_s"]["value"] == pytest.approx(cfg.drag.xi_perp_pa_s, rel=0.01)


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
