"""The non-local rung (ehd.sbt): exact Stokes results, RFT limits, the ladder."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robochlam_nodes.ehd import methods, nonlinear, sbt
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament, Scene, paper_scene

MU = 1.0


def _order(errors: list[float]) -> np.ndarray:
    """Observed orders of a sequence of errors at resolutions doubling each time."""
    e = np.abs(np.asarray(errors))
    return np.log2(e[:-1] / e[1:])


# ---------------------------------------------------------------- exact Stokes results


def _chwang_wu(c: float, b: float) -> tuple[float, float, float]:
    """Prolate spheroid (semi-axes c > b), mu = 1: axial and transverse drag per unit speed and
    the torque per unit rate of rotation about a minor axis (Chwang & Wu, J. Fluid Mech. 63,
    607, 1974, and 67, 787, 1975)."""
    e = math.sqrt(1.0 - (b / c) ** 2)
    le = math.log((1.0 + e) / (1.0 - e))
    axial = 16.0 * math.pi * c * e**3 / (-2.0 * e + (1.0 + e * e) * le)
    transverse = 32.0 * math.pi * c * e**3 / (2.0 * e + (3.0 * e * e - 1.0) * le)
    torque = 32.0 / 3.0 * math.pi * c**3 * e**3 * (2.0 - e * e) / (-2.0 * e + (1.0 + e * e) * le)
    return axial, transverse, torque


def _spheroid_rod(c: float, b: float, n: int) -> tuple[float, float, float]:
    """The same three resistances of a regularized-Stokeslet rod with eps(s) = sqrt(e) a(s)."""
    xs = np.linspace(-c, c, n + 1)
    ell = np.diff(xs)
    xm = 0.5 * (xs[:-1] + xs[1:])
    zeros = np.zeros(n)
    radius = b * np.sqrt(1.0 - (xm / c) ** 2)
    mob = sbt.segment_mobility(
        np.column_stack([xm, zeros]),
        np.column_stack([xs[:-1], zeros]),
        np.tile([1.0, 0.0], (n, 1)),
        ell,
        sbt.EPS_PER_RADIUS * radius,
        MU,
    )
    axial = np.linalg.solve(mob, np.tile([1.0, 0.0], n)).reshape(n, 2)[:, 0] @ ell
    transverse = np.linalg.solve(mob, np.tile([0.0, 1.0], n)).reshape(n, 2)[:, 1] @ ell
    spin = np.linalg.solve(mob, np.column_stack([zeros, xm]).ravel()).reshape(n, 2)[:, 1]
    return float(axial), float(transverse), float((xm * spin) @ ell)


def test_slender_spheroid_drag_and_torque_match_chwang_wu():
    # c / b = 1000, 64 segments: measured errors 5e-7 (forces) and 1.8e-4 (torque).
    exact = _chwang_wu(1.0, 1e-3)
    got = _spheroid_rod(1.0, 1e-3, 64)
    rel = [g / x - 1.0 for g, x in zip(got, exact, strict=True)]
    assert abs(rel[0]) < 1e-5 and abs(rel[1]) < 1e-5
    assert abs(rel[2]) < 5e-4


def test_spheroid_torque_converges_at_second_order_in_the_segment_length():
    exact = _chwang_wu(1.0, 1e-3)[2]
    errors = [_spheroid_rod(1.0, 1e-3, n)[2] / exact - 1.0 for n in (16, 32, 64)]
    orders = _order(errors)
    # Measured 2.09 and 2.10.
    assert np.all((orders > 1.8) & (orders < 2.5)), orders


@pytest.mark.parametrize("aspect", [10.0, 100.0])
def test_spheroid_model_error_is_second_order_in_the_aspect_ratio(aspect):
    # Slender-body theory itself is exact to O((b/c)^2 ln): measured 1.3e-2 at c/b = 10 (the
    # torque) and 4e-5 at c/b = 100.
    exact = _chwang_wu(1.0, 1.0 / aspect)
    got = _spheroid_rod(1.0, 1.0 / aspect, 64)
    for g, x in zip(got, exact, strict=True):
        assert abs(g / x - 1.0) < 2.0 / aspect**2


def test_straight_segment_reproduces_the_slender_body_local_terms_at_extreme_slenderness():
    # Keller-Rubinow at the middle of a cylinder of length L, radius a:
    # 8 pi mu u_n = [ln(L^2/a^2) + 1] f_n, 8 pi mu u_t = [2 ln(L^2/a^2) - 2] f_t, up to
    # O((eps / (L/2))^2) (5e-5 at L/a = 100); the closed forms keep full precision at 1e8.
    for slender in (1e2, 1e5, 1e8):
        a = 1.0 / slender
        mob = sbt.segment_mobility(
            np.array([[0.5, 0.0]]), np.zeros((1, 2)), np.array([[1.0, 0.0]]),
            np.array([1.0]), np.array([sbt.EPS_PER_RADIUS * a]), MU,
        ) * 8.0 * math.pi * MU
        log = math.log(1.0 / a**2)
        rel = max(1e-10, 2.0 * (sbt.EPS_PER_RADIUS * a / 0.5) ** 2)
        assert mob[1, 1] == pytest.approx(log + 1.0, rel=rel)
        assert mob[0, 0] == pytest.approx(2.0 * log - 2.0, rel=rel)
        assert mob[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_image_system_gives_faxen_wall_correction_for_a_point_force():
    # A short segment (a point force) parallel to a wall: its own image slows it by
    # 9 / (16 h) in units of f / (6 pi mu) (Faxen), i.e. 8 pi mu u_img = -3 f / (4 h).
    h = 0.3
    tiny = 1e-6
    wall = sbt.segment_mobility(
        np.array([[0.0, 0.0]]), np.array([[-tiny / 2, 0.0]]), np.array([[1.0, 0.0]]),
        np.array([tiny]), np.array([1e-3]), MU, h,
    )
    free = sbt.segment_mobility(
        np.array([[0.0, 0.0]]), np.array([[-tiny / 2, 0.0]]), np.array([[1.0, 0.0]]),
        np.array([tiny]), np.array([1e-3]), MU, None,
    )
    image = (wall - free) * 8.0 * math.pi * MU / tiny
    assert image[0, 0] == pytest.approx(-0.75 / h, rel=1e-6)
    assert image[1, 1] == pytest.approx(-0.75 / h, rel=1e-6)


def _wall_rod(length: float, a: float, h: float, n: int) -> tuple[float, float]:
    """Force per length at the middle of a rod translating parallel to a wall, axially and
    transversely (in the plane parallel to the wall), per unit speed."""
    xs = np.linspace(0.0, length, n + 1)
    zeros = np.zeros(n)
    mob = sbt.segment_mobility(
        np.column_stack([0.5 * (xs[:-1] + xs[1:]), zeros]), np.column_stack([xs[:-1], zeros]),
        np.tile([1.0, 0.0], (n, 1)), np.diff(xs), np.full(n, sbt.EPS_PER_RADIUS * a), MU, h,
    )
    mid = slice(n // 2 - 1, n // 2 + 1)
    axial = np.linalg.solve(mob, np.tile([1.0, 0.0], n)).reshape(n, 2)[mid, 0].mean()
    normal = np.linalg.solve(mob, np.tile([0.0, 1.0], n)).reshape(n, 2)[mid, 1].mean()
    return float(axial), float(normal)


def test_rod_parallel_to_a_wall_has_the_katz_blake_drag():
    # a << h << L (Katz, Blake & Paveri-Fontana 1975; Brennen & Winet 1977):
    # xi_perp = 4 pi mu / ln(2h/a), xi_par = 2 pi mu / ln(2h/a).
    h, a = 1.0, 0.01
    log = math.log(2.0 * h / a)
    errors = []
    for ratio in (20, 80):
        axial, normal = _wall_rod(ratio * h, a, h, 2 * ratio)
        assert normal / (4.0 * math.pi * MU / log) - 1.0 == pytest.approx(0.0, abs=1e-4)
        errors.append(axial / (2.0 * math.pi * MU / log) - 1.0)
    # The axial end effect falls like (h/L)^2: measured 4.9e-3 -> 3.4e-4 (order 1.92).
    assert abs(errors[1]) < 1e-3
    assert math.log(errors[0] / errors[1]) / math.log(4.0) > 1.7


# ---------------------------------------------------------------- the discrete tail


@pytest.mark.slow
def test_rod_with_local_drag_reproduces_the_nonlinear_rft_solver():
    # Same mechanics, RFT drag: must converge to ehd.nonlinear (eqs. 5-6) at second order in ds.
    scene = paper_scene(1.31, 0.435)
    ref = nonlinear.solve_periodic(scene, 25, 64, periodic_tolerance=1e-7).mean_force_n
    errors = [
        sbt.solve_periodic(scene, None, n, 64, hydrodynamics="rft",
                           periodic_tolerance=1e-7).mean_force_n / ref - 1.0
        for n in (8, 16, 32)
    ]
    # Measured -1.0e-2 at N = 16, -2.6e-3 at N = 32 (orders 1.9-2.0).
    assert abs(errors[-1]) < 4e-3
    assert np.all(_order(errors) > 1.7), errors


def test_time_stepping_is_fourth_order():
    scene = paper_scene(1.31, 0.435)
    forces = [
        sbt.solve_periodic(scene, None, 12, s, hydrodynamics="rft",
                           periodic_tolerance=1e-8).mean_force_n
        for s in (16, 32, 64, 128)
    ]
    errors = [f - forces[-1] for f in forces[:-1]]
    # Measured about 4.4 (BDF4 with extrapolated geometry).
    assert _order(errors)[-1] > 3.5, errors


def _free_scene(slenderness: float, amplitude: float, ell: float = 2.2) -> tuple[Scene, sbt.Wire]:
    length, stiffness, mu = 0.2, 6.1e-4, 3.18
    a = length / slenderness
    drag = Drag.free_space(mu, 2.0 * a, length)
    omega = ell**4 * stiffness / (drag.xi_perp_pa_s * length**4)
    scene = Scene(Filament(length, stiffness), drag, Actuation(amplitude, omega))
    return scene, sbt.Wire(mu, 2.0 * a, None)


@pytest.mark.slow
def test_sbt_tends_to_rft_as_ln_slenderness_grows_and_gives_the_linear_limit():
    from robochlam_nodes.ehd import linear

    diffs = []
    for slender in (1e2, 1e4, 1e8):
        scene, wire = _free_scene(slender, 0.05)
        pred = sbt.predict(scene, wire=wire)
        diffs.append(pred.mean_force_n / linear.mean_thrust(scene) - 1.0)
    logs = np.log([1e2, 1e4, 1e8])
    # Measured -5.4 %, -0.9 %, -0.3 %: falling at least like 1/ln(L/a) (observed exponent 1.4
    # on the last pair), and at L/a = 1e8 small-amplitude SBT is linear RFT with Cox's
    # coefficients to 0.5 % (eq. 7, Lighthill's slender limit).
    exponents = np.log(np.abs(diffs[:-1]) / np.abs(diffs[1:])) / np.log(logs[1:] / logs[:-1])
    assert np.all(exponents > 0.9), (diffs, exponents)
    assert abs(diffs[-1]) < 5e-3


def test_paper_scene_prediction_is_complete_and_within_its_own_one_percent():
    pred = methods.predict(paper_scene(1.31, 0.435), method="sbt")
    assert pred.method == "sbt" and pred.converged
    assert 0.0 < pred.error_estimate < 0.01
    assert "wall at h = 0.045 m" in pred.message
    assert pred.x_m[:, 0] == pytest.approx(0.0) and pred.y_m[:, 0] == pytest.approx(0.0)
    # Inextensible: the joints stay ds apart.
    steps = np.hypot(np.diff(pred.x_m, axis=1), np.diff(pred.y_m, axis=1))
    assert steps == pytest.approx(0.2 / (pred.s_m.size - 1), rel=1e-12)
    assert pred.force_n.mean() == pytest.approx(pred.mean_force_n, rel=0.02)


def test_mean_force_converges_at_the_measured_order():
    # The regularized line's end layer, resolved by the graded end elements, used to cost the
    # mean force one order (observed 1.05 with uniform segments). Band: the measured
    # 1.83-1.92 (bench/results/sbt_resolution.md) widened by 0.15 either way; SPACE_ORDER,
    # which the extrapolation uses, must lie in it.
    scene = paper_scene().at_dimensionless_length(0.8, 0.435)
    forces = [
        sbt.solve_periodic(scene, sbt.paper_wire(), n, 32, periodic_tolerance=1e-7,
                           max_periods=200).mean_force_n
        for n in (8, 16, 32)
    ]
    observed = _order(np.diff(forces))
    assert 1.68 <= observed[0] <= 2.07, observed
    assert 1.68 <= sbt.SPACE_ORDER <= 2.07


def test_adaptive_prediction_matches_the_independent_chain_at_calL_1_73():
    # Reference: an independent regularized-Stokeslet chain with Blake's images (issue 24),
    # paper tail and wire, a0 = 0.435, calL = 1.73: <F> = 6.9162e-4 N (to 5 digits). The
    # uniform-segment rod used to reach 0.98915 of it at N = 32.
    scene = paper_scene().at_dimensionless_length(1.73, 0.435)
    pred = sbt.predict(scene, tolerance=0.003)
    assert pred.mean_force_n / 6.9162e-4 == pytest.approx(1.0, abs=0.003)
    assert abs(pred.mean_force_n / 6.9162e-4 - 1.0) <= 1.5 * pred.error_estimate
    assert pred.error_estimate <= 0.003
    assert "adaptive: within tolerance 0.003" in pred.message


def test_options_are_checked():
    with pytest.raises(ValueError, match="n_segments"):
        sbt.solve_periodic(paper_scene(), None, 2, 64)
    with pytest.raises(ValueError, match="order"):
        sbt.solve_periodic(paper_scene(), None, 8, 16, order=5)
    with pytest.raises(ValueError, match="hydrodynamics"):
        sbt.solve_periodic(paper_scene(), None, 8, 16, hydrodynamics="bem")
    with pytest.raises(ValueError, match="wall_distance_m"):
        sbt.Wire(3.18, 5e-4, 1e-4)
    with pytest.raises(ModelError, match="not slender"):
        sbt.solve_periodic(paper_scene(), sbt.Wire(3.18, 0.05, None), 8, 16)


# ---------------------------------------------------------------- the ladder


def _map(rft_error: float, sbt_error: float = 0.0) -> sbt.RftErrorMap:
    shape = (2, 2, 2, 2)
    return sbt.RftErrorMap({
        "slenderness": [100.0, 1000.0],
        "length_over_wall": [0.0, 5.0],
        "dimensionless_lengths": [1.0, 4.0],
        "amplitudes_rad": [0.1, 1.0],
        "relative_error": np.full(shape, rft_error).tolist(),
        "sbt_error_estimate": np.full(shape, sbt_error).tolist(),
    })


def test_map_lookup_is_conservative_and_keeps_wall_and_free_space_apart():
    shape = (2, 2, 2, 2)
    table = np.full(shape, 0.01)
    table[:, 1] = 0.08  # with a wall
    table[1, 1, 1, 1] = 0.2
    data = {
        "slenderness": [100.0, 1000.0],
        "length_over_wall": [0.0, 5.0],
        "dimensionless_lengths": [1.0, 4.0],
        "amplitudes_rad": [0.1, 1.0],
        "relative_error": table.tolist(),
        "sbt_error_estimate": np.zeros(shape).tolist(),
    }
    table_map = sbt.RftErrorMap(data)
    scene = paper_scene(1.31, 0.435)  # L = 0.2 m, calL 2.2
    assert table_map.rft_error(scene, sbt.Wire(3.18, 2 * 0.2 / 800, None)) == 0.01
    assert table_map.rft_error(scene, sbt.Wire(3.18, 2 * 0.2 / 800, 0.04)) == 0.2
    # Outside the grid (L/a = 8000): edge values, doubled.
    assert table_map.rft_error(scene, sbt.Wire(3.18, 2 * 0.2 / 8000, None)) == 0.02
    bad = dict(data, length_over_wall=[1.0, 5.0])
    with pytest.raises(ModelError, match="L/h"):
        sbt.RftErrorMap(bad)
    # The map's SBT values are references only to within their own estimate: it is counted.
    uncertain = sbt.RftErrorMap(dict(data, sbt_error_estimate=np.full(shape, 0.003).tolist()))
    assert uncertain.rft_error(scene, sbt.Wire(3.18, 2 * 0.2 / 800, None)) == pytest.approx(0.013)


@pytest.mark.parametrize(
    ("rft_error", "expected"), [(0.001, "linear"), (0.2, "sbt")]
)
def test_auto_climbs_to_sbt_only_where_rft_misses_the_tolerance(monkeypatch, rft_error, expected):
    monkeypatch.setattr(sbt, "_RFT_MAP", _map(rft_error))
    # The registered sbt entry (its estimate, its wire) with a cheap stand-in for the solver.
    fake = dataclasses.replace(
        methods.entry("sbt"), function=lambda scene, on_step=None, **o: dataclass_sbt(scene, o)
    )
    monkeypatch.setitem(methods.METHODS, "sbt", fake)
    scene = paper_scene(1.31, 0.1)
    pred = methods.predict(scene, tolerance=0.05, wire=sbt.Wire(3.18, 5e-4, 0.04))
    assert pred.method == expected
    assert f"auto: {expected}" in pred.message
    assert f"RFT model error {rft_error:.1e}" in pred.message


def dataclass_sbt(scene, options):
    import dataclasses

    from robochlam_nodes.ehd import linear

    assert isinstance(options["wire"], sbt.Wire)
    return dataclasses.replace(linear.solve(scene, n_points=11, n_phases=8), method="sbt")


def test_rft_methods_count_rft_model_error_when_the_wire_is_known(monkeypatch):
    monkeypatch.setattr(sbt, "_RFT_MAP", _map(0.07))
    scene = paper_scene(1.31, 0.1)
    plain = methods.predict(scene, method="linear")
    counted = methods.predict(scene, method="linear", wire=sbt.Wire(3.18, 5e-4, 0.04))
    assert counted.error_estimate == pytest.approx(plain.error_estimate + 0.07)
    assert "RFT model error 7.0e-02 (RFT-vs-SBT map) included" in counted.message


def test_committed_tables_cover_the_paper_scene():
    scene = paper_scene(1.31, 0.435)
    error = sbt.rft_model_error(scene, sbt.paper_wire())
    assert 0.0 < error < 0.5
    plan = sbt.plan(scene, sbt.paper_wire(), 0.01)
    assert plan.outside == "" and 0.0 < plan.error <= 0.01
    assert plan.n_segments in (16, 32) and 0.0 < plan.cost_s < 5.0
    finer = sbt.plan(scene, sbt.paper_wire(), 0.003)
    assert finer.n_segments > plan.n_segments and finer.cost_s > plan.cost_s


def test_plan_says_when_the_scene_is_outside_the_measured_table():
    scene = paper_scene().at_dimensionless_length(30.0, 0.435)
    assert "calL 30 outside the measured" in sbt.plan(scene, sbt.paper_wire(), 0.01).outside


def test_auto_without_a_wire_says_rft_model_error_is_not_counted(monkeypatch):
    monkeypatch.setattr(sbt, "_RFT_MAP", _map(0.5))
    pred = methods.predict(paper_scene(1.31, 0.1), tolerance=0.05)
    assert pred.method == "linear"
    assert "RFT model error not counted (no wire" in pred.message
