"""Scene records: validation, drag formulas and the paper scene."""

from __future__ import annotations

import dataclasses
import math

import pytest

from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import (
    Actuation,
    Drag,
    Filament,
    Scene,
    omega_for_dimensionless_length,
    paper_scene,
)

PAPER_OMEGAS = (0.50, 1.31, 5.24)
PAPER_CALL = (1.73, 2.20, 3.11)


@pytest.mark.parametrize(("omega", "expected"), list(zip(PAPER_OMEGAS, PAPER_CALL, strict=True)))
def test_paper_scene_reproduces_quoted_dimensionless_lengths(omega, expected):
    # The paper quotes two decimals: a rounding tolerance of 0.005.
    scene = paper_scene(omega)
    assert scene.dimensionless_length == pytest.approx(expected, abs=0.005)
    assert scene.drag.difference_pa_s == pytest.approx(3.35, abs=1e-12)
    assert scene.drag.xi_perp_pa_s == pytest.approx(6.82)


@pytest.mark.parametrize(("omega", "expected"), list(zip(PAPER_OMEGAS, PAPER_CALL, strict=True)))
def test_near_wall_drag_at_4p5_cm_gives_paper_values(omega, expected):
    # 0.5 mm wire, 3.18 Pa s, h = 4.5 cm: xi_perp = 6.79 Pa s, difference 3.39 Pa s (1.3 % above
    # the paper's 3.35), calL equal to the quoted ones within their rounding (0.005).
    drag = Drag.near_wall(3.18, 0.5e-3, 0.045)
    assert drag.xi_perp_pa_s == pytest.approx(6.789, abs=1e-3)
    assert drag.xi_par_pa_s == pytest.approx(drag.xi_perp_pa_s / 2.0)
    assert drag.difference_pa_s == pytest.approx(3.35, rel=0.015)
    scene = dataclasses.replace(paper_scene(omega), drag=drag)
    assert scene.dimensionless_length == pytest.approx(expected, abs=0.005)


def test_strict_half_ratio_with_quoted_difference_misses_rounding_slightly():
    # xi_par = xi_perp / 2 with xi_perp - xi_par = 3.35 needs xi_perp = 6.70: calL 1.72/2.19/3.10.
    drag = Drag(6.70, 3.35)
    got = [dataclasses.replace(paper_scene(w), drag=drag).dimensionless_length
           for w in PAPER_OMEGAS]
    for value, quoted in zip(got, PAPER_CALL, strict=True):
        assert value == pytest.approx(quoted, rel=0.006)
        assert abs(value - quoted) > 0.005


def test_free_space_cox_drag_difference_is_about_40_percent_below_wall_value():
    drag = Drag.free_space(3.18, 0.5e-3, 0.20)
    log = math.log(0.20 / 0.25e-3)
    assert drag.xi_perp_pa_s == pytest.approx(4 * math.pi * 3.18 / (log + 0.193), rel=1e-12)
    assert drag.xi_par_pa_s == pytest.approx(2 * math.pi * 3.18 / (log - 0.807), rel=1e-12)
    # The paper: the wall-corrected difference 3.35 is "about 40 % greater" (here 39 %).
    assert 3.35 / drag.difference_pa_s == pytest.approx(1.40, abs=0.03)


def test_youngs_modulus_of_steel_gives_paper_stiffness():
    fil = Filament.from_youngs_modulus(0.20, 2.0e11, 0.5e-3)
    assert fil.stiffness_n_m2 == pytest.approx(6.1e-4, rel=0.01)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: Filament(-0.2, 6.1e-4), "length_m"),
        (lambda: Filament(0.2, 0.0), "stiffness_n_m2"),
        (lambda: Filament(float("nan"), 6.1e-4), "length_m"),
        (lambda: Drag(float("nan"), 3.0), "xi_perp_pa_s"),
        (lambda: Drag(6.8, -1.0), "xi_par_pa_s"),
        (lambda: Actuation(0.0, 1.31), "amplitude_rad"),
        (lambda: Actuation(4.0, 1.31), "amplitude_rad"),
        (lambda: Actuation(0.4, float("inf")), "angular_frequency_rad_s"),
        (lambda: Actuation(0.4, 1.31, float("nan")), "phase_rad"),
        (lambda: Drag.near_wall(3.18, 0.5e-3, 1e-4), "wall_distance_m"),
        (lambda: Drag.free_space(3.18, 0.5e-3, 1e-3), "length_m"),
        (lambda: Filament.from_youngs_modulus(0.2, 2e11, 0.0), "diameter_m"),
    ],
)
def test_non_physical_values_are_rejected_naming_field_and_range(build, field):
    with pytest.raises(ValueError, match=field) as info:
        build()
    assert any(word in str(info.value) for word in (">", "<", "in (", "finite"))


def test_xi_par_not_below_xi_perp_must_be_stated():
    with pytest.raises(ValueError, match="allow_xi_par_ge_xi_perp"):
        Drag(3.0, 3.0)
    drag = Drag(3.0, 4.0, allow_xi_par_ge_xi_perp=True)
    scene = Scene(paper_scene().filament, drag, Actuation(0.4, 1.31))
    assert scene.force_scale_n < 0.0
    iso = Scene(paper_scene().filament, Drag(3.0, 3.0, True), Actuation(0.4, 1.31))
    with pytest.raises(ModelError, match="isotropic"):
        iso.dimensionless_force(1.0)


def test_scene_scales_follow_their_definitions():
    scene = paper_scene(1.31, 0.814)
    lw = (6.1e-4 / (1.31 * 6.82)) ** 0.25
    assert scene.penetration_length_m == pytest.approx(lw, rel=1e-14)
    assert scene.dimensionless_length == pytest.approx(0.20 / lw, rel=1e-14)
    assert scene.force_scale_n == pytest.approx(0.814**2 * lw**2 * 3.35 * 1.31, rel=1e-12)
    assert scene.dimensionless_force(2 * scene.force_scale_n) == pytest.approx(2.0)


def test_with_actuation_replaces_only_named_fields_and_revalidates():
    scene = paper_scene(1.31, 0.435)
    other = scene.with_actuation(angular_frequency_rad_s=5.24)
    assert other.actuation == Actuation(0.435, 5.24)
    assert other.filament == scene.filament and other.drag == scene.drag
    with pytest.raises(ValueError, match="amplitude_rad"):
        scene.with_actuation(amplitude_rad=-1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.drag.xi_perp_pa_s = 1.0  # type: ignore[misc]


def test_omega_for_dimensionless_length_inverts_the_scene_definition():
    scene = paper_scene(1.31)
    w = omega_for_dimensionless_length(scene.dimensionless_length, scene.filament, scene.drag)
    assert w == pytest.approx(1.31, rel=1e-12)
