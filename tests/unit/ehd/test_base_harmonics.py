"""A base angle with odd harmonics (the Scotch yoke's): series, superposed linear theory,
the periodic and time-stepping solvers, and the methods that refuse it."""

import dataclasses
import math

import numpy as np
import pytest

from robochlam_nodes.ehd import linear, nonlinear, periodic
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.scene import Actuation, paper_scene

THETA = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)


def _yoke(omega=1.31, peak=0.435):
    return dataclasses.replace(paper_scene(omega, peak),
                               actuation=Actuation.scotch_yoke(peak, omega))


@pytest.mark.parametrize("peak", [0.05, 0.435, 0.814, 1.3])
def test_the_yoke_series_is_the_atan_law_to_1e_10_rad(peak):
    act = Actuation.scotch_yoke(peak, 1.0)
    exact = np.arctan(math.tan(peak) * np.sin(THETA))
    assert np.max(np.abs(act.base_angle(THETA) - exact)) < 1e-9
    assert math.isclose(act.amplitude_rad, 2.0 * math.tan(peak / 2.0), rel_tol=1e-15)
    assert act.amplitude_rad > peak  # a flatter top: a larger fundamental than the peak


def test_harmonics_as_large_as_the_fundamental_are_refused_and_an_amplitude_scales_them():
    with pytest.raises(ValueError, match="smaller than the fundamental"):
        Actuation(0.1, 1.0, 0.0, (0.1,))
    with pytest.raises(ValueError, match="finite"):
        Actuation(0.1, 1.0, 0.0, (math.nan,))
    scene = _yoke()
    half = scene.with_actuation(amplitude_rad=scene.actuation.amplitude_rad / 2.0)
    assert np.allclose(half.actuation.base_angle(THETA), scene.actuation.base_angle(THETA) / 2.0,
                       rtol=0.0, atol=1e-15)
    assert Actuation(0.2, 1.0, 0.0, (0.0, 0.0)).is_sinusoidal  # trailing zeros dropped


@pytest.mark.parametrize("omega", [0.5, 1.31, 5.24, 40.0])
def test_superposed_linear_theory_reproduces_the_closed_form_of_a_sinusoid(omega):
    scene = paper_scene(omega, 0.435)
    force, s, x, y = linear._superposed(scene, THETA, 101)
    assert s[0] == 0.0 and s[-1] == scene.filament.length_m
    _, x_ref, y_ref = linear.shapes(scene, THETA, 101)
    ref = linear.instantaneous_thrust(scene, THETA)
    assert np.max(np.abs(force - ref)) <= 1e-12 * np.max(np.abs(ref))
    assert np.max(np.abs(x - x_ref)) < 1e-15 and np.max(np.abs(y - y_ref)) < 1e-15


def test_linear_mean_thrust_of_the_yoke_is_the_sum_over_harmonics_and_its_series_agrees():
    scene = _yoke()
    pred = predict(scene, "linear")
    by_harmonic = [
        part.force_scale_n * float(linear.universal_force(part.dimensionless_length))
        for _, part in linear.harmonic_scenes(scene)
    ]
    assert math.isclose(pred.mean_force_n, math.fsum(by_harmonic), rel_tol=1e-15)
    # The instantaneous series (quadrature of the drag) has the analytic mean.
    assert math.isclose(float(np.mean(pred.force_n)), pred.mean_force_n, rel_tol=1e-12)
    sine = linear.mean_thrust(paper_scene(1.31, 0.435))
    # Fundamental 2 tan(a/2) = 1.0146 a: (1.0146)^2 = +3.0 %, the 3rd harmonic +0.3 %.
    assert 1.030 < pred.mean_force_n / sine < 1.035
    assert "superposed over the base angle's harmonics" in pred.message


def test_time_stepping_with_the_yoke_tends_to_the_superposed_linear_theory_at_small_slopes():
    scene = _yoke(peak=0.02)
    lin = predict(scene, "linear")
    sol = nonlinear.solve_periodic(scene, 25, 256)
    # The nonlinear correction is O(a0^2) = 4e-4 of the mean.
    assert math.isclose(sol.mean_force_n, lin.mean_force_n, rel_tol=2e-3)
    inst = linear.instantaneous_thrust(scene, sol.phases_rad)
    assert np.max(np.abs(sol.thrust_base_n - inst)) < 5e-3 * np.max(np.abs(inst))


def test_periodic_orbit_and_time_stepping_agree_on_the_yoke_and_differ_from_the_sinusoid():
    sine, yoke = paper_scene(1.31, 0.435), _yoke()
    orbit = periodic.solve(yoke, 33, 16).mean_force_n
    stepped = nonlinear.solve_periodic(yoke, 33, 256).mean_force_n
    assert math.isclose(orbit, stepped, rel_tol=1e-5)  # measured 4e-8
    ratio = orbit / periodic.solve(sine, 33, 16).mean_force_n
    assert 1.028 < ratio < 1.034  # measured +3.11 %


def test_periodic_raises_its_phases_to_carry_the_harmonics():
    pred = predict(_yoke(), "periodic", n_points=17, n_harmonics=2)
    assert "K raised to 8" in pred.message
    assert math.isclose(pred.mean_force_n, predict(_yoke(), "periodic", n_points=17,
                                                   n_harmonics=16).mean_force_n, rel_tol=1e-6)


@pytest.mark.parametrize("method", ["sbt", "linear-fd"])
def test_methods_for_a_sinusoid_only_refuse_the_yoke_with_the_reason(method):
    with pytest.raises(ModelError, match="needs a sinusoidal base angle"):
        predict(_yoke(), method)


def test_auto_picks_a_method_that_solves_the_harmonics():
    pred = predict(_yoke(), "auto")
    assert pred.method in ("linear", "periodic", "nonlinear") and pred.converged
    ref = periodic.solve(_yoke(), 33, 16).mean_force_n
    assert abs(pred.mean_force_n / ref - 1.0) <= max(pred.error_estimate, 1e-6)
