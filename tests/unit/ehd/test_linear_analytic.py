"""The closed-form linear (small-slope) solution: boundary problem, calF curve, thrust."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from robochlam_nodes.ehd import linear
from robochlam_nodes.ehd.scene import paper_scene

RATES = np.array(linear._RATES)


def _direct_calf(ell: float) -> float:
    """calF from a plain 4x4 solve in the basis exp(k xi) (independent of the closed form)."""
    m = np.array(
        [
            np.ones(4),
            RATES,
            RATES**2 * np.exp(RATES * ell),
            RATES**3 * np.exp(RATES * ell),
        ]
    )
    c = np.linalg.solve(m, np.array([0.0, -1j, 0.0, 0.0]))
    eta1, eta2, eta3 = (np.sum(c * RATES**k) for k in (1, 2, 3))
    return float(-(0.5 * (eta1 * np.conj(eta3)).real - 0.25 * abs(eta2) ** 2))


def test_basis_rates_solve_the_dimensionless_equation():
    np.testing.assert_allclose(RATES**4, -1j, atol=1e-15)


def test_closed_form_coefficients_satisfy_all_four_boundary_conditions():
    ell = np.array([0.3, 1.0, 2.2, 7.5, 40.0])
    coef = linear.coefficients(ell)
    betas = np.array(linear._offsets(ell))
    at0 = np.exp(betas)
    at_end = np.exp(RATES[:, None] * ell[None, :] + betas)
    eta0 = np.sum(coef * at0, axis=0)
    eta1 = np.sum(coef * RATES[:, None] * at0, axis=0)
    eta2_end = np.sum(coef * RATES[:, None] ** 2 * at_end, axis=0)
    eta3_end = np.sum(coef * RATES[:, None] ** 3 * at_end, axis=0)
    np.testing.assert_allclose(eta0, 0.0, atol=1e-14)
    np.testing.assert_allclose(eta1, -1j, atol=1e-14)
    np.testing.assert_allclose(eta2_end, 0.0, atol=1e-14)
    np.testing.assert_allclose(eta3_end, 0.0, atol=1e-14)


@pytest.mark.parametrize("ell", [0.5, 1.0, 1.73, 2.2, 3.11, 6.0, 12.0])
def test_universal_force_matches_direct_four_by_four_solve(ell):
    assert linear.universal_force(ell) == pytest.approx(_direct_calf(ell), rel=1e-11)


def test_universal_force_is_vectorized_and_agrees_with_scalar_path(rng):
    ell = rng.uniform(0.1, 30.0, size=(7, 11))
    vec = linear.universal_force(ell)
    assert vec.shape == (7, 11)
    scalar = np.array([[linear.universal_force(float(v)) for v in row] for row in ell])
    np.testing.assert_allclose(vec, scalar, rtol=1e-12, atol=1e-18)


def test_universal_curve_maximum_location_and_value():
    res = minimize_scalar(
        lambda e: -linear.universal_force(e), bounds=(1.0, 4.0), method="bounded",
        options={"xatol": 1e-9},
    )
    # Paper: maximum "at calL ~ 2.1". Closed form: calL* = 2.1583, calF* = 0.24201.
    assert res.x == pytest.approx(2.1583, abs=2e-4)
    assert -res.fun == pytest.approx(0.24201, abs=2e-5)
    assert 2.0 < res.x < 2.3


def test_large_length_tends_to_semi_infinite_plateau():
    # Semi-infinite filament: eta = a (e^{-kappa xi} - e^{-i kappa xi}), calF = (2 - sqrt 2)/4.
    assert linear.SEMI_INFINITE_FORCE == pytest.approx((2 - math.sqrt(2)) / 4, rel=1e-15)
    ell = np.array([10.0, 20.0, 50.0, 1e3])
    gap = np.abs(linear.universal_force(ell) - linear.SEMI_INFINITE_FORCE)
    # The free-end correction decays exponentially (8.5e-5 at 10, 3.9e-9 at 20).
    assert gap[0] < 2e-4
    assert gap[1] < 1e-7
    np.testing.assert_allclose(gap[2:], 0.0, atol=1e-12)


def test_short_stiff_tail_gives_vanishing_force():
    # calF ~ 7 calL^6 / 720 for a nearly rigid tail (scallop theorem).
    ell = np.array([0.1, 0.2])
    np.testing.assert_allclose(linear.universal_force(ell), 7 * ell**6 / 720, rtol=0.01)


@pytest.mark.parametrize("bad", [0.05, -1.0, float("nan"), float("inf")])
def test_out_of_range_dimensionless_length_is_rejected(bad):
    with pytest.raises(ValueError, match="dimensionless_length"):
        linear.universal_force(bad)
    with pytest.raises(ValueError, match="dimensionless_length"):
        linear.universal_force(np.array([1.0, bad]))


def test_complex_amplitude_solves_the_hyperdiffusion_equation():
    scene = paper_scene(1.31)
    length = scene.filament.length_m
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    omega = scene.actuation.angular_frequency_rad_s
    x = np.linspace(0.0, length, 401)
    h = x[1] - x[0]
    y = linear.complex_amplitude(scene, x)
    d4 = (y[:-4] - 4 * y[1:-3] + 6 * y[2:-2] - 4 * y[3:-1] + y[4:]) / h**4
    residual = 1j * omega * y[2:-2] + k * d4
    # Central fourth difference: relative error (h / l_w)^2 / 6 = 1.3e-4 here (h = 0.5 mm).
    assert np.max(np.abs(residual)) < 5e-4 * np.max(np.abs(1j * omega * y))
    assert abs(y[0]) < 1e-15 * np.max(np.abs(y))
    slope0 = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * h)
    assert abs(slope0 + 1j * scene.actuation.amplitude_rad) < 1e-3 * scene.actuation.amplitude_rad


def test_mean_thrust_is_eq7_with_drag_difference_factor():
    scene = paper_scene(1.31)
    a = scene.filament.stiffness_n_m2
    xi, dxi = scene.drag.xi_perp_pa_s, scene.drag.difference_pa_s
    # Derivatives at the base from a polynomial fit of Y near x = 0.
    x = np.linspace(0.0, 0.3 * scene.penetration_length_m, 60)
    y = linear.complex_amplitude(scene, x)
    poly_r = np.polynomial.Polynomial.fit(x, y.real, 10).convert()
    poly_i = np.polynomial.Polynomial.fit(x, y.imag, 10).convert()
    d = [complex(poly_r.deriv(k)(0.0), poly_i.deriv(k)(0.0)) for k in (1, 2, 3)]
    bracket = 0.5 * (d[0] * np.conj(d[2])).real - 0.25 * abs(d[1]) ** 2
    eq7 = -a * dxi / xi * bracket
    assert linear.mean_thrust(scene) == pytest.approx(eq7, rel=1e-5)
    assert linear.mean_thrust(scene) > 0.0


def _drag_thrust(scene, theta, n=4001, dtheta=1e-4):
    """Thrust from the full RFT drag f = -[xi_perp nn + xi_par tt].r_t on the analytic shape."""
    length = scene.filament.length_m
    omega = scene.actuation.angular_frequency_rad_s
    s = np.linspace(0.0, length, n)
    big_y = linear.complex_amplitude(scene, s)
    big_ys = np.gradient(big_y, s, edge_order=2)

    def shape(th):
        y = (big_y * np.exp(1j * th)).real
        ys = (big_ys * np.exp(1j * th)).real
        sq = ys * ys
        x = s - 0.5 * np.concatenate([[0.0], np.cumsum(0.5 * (sq[1:] + sq[:-1]) * np.diff(s))])
        return x, y

    xp, yp = shape(theta + dtheta)
    xm, ym = shape(theta - dtheta)
    x0, y0 = shape(theta)
    rt = np.stack([xp - xm, yp - ym]) * omega / (2 * dtheta)
    tx, ty = np.gradient(x0, s, edge_order=2), np.gradient(y0, s, edge_order=2)
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    nx, ny = -ty, tx
    perp, par = scene.drag.xi_perp_pa_s, scene.drag.xi_par_pa_s
    fx = -perp * nx * (nx * rt[0] + ny * rt[1]) - par * tx * (tx * rt[0] + ty * rt[1])
    return -np.trapezoid(fx, s)


def test_instantaneous_thrust_matches_drag_integrated_on_analytic_shape():
    # Small amplitude: third-order terms are a0^2 = 1e-6 relative to the second-order force.
    scene = paper_scene(1.31, 1e-3)
    phases = np.linspace(0.0, 2 * math.pi, 12, endpoint=False)
    direct = np.array([_drag_thrust(scene, th) for th in phases])
    model = linear.instantaneous_thrust(scene, phases)
    amplitude = np.max(np.abs(model))
    np.testing.assert_allclose(model, direct, atol=1e-4 * amplitude)
    # Thrust sign: the tail pushes the swimmer forward on average.
    assert direct.mean() > 0.0


def test_instantaneous_thrust_period_mean_is_eq7_and_retraction_term_matters():
    scene = paper_scene(1.31, 0.435)
    phases = np.arange(64) * (2 * math.pi / 64)
    force = linear.instantaneous_thrust(scene, phases)
    assert force.mean() == pytest.approx(linear.mean_thrust(scene), rel=1e-12)
    _, harmonic = linear.thrust_harmonics(scene)
    ell = np.asarray(scene.dimensionless_length)
    d1, d2, d3 = linear._base_derivatives(linear.coefficients(ell), ell)
    unit = 1.31 * 0.435**2 * scene.penetration_length_m**2
    eq7_only = -0.5 * unit * scene.drag.difference_pa_s * complex(d1 * d3 - 0.5 * d2 * d2)
    # The tangential-drag (retraction) term changes the 2-omega oscillation by > 30 %.
    assert abs(harmonic - eq7_only) > 0.3 * abs(eq7_only)


def test_shapes_keep_arc_length_to_second_order_and_follow_base_angle():
    scene = paper_scene(1.31, 0.05)
    phases = np.array([0.0, math.pi / 2, 2.0])
    _, x, y = linear.shapes(scene, phases, 801)
    assert x.shape == y.shape == (3, 801)
    seg = np.hypot(np.diff(x, axis=1), np.diff(y, axis=1)).sum(axis=1)
    # Length error is fourth order in the slope: a0^4 = 6e-6 relative.
    np.testing.assert_allclose(seg, scene.filament.length_m, rtol=2e-5)
    slope0 = (y[:, 1] - y[:, 0]) / (x[:, 1] - x[:, 0])
    np.testing.assert_allclose(slope0, 0.05 * np.sin(phases), atol=2e-4)


def test_solve_returns_consistent_linear_prediction():
    scene = paper_scene(5.24)
    pred = linear.solve(scene, n_points=41, n_phases=32)
    assert pred.method == "linear" and pred.converged
    assert pred.dimensionless_length == pytest.approx(3.1115, abs=1e-4)
    assert pred.dimensionless_force == pytest.approx(linear.universal_force(3.1115476), rel=1e-6)
    assert pred.mean_force_n == pytest.approx(np.mean(pred.force_n), rel=1e-12)
    assert pred.x_m.shape == (32, 41) and pred.compute_time_s >= 0.0
