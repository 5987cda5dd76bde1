"""Verification of the nonlinear solver (eqs. 5-6 with the corrected eq. 6)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.polynomial import chebyshev as cheb

from robochlam_nodes.ehd import linear, nonlinear
from robochlam_nodes.ehd.accuracy import scene_at
from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.scene import paper_scene


@pytest.fixture(scope="module")
def small_amplitude():
    """Paper scene (calL = 2.2) at a0 = 0.01: the nonlinear terms are O(a0^2) = 1e-4."""
    scene = paper_scene(1.31, 0.01)
    return scene, nonlinear.solve_periodic(scene, 17, 24)


@pytest.fixture(scope="module")
def large_amplitude():
    """Paper scene at a0 = 0.814, calL = 2.2 (the benchmark scene)."""
    scene = paper_scene(1.31, 0.814)
    return scene, nonlinear.solve_periodic(scene, 17, 32)


def test_nonlinear_mean_force_converges_to_linear_at_small_amplitude(small_amplitude):
    scene, sol = small_amplitude
    # Discretization (17 nodes, 24 steps) ~1.5e-4, nonlinear correction ~1e-5.
    assert sol.mean_force_n == pytest.approx(linear.mean_thrust(scene), rel=5e-4)
    calf = scene.dimensionless_force(sol.mean_force_n)
    expected = float(linear.universal_force(scene.dimensionless_length))
    assert calf == pytest.approx(expected, rel=5e-4)


def test_nonlinear_shapes_converge_to_linear_at_small_amplitude(small_amplitude):
    scene, sol = small_amplitude
    big_y = linear.complex_amplitude(scene, sol.s_m)
    y_lin = (big_y[None, :] * np.exp(1j * sol.phases_rad)[:, None]).real
    assert np.max(np.abs(sol.y_m - y_lin)) <= 1e-4 * np.max(np.abs(y_lin))
    # x is s minus a second-order retraction: a0^2-small, here below 1e-4 L.
    assert np.max(np.abs(sol.x_m - sol.s_m[None, :])) <= 1e-4 * scene.filament.length_m


def test_nonlinear_instantaneous_thrust_matches_second_order_linear_force(small_amplitude):
    scene, sol = small_amplitude
    expected = linear.instantaneous_thrust(scene, sol.phases_rad)
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(sol.thrust_base_n - expected)) <= 1e-3 * scale
    # The retraction term matters: eq. 7 without it is far from the computed force.
    eq7_only = np.full_like(expected, linear.mean_thrust(scene))
    assert np.max(np.abs(sol.thrust_base_n - eq7_only)) > 0.3 * scale


def test_base_reaction_and_drag_integral_thrust_agree(large_amplitude):
    _, sol = large_amplitude
    scale = np.max(np.abs(sol.thrust_base_n))
    assert np.max(np.abs(sol.thrust_base_n - sol.thrust_drag_n)) <= 1e-4 * scale
    assert np.mean(sol.thrust_drag_n) == pytest.approx(sol.mean_force_n, rel=1e-4)


def test_thrust_is_positive_along_swimmer_body_x(large_amplitude):
    _, sol = large_amplitude
    assert sol.mean_force_n > 0.0
    # The tail trails along +x of tail_base: its tip stays at x > 0.
    assert np.all(sol.x_m[:, -1] > 0.0)


def test_printed_eq6_coefficient_gives_about_three_times_the_linear_thrust():
    scene = paper_scene(1.31, 0.01)
    lin = linear.mean_thrust(scene)
    printed_run = nonlinear.solve_periodic(scene, 17, 24, _printed_eq6=True)
    printed = printed_run.mean_force_n
    corrected = nonlinear.solve_periodic(scene, 17, 24).mean_force_n
    assert 2.7 < printed / lin < 3.4
    assert corrected / lin == pytest.approx(1.0, abs=5e-4)
    # The printed tension violates inextensibility: its base reaction no longer equals the
    # drag of the actual motion (which still gives the linear thrust).
    assert np.mean(printed_run.thrust_drag_n) / lin == pytest.approx(1.0, abs=1e-3)


def test_nonlinear_converges_spectrally_in_space(large_amplitude):
    scene, _ = large_amplitude
    ref = nonlinear.solve_periodic(scene, 25, 32).mean_force_n
    points = [9, 11, 13, 15]
    errors = [abs(nonlinear.solve_periodic(scene, n, 32).mean_force_n / ref - 1.0) for n in points]
    # Measured: 8e-2, 9e-3, 9e-4, 1e-4 -> every two nodes gain at least a factor 5 (geometric).
    for coarse, fine in itertools.pairwise(errors):
        assert fine < coarse / 5.0
    order = math.log(errors[0] / errors[-1]) / math.log(points[-1] / points[0])
    assert order > 8.0


def test_nonlinear_converges_at_third_order_or_better_in_time(large_amplitude):
    scene, _ = large_amplitude
    ref = nonlinear.solve_periodic(scene, 15, 96).mean_force_n
    steps = [12, 16, 24]
    errors = [abs(nonlinear.solve_periodic(scene, 15, s).mean_force_n / ref - 1.0) for s in steps]
    orders = [
        math.log(errors[i] / errors[i + 1]) / math.log(steps[i + 1] / steps[i])
        for i in range(len(steps) - 1)
    ]
    # Radau IIA is order 5 classically; on this stiff DAE the stage order 3 shows (measured 3.4).
    assert all(3.0 <= p <= 5.5 for p in orders), orders


def test_motion_from_rest_is_periodic_after_about_two_periods():
    scene = paper_scene(1.31, 0.435)
    omega = scene.actuation.angular_frequency_rad_s
    steps = 32
    dt = scene.actuation.period_s / steps
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=21, collocation_points=17)
    forces = np.empty((4, steps))
    tips = np.empty((4, steps))
    for period in range(4):
        for k in range(steps):
            t = (period * steps + k + 1) * dt
            tail.step(dt, 0.435 * math.sin(omega * t))
            forces[period, k] = tail.thrust_n
            tips[period, k] = tail.shape()[2][-1]
    scale = np.max(np.abs(forces[-1]))
    change = [np.max(np.abs(forces[p + 1] - forces[p])) / scale for p in range(3)]
    # The slowest mode decays by about 0.03 per period at calL = 2.2 (measured 1.3, 0.059,
    # 0.0019): the first period is transient, from the third on the motion repeats to 0.5 %.
    assert change[0] > 0.5
    assert change[1] < 0.1
    assert change[2] < 0.005
    assert abs(np.mean(forces[2]) / np.mean(forces[3]) - 1.0) < 0.003
    tip_scale = np.max(np.abs(tips[-1]))
    assert np.max(np.abs(tips[3] - tips[2])) < 0.005 * tip_scale
    periodic = nonlinear.solve_periodic(scene, 17, steps, initial="rest")
    assert periodic.periods <= 6
    # Stepping API: quadratic base-angle interpolation, second order (measured 2e-3 at 32).
    assert np.mean(forces[-1]) == pytest.approx(periodic.mean_force_n, rel=4e-3)


def test_tail_shape_keeps_its_length_and_base():
    scene = paper_scene(5.24, 0.814)
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=201)
    omega = scene.actuation.angular_frequency_rad_s
    for k in range(1, 41):
        tail.step(0.01, 0.814 * math.sin(omega * 0.01 * k))
        s, x, y = tail.shape()
        assert x[0] == pytest.approx(0.0, abs=1e-12) and y[0] == pytest.approx(0.0, abs=1e-12)
        length = np.sum(np.hypot(np.diff(x), np.diff(y)))
        # psi form: inextensible by construction; the polyline chord sum is short by O(ds^2).
        assert length == pytest.approx(scene.filament.length_m, rel=1e-4)
        assert math.isfinite(tail.thrust_n)
    assert s[-1] == pytest.approx(scene.filament.length_m)
    assert tail.base_angle_rad == pytest.approx(0.814 * math.sin(omega * 0.4))


def test_tail_is_stable_for_10_ms_steps_at_calL_4():
    scene = scene_at(0.8, 4.0)
    omega = scene.actuation.angular_frequency_rad_s
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag)
    dt = 0.01
    n = round(2 * scene.actuation.period_s / dt)
    forces = []
    for k in range(1, n + 1):
        tail.step(dt, 0.8 * math.sin(omega * dt * k))
        forces.append(tail.thrust_n)
    forces = np.array(forces)
    assert np.all(np.isfinite(forces))
    assert tail.retries == 0
    assert tail.time_s == pytest.approx(n * dt)
    # Bounded by the rigid-rod drag scale xi_perp omega a0 L^2 (a loose physical bound).
    bound = scene.drag.xi_perp_pa_s * omega * 0.8 * scene.filament.length_m**2
    assert np.max(np.abs(forces)) < bound


def test_tail_accepts_an_arbitrary_base_angle_history(rng):
    scene = paper_scene()
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=401, collocation_points=13)
    angles = np.cumsum(rng.normal(0.0, 0.05, size=50))
    for angle in angles:
        tail.step(0.02, float(angle))
    _, x, y = tail.shape()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y))
    # The base tangent follows the prescribed angle.
    assert math.atan2(y[1] - y[0], x[1] - x[0]) == pytest.approx(angles[-1], abs=0.01)
    tail.reset(0.3)
    _, x, y = tail.shape()
    assert tail.time_s == 0.0 and tail.thrust_n == 0.0
    assert y[-1] == pytest.approx(scene.filament.length_m * math.sin(0.3))


def test_tail_rejects_invalid_steps():
    scene = paper_scene()
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=11, collocation_points=13)
    with pytest.raises(ValueError, match="dt_s"):
        tail.step(0.0, 0.1)
    with pytest.raises(ValueError, match="base_angle_rad"):
        tail.step(0.01, math.nan)
    with pytest.raises(ValueError, match="collocation_points"):
        nonlinear.NonlinearTail(scene.filament, scene.drag, collocation_points=4)


def test_failed_step_raises_convergence_error_and_keeps_a_finite_state():
    scene = paper_scene()
    tail = nonlinear.NonlinearTail(
        scene.filament, scene.drag, n_points=11, collocation_points=13, max_halvings=0
    )
    tail.step(0.05, 0.2)
    before = tail.shape()
    thrust = tail.thrust_n
    tail._stepper.max_newton = 2  # cannot converge: the tension needs a third iterate
    with pytest.raises(ConvergenceError, match="halvings"):
        tail.step(100.0, 3.0)
    after = tail.shape()
    assert tail.thrust_n == thrust and tail.time_s == pytest.approx(0.05)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
        assert np.all(np.isfinite(b))


def test_non_finite_attempt_is_retried_with_half_steps(monkeypatch):
    scene = paper_scene()
    reference = nonlinear.NonlinearTail(
        scene.filament, scene.drag, n_points=11, collocation_points=13
    )
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=11, collocation_points=13)
    kernel = tail._kernel
    original = kernel.residual
    calls = {"n": 0}

    def poisoned(y, g):
        calls["n"] += 1
        out = original(y, g)
        if calls["n"] <= 2:  # the simplified and the full Newton attempt of the whole step
            out = np.full_like(out, np.nan)
        return out

    monkeypatch.setattr(kernel, "residual", poisoned)
    tail.step(0.1, 0.3)
    assert tail.retries >= 1
    assert math.isfinite(tail.thrust_n)
    # Same base-angle curve in one step: differs only by the (small) time-step error.
    reference.step(0.1, 0.3)
    assert tail.thrust_n == pytest.approx(reference.thrust_n, rel=1e-2)


def _rig_like_run(reuse_theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
    """240 steps of 20 ms on a sine, then 120 of 10 ms after a 0.3 rad jump to another path.

    Returns the thrust, the centrelines, the factorization count after every step and the
    stepper.
    """
    scene = paper_scene(1.31, 0.435)
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=21)
    stepper = tail._stepper
    stepper.reuse_theta = reuse_theta
    forces, shapes, counts = [], [], []
    t = 0.0
    for k in range(1, 361):
        dt = 0.02 if k <= 240 else 0.01
        t += dt
        angle = 0.435 * math.sin(1.31 * t) if k <= 240 else 0.3 + 0.2 * math.sin(4.0 * (t - 4.8))
        tail.step(dt, angle)
        forces.append(tail.thrust_n)
        shapes.append(np.concatenate(tail.shape()[1:]))
        counts.append(stepper.factorizations)
    return np.array(forces), np.array(shapes), np.array(counts), stepper


def test_kept_newton_factors_give_the_fresh_factor_solution_with_few_factorizations():
    kept_f, kept_s, kept_n, kept = _rig_like_run(nonlinear._Radau.REUSE_THETA)
    fresh_f, fresh_s, fresh_n, fresh = _rig_like_run(-1.0)  # never kept: one or more per step
    length = paper_scene().filament.length_m
    # Both converge to the Newton tolerance (1e-8 of the state): measured 7e-8 and 1e-8 of the
    # thrust (the base reaction amplifies the state's error) and 3e-10 L of the shape.
    for part in (slice(0, 240), slice(240, 360)):
        scale = np.max(np.abs(fresh_f[part]))
        assert np.max(np.abs(kept_f[part] - fresh_f[part])) <= 1e-6 * scale
    assert np.max(np.abs(kept_s - fresh_s)) <= 1e-8 * length
    assert kept.retries == fresh.retries == 0
    assert fresh_n[-1] >= 360
    assert kept_n[-1] <= 0.35 * 360  # measured 96 for 360 steps
    # The first 10 ms step factors afresh (the kept factors belong to h = 20 ms).
    assert kept_n[240] > kept_n[239]


def _jittered_run(reuse_theta: float) -> tuple[np.ndarray, object]:
    """300 steps of 20 ms +- 5 % (a timer's jitter, seeded) on a sine: the thrust, the stepper."""
    scene = paper_scene(1.31, 0.435)
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=21)
    tail._stepper.reuse_theta = reuse_theta
    rng = np.random.default_rng(3)
    t, forces = 0.0, []
    for dt in 0.02 * (1.0 + 0.05 * rng.uniform(-1.0, 1.0, 300)):
        t += dt
        tail.step(float(dt), 0.435 * math.sin(1.31 * t))
        forces.append(tail.thrust_n)
    return np.array(forces), tail._stepper


def test_steps_that_jitter_keep_their_factors_and_the_fresh_factor_solution():
    kept_f, kept = _jittered_run(nonlinear._Radau.REUSE_THETA)
    fresh_f, fresh = _jittered_run(-1.0)
    # Measured: 0.24 factorizations per step (fresh: 1), the thrust within 1e-7 of its swing.
    assert np.max(np.abs(kept_f - fresh_f)) <= 1e-6 * np.max(np.abs(fresh_f))
    assert fresh.factorizations >= 300
    assert kept.factorizations <= 0.4 * 300
    assert kept.retries == fresh.retries == 0


def test_the_next_stages_are_predicted_for_a_step_of_another_length():
    # The extrapolation weights for a ratio of 1 are the equal-step matrix, and for any ratio
    # reproduce a cubic in time exactly (the collocation polynomial of the last step).
    near_one = nonlinear._extrapolation_z(1.0 + 1e-9)
    assert np.allclose(near_one, nonlinear._RADAU_EXTRAP_Z, atol=1e-7)
    nodes = np.concatenate([[0.0], nonlinear._RADAU_C])
    for ratio in (0.5, 0.9, 1.1, 2.0):
        cubic = np.polynomial.Polynomial([0.3, -1.2, 0.7, 2.1])
        increments = cubic(nodes[1:]) - cubic(0.0)
        predicted = cubic(0.0) + nonlinear._extrapolation_z(ratio) @ increments
        assert predicted == pytest.approx(cubic(1.0 + ratio * nonlinear._RADAU_C), rel=1e-12)


def test_a_step_failing_with_kept_factors_is_retried_with_fresh_ones(monkeypatch):
    scene = paper_scene(1.31, 0.435)
    tails = [nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=21) for _ in range(2)]
    tails[1]._stepper.reuse_theta = -1.0
    stepper = tails[0]._stepper
    h = 0.02 / tails[0]._time_scale_s
    k = 0
    while k < 40 or not stepper._reusable(h):  # a step whose factors qualify
        k += 1
        for tail in tails:
            tail.step(0.02, 0.435 * math.sin(1.31 * 0.02 * k))
        assert k < 200
    lu = stepper._lu
    stepper._lu = (lu[0], np.full_like(lu[1], np.nan), *lu[2:])  # kept factors now fail
    modes = []
    attempt = stepper._attempt

    def spy(y0, t0, h_, g, mode):
        modes.append(mode)
        return attempt(y0, t0, h_, g, mode)

    monkeypatch.setattr(stepper, "_attempt", spy)
    count = stepper.factorizations
    for tail in tails:
        tail.step(0.02, 0.435 * math.sin(1.31 * 0.02 * (k + 1)))
    assert modes == ["kept", "fresh"]
    assert stepper.retries == 0 and stepper.factorizations > count
    assert tails[0].thrust_n == pytest.approx(tails[1].thrust_n, rel=1e-6)
    np.testing.assert_allclose(tails[0].shape()[2], tails[1].shape()[2], rtol=0, atol=1e-9)


def test_reset_and_a_new_step_size_factor_afresh():
    scene = paper_scene(1.31, 0.435)
    tail = nonlinear.NonlinearTail(scene.filament, scene.drag, n_points=21)
    stepper = tail._stepper
    h = 0.02 / tail._time_scale_s
    for k in range(1, 101):  # until the factors qualify (a step or two after the start)
        tail.step(0.02, 0.435 * math.sin(1.31 * 0.02 * k))
        if stepper._reusable(h):
            break
    assert stepper._reusable(h) and not stepper._reusable(0.5 * h)
    tail.reset(0.1)
    assert not stepper._reusable(h)
    count = stepper.factorizations
    tail.step(0.02, 0.1)
    assert stepper.factorizations > count


def test_periodic_run_with_kept_factors_matches_fresh_factors(monkeypatch):
    scene = paper_scene(1.31, 0.435)
    kept = nonlinear.solve_periodic(scene, 17, 48)
    monkeypatch.setattr(nonlinear._Radau, "REUSE_THETA", -1.0)
    fresh = nonlinear.solve_periodic(scene, 17, 48)
    steps = fresh.periods * 48
    # Measured: 0.34 factorizations per step (fresh: 1), mean force 3e-8, thrust 1.5e-7 of its
    # amplitude, shape 9e-10 L apart.
    assert fresh.factorizations >= steps
    assert kept.factorizations < 0.7 * steps
    assert kept.periods == fresh.periods
    assert kept.mean_force_n == pytest.approx(fresh.mean_force_n, rel=3e-7)
    scale = np.max(np.abs(fresh.thrust_base_n))
    assert np.max(np.abs(kept.thrust_base_n - fresh.thrust_base_n)) <= 1e-6 * scale
    assert np.max(np.abs(kept.y_m - fresh.y_m)) <= 1e-8 * scene.filament.length_m


def test_solver_never_returns_nan_when_steps_fail():
    scene = scene_at(1.2, 6.0)
    with pytest.raises(ConvergenceError):
        nonlinear.solve_periodic(scene, 9, 4, max_halvings=0, max_periods=3)


def test_solve_periodic_rejects_bad_options():
    scene = paper_scene()
    with pytest.raises(ValueError, match="steps_per_period"):
        nonlinear.solve_periodic(scene, 17, 2)
    with pytest.raises(ValueError, match="n_points"):
        nonlinear.solve_periodic(scene, 5, 16)
    with pytest.raises(ValueError, match="initial"):
        nonlinear.solve_periodic(scene, 13, 16, initial="guess")


def _integral_one_unit_vector_at_a_time(n_points: int) -> np.ndarray:
    """The Chebyshev cumulative-integral matrix as it was built first: one T_k at a time."""
    n = n_points - 1
    x = np.cos(np.pi * np.arange(n + 1) / n)
    coef_of_values = np.linalg.inv(cheb.chebvander(x, n))
    anti = np.empty((n + 1, n + 1))
    for k in range(n + 1):
        e = np.zeros(n + 1)
        e[k] = 1.0
        ck = cheb.chebint(e)
        anti[:, k] = (cheb.chebval(1.0, ck) - cheb.chebval(x, ck)) / 2.0
    return anti @ coef_of_values


@pytest.mark.parametrize("n_points", [8, 10, 11, 13, 17, 21, 25, 33, 41, 49, 65])
def test_grid_integral_matrix_is_bit_identical_to_the_one_column_at_a_time_build(n_points):
    grid = nonlinear._Grid.build(n_points)
    reference = _integral_one_unit_vector_at_a_time(n_points)
    assert np.array_equal(grid.integral, reference)
    assert np.array_equal(grid.weights, reference[-1])


def test_grid_integral_matrix_integrates_polynomials_exactly():
    grid = nonlinear._Grid.build(17)
    # int_0^s t^5 dt = s^6 / 6, exact for a degree-16 interpolant up to rounding.
    np.testing.assert_allclose(grid.integral @ grid.s**5, grid.s**6 / 6.0, rtol=0, atol=1e-14)


def test_grid_is_built_once_per_resolution_with_read_only_arrays():
    grid = nonlinear._Grid.get(17)
    assert nonlinear._Grid.get(17) is grid
    assert nonlinear._Kernel(17, 0.5).grid is grid
    with pytest.raises(ValueError, match="read-only"):
        grid.d1[0, 0] = 1.0
