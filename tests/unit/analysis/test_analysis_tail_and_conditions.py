"""Tail description files, and steady conditions from Actuation samples or the base angle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robochlam_nodes.analysis.conditions import (
    conditions_from_actuation,
    conditions_from_base_angle,
)
from robochlam_nodes.analysis.errors import TailDescriptionError
from robochlam_nodes.analysis.tail import load_tail_description, paper_tail, tail_from_mapping
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament
from robochlam_nodes.rig.actuation import yoke_harmonics


def test_tail_from_stiffness_and_drag_coefficients():
    tail = tail_from_mapping({"length_m": 0.2, "stiffness_n_m2": 6.1e-4, "xi_perp_pa_s": 6.82,
                              "xi_par_pa_s": 3.47})
    assert tail.filament == Filament(0.2, 6.1e-4) and tail.drag == Drag(6.82, 3.47)
    assert not tail.is_default


def test_tail_from_geometry_uses_the_ehd_constructors():
    tail = tail_from_mapping({"length_m": 0.2, "youngs_modulus_pa": 2e11, "diameter_m": 0.5e-3,
                              "viscosity_pa_s": 3.18, "wall_distance_m": 0.045})
    assert tail.filament == Filament.from_youngs_modulus(0.2, 2e11, 0.5e-3)
    assert tail.drag == Drag.near_wall(3.18, 0.5e-3, 0.045)
    free = tail_from_mapping({"length_m": 0.2, "stiffness_n_m2": 6.1e-4, "viscosity_pa_s": 3.18,
                              "diameter_m": 0.5e-3})
    assert free.drag == Drag.free_space(3.18, 0.5e-3, 0.2)


def test_tail_file_is_read(tmp_path):
    path = tmp_path / "tail.yaml"
    path.write_text("length_m: 0.3\nstiffness_n_m2: 1.3e-3\nxi_perp_pa_s: 7\nxi_par_pa_s: 3.5\n")
    tail = load_tail_description(path)
    assert tail.filament.length_m == 0.3 and tail.source == str(path)
    assert tail.to_dict()["xi_par_pa_s"] == 3.5


@pytest.mark.parametrize(
    "data, match",
    [
        ({"stiffness_n_m2": 1e-3, "xi_perp_pa_s": 6, "xi_par_pa_s": 3}, "length_m is required"),
        ({"length_m": 0.2, "xi_perp_pa_s": 6, "xi_par_pa_s": 3}, "stiffness_n_m2, or"),
        ({"length_m": 0.2, "stiffness_n_m2": 1e-3}, "xi_perp_pa_s and xi_par_pa_s, or"),
        ({"length_m": 0.2, "stiffness_n_m2": 1e-3, "youngs_modulus_pa": 2e11, "diameter_m": 1e-3,
          "xi_perp_pa_s": 6, "xi_par_pa_s": 3}, "not both"),
        ({"length_m": -0.2, "stiffness_n_m2": 1e-3, "xi_perp_pa_s": 6, "xi_par_pa_s": 3},
         "length_m must be a finite number > 0"),
        ({"length_m": "long", "stiffness_n_m2": 1e-3, "xi_perp_pa_s": 6, "xi_par_pa_s": 3},
         "length_m must be a number"),
        ({"length_m": 0.2, "stiffness_n_m2": 1e-3, "xi_perp_pa_s": 3, "xi_par_pa_s": 6},
         "xi_par_pa_s must be < xi_perp_pa_s"),
        ({"length_m": 0.2, "colour": "red"}, "unknown keys colour"),
    ],
)
def test_inconsistent_tail_descriptions_are_refused(data, match):
    with pytest.raises(TailDescriptionError, match=match):
        tail_from_mapping(data, "tail.yaml")


def test_unreadable_tail_files_are_refused(tmp_path):
    with pytest.raises(TailDescriptionError, match="cannot read"):
        load_tail_description(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("length_m: [0.2\n")
    with pytest.raises(TailDescriptionError, match="not valid YAML"):
        load_tail_description(bad)
    listed = tmp_path / "list.yaml"
    listed.write_text("- 0.2\n")
    with pytest.raises(TailDescriptionError, match="mapping"):
        load_tail_description(listed)
    assert issubclass(TailDescriptionError, ValueError)


def test_paper_tail_reproduces_the_paper_dimensionless_lengths():
    tail = paper_tail()
    assert tail.is_default
    ells = [tail.scene(0.435, w).dimensionless_length for w in (0.50, 1.31, 5.24)]
    assert [round(x, 2) for x in ells] == [1.73, 2.20, 3.11]


def actuation_samples():
    """Idle 1 s, ramp 2 s, run at omega 1 for 20 s, run at omega 2 for 10 s, stop."""
    rows = []
    t = np.arange(0.0, 35.0, 0.05)
    phase = 0.0
    for k, tt in enumerate(t):
        if tt < 1.0:
            omega, state = 1.0, 0
        elif tt < 3.0:
            omega, state = 1.0, 1
        elif tt < 23.0:
            omega, state = 1.0, 2
        elif tt < 33.0:
            omega, state = 2.0, 2
        else:
            omega, state = 2.0, 3
        if k:
            phase = (phase + omega * 0.05) % (2 * math.pi)
        rows.append((tt, 0.435, omega, phase, state))
    return [np.array(c) for c in zip(*rows, strict=True)]


def test_conditions_from_actuation_split_on_frequency_and_state():
    conds = conditions_from_actuation(*actuation_samples())
    assert [c.angular_frequency_rad_s for c in conds] == [1.0, 2.0]
    # a condition starts at the sample before its first one (the change lies between them)
    assert conds[0].t_start_s == pytest.approx(2.95) and conds[0].t_end_s == pytest.approx(22.95)
    assert conds[1].t_start_s == pytest.approx(22.95) and conds[1].t_end_s == pytest.approx(32.95)
    assert all(c.source == "actuation" for c in conds)
    t = np.array([5.0, 5.025])
    np.testing.assert_allclose(conds[0].phase_at(t), np.interp(t, conds[0].phase_t_s,
                                                                np.unwrap(conds[0].phase_rad)) %
                               (2 * math.pi))


def test_conditions_from_base_angle_fit_amplitude_frequency_and_phase(rng):
    t = np.arange(0.0, 80.0, 0.01)
    omega1, omega2 = 1.31, 3.0
    angle = np.zeros_like(t)
    ramp = (t >= 2.0) & (t < 6.0)  # amplitude ramps up, a transient
    angle[ramp] = 0.435 * (t[ramp] - 2.0) / 4.0 * np.sin(omega1 * (t[ramp] - 2.0))
    run1 = (t >= 6.0) & (t < 2.0 + 8 * 2 * math.pi / omega1)  # stops at a zero crossing
    angle[run1] = 0.435 * np.sin(omega1 * (t[run1] - 2.0))
    run2 = (t >= 50.0) & (t < 78.0)
    angle[run2] = 0.814 * np.sin(omega2 * (t[run2] - 50.0) + 0.3)
    angle += rng.normal(0.0, 2e-3, t.size)
    conds = conditions_from_base_angle(t, angle)
    assert len(conds) == 2
    first, second = conds
    assert first.angular_frequency_rad_s == pytest.approx(omega1, rel=1e-4)
    assert first.amplitude_rad == pytest.approx(0.435, rel=2e-3)
    assert first.t_start_s >= 6.0 - 1e-9  # the ramp is not part of the steady condition
    assert second.angular_frequency_rad_s == pytest.approx(omega2, rel=1e-4)
    assert second.amplitude_rad == pytest.approx(0.814, rel=2e-3)
    assert first.fit_rms_rad == pytest.approx(2e-3, rel=0.1)
    # the fitted phase is that of the base angle a0 sin(phase)
    sel = (t > 55.0) & (t < 60.0)
    expected = np.mod(omega2 * (t[sel] - 50.0) + 0.3, 2 * math.pi)
    got = second.phase_at(t[sel])
    assert np.max(np.abs(np.angle(np.exp(1j * (got - expected))))) < 5e-3


def test_no_conditions_in_a_still_signal(rng):
    t = np.arange(0.0, 20.0, 0.01)
    assert conditions_from_base_angle(t, rng.normal(0.0, 1e-3, t.size)) == []


def test_a_condition_carries_the_yoke_harmonics_its_actuation_reported():
    columns = actuation_samples()
    yoke = tuple(yoke_harmonics(0.435, 5))
    conds = conditions_from_actuation(*columns, harmonics=[yoke] * columns[0].size)
    act = conds[0].actuation()
    assert act.amplitude_rad == pytest.approx(2 * math.tan(0.435 / 2), rel=1e-9)
    assert len(act.odd_harmonics_rad) == 2  # k = 3, 5
    exact = Actuation.scotch_yoke(0.435, 1.0)
    assert act.odd_harmonics_rad[0] == pytest.approx(exact.odd_harmonics_rad[0], rel=1e-6)
    # Without harmonics (an older bag, a sinusoidal drive): the sinusoid of the amplitude.
    plain = conditions_from_actuation(*columns)[0].actuation()
    assert plain.is_sinusoidal and plain.amplitude_rad == 0.435
