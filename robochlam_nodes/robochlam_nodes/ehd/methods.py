"""The method registry, ``predict`` and the ``auto`` choice.

Every entry of :data:`METHODS` is a :class:`Method`: the function (called as
``METHODS[name](scene, on_step=None, **options)``, returning a
:class:`~robochlam_nodes.ehd.prediction.Prediction` whose ``error_estimate`` is the estimated
relative error of the mean force against the converged nonlinear (eqs. 5-6) solution of
resistive-force theory), what it needs from the scene, whether it steps in time, whether it may
fail to converge (then ``predict`` falls back to ``linear``), and its error estimate for
``auto`` (``estimate(scene, tolerance) -> Candidate(options, error, cost_s)``). Adding a method
is one entry; :func:`choose` has no special case by name.

* ``linear``: closed form (:mod:`.linear`); error = the measured small-slope model error
  ``accuracy.linear_relative_error(a0, calL)``.
* ``linear-fd``: time-stepped small-slope equation (:mod:`.linear_fd`); error = the model error
  plus its own discretization error (measured against the closed form). It is never more
  accurate than ``linear``, so it offers ``auto`` no estimate; it exists for transients and
  checks.
* ``nonlinear``: eqs. 5-6 stepped to periodic steady state (:mod:`.nonlinear`); error = the
  largest of the tabulated discretization error of the chosen resolution
  (``accuracy.nonlinear_resolution``), the disagreement of its two force forms and its
  period-to-period change.
* ``periodic``: eqs. 5-6, the periodic orbit solved directly by Newton, spectral in time and
  arc length (:mod:`.periodic`); error = the tabulated discretization error of the resolution
  (``accuracy.periodic_resolution``) or the force-form disagreement, whichever is larger.
* ``sbt``: the rung above RFT, non-local hydrodynamics with the tank's wall (:mod:`.sbt`);
  error = its own discretization error against converged Stokes flow (Richardson with the
  measured order, N adaptive to the tolerance); ``auto`` weighs it with the level and cost the
  measured resolution table expects (:func:`.sbt.plan`). Given a ``wire``
  (viscosity, diameter, wall), the RFT methods add RFT's own model error measured against it
  (``sbt.rft_model_error``), and ``auto`` climbs to ``sbt`` where RFT then misses the tolerance.

``auto`` takes the cheapest candidate (measured costs of the accuracy map) whose estimate is
within the tolerance, else the most accurate one. The estimates come from the measured tables
of :mod:`.accuracy`, :mod:`.sbt`'s resolution table and the RFT-vs-SBT map, not from a rule of
thumb. Where the chosen candidate's estimate is read outside the measured region of its table
(``Candidate.outside``: calL, a0, L/h or L/a beyond the grid), it is no measurement and ``auto``
checks instead (:func:`_checked`): with a wire it runs ``sbt``, which measures its own error;
without, ``periodic`` at two resolutions, returning the finer one with their difference as its
estimate. The message says which, and states the final estimate against the tolerance. A named
method outside its table says in its message that its tabulated error is an edge value.

All methods predict the periodic steady state. Transients from rest are stepped with
:func:`robochlam_nodes.ehd.linear_fd.simulate` (small slopes) or
:class:`robochlam_nodes.ehd.nonlinear.NonlinearTail`.

Failures of a method that may fail (:class:`~robochlam_nodes.ehd.errors.ConvergenceError`,
floating-point errors, non-finite values) make :func:`predict` fall back to ``linear``, with
``converged=False`` and the reason in ``message``; a Prediction never holds NaN. So do results
that are not credible, which :func:`predict` refuses instead of returning them as converged:

* an error estimate above :data:`MAX_CREDIBLE_ERROR` (50 %): the method says itself that its
  number is not known to within a factor of two;
* two force forms (the base force and the integrated drag, equal for an exact solution) that
  differ by more than :data:`MAX_FORM_DISAGREEMENT` (10 %): the solution is not resolved, whatever
  a table says of its resolution (at A = 1e-8, calL = 35, ``periodic`` returned calF = 4.2 with
  forms 97 % apart);
* no periodic state within the method's period limit (the time steppers raise).

Every call of :func:`predict` has a time budget (``time_budget_s``, default
:data:`DEFAULT_TIME_BUDGET_S`): the progress hook of a method that ran past it raises
:class:`~robochlam_nodes.ehd.errors.TimeBudgetError`, which falls back like a failure and says
after how many steps the budget ran out. Methods report progress per time step (``nonlinear``,
``linear-fd``, ``sbt``, including its resolution checks) or once per solve (``linear``,
``periodic``: a bounded Newton iteration), so the budget is overrun by at most one step or solve.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from robochlam_nodes.ehd import linear, linear_fd, nonlinear, periodic
from robochlam_nodes.ehd.errors import ConvergenceError, ModelError, TimeBudgetError
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Scene
from robochlam_nodes.ehd.spectral import barycentric_interpolate, periodic_resample

ProgressHook = Callable[[int, int], None]
DEFAULT_TOLERANCE = 0.01
# Nonlinear resolution used when neither the caller nor the accuracy table chooses one.
_NONLINEAR_DEFAULT_POINTS = 21
_NONLINEAR_DEFAULT_STEPS = 24
#: Estimated relative error above which a result is refused (``converged=False``, fallback).
MAX_CREDIBLE_ERROR = 0.5
#: Relative disagreement of the two force forms above which a result is refused.
MAX_FORM_DISAGREEMENT = 0.1
#: Wall-time budget of one :func:`predict` call [s] (None: unlimited).
DEFAULT_TIME_BUDGET_S = 60.0


def _import_accuracy() -> tuple[Any, str]:
    try:
        from robochlam_nodes.ehd import accuracy
    except ImportError as exc:
        return None, str(exc)
    return accuracy, ""


# The solvers and the accuracy map (which reads the measured tables) are imported with this
# module, not at the first prediction: their imports were most of a fresh process's first solve
# (bench/results/first_solve.md). ``sbt`` stays lazy: its solve takes 0.3 s, so its import
# (~7 ms) is no matter there, and every other caller would pay it.
_ACCURACY, _ACCURACY_ERROR = _import_accuracy()


def _accuracy() -> Any:
    """The accuracy-map module (imported with this one).

    Raises:
        ModelError: It could not be imported.
    """
    if _ACCURACY is None:
        raise ModelError(f"the accuracy map (ehd.accuracy) is not available: {_ACCURACY_ERROR}")
    return _ACCURACY


def _model_error(scene: Scene) -> tuple[float, str]:
    """Measured small-slope model error of the mean force and a note for the message."""
    a0 = scene.actuation.amplitude_rad
    try:
        err = float(_accuracy().linear_relative_error(a0, scene.dimensionless_length))
    except ModelError as exc:
        return 0.0, f"; small-slope model error not included ({exc})"
    if not (math.isfinite(err) and err >= 0.0):
        raise ModelError(f"accuracy.linear_relative_error returned {err}")
    outside = _outside(_accuracy(), "linear", scene)
    if outside:
        return err, f"; small-slope model error {err:.1e} is an edge value, not a measurement " \
                    f"({outside})"
    return err, ""


def _linear_method(
    scene: Scene,
    on_step: ProgressHook | None = None,
    n_points: int = 101,
    n_phases: int = 64,
) -> Prediction:
    """METHODS['linear']: closed-form small-slope solution with its measured model error."""
    start = time.perf_counter()
    pred = linear.solve(scene, n_points=n_points, n_phases=n_phases, on_step=on_step)
    model, note = _model_error(scene)
    return dataclasses.replace(
        pred,
        error_estimate=model + pred.error_estimate,
        message=pred.message + note,
        compute_time_s=time.perf_counter() - start,
    )


def _linear_fd_method(
    scene: Scene,
    on_step: ProgressHook | None = None,
    n_points: int = 100,
    steps_per_period: int = 256,
    scheme: str = "crank-nicolson",
    n_phases: int = 64,
) -> Prediction:
    """METHODS['linear-fd']: time-stepped small-slope solution (periodic orbit)."""
    start = time.perf_counter()
    pred = linear_fd.solve(
        scene,
        n_points=n_points,
        steps_per_period=steps_per_period,
        scheme=scheme,
        n_phases=n_phases,
        on_step=on_step,
    )
    model, note = _model_error(scene)
    return dataclasses.replace(
        pred,
        error_estimate=model + pred.error_estimate,
        message=pred.message + note,
        compute_time_s=time.perf_counter() - start,
    )


#: Uniform arc-length samples and phases of the nonlinear method's output record.
_SHAPE_POINTS = 101
_MIN_PHASES = 64


def _spectral_resample(
    phases: np.ndarray, force: np.ndarray, s: np.ndarray, x: np.ndarray, y: np.ndarray
) -> dict[str, np.ndarray]:
    """The solver's output on a fine grid, interpolated spectrally.

    The solver's nodes are few (Chebyshev-Lobatto in s, uniform steps in phase): the Prediction's
    linear interpolation between them would cost shapes about 0.1-0.3 mm at the cheap
    resolutions ``auto`` picks. Barycentric interpolation in s and trigonometric (FFT)
    interpolation in the periodic phase keep the solver's own accuracy on 101 uniform points and
    at least 64 phases.
    """
    m = max(_MIN_PHASES, phases.size)
    if m > phases.size:
        force = periodic_resample(force, m)
        x = periodic_resample(x, m, axis=0)
        y = periodic_resample(y, m, axis=0)
        phases = phases[0] + np.arange(m) * (2.0 * math.pi / m)
    s_uniform = np.linspace(0.0, float(s[-1]), _SHAPE_POINTS)
    x = barycentric_interpolate(s, x, s_uniform, axis=1)
    y = barycentric_interpolate(s, y, s_uniform, axis=1)
    return {"phases_rad": phases, "force_n": force, "s_m": s_uniform, "x_m": x, "y_m": y}


def _check_forms(forms: float, scene: Scene, mean_force_n: float) -> None:
    """Refuse a solution whose two force forms disagree by more than MAX_FORM_DISAGREEMENT.

    Raises:
        ConvergenceError: Naming the disagreement and the refused calF.
    """
    if not forms <= MAX_FORM_DISAGREEMENT:
        raise ConvergenceError(
            f"not resolved: its two force forms differ by {forms:.0%} "
            f"(> {MAX_FORM_DISAGREEMENT:.0%}; refused calF = "
            f"{scene.dimensionless_force(mean_force_n):.3g})"
        )


def _nonlinear_method(
    scene: Scene,
    on_step: ProgressHook | None = None,
    n_points: int | None = None,
    steps_per_period: int | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    n_phases: int | None = None,
    **solver_options: Any,
) -> Prediction:
    """METHODS['nonlinear']: eqs. 5-6 to periodic steady state.

    Without ``n_points``/``steps_per_period`` the resolution comes from
    ``accuracy.nonlinear_resolution(tolerance, a0, calL)``. Extra options go to
    :func:`robochlam_nodes.ehd.nonlinear.solve_periodic`. ``n_phases`` is accepted for
    symmetry with the other methods; the phases are the solver's steps.
    """
    start = time.perf_counter()
    if scene.force_scale_n == 0.0:
        raise ModelError("calF is undefined for isotropic drag (xi_perp == xi_par)")
    a0 = scene.actuation.amplitude_rad
    ell = scene.dimensionless_length
    table_error = 0.0
    source = "given"
    if n_points is not None and steps_per_period is not None:
        # Tabulated error of a given resolution, when the map offers that look-up.
        try:
            lookup = getattr(_accuracy(), "nonlinear_error", None)
            if lookup is not None:
                table_error = float(lookup(n_points, steps_per_period, a0, ell))
                source = "given; error from the accuracy map"
        except ModelError:
            table_error = 0.0
    else:
        try:
            acc = _accuracy()
            pts, steps, table_error = acc.nonlinear_resolution(tolerance, a0, ell)
            source = "from the accuracy map"
            outside = _outside(acc, "nonlinear", scene)
            if outside:
                source += f"; its error is an edge value, not a measurement: {outside}"
        except ModelError:
            pts, steps = _NONLINEAR_DEFAULT_POINTS, _NONLINEAR_DEFAULT_STEPS
            source = "default (accuracy map unavailable)"
        n_points = int(pts) if n_points is None else n_points
        steps_per_period = int(steps) if steps_per_period is None else steps_per_period
    sol = nonlinear.solve_periodic(
        scene,
        n_points=n_points,
        steps_per_period=steps_per_period,
        on_step=on_step,
        **solver_options,
    )
    arrays = (sol.thrust_base_n, sol.thrust_drag_n, sol.x_m, sol.y_m)
    if not (math.isfinite(sol.mean_force_n) and all(np.all(np.isfinite(a)) for a in arrays)):
        raise ConvergenceError("nonlinear solver produced non-finite values")
    mean = float(sol.mean_force_n)
    ref = max(abs(mean), 1e-300)
    forms = abs(float(np.mean(sol.thrust_drag_n)) - mean) / ref
    _check_forms(forms, scene, mean)
    error = max(float(table_error), forms, float(sol.periodic_change))
    return Prediction(
        method="nonlinear",
        mean_force_n=mean,
        dimensionless_length=ell,
        dimensionless_force=scene.dimensionless_force(mean),
        compute_time_s=time.perf_counter() - start,
        error_estimate=error,
        converged=True,
        message=(
            f"N = {n_points}, {steps_per_period} steps per period ({source}); periodic after "
            f"{sol.periods} periods; force forms differ by {forms:.1e}"
        ),
        **_spectral_resample(sol.phases_rad, sol.thrust_base_n, sol.s_m, sol.x_m, sol.y_m),
    )


#: A base-angle harmonic smaller than this fraction of the fundamental is below the periodic
#: solver's resolution rule (its thrust is ~1e-12 of the mean).
HARMONIC_RESOLVED = 1e-6


def _resolved_phases(scene: Scene) -> int:
    """Half-period samples K that carry every harmonic of the base angle above HARMONIC_RESOLVED.

    psi holds the odd harmonics 1..K-1, so K is the smallest even number above the largest k.
    """
    act = scene.actuation
    ks = [k for k, h in act.harmonics() if abs(h) > HARMONIC_RESOLVED * act.amplitude_rad]
    return max(ks) + 1 if max(ks) > 1 else 2


def _periodic_method(
    scene: Scene,
    on_step: ProgressHook | None = None,
    n_points: int | None = None,
    n_harmonics: int | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    n_phases: int | None = None,
    initial: Any = None,
    tabulated: bool = True,
) -> Prediction:
    """METHODS['periodic']: eqs. 5-6, periodic orbit solved directly (:mod:`.periodic`).

    ``n_points`` Chebyshev nodes and ``n_harmonics`` half-period Fourier samples K (psi holds
    the odd harmonics 1..K-1); without them the resolution comes from
    ``accuracy.periodic_resolution(tolerance, a0, calL)``. Error estimate: the largest of the
    tabulated discretization error of that resolution and the disagreement of the two force
    forms. ``n_phases`` is accepted for symmetry (the output is resampled to >= 64 phases);
    ``initial`` is a neighbouring :class:`~robochlam_nodes.ehd.periodic.PeriodicOrbit`.
    ``tabulated=False`` leaves the table out (the estimate is then the force-form disagreement
    only: for a caller that measures the resolution error itself, ``auto``'s check).
    """
    del n_phases
    start = time.perf_counter()
    if scene.force_scale_n == 0.0:
        raise ModelError("calF is undefined for isotropic drag (xi_perp == xi_par)")
    a0 = scene.actuation.amplitude_rad
    ell = scene.dimensionless_length
    table_error = 0.0
    source = "given"
    resolved = _resolved_phases(scene)
    raised = f"; K raised to {resolved} for the base angle's harmonics"
    if n_harmonics is not None and n_harmonics < resolved:
        n_harmonics = resolved
        source += raised
    acc = None
    try:
        acc = _accuracy()
    except ModelError:
        source += "; no accuracy map"
    if n_points is None or n_harmonics is None:
        if acc is not None and hasattr(acc, "periodic_resolution"):
            pts, harm, table_error, _ = acc.periodic_resolution(tolerance, a0, ell)
            source = "from the accuracy map"
            outside = _outside(acc, "periodic", scene)
            if outside:
                source += f"; its error is an edge value, not a measurement: {outside}"
        else:
            pts, harm = periodic.DEFAULT_POINTS, periodic.DEFAULT_PHASES
            source = "default (accuracy map unavailable)"
        n_points = int(pts) if n_points is None else n_points
        n_harmonics = int(harm) if n_harmonics is None else n_harmonics
    elif not tabulated:
        source += "; no table error"
    elif acc is not None and hasattr(acc, "periodic_error"):
        table_error = float(acc.periodic_error(n_points, n_harmonics, a0, ell))
        source += "; error from the accuracy map"
    if n_harmonics < resolved:
        n_harmonics = resolved
        source += raised
    sol = periodic.solve(scene, n_points, n_harmonics, initial=initial, on_step=on_step)
    mean = float(sol.mean_force_n)
    forms = abs(float(np.mean(sol.thrust_drag_n)) - mean) / max(abs(mean), 1e-300)
    _check_forms(forms, scene, mean)
    return Prediction(
        method="periodic",
        mean_force_n=mean,
        dimensionless_length=ell,
        dimensionless_force=scene.dimensionless_force(mean),
        compute_time_s=time.perf_counter() - start,
        error_estimate=max(float(table_error), forms),
        converged=True,
        message=(
            f"N = {n_points}, K = {n_harmonics} half-period samples ({source}); periodic orbit "
            f"in {sol.newton_iterations} Newton iterations; force forms differ by {forms:.1e}"
        ),
        **_spectral_resample(sol.phases_rad, sol.thrust_base_n, sol.s_m, sol.x_m, sol.y_m),
    )


@dataclass(frozen=True, slots=True)
class Candidate:
    """What a method offers ``auto`` for one scene and tolerance.

    Attributes:
        options: Keyword options the method is called with.
        error: Its estimated relative error of the mean force (>= 0).
        cost_s: Its estimated compute time [s] (measured tables).
        outside: Empty when ``error`` is read inside the measured region of its table; else why
            it is not (the value is then an edge value, not a measurement, and ``auto`` checks).
    """

    options: dict[str, Any]
    error: float
    cost_s: float
    outside: str = ""


#: ``estimate(scene, tolerance)`` (``estimate(scene, tolerance, wire)`` for ``takes_wire``).
Estimator = Callable[..., "Candidate | None"]


@dataclass(frozen=True, slots=True)
class Method:
    """One registered method: everything ``predict`` and ``auto`` need to know about it.

    Attributes:
        function: ``function(scene, on_step=None, **options) -> Prediction``.
        needs: Names of Scene attributes that must be present and not None (e.g. a wall
            geometry); a scene without them is not offered to the method.
        steps_in_time: True for methods that integrate a transient to steady state.
        may_fail: True when the method can fail to converge (time stepping, Newton):
            ``predict`` then falls back to ``linear`` instead of raising.
        estimate: ``estimate(scene, tolerance) -> Candidate | None`` for ``auto`` (None, or
            an estimator returning None: ``auto`` never picks it).
        takes_tolerance: ``predict`` passes its ``tolerance`` to the method (resolution choice).
        local_drag: Resistive-force theory (local drag): when the wire is known, RFT's own
            model error (measured against non-local hydrodynamics) is added to its estimates.
        takes_wire: The method needs the wire (radius, wall): it and its estimator receive it
            (``estimate(scene, tolerance, wire)``, wire possibly None).
        base_harmonics: The method solves a base angle with odd harmonics (the Scotch yoke's,
            :meth:`Actuation.scotch_yoke`); one without it takes a sinusoid only.
    """

    function: Callable[..., Prediction]
    needs: tuple[str, ...] = ()
    steps_in_time: bool = False
    may_fail: bool = False
    estimate: Estimator | None = None
    takes_tolerance: bool = False
    local_drag: bool = True
    takes_wire: bool = False
    base_harmonics: bool = False

    def __call__(
        self, scene: Scene, on_step: ProgressHook | None = None, **options: Any
    ) -> Prediction:
        """Run the method: ``function(scene, on_step=on_step, **options)``."""
        return self.function(scene, on_step=on_step, **options)

    def missing(self, scene: Scene) -> list[str]:
        """The needs the scene does not provide."""
        missing = [need for need in self.needs if getattr(scene, need, None) is None]
        if not self.base_harmonics and not scene.actuation.is_sinusoidal:
            missing.append("a sinusoidal base angle (this one has odd harmonics)")
        return missing


def _cost(acc: Any, name: str, *args: Any) -> float:
    """A measured cost from the accuracy map, or inf when it has none."""
    lookup = getattr(acc, name, None)
    if lookup is None:
        return math.inf
    try:
        return float(lookup(*args))
    except (ModelError, ValueError):
        return math.inf


def _outside(acc: Any, table: str, scene: Scene) -> str:
    """The accuracy map's reason why the scene is outside a table ('' inside, or no such check)."""
    lookup = getattr(acc, "outside", None)
    if lookup is None:
        return ""
    return str(lookup(table, scene.actuation.amplitude_rad, scene.dimensionless_length))


def _estimate_linear(scene: Scene, tolerance: float) -> Candidate:
    acc = _accuracy()
    a0, ell = scene.actuation.amplitude_rad, scene.dimensionless_length
    err = float(acc.linear_relative_error(a0, ell))
    return Candidate({}, err, _cost(acc, "linear_cost"), _outside(acc, "linear", scene))


def _estimate_nonlinear(scene: Scene, tolerance: float) -> Candidate:
    acc = _accuracy()
    pts, steps, err = acc.nonlinear_resolution(
        tolerance, scene.actuation.amplitude_rad, scene.dimensionless_length
    )
    options = {"n_points": int(pts), "steps_per_period": int(steps), "tolerance": tolerance}
    return Candidate(
        options,
        float(err),
        _cost(acc, "nonlinear_cost", int(pts), int(steps)),
        _outside(acc, "nonlinear", scene),
    )


def _estimate_periodic(scene: Scene, tolerance: float) -> Candidate | None:
    acc = _accuracy()
    lookup = getattr(acc, "periodic_resolution", None)
    if lookup is None:
        return None
    a0, ell = scene.actuation.amplitude_rad, scene.dimensionless_length
    pts, harm, err, cost = lookup(tolerance, a0, ell)
    options = {"n_points": int(pts), "n_harmonics": int(harm), "tolerance": tolerance}
    return Candidate(options, float(err), float(cost), _outside(acc, "periodic", scene))


def _sbt_method(scene: Scene, on_step: ProgressHook | None = None, **options: Any) -> Prediction:
    """METHODS['sbt']: non-local hydrodynamics with the wall (:func:`.sbt.predict`)."""
    from robochlam_nodes.ehd import sbt

    return sbt.predict(scene, on_step=on_step, **options)


def _estimate_sbt(scene: Scene, tolerance: float, wire: Any) -> Candidate | None:
    """The ``sbt`` candidate, offered only with a wire.

    The level its adaptive resolution is expected to stop at for ``tolerance``, with that
    level's error and the cost model's CPU time, from the measured table (:func:`.sbt.plan`).
    """
    if wire is None:
        return None
    from robochlam_nodes.ehd import sbt

    plan = sbt.plan(scene, wire, tolerance)
    return Candidate({"wire": wire}, plan.error, plan.cost_s, plan.outside)


METHODS: dict[str, Method | Callable[..., Prediction]] = {
    "linear": Method(_linear_method, estimate=_estimate_linear, base_harmonics=True),
    "linear-fd": Method(_linear_fd_method, steps_in_time=True, may_fail=True),
    "nonlinear": Method(
        _nonlinear_method,
        steps_in_time=True,
        may_fail=True,
        estimate=_estimate_nonlinear,
        takes_tolerance=True,
        base_harmonics=True,
    ),
    "periodic": Method(
        _periodic_method, may_fail=True, estimate=_estimate_periodic, takes_tolerance=True,
        base_harmonics=True,
    ),
    "sbt": Method(
        _sbt_method,
        steps_in_time=True,
        may_fail=True,
        takes_tolerance=True,
        estimate=_estimate_sbt,
        local_drag=False,
        takes_wire=True,
    ),
}
"""Registered methods. An entry is a :class:`Method`; a bare function
``f(scene, on_step=None, **options) -> Prediction`` is accepted as ``Method(f)`` (named
explicitly only, never picked by ``auto``, no fall-back). ``auto`` ranks by estimated cost,
not by this order."""


def entry(name: str) -> Method:
    """The registered :class:`Method` of a name (a bare function is wrapped as ``Method(f)``).

    Raises:
        ModelError: For an unknown name.
    """
    value = METHODS.get(name)
    if value is None:
        raise _unknown(name)
    return value if isinstance(value, Method) else Method(value)


def _rft_model_error(scene: Scene, wire: Any) -> tuple[float, str]:
    """RFT's own model error (measured against ``sbt``) for a scene with a known wire.

    Returns (relative error, note). Without a wire (viscosity, diameter, wall) RFT's error
    cannot be looked up and is not counted (0, with a note saying so).
    """
    if wire is None:
        return 0.0, "RFT model error not counted (no wire: give viscosity and diameter)"
    from robochlam_nodes.ehd import sbt

    err = float(sbt.rft_model_error(scene, wire))
    outside = sbt.rft_outside(scene, wire)
    if outside:
        return err, f"RFT model error {err:.1e} is an edge value, not a measurement ({outside})"
    return err, f"RFT model error {err:.1e} (RFT-vs-SBT map)"


def method_names() -> list[str]:
    """Names accepted by :func:`predict`: ``auto`` and the registered methods."""
    return ["auto", *METHODS]


def _unknown(name: str) -> ModelError:
    return ModelError(
        f"unknown method {name!r}; registered methods are: {', '.join(method_names())}"
    )


def _ladder_reason(scene: Scene, wire: Any, name: str) -> str:
    """Why ``auto`` stopped at its rung, as far as RFT's own model error is concerned."""
    _, rft_note = _rft_model_error(scene, wire)
    if wire is None:
        return f"; {rft_note}"
    if name == "sbt":
        return f"; climbed to sbt: RFT misses the tolerance, {rft_note}"
    return f"; {rft_note} included"


def choose(
    scene: Scene, tolerance: float = DEFAULT_TOLERANCE, wire: Any = None
) -> tuple[str, dict[str, Any], float]:
    """The ``auto`` choice: cheapest registered method whose estimated error is within tolerance.

    Every entry with an ``estimate`` and whose ``needs`` the scene provides is asked for a
    :class:`Candidate`; the cheapest within ``tolerance`` wins (ties: registration order). With
    a ``wire``, RFT's own model error is added to the local-drag methods' estimates, so
    ``auto`` climbs to the non-local rung only where RFT misses the tolerance.

    Args:
        scene: The scene (a0 and calL matter).
        tolerance: Requested relative error of the mean force (> 0).
        wire: Optional :class:`~robochlam_nodes.ehd.sbt.Wire` (viscosity, diameter, wall): with
            it, RFT's own model error (the RFT-vs-SBT map) is added to the estimates of the RFT
            methods, and ``sbt`` is chosen when they then miss the tolerance.

    Returns:
        (method name, options for it, estimated relative error). When no method reaches the
        tolerance, the most accurate candidate is returned with its (larger) estimate.

    Raises:
        ModelError: If the accuracy map is unavailable.
    """
    name, cand = choose_candidate(scene, tolerance, wire)
    return name, dict(cand.options), float(cand.error)


def choose_candidate(
    scene: Scene, tolerance: float = DEFAULT_TOLERANCE, wire: Any = None
) -> tuple[str, Candidate]:
    """:func:`choose` with the whole :class:`Candidate` (its ``outside`` included).

    With a wire, a local-drag candidate is also ``outside`` where the RFT-vs-SBT map does not
    cover the scene.
    """
    tol = _check_tolerance(tolerance)
    rft_err, _ = _rft_model_error(scene, wire)
    rft_outside = ""
    if wire is not None:
        from robochlam_nodes.ehd import sbt

        rft_outside = sbt.rft_outside(scene, wire)
    candidates: list[tuple[str, Candidate]] = []
    for name in METHODS:
        method = entry(name)
        if method.estimate is None or method.missing(scene):
            continue
        if method.takes_wire:
            cand = method.estimate(scene, tol, wire)
        else:
            cand = method.estimate(scene, tol)
        if cand is None:
            continue
        if method.local_drag and rft_err:
            cand = dataclasses.replace(cand, error=cand.error + rft_err)
        if method.local_drag and rft_outside:
            cand = dataclasses.replace(
                cand, outside="; ".join(v for v in (cand.outside, rft_outside) if v)
            )
        candidates.append((name, cand))
    if not candidates:
        raise ModelError("no registered method offers an error estimate for this scene")
    within = [(c.cost_s, i) for i, (_, c) in enumerate(candidates) if c.error <= tol]
    if within:
        best = candidates[min(within)[1]]
    else:
        best = min(candidates, key=lambda item: item[1].error)
    return best


#: Resolution of the two-resolution check of ``periodic`` outside the measured tables: at
#: least CHECK_POINTS_PER_CALL calL + 9 Chebyshev nodes (the base layer has width ~ L / calL),
#: at most 49, then 16 more nodes and twice the half-period samples.
CHECK_POINTS_PER_CALL = 4.0


def _check_resolutions(scene: Scene, tolerance: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """The coarse and the fine (n_points, K) of the periodic check."""
    a0, ell = scene.actuation.amplitude_rad, scene.dimensionless_length
    try:
        pts, harm, _, _ = _accuracy().periodic_resolution(tolerance, a0, ell)
    except (ModelError, AttributeError):
        pts, harm = periodic.DEFAULT_POINTS, periodic.DEFAULT_PHASES
    want = math.ceil(CHECK_POINTS_PER_CALL * ell) + 9
    n1 = min(49, max(int(pts), want))
    k1 = max(int(harm), 8)
    return (n1, k1), (n1 + 16, min(128, 2 * k1))


def _checked(
    scene: Scene,
    tol: float,
    wire: Any,
    name: str,
    cand: Candidate,
    on_step: ProgressHook | None,
    time_budget_s: float | None,
    options: dict[str, Any],
) -> Prediction:
    """``auto`` where the chosen estimate is read outside the measured region: check it.

    With a wire the check is the non-local rung, which measures its own error (resolution
    levels and Richardson). Without one, ``periodic`` at two resolutions
    (:func:`_check_resolutions`): the finer one is returned and its estimate is what the pair
    measured (their difference, or the finer one's force-form disagreement if larger), plus
    nothing from a table. A check that fails or is refused falls back like any failure.
    """
    start = time.perf_counter()
    why = f"auto: {name}'s estimate {cand.error:.2e} is not a measurement ({cand.outside})"
    if wire is not None and entry("sbt").estimate is not None and not entry("sbt").missing(scene):
        pred = predict(scene, "sbt", tol, on_step, time_budget_s, wire=wire, **options)
        checked = f"{why}; checked with sbt, which measures its own error"
    else:
        (n1, k1), (n2, k2) = _check_resolutions(scene, tol)
        first = predict(scene, "periodic", tol, on_step, time_budget_s, n_points=n1,
                        n_harmonics=k1, tabulated=False)
        if not first.converged:
            return dataclasses.replace(first, message=f"{why}; check failed: {first.message}")
        left = None if time_budget_s is None else max(
            1e-3, time_budget_s - (time.perf_counter() - start)
        )
        pred = predict(scene, "periodic", tol, on_step, left, n_points=n2, n_harmonics=k2,
                       tabulated=False)
        if not pred.converged:
            return dataclasses.replace(pred, message=f"{why}; check failed: {pred.message}")
        measured = abs(first.mean_force_n - pred.mean_force_n) / max(abs(pred.mean_force_n),
                                                                     1e-300)
        rft_err, rft_note = _rft_model_error(scene, wire)
        error = max(measured, pred.error_estimate) + rft_err  # untabulated: the forms
        pred = dataclasses.replace(pred, error_estimate=error)
        checked = (
            f"{why}; checked with periodic at N = {n1}, K = {k1} and N = {n2}, K = {k2}: "
            f"they differ by {measured:.1e}; {rft_note}"
        )
    if not pred.converged:
        return dataclasses.replace(pred, message=f"{checked}; {pred.message}")
    verdict = "within" if pred.error_estimate <= tol else "ABOVE"
    return dataclasses.replace(
        pred,
        message=(
            f"{checked}; error estimate {pred.error_estimate:.2e} {verdict} tolerance {tol:g}; "
            f"{pred.message}"
        ),
        compute_time_s=time.perf_counter() - start,
    )


def _check_budget(time_budget_s: float | None) -> float | None:
    if time_budget_s is None:
        return None
    budget = float(time_budget_s)
    if not (math.isfinite(budget) and budget > 0.0):
        raise ValueError(f"time_budget_s must be > 0 s (or None: unlimited), got {budget}")
    return budget


def _budget_hook(
    on_step: ProgressHook | None, name: str, budget_s: float, start: float
) -> ProgressHook:
    """``on_step`` that raises TimeBudgetError once ``budget_s`` has passed since ``start``."""

    def hook(done: int, total: int) -> None:
        if on_step is not None:
            on_step(done, total)
        elapsed = time.perf_counter() - start
        if elapsed > budget_s:
            raise TimeBudgetError(
                f"{name} ran out of its time budget of {budget_s:g} s after {elapsed:.3g} s, "
                f"at step {done} of {total} planned"
            )

    return hook


def _refusal(pred: Prediction) -> str:
    """Why a method's prediction is not credible ('' when it is): see the module doc."""
    if not pred.converged:
        return f"not converged: {pred.message}"
    if pred.error_estimate > MAX_CREDIBLE_ERROR:
        return (
            f"its error estimate {pred.error_estimate:.0%} exceeds {MAX_CREDIBLE_ERROR:.0%} "
            f"(refused calF = {pred.dimensionless_force:.3g})"
        )
    return ""


def _check_tolerance(tolerance: float) -> float:
    tol = float(tolerance)
    if not (math.isfinite(tol) and 0.0 < tol < 1.0):
        raise ValueError(f"tolerance must be in (0, 1) (relative), got {tol}")
    return tol


def predict(
    scene: Scene,
    method: str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
    on_step: ProgressHook | None = None,
    time_budget_s: float | None = DEFAULT_TIME_BUDGET_S,
    **options: Any,
) -> Prediction:
    """One prediction for one scene.

    Args:
        scene: The scene.
        method: ``auto`` or a key of :data:`METHODS`.
        tolerance: Relative error of the mean force requested from ``auto`` (default 1 %);
            also passed to ``nonlinear`` to choose its resolution.
        on_step: Optional progress hook ``on_step(done, total)``.
        time_budget_s: Wall time [s] the method may take (None: unlimited); a method still
            running after it stops at its next progress report and falls back (module doc).
        **options: Method options (e.g. ``n_points``, ``steps_per_period``, ``scheme``);
            with ``auto`` only ``n_phases`` and ``wire`` are accepted. ``wire`` (a
            :class:`~robochlam_nodes.ehd.sbt.Wire`) is the geometry of ``sbt``; given to an RFT
            method or ``auto``, RFT's own model error is added to the estimate.

    Returns:
        The prediction. If a method that may fail fails, runs out of its time budget or returns
        a result that is not credible (module doc), it is the ``linear`` prediction with
        ``converged=False`` and the reason in ``message``.

    Raises:
        ModelError: Unknown method, options given to ``auto``, or no accuracy map for ``auto``.
        ValueError: Out-of-range options.
    """
    tol = _check_tolerance(tolerance)
    start = time.perf_counter()
    note = ""
    wire = options.pop("wire", None)
    if method == "auto":
        extra = set(options) - {"n_phases"}
        if extra:
            raise ModelError(
                f"options {sorted(extra)} are not accepted with method 'auto'; name a method"
            )
        name, cand = choose_candidate(scene, tol, wire)
        if cand.outside:
            return _checked(scene, tol, wire, name, cand, on_step, time_budget_s, options)
        options = {**cand.options, **options}
        estimate = cand.error
        note = (
            f"auto: {name} (estimated error {estimate:.2e}"
            f"{' within' if estimate <= tol else ' above'} tolerance {tol:g}"
            f"{_ladder_reason(scene, wire, name)}); "
        )
    else:
        name = method
        if entry(name).takes_tolerance:
            options.setdefault("tolerance", tol)
    chosen_method = entry(name)
    if chosen_method.takes_wire and wire is not None:
        options.setdefault("wire", wire)
    missing = chosen_method.missing(scene)
    if missing:
        raise ModelError(f"method {name!r} needs {', '.join(missing)}, which the scene lacks")
    budget = _check_budget(time_budget_s)
    hook = on_step if budget is None else _budget_hook(on_step, name, budget, start)
    try:
        pred = chosen_method(scene, on_step=hook, **options)
        refusal = _refusal(pred)
        if refusal and chosen_method.may_fail:
            raise ConvergenceError(refusal)
    except (ConvergenceError, FloatingPointError, np.linalg.LinAlgError) as exc:
        if not chosen_method.may_fail:
            raise
        fallback = entry("linear")(scene)
        return dataclasses.replace(
            fallback,
            converged=False,
            message=f"{note}{name} failed ({exc}); fell back to linear: {fallback.message}",
            compute_time_s=time.perf_counter() - start,
        )
    if wire is not None and chosen_method.local_drag:
        rft_err, rft_note = _rft_model_error(scene, wire)
        pred = dataclasses.replace(
            pred,
            error_estimate=pred.error_estimate + rft_err,
            message=pred.message if note else f"{pred.message}; {rft_note} included",
        )
    if refusal:  # a method without a fall-back (linear): its own result, marked as such
        pred = dataclasses.replace(
            pred, converged=False, message=f"{name} not credible ({refusal}): {pred.message}"
        )
    if note:
        pred = dataclasses.replace(
            pred, message=note + pred.message, compute_time_s=time.perf_counter() - start
        )
    return pred
