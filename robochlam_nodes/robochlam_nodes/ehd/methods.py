"""The method table, ``predict`` and the ``auto`` choice.

Every entry of :data:`METHODS` is called as ``METHODS[name](scene, on_step=None, **options)``
and returns a :class:`~robochlam_nodes.ehd.prediction.Prediction` whose ``error_estimate`` is
the estimated relative error of the mean force against the converged nonlinear (eqs. 5-6)
solution of resistive-force theory:

* ``linear``: closed form (:mod:`.linear`); error = the measured small-slope model error
  ``accuracy.linear_relative_error(a0, calL)``.
* ``linear-fd``: time-stepped small-slope equation (:mod:`.linear_fd`); error = the model error
  plus its own discretization error (measured against the closed form). It is never more
  accurate than ``linear``, so ``auto`` does not pick it; it exists for transients and checks.
* ``nonlinear``: eqs. 5-6 stepped to periodic steady state (:mod:`.nonlinear`); error = the
  largest of the tabulated discretization error of the chosen resolution
  (``accuracy.nonlinear_resolution``), the disagreement of its two force forms and its
  period-to-period change.

``auto`` takes the cheapest method whose estimate is within the tolerance: ``linear`` when the
small-slope model error at (a0, calL) is small enough (small amplitudes), else ``nonlinear``
at the cheapest resolution meeting the tolerance. The estimates come from the measured tables
of :mod:`.accuracy`, not from a rule of thumb.

All methods predict the periodic steady state. Transients from rest are stepped with
:func:`robochlam_nodes.ehd.linear_fd.simulate` (small slopes) or
:class:`robochlam_nodes.ehd.nonlinear.NonlinearTail`.

Failures of a time-stepping method (:class:`~robochlam_nodes.ehd.errors.ConvergenceError`,
floating-point errors, non-finite values) make :func:`predict` fall back to ``linear``, with
``converged=False`` and the reason in ``message``; a Prediction never holds NaN.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robochlam_nodes.ehd import linear, linear_fd
from robochlam_nodes.ehd.errors import ConvergenceError, ModelError
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Scene

ProgressHook = Callable[[int, int], None]
DEFAULT_TOLERANCE = 0.01
# Nonlinear resolution used when neither the caller nor the accuracy table chooses one.
_NONLINEAR_DEFAULT_POINTS = 21
_NONLINEAR_DEFAULT_STEPS = 24


def _accuracy() -> Any:
    """The accuracy-map module, imported lazily (it loads measured tables)."""
    try:
        from robochlam_nodes.ehd import accuracy
    except ImportError as exc:
        raise ModelError(f"the accuracy map (ehd.accuracy) is not available: {exc}") from None
    return accuracy


def _model_error(scene: Scene) -> tuple[float, str]:
    """Measured small-slope model error of the mean force and a note for the message."""
    a0 = scene.actuation.amplitude_rad
    try:
        err = float(_accuracy().linear_relative_error(a0, scene.dimensionless_length))
    except ModelError as exc:
        return 0.0, f"; small-slope model error not included ({exc})"
    if not (math.isfinite(err) and err >= 0.0):
        raise ModelError(f"accuracy.linear_relative_error returned {err}")
    return err, ""


def _with(prediction: Prediction, **changes: Any) -> Prediction:
    """A copy of a Prediction with some fields replaced (keeps validation)."""
    fields = {name: getattr(prediction, name) for name in Prediction.__dataclass_fields__}
    fields.update(changes)
    return Prediction(**fields)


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
    return _with(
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
    return _with(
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
    # Imported here: scipy.signal loads scipy.stats (~40 MB), which only the nonlinear method needs.
    from scipy import signal
    from scipy.interpolate import BarycentricInterpolator

    m = max(_MIN_PHASES, phases.size)
    if m > phases.size:
        force = signal.resample(force, m)
        x = signal.resample(x, m, axis=0)
        y = signal.resample(y, m, axis=0)
        phases = phases[0] + np.arange(m) * (2.0 * math.pi / m)
    s_uniform = np.linspace(0.0, float(s[-1]), _SHAPE_POINTS)
    x = BarycentricInterpolator(s, x, axis=1)(s_uniform)
    y = BarycentricInterpolator(s, y, axis=1)(s_uniform)
    return {"phases_rad": phases, "force_n": force, "s_m": s_uniform, "x_m": x, "y_m": y}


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
    from robochlam_nodes.ehd import nonlinear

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


METHODS: dict[str, Callable[..., Prediction]] = {
    "linear": _linear_method,
    "linear-fd": _linear_fd_method,
    "nonlinear": _nonlinear_method,
}
"""Registered methods, cheapest first."""

_TIME_STEPPING = ("linear-fd", "nonlinear")


def method_names() -> list[str]:
    """Names accepted by :func:`predict`: ``auto`` and the registered methods."""
    return ["auto", *METHODS]


def _unknown(name: str) -> ModelError:
    return ModelError(
        f"unknown method {name!r}; registered methods are: {', '.join(method_names())}"
    )


def choose(scene: Scene, tolerance: float = DEFAULT_TOLERANCE) -> tuple[str, dict[str, Any], float]:
    """The ``auto`` choice: cheapest method whose estimated error is within ``tolerance``.

    Args:
        scene: The scene (a0 and calL matter).
        tolerance: Requested relative error of the mean force (> 0).

    Returns:
        (method name, options for it, estimated relative error). When no method reaches the
        tolerance, the most accurate candidate is returned with its (larger) estimate.

    Raises:
        ModelError: If the accuracy map is unavailable.
    """
    tol = _check_tolerance(tolerance)
    acc = _accuracy()
    a0 = scene.actuation.amplitude_rad
    ell = scene.dimensionless_length
    lin_err = float(acc.linear_relative_error(a0, ell))
    if lin_err <= tol:
        return "linear", {}, lin_err
    pts, steps, nl_err = acc.nonlinear_resolution(tol, a0, ell)
    options = {"n_points": int(pts), "steps_per_period": int(steps), "tolerance": tol}
    if float(nl_err) <= lin_err:
        return "nonlinear", options, float(nl_err)
    return "linear", {}, lin_err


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
    **options: Any,
) -> Prediction:
    """One prediction for one scene.

    Args:
        scene: The scene.
        method: ``auto`` or a key of :data:`METHODS`.
        tolerance: Relative error of the mean force requested from ``auto`` (default 1 %);
            also passed to ``nonlinear`` to choose its resolution.
        on_step: Optional progress hook ``on_step(done, total)``.
        **options: Method options (e.g. ``n_points``, ``steps_per_period``, ``scheme``);
            with ``auto`` only ``n_phases`` is accepted.

    Returns:
        The prediction. If a time-stepping method fails it is the ``linear`` prediction with
        ``converged=False`` and the reason in ``message``.

    Raises:
        ModelError: Unknown method, options given to ``auto``, or no accuracy map for ``auto``.
        ValueError: Out-of-range options.
    """
    tol = _check_tolerance(tolerance)
    start = time.perf_counter()
    note = ""
    if method == "auto":
        extra = set(options) - {"n_phases"}
        if extra:
            raise ModelError(
                f"options {sorted(extra)} are not accepted with method 'auto'; name a method"
            )
        name, chosen, estimate = choose(scene, tol)
        options = {**chosen, **options}
        note = (
            f"auto: {name} (estimated error {estimate:.2e}"
            f"{' within' if estimate <= tol else ' above'} tolerance {tol:g}); "
        )
    elif method in METHODS:
        name = method
        if name == "nonlinear":
            options.setdefault("tolerance", tol)
    else:
        raise _unknown(method)
    try:
        pred = METHODS[name](scene, on_step=on_step, **options)
    except (ConvergenceError, FloatingPointError, np.linalg.LinAlgError) as exc:
        if name not in _TIME_STEPPING:
            raise
        fallback = METHODS["linear"](scene)
        return _with(
            fallback,
            converged=False,
            message=f"{note}{name} failed ({exc}); fell back to linear: {fallback.message}",
            compute_time_s=time.perf_counter() - start,
        )
    if note:
        pred = _with(
            pred, message=note + pred.message, compute_time_s=time.perf_counter() - start
        )
    return pred
