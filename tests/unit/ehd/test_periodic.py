"""The periodic-orbit solver against the time-stepping solver, the linear limit, and itself."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robochlam_nodes.ehd import linear, methods, nonlinear, periodic
from robochlam_nodes.ehd.accuracy import scene_at
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import paper_scene


def test_antiperiodic_derivative_is_exact_for_odd_harmonics():
    d = periodic.antiperiodic_derivative(8)
    theta = math.pi * np.arange(8) / 8
    for k in (1, 3, 5, 7):
        f = np.sin(k * theta) + 0.3 * np.cos(k * theta)
        df = k * np.cos(k * theta) - 0.3 * k * np.sin(k * theta)
        assert np.max(np.abs(d @ f - df)) < 1e-12 * k
    with pytest.raises(ValueError, match="even"):
        periodic.antiperiodic_derivative(7)


def test_batched_jacobian_is_the_kernel_jacobian():
    scene = paper_scene(1.31, 0.814)
    sol = periodic.solve(scene, 17, 8)
    prob = periodic._Problem.get(17, 8, sol.orbit.par_over_perp)
    y = sol.orbit.state + 0.01 * np.random.default_rng(1).standard_normal(sol.orbit.state.shape)
    jac = prob.local_jacobians(y)
    scale = np.max(np.abs(prob.kernel.grid.d4))
    for k in range(8):
        assert np.max(np.abs(jac[k] - prob.kernel.jacobian(y[k]))) <= 1e-14 * scale


@pytest.mark.slow
@pytest.mark.parametrize("omega", [0.50, 1.31, 5.24])
def test_periodic_orbit_equals_the_time_stepped_steady_state(omega):
    # The paper's scenes at the larger amplitude: mean force within 2e-6 (measured 5e-7), the
    # instantaneous thrust and the shapes within 1e-4 of their peaks.
    scene = paper_scene(omega, 0.814)
    orbit = periodic.solve(scene, 25, 16)
    stepped = nonlinear.solve_periodic(scene, 25, 128, periodic_tolerance=1e-9)
    assert orbit.mean_force_n == pytest.approx(stepped.mean_force_n, rel=2e-6)
    # Same phases: the stepped run has 128 samples per period, the orbit 32.
    step = 128 // orbit.phases_rad.size
    peak = np.max(np.abs(stepped.thrust_base_n))
    assert np.max(np.abs(orbit.thrust_base_n - stepped.thrust_base_n[::step])) < 1e-4 * peak
    assert np.max(np.abs(orbit.y_m - stepped.y_m[::step])) < 1e-4 * scene.filament.length_m
    # The two independent force forms agree.
    assert np.mean(orbit.thrust_drag_n) == pytest.approx(orbit.mean_force_n, rel=1e-6)


@pytest.mark.parametrize("omega", [0.50, 1.31, 5.24])
def test_small_amplitude_orbit_is_the_linear_solution(omega):
    # a0 = 0.01: nonlinear corrections are O(a0^2) = 1e-4 relative.
    scene = paper_scene(omega, 0.01)
    sol = periodic.solve(scene, 21, 8)
    assert sol.mean_force_n == pytest.approx(linear.mean_thrust(scene), rel=3e-4)
    full = linear.instantaneous_thrust(scene, sol.phases_rad)
    assert np.max(np.abs(sol.thrust_base_n - full)) < 3e-4 * np.max(np.abs(full))


def test_orbit_has_the_half_wave_symmetry():
    sol = periodic.solve(paper_scene(1.31, 0.814), 17, 8)
    k = sol.phases_rad.size // 2
    assert np.allclose(sol.y_m[k:], -sol.y_m[:k], atol=1e-12)
    assert np.allclose(sol.thrust_base_n[k:], sol.thrust_base_n[:k], rtol=1e-12, atol=0.0)


@pytest.mark.slow
def test_convergence_is_geometric_in_harmonics_and_nodes():
    scene = scene_at(0.814, 3.11)
    ref = periodic.solve(scene, 33, 32).mean_force_n
    time_err = [abs(periodic.solve(scene, 33, k).mean_force_n / ref - 1) for k in (2, 4, 6)]
    space_err = [abs(periodic.solve(scene, n, 32).mean_force_n / ref - 1) for n in (11, 15, 19)]
    # Measured: K = 2 -> 6 gains about 3 decades; n = 11 -> 19 about 3.
    assert time_err[0] > 30 * time_err[1] > 0 and time_err[2] < 1e-6
    assert space_err[0] > 10 * space_err[1] > 10 * space_err[2]
    assert space_err[2] < 2e-5


def test_continuation_from_a_neighbour_converges_faster_to_the_same_orbit():
    first = periodic.solve(scene_at(0.814, 2.2), 17, 8)
    target = scene_at(0.814, 2.25)
    cold = periodic.solve(target, 17, 8)
    warm = periodic.solve(target, 17, 8, initial=first.orbit)
    assert warm.newton_iterations < cold.newton_iterations
    assert warm.mean_force_n == pytest.approx(cold.mean_force_n, rel=1e-9)


def test_force_curve_by_continuation_matches_single_solves():
    ells = np.linspace(1.0, 4.0, 7)
    scene = paper_scene(1.31, 0.814)
    curve = periodic.dimensionless_force_curve(scene, ells, 17, 8)
    for ell, value in zip(ells[::3], curve[::3], strict=True):
        one = scene_at(0.814, float(ell), scene)
        expected = one.dimensionless_force(periodic.solve(one, 17, 8).mean_force_n)
        assert value == pytest.approx(expected, rel=1e-8)
    # The nonlinear curve lies below the universal linear one near its maximum.
    assert np.all(curve[1:5] < linear.universal_force(ells[1:5]))


def test_wrong_resolution_and_guess_are_rejected():
    scene = paper_scene()
    with pytest.raises(ValueError, match="n_phases"):
        periodic.solve(scene, 17, 5)
    with pytest.raises(ValueError, match="n_points"):
        periodic.solve(scene, 4, 8)
    with pytest.raises(ValueError, match="initial state"):
        periodic.solve(scene, 17, 8, initial=np.zeros((3, 3)))


def test_periodic_method_in_the_registry_reports_its_resolution_and_error():
    pred = methods.predict(paper_scene(1.31, 0.814), method="periodic", tolerance=1e-4)
    assert pred.method == "periodic" and pred.converged
    assert 0.0 <= pred.error_estimate <= 1e-4
    assert "from the accuracy map" in pred.message
    ref = nonlinear.solve_periodic(paper_scene(1.31, 0.814), 25, 128, periodic_tolerance=1e-9)
    assert pred.mean_force_n == pytest.approx(ref.mean_force_n, rel=1e-4)
    assert pred.phases_rad.size >= 64 and pred.s_m.size == 101


def test_a_bare_function_entry_is_a_named_method_only(monkeypatch):
    # The pre-registry style ("name": function) keeps working: callable by name, never auto.
    def bare(scene, on_step=None, **options):
        return dataclasses.replace(linear.solve(scene, n_points=11, n_phases=8), method="bare")

    monkeypatch.setitem(methods.METHODS, "bare", bare)
    assert methods.predict(paper_scene(), method="bare").method == "bare"
    assert methods.choose(paper_scene(1.31, 0.814))[0] != "bare"


def test_auto_skips_a_method_whose_needs_the_scene_lacks(monkeypatch):
    calls = []

    def estimate(scene, tol):
        calls.append(scene)
        return methods.Candidate({}, 0.0, 0.0)

    entry = methods.Method(methods.entry("linear").function, needs=("wall",), estimate=estimate)
    monkeypatch.setitem(methods.METHODS, "walled", entry)
    assert methods.choose(paper_scene(1.31, 0.814))[0] != "walled"
    assert calls == []
    with pytest.raises(ModelError, match="needs wall"):
        methods.predict(paper_scene(), method="walled")


@pytest.mark.slow
def test_periodic_resolution_is_the_cheapest_measured_one_within_tolerance():
    from robochlam_nodes.ehd import accuracy

    table = accuracy.AccuracyMap.load()
    for tol in (1e-2, 1e-3, 1e-4):
        n, k, err, cost = table.periodic_resolution(tol, 0.814, 2.2)
        assert err <= tol and cost > 0.0
        assert table.periodic_error(n, k, 0.814, 2.2) == pytest.approx(err)
        # The measured error of that resolution is within the tolerance (reference N=33, K=16).
        scene = scene_at(0.814, 2.2)
        ref = periodic.solve(scene, 33, 16).mean_force_n
        assert abs(periodic.solve(scene, n, k).mean_force_n / ref - 1.0) <= tol
    # Below the table's coarsest entries no claim is made.
    assert table.periodic_error(4, 2, 0.814, 2.2) == 1.0


def test_a_malformed_periodic_section_is_refused():
    import json

    from robochlam_nodes.ehd import accuracy

    data = json.loads(accuracy.DATA_FILE.read_text())
    data["periodic"]["cost_s"] = data["periodic"]["cost_s"][:-1]
    with pytest.raises(ModelError, match="periodic"):
        accuracy.AccuracyMap(data)
