"""Finite-difference time stepping of the small-slope equation: convergence and stability."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from robochlam_nodes.ehd import linear, linear_fd
from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.scene import Drag, paper_scene


def _order(errors):
    errors = np.asarray(errors)
    return np.log2(errors[:-1] / errors[1:])


def _shape_error(pred, scene):
    _, _, y_exact = linear.shapes(scene, pred.phases_rad, pred.s_m.size)
    return float(np.max(np.abs(pred.y_m - y_exact)))


def test_linear_fd_converges_second_order_in_space():
    # Crank-Nicolson with 1024 steps per period: time error (1.4e-6) << space error.
    scene = paper_scene(1.31)
    exact = linear.universal_force(scene.dimensionless_length)
    force_err, shape_err = [], []
    for n in (50, 100, 200):
        pred = linear_fd.solve(scene, n_points=n, steps_per_period=1024, n_phases=32)
        force_err.append(abs(pred.dimensionless_force - exact) / exact)
        shape_err.append(_shape_error(pred, scene))
    assert force_err[-1] < 1e-4
    assert np.all((_order(force_err) > 1.8) & (_order(force_err) < 2.2)), force_err
    assert np.all((_order(shape_err) > 1.8) & (_order(shape_err) < 2.2)), shape_err


def test_semidiscrete_solution_has_same_spatial_error_as_stepping():
    scene = paper_scene(0.50)
    exact = linear.mean_thrust(scene)
    errs = [abs(linear_fd.semidiscrete_periodic(scene, n).mean_force_n - exact) / exact
            for n in (50, 100, 200)]
    assert np.all((_order(errs) > 1.8) & (_order(errs) < 2.2)), errs


@pytest.mark.parametrize("scheme", ["crank-nicolson", "bdf2"])
def test_linear_fd_converges_second_order_in_time(scheme):
    # Reference: the same spatial grid solved exactly in time, so only the time error remains.
    scene = paper_scene(1.31)
    ref = linear_fd.semidiscrete_periodic(scene, 50, n_phases=16)
    force_err, shape_err = [], []
    for k in (64, 128, 256):
        pred = linear_fd.solve(scene, n_points=50, steps_per_period=k, scheme=scheme, n_phases=16)
        force_err.append(abs(pred.mean_force_n - ref.mean_force_n) / ref.mean_force_n)
        shape_err.append(float(np.max(np.abs(pred.y_m - ref.y_m))))
    assert np.all((_order(shape_err) > 1.8) & (_order(shape_err) < 2.2)), shape_err
    if scheme == "crank-nicolson":
        # (BDF2's mean force is pre-asymptotic at these steps: orders 1.0-1.9.)
        assert np.all((_order(force_err) > 1.8) & (_order(force_err) < 2.2)), force_err


def test_explicit_limit_follows_h4_scaling():
    scene = paper_scene(1.31)
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    for n in (25, 50):
        h = scene.filament.length_m / (n - 1)
        # Interior symbol max 16 / h^4: dt_max = 2 h^4 / (16 K), boundary rows shift it < 2 %.
        assert linear_fd.explicit_stability_limit(scene, n) == pytest.approx(
            h**4 / (8 * k), rel=0.02
        )


def test_explicit_step_unstable_just_above_limit_and_stable_below():
    scene = paper_scene(1.31)
    limit = linear_fd.explicit_stability_limit(scene, 20)
    below = linear_fd.simulate(scene, 20, 0.95 * limit, 3000, scheme="explicit-euler")
    assert np.all(np.isfinite(below.y_m))
    assert np.max(np.abs(below.y_m)) < 0.01 * scene.filament.length_m
    with pytest.raises(ConvergenceError, match="diverged"):
        linear_fd.simulate(scene, 20, 1.05 * limit, 3000, scheme="explicit-euler")
    assert linear_fd.amplification_radius(scene, 20, 1.05 * limit, "explicit-euler") > 1.09
    assert linear_fd.amplification_radius(scene, 20, 0.95 * limit, "explicit-euler") <= 1.0


@pytest.mark.parametrize("scheme", ["crank-nicolson", "bdf2"])
def test_implicit_schemes_stable_far_beyond_explicit_limit(scheme):
    scene = paper_scene(1.31)
    limit = linear_fd.explicit_stability_limit(scene, 30)
    assert linear_fd.amplification_radius(scene, 30, 1e5 * limit, scheme) <= 1.0
    hist = linear_fd.simulate(scene, 30, 1e5 * limit, 200, scheme=scheme)
    assert np.max(np.abs(hist.y_m)) < scene.actuation.amplitude_rad * scene.filament.length_m


def test_solve_refuses_explicit_step_beyond_limit():
    with pytest.raises(ConvergenceError, match="unstable"):
        linear_fd.solve(paper_scene(1.31), n_points=30, steps_per_period=64,
                        scheme="explicit-euler")


def test_transient_from_rest_decays_onto_periodic_orbit():
    # Slowest mode decays as exp(-2 pi (1.875 / calL)^4) = 0.037 per period at calL = 2.2.
    scene = paper_scene(1.31)
    k = 64
    dt = 2 * math.pi / (1.31 * k)
    hist = linear_fd.simulate(scene, 40, dt, 8 * k, scheme="bdf2")
    orbit = linear_fd.solve(scene, n_points=40, steps_per_period=k, scheme="bdf2", n_phases=k)
    size = np.max(np.abs(orbit.y_m))
    gaps = [np.max(np.abs(hist.y_m[p * k] - orbit.y_m[0])) / size for p in range(1, 9)]
    assert gaps[0] > 1e-3  # the first period is visibly transient
    assert gaps[1] < 0.1  # about two periods to settle, as in the paper
    assert gaps[-1] < 1e-8
    assert all(b < a for a, b in itertools.pairwise(gaps))
    assert hist.thrust_n[-k:].mean() == pytest.approx(orbit.mean_force_n, rel=1e-6)


def test_fd_thrust_sign_and_error_estimate_against_closed_form():
    scene = paper_scene(5.24, 0.435)
    pred = linear_fd.solve(scene, n_points=60, steps_per_period=128)
    exact = linear.mean_thrust(scene)
    assert pred.mean_force_n > 0.0
    assert pred.error_estimate == pytest.approx(abs(pred.mean_force_n - exact) / exact, rel=1e-9)
    assert pred.error_estimate < 2e-3
    np.testing.assert_allclose(
        pred.force_n, linear.instantaneous_thrust(scene, pred.phases_rad),
        atol=5e-3 * np.max(np.abs(pred.force_n)),
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_points": 5}, "n_points"),
        ({"steps_per_period": 2}, "steps_per_period"),
        ({"scheme": "rk4"}, "scheme"),
    ],
)
def test_bad_fd_options_are_rejected(kwargs, field):
    with pytest.raises(ValueError, match=field):
        linear_fd.solve(paper_scene(), **kwargs)


def test_isotropic_drag_gives_no_fd_thrust_but_defined_calf():
    base = paper_scene(1.31)
    scene = dataclasses.replace(base, drag=Drag(6.82, 6.82, allow_xi_par_ge_xi_perp=True))
    pred = linear_fd.solve(scene, n_points=60, steps_per_period=128)
    # Isotropic drag: f = -xi r_t integrates to -xi d/dt int r ds, zero on average.
    assert abs(pred.mean_force_n) < 1e-8 * linear.mean_thrust(base)
    assert pred.dimensionless_force == pytest.approx(
        linear.universal_force(scene.dimensionless_length), rel=2e-3
    )


def test_simulate_reports_progress_and_follows_phase_offset():
    scene = paper_scene(1.31).with_actuation(phase_rad=math.pi / 2)
    calls = []
    hist = linear_fd.simulate(scene, 20, 0.01, 50, on_step=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (50, 50)
    assert hist.t_s.shape == (51,) and hist.y_m.shape == (51, 20)
    assert hist.phases_rad[0] == pytest.approx(math.pi / 2)
    # At rest at t = 0 although the base slope jumps to a0 (phase pi/2): y = 0 initially.
    np.testing.assert_array_equal(hist.y_m[0], 0.0)
    assert np.all(np.isfinite(hist.thrust_n))
