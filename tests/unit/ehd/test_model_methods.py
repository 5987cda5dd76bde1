"""The method table, predict() and the auto choice (accuracy map monkeypatched)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from robochlam_nodes.ehd import linear, methods, nonlinear
from robochlam_nodes.ehd.errors import ConvergenceError, ModelError
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import paper_scene


def _fake_accuracy(linear_error, nonlinear=(16, 20, 0.002), calls=None):
    def linear_relative_error(amplitude_rad, dimensionless_length):
        if calls is not None:
            calls.append(("linear", amplitude_rad, dimensionless_length))
        return linear_error

    def nonlinear_resolution(tolerance, amplitude_rad, dimensionless_length):
        if calls is not None:
            calls.append(("nonlinear", tolerance, amplitude_rad, dimensionless_length))
        return nonlinear

    return SimpleNamespace(
        linear_relative_error=linear_relative_error, nonlinear_resolution=nonlinear_resolution
    )


@pytest.fixture
def spy_nonlinear(monkeypatch):
    """Replace the nonlinear method by a cheap spy that records its options."""
    seen = {}

    def fake(scene, on_step=None, **options):
        seen.update(options)
        pred = linear.solve(scene, n_points=11, n_phases=8)
        return dataclasses.replace(pred, method="nonlinear", error_estimate=0.002)

    monkeypatch.setitem(
        methods.METHODS, "nonlinear", dataclasses.replace(methods.entry("nonlinear"), function=fake)
    )
    return seen


def test_unknown_method_names_registered_ones():
    with pytest.raises(ModelError) as info:
        methods.predict(paper_scene(), method="spectral")
    assert str(info.value) == (
        "unknown method 'spectral'; registered methods are: auto, linear, linear-fd, nonlinear, "
        "periodic, sbt"
    )


def test_method_table_holds_the_five_methods():
    assert list(methods.METHODS) == ["linear", "linear-fd", "nonlinear", "periodic", "sbt"]
    assert methods.method_names() == ["auto", "linear", "linear-fd", "nonlinear", "periodic", "sbt"]


def test_auto_picks_linear_when_its_measured_error_is_within_tolerance(monkeypatch):
    calls = []
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.004, calls=calls))
    scene = paper_scene(1.31, 0.1)
    pred = methods.predict(scene, tolerance=0.01)
    assert pred.method == "linear" and pred.converged
    assert pred.error_estimate == pytest.approx(0.004, rel=1e-6)
    assert "auto: linear" in pred.message
    assert calls[0] == ("linear", 0.1, pytest.approx(scene.dimensionless_length))


def test_auto_picks_nonlinear_at_tabulated_resolution_when_linear_is_too_coarse(
    monkeypatch, spy_nonlinear
):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.05, (24, 32, 0.003)))
    pred = methods.predict(paper_scene(1.31, 0.814), tolerance=0.01)
    assert pred.method == "nonlinear"
    assert spy_nonlinear["n_points"] == 24 and spy_nonlinear["steps_per_period"] == 32
    assert spy_nonlinear["tolerance"] == 0.01
    assert "within tolerance" in pred.message


def test_auto_reports_when_no_method_reaches_tolerance(monkeypatch, spy_nonlinear):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.05, (64, 128, 0.02)))
    pred = methods.predict(paper_scene(1.31, 0.814), tolerance=0.001)
    assert pred.method == "nonlinear"
    assert "above tolerance" in pred.message


def test_auto_needs_the_accuracy_map(monkeypatch):
    def missing():
        raise ModelError("the accuracy map (ehd.accuracy) is not available: test")

    monkeypatch.setattr(methods, "_accuracy", missing)
    with pytest.raises(ModelError, match="accuracy map"):
        methods.predict(paper_scene())
    pred = methods.predict(paper_scene(), method="linear")
    assert "model error not included" in pred.message


def test_auto_rejects_method_options():
    with pytest.raises(ModelError, match="not accepted with method 'auto'"):
        methods.predict(paper_scene(), n_points=40)


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.0, float("nan")])
def test_tolerance_out_of_range_is_rejected(bad):
    with pytest.raises(ValueError, match="tolerance"):
        methods.predict(paper_scene(), method="linear", tolerance=bad)


@pytest.mark.parametrize(
    ("method", "options"),
    [
        ("linear", {}),
        ("linear-fd", {"n_points": 40, "steps_per_period": 64}),
        ("nonlinear", {"n_points": 12, "steps_per_period": 16}),
    ],
)
def test_every_method_returns_a_complete_prediction(monkeypatch, method, options):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.02))
    scene = paper_scene(1.31, 0.435)
    steps = []
    pred = methods.predict(scene, method=method, on_step=lambda d, t: steps.append((d, t)),
                           **options)
    assert isinstance(pred, Prediction) and pred.method == method
    assert pred.converged and pred.message
    assert pred.compute_time_s > 0.0
    assert 0.0 <= pred.error_estimate < 0.1
    assert steps, "progress hook not called"
    assert pred.dimensionless_length == pytest.approx(2.2002, abs=1e-4)
    # Every method agrees with the closed form within the small-slope error at a0 = 0.435 (4 %).
    assert pred.mean_force_n == pytest.approx(linear.mean_thrust(scene), rel=0.04)
    assert pred.dimensionless_force == pytest.approx(
        pred.mean_force_n / scene.force_scale_n, rel=1e-12
    )
    if method == "linear-fd":
        assert pred.error_estimate > 0.02  # model error plus its own discretization
    if method == "nonlinear":
        assert 0.0 < pred.error_estimate < 0.01  # discretization only (no model error)


def test_predict_falls_back_to_linear_when_fd_genuinely_diverges(monkeypatch):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.02))
    scene = paper_scene(1.31)
    pred = methods.predict(scene, method="linear-fd", n_points=40, steps_per_period=64,
                           scheme="explicit-euler")
    assert pred.method == "linear" and not pred.converged
    assert "linear-fd failed" in pred.message and "unstable" in pred.message
    assert pred.mean_force_n == pytest.approx(linear.mean_thrust(scene), rel=1e-12)
    assert np.all(np.isfinite(pred.force_n)) and math.isfinite(pred.mean_force_n)


@pytest.mark.parametrize(
    "failure",
    [
        ConvergenceError("Newton failed after 6 halvings"),
        FloatingPointError("overflow encountered in multiply"),
    ],
)
def test_predict_falls_back_when_nonlinear_raises(monkeypatch, failure):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.05, (16, 20, 0.002)))

    def broken(*args, **kwargs):
        raise failure

    monkeypatch.setattr(nonlinear, "solve_periodic", broken)
    pred = methods.predict(paper_scene(1.31, 0.814))
    assert pred.method == "linear" and not pred.converged
    assert str(failure) in pred.message and "fell back to linear" in pred.message
    assert pred.error_estimate == pytest.approx(0.05, rel=1e-6)


def test_predict_falls_back_when_nonlinear_returns_non_finite(monkeypatch):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.05))
    real = nonlinear.solve_periodic

    def poisoned(*args, **kwargs):
        sol = real(*args, **kwargs)
        bad = sol.thrust_base_n.copy()
        bad[3] = np.nan
        return dataclasses.replace(sol, thrust_base_n=bad, mean_force_n=math.nan)

    monkeypatch.setattr(nonlinear, "solve_periodic", poisoned)
    pred = methods.predict(paper_scene(1.31, 0.435), method="nonlinear", n_points=12,
                           steps_per_period=16)
    assert pred.method == "linear" and not pred.converged
    assert "non-finite" in pred.message
    assert np.all(np.isfinite(pred.force_n))


def test_linear_errors_are_not_swallowed(monkeypatch):
    monkeypatch.setattr(methods, "_accuracy", lambda: _fake_accuracy(0.05))
    with pytest.raises(ValueError, match="n_points"):
        methods.predict(paper_scene(), method="linear", n_points=1)


def test_auto_with_the_measured_accuracy_map():
    # Integration with ehd.accuracy (measured table): small amplitude -> linear; the paper's
    # a0 = 0.435 is about 2.5 % off in the linear theory -> the periodic-orbit solver (the
    # cheapest nonlinear method) at 1 %, linear at 5 %.
    accuracy = pytest.importorskip("robochlam_nodes.ehd.accuracy")
    small = methods.predict(paper_scene(1.31, 0.1))
    assert small.method == "linear"
    assert small.error_estimate == pytest.approx(
        accuracy.linear_relative_error(0.1, small.dimensionless_length), rel=1e-6
    )
    assert small.error_estimate < 0.01
    paper = paper_scene(1.31, 0.435)
    strict = methods.predict(paper, tolerance=0.01)
    assert strict.method == "periodic" and strict.converged
    assert strict.error_estimate <= 0.01
    loose = methods.predict(paper, tolerance=0.05)
    assert loose.method == "linear"
    # The measured linear error is what separates them.
    gap = abs(loose.mean_force_n - strict.mean_force_n) / abs(strict.mean_force_n)
    assert gap == pytest.approx(loose.error_estimate, rel=0.2)


@pytest.mark.parametrize("omega", [0.50, 1.31, 5.24])
def test_full_second_order_thrust_matches_nonlinear_solver_at_small_amplitude(omega):
    # a0 = 0.01: the nonlinear instantaneous thrust must equal the linear theory's full
    # second-order force (with the retraction drag) to O(a0^2) = 1e-4 relative; eq. 7 taken
    # instantaneously misses the 2-omega oscillation by 25-75 %.
    scene = paper_scene(omega, 0.01)
    sol = nonlinear.solve_periodic(scene, 21, 48)
    full = linear.instantaneous_thrust(scene, sol.phases_rad)
    peak = np.max(np.abs(full))
    np.testing.assert_allclose(sol.thrust_base_n, full, atol=2e-4 * peak)
    mean, _ = linear.thrust_harmonics(scene)
    ell = np.asarray(scene.dimensionless_length)
    d1, d2, d3 = linear._base_derivatives(linear.coefficients(ell), ell)
    unit = omega * 0.01**2 * scene.penetration_length_m**2
    beta2 = complex(d1 * d3 - 0.5 * d2 * d2)
    eq7_only = mean - 0.5 * unit * scene.drag.difference_pa_s * (
        beta2 * np.exp(2j * sol.phases_rad)).real
    assert np.max(np.abs(sol.thrust_base_n - eq7_only)) > 0.2 * peak


def test_nonlinear_shapes_between_solver_nodes_keep_the_solver_accuracy():
    """Coarse solver nodes (13 in s, 24 phases) are interpolated spectrally, not linearly."""
    scene = paper_scene(5.24, 0.435)
    coarse = methods.predict(scene, method="nonlinear", n_points=13, steps_per_period=24)
    fine = methods.predict(scene, method="nonlinear", n_points=33, steps_per_period=128)
    assert coarse.s_m.size == 101 and coarse.phases_rad.size >= 64
    worst = 0.0
    for phase in np.linspace(0.0, 2 * math.pi, 25)[:-1] + 0.05:  # off the solver's phases
        _, xc, yc = coarse.shape_at(phase)
        _, xf, yf = fine.shape_at(phase)
        worst = max(worst, float(np.sqrt(np.mean((np.interp(xf, xc, yc) - yf) ** 2))))
    # Linear interpolation between those nodes was off by ~0.1-0.3 mm; spectral: < 0.02 mm.
    assert worst < 2e-5


_FIRST_SOLVES = """
import json, sys
from robochlam_nodes.ehd import methods
from robochlam_nodes.ehd.scene import paper_scene
loaded = set(sys.modules)
for method in ("auto", "linear", "linear-fd", "nonlinear", "periodic"):
    methods.predict(paper_scene(1.31, 0.435), method=method)
print(json.dumps(sorted(set(sys.modules) - loaded)))
"""


def test_first_solves_of_a_fresh_process_import_nothing():
    # What the first prediction of a process imported (the solvers, the accuracy map and its
    # tables) was most of its cost (bench/results/first_solve.md); importing methods does it.
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_SOLVES], capture_output=True, text=True, timeout=120,
        check=True,
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
