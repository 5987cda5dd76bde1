r"""Weighted least squares for the bending stiffness A and the drag coefficients.

Parameters: ``ln A``, ``ln xi_perp`` (and ``ln xi_par`` with ``fit_xi_par``; otherwise
``xi_par = xi_perp * (xi_par / xi_perp)_nominal``) and a constant gauge offset c [N] (nuisance:
the measured thrust is ``<F>_model + c``).

Residuals, each divided by its 1-sigma uncertainty: per condition the period-mean thrust
``(<F>(A, xi) + c - <F>_measured) / sigma_F`` and, per shape station, the real and imaginary
parts of ``H_model(s_k) - H_measured(s_k)`` (the bending wave's first harmonic: amplitude and
phase along s, :mod:`.data`). Why both: the shapes depend on the parameters only through calL,
i.e. through ``xi_perp / A``, while the thrust scale is ``a0^2 l_w^2 (xi_perp - xi_par) omega
calF`` ~ ``sqrt(A xi_perp)``; together (and with two or more frequencies, for the offset) they
determine A, xi_perp and c.

The model is the one ``auto`` picks for each condition's nominal scene at ``tolerance``
(:func:`robochlam_nodes.ehd.methods.choose`); its method and resolution are then fixed during
the fit, so that the residuals are smooth in the parameters. The minimisation is
:func:`scipy.optimize.least_squares` (trust region, finite-difference Jacobian in the log
parameters). Uncertainties: the covariance ``s^2 (J^T J)^-1`` from the Jacobian at the optimum,
scaled by the residual variance ``s^2 = chi^2 / (m - p)`` (so an under-stated data uncertainty
does not make the parameters look better known than the scatter allows); one standard deviation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.methods import choose, entry
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament, Scene
from robochlam_nodes.fit.data import ConditionData, FitData, check_determined, prediction_harmonics
from robochlam_nodes.fit.errors import FitError, UnderdeterminedError

DEFAULT_TOLERANCE = 1e-3
"""Relative model tolerance asked from ``auto`` for the fit (well below the data's scatter)."""

# Relative 1-sigma uncertainty of a fitted parameter above which the data are declared not to
# determine it (a ridge in the chi^2 landscape).
_MAX_RELATIVE_UNCERTAINTY = 0.5


@dataclass(frozen=True, slots=True)
class Estimate:
    """A fitted value and its 1-sigma uncertainty (same unit)."""

    value: float
    uncertainty: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready {"value", "uncertainty"}."""
        return {"value": self.value, "uncertainty": self.uncertainty}


@dataclass(frozen=True, slots=True)
class ConditionFit:
    """One condition at the fitted parameters.

    Attributes:
        data: The measured data.
        prediction: The model at the fit.
        method: The model method used.
        dimensionless_length: Fitted calL.
        thrust_residual_n: Measured - (model + offset) [N].
        shape_residual_rms_m: RMS of |H_measured - H_model| over the stations [m] (None without
            shapes).
        chi2: This condition's share of chi^2.
    """

    data: ConditionData
    prediction: Prediction
    method: str
    dimensionless_length: float
    thrust_residual_n: float
    shape_residual_rms_m: float | None
    chi2: float


@dataclass(frozen=True, slots=True)
class FitResult:
    """The fit.

    Attributes:
        stiffness: A [N m^2].
        xi_perp: xi_perp [Pa s].
        xi_par: xi_par [Pa s] (fixed ratio unless fitted: its uncertainty then follows xi_perp).
        offset: Gauge offset [N].
        xi_par_fitted: Whether xi_par was a free parameter.
        conditions: Per-condition results.
        method: Model method(s) used.
        chi2: chi^2 at the optimum; ``dof`` its degrees of freedom.
        dof: Residuals minus parameters.
        correlation: Correlation matrix of the fitted parameters (names in ``parameter_names``).
        parameter_names: Names of the fitted parameters.
        nominal: The tail description the fit started from.
        notes: What was done and why.
        compute_time_s: Wall time of the fit [s].
        evaluations: Model evaluations (one per condition each).
    """

    stiffness: Estimate
    xi_perp: Estimate
    xi_par: Estimate
    offset: Estimate
    xi_par_fitted: bool
    conditions: tuple[ConditionFit, ...]
    method: str
    chi2: float
    dof: int
    correlation: np.ndarray
    parameter_names: tuple[str, ...]
    nominal: TailDescription
    notes: tuple[str, ...] = field(default_factory=tuple)
    compute_time_s: float = 0.0
    evaluations: int = 0

    def tail(self) -> TailDescription:
        """The fitted tail as a TailDescription."""
        return TailDescription(
            Filament(self.nominal.filament.length_m, self.stiffness.value),
            Drag(self.xi_perp.value, self.xi_par.value, allow_xi_par_ge_xi_perp=True),
            "fit",
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``robochlam fit --json`` (docs/formats.md)."""
        conds = []
        for c in self.conditions:
            conds.append({
                "angular_frequency_rad_s": c.data.angular_frequency_rad_s,
                "amplitude_rad": c.data.amplitude_rad,
                "omega": c.data.angular_frequency_rad_s,
                "a0": c.data.amplitude_rad,
                "dimensionless_length": c.dimensionless_length,
                "fitted_calL": c.dimensionless_length,
                "cycles": c.data.cycles,
                "method": c.method,
                "measured_mean_force_n": c.data.thrust_mean_n,
                "measured_mean_force_uncertainty_n": c.data.thrust_sigma_n,
                "fitted_mean_force_n": c.prediction.mean_force_n + self.offset.value,
                "shape_frames": 0 if c.data.shapes is None else c.data.shapes.frames,
                "residuals": {
                    "thrust_n": c.thrust_residual_n,
                    "thrust_sigma": c.thrust_residual_n / c.data.thrust_sigma_n,
                    "shape_rms_m": c.shape_residual_rms_m,
                    "chi2": c.chi2,
                },
            })
        return {
            "parameters": {
                "stiffness_n_m2": self.stiffness.to_dict(),
                "xi_perp_pa_s": self.xi_perp.to_dict(),
                "xi_par_pa_s": {**self.xi_par.to_dict(), "fitted": self.xi_par_fitted},
                "gauge_offset_n": self.offset.to_dict(),
            },
            "nominal": {
                "stiffness_n_m2": self.nominal.filament.stiffness_n_m2,
                "xi_perp_pa_s": self.nominal.drag.xi_perp_pa_s,
                "xi_par_pa_s": self.nominal.drag.xi_par_pa_s,
                "length_m": self.nominal.filament.length_m,
            },
            "conditions": conds,
            "method": self.method,
            "chi2": self.chi2,
            "dof": self.dof,
            "reduced_chi2": self.chi2 / max(self.dof, 1),
            "correlation": {
                "parameters": list(self.parameter_names),
                "matrix": self.correlation.tolist(),
            },
            "compute_time_s": self.compute_time_s,
            "model_evaluations": self.evaluations,
            "notes": list(self.notes),
        }


class _Model:
    """Residual function of the fit (one model evaluation per condition per call)."""

    def __init__(
        self,
        data: FitData,
        nominal: TailDescription,
        fit_xi_par: bool,
        method: str,
        tolerance: float,
        fit_offset: bool = True,
    ) -> None:
        self.fit_offset = fit_offset
        self.data = data
        self.nominal = nominal
        self.fit_xi_par = fit_xi_par
        self.ratio = nominal.drag.xi_par_pa_s / nominal.drag.xi_perp_pa_s
        self.length = nominal.filament.length_m
        self.choices: list[tuple[str, dict[str, Any]]] = []
        for cond in data.conditions:
            scene = nominal.scene(cond.amplitude_rad, cond.angular_frequency_rad_s)
            if method == "auto":
                name, options, _ = choose(scene, tolerance)
            else:
                name, options = method, {}
                if entry(name).takes_tolerance:
                    options["tolerance"] = tolerance
            self.choices.append((name, options))
        self.evaluations = 0
        thrusts = np.array([c.thrust_mean_n for c in data.conditions])
        self.offset_scale = float(max(np.max(np.abs(thrusts)), 1e-12))

    def unpack(self, x: np.ndarray) -> tuple[float, float, float, float]:
        a = math.exp(x[0])
        perp = math.exp(x[1])
        par = math.exp(x[2]) if self.fit_xi_par else perp * self.ratio
        offset = x[-1] * self.offset_scale if self.fit_offset else 0.0
        return a, perp, par, offset

    def start(self, tail: TailDescription | None = None) -> np.ndarray:
        tail = self.nominal if tail is None else tail
        x = [math.log(tail.filament.stiffness_n_m2), math.log(tail.drag.xi_perp_pa_s)]
        if self.fit_xi_par:
            x.append(math.log(tail.drag.xi_par_pa_s))
        if self.fit_offset:
            x.append(0.0)
        return np.array(x)

    def predictions(self, x: np.ndarray) -> list[Prediction]:
        a, perp, par, _ = self.unpack(x)
        fil = Filament(self.length, a)
        drag = Drag(perp, par, allow_xi_par_ge_xi_perp=True)
        out = []
        for cond, (name, options) in zip(self.data.conditions, self.choices, strict=True):
            scene = Scene(fil, drag, Actuation(cond.amplitude_rad, cond.angular_frequency_rad_s))
            try:
                pred = entry(name)(scene, **options)
            except (ModelError, ValueError, FloatingPointError) as exc:
                raise FitError(f"model {name} failed at A = {a:.4g} N m^2, xi_perp = "
                               f"{perp:.4g} Pa s: {exc}") from None
            self.evaluations += 1
            out.append(pred)
        return out

    def residuals(self, x: np.ndarray, preds: list[Prediction] | None = None) -> np.ndarray:
        _, _, _, offset = self.unpack(x)
        preds = self.predictions(x) if preds is None else preds
        parts = []
        for cond, pred in zip(self.data.conditions, preds, strict=True):
            parts.append(
                np.array([(pred.mean_force_n + offset - cond.thrust_mean_n) / cond.thrust_sigma_n])
            )
            if cond.shapes is not None:
                h = prediction_harmonics(pred, cond.shapes.s_m)
                d = h - cond.shapes.value_m
                parts.append(d.real / cond.shapes.sigma_re_m)
                parts.append(d.imag / cond.shapes.sigma_im_m)
        return np.concatenate(parts)


def _condition_fits(data: FitData, model: _Model, x: np.ndarray, offset: float
                    ) -> list[ConditionFit]:
    """Each condition's prediction at the fitted parameters, its residuals and chi^2 share."""
    out = []
    for cond, pred, (name, _) in zip(data.conditions, model.predictions(x), model.choices,
                                     strict=True):
        resid_f = cond.thrust_mean_n - (pred.mean_force_n + offset)
        c2 = (resid_f / cond.thrust_sigma_n) ** 2
        rms = None
        if cond.shapes is not None:
            d = prediction_harmonics(pred, cond.shapes.s_m) - cond.shapes.value_m
            rms = float(np.sqrt(np.mean(np.abs(d) ** 2)))
            c2 += float(np.sum((d.real / cond.shapes.sigma_re_m) ** 2
                               + (d.imag / cond.shapes.sigma_im_m) ** 2))
        out.append(ConditionFit(cond, pred, name, pred.dimensionless_length, resid_f, rms, c2))
    return out


def fit_data(
    data: FitData,
    nominal: TailDescription,
    fit_xi_par: bool = False,
    method: str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
    on_step: Callable[[int], None] | None = None,
    fit_offset: bool = True,
    start: TailDescription | None = None,
) -> FitResult:
    """Fit A, xi_perp (, xi_par) and the gauge offset to the data (module docstring).

    Args:
        data: Per-condition thrust and shape harmonics (:func:`robochlam_nodes.fit.data.read_bag`).
        nominal: The nominal tail: its length is kept, its A and xi are the starting point.
        fit_xi_par: Fit xi_par too (else xi_par / xi_perp stays nominal).
        method: Model method, "auto" (per condition, at ``tolerance``) or a registered name.
        tolerance: Relative model tolerance for ``auto``.
        on_step: Called with the number of model evaluations so far (progress).
        fit_offset: Fit the constant gauge offset (needs two or more conditions); False keeps
            it at 0 (a freshly tared gauge), so one condition with shapes suffices.
        start: Starting point of the minimisation (default ``nominal``), e.g. the previous
            estimate of a live fit.

    Returns:
        The fit.

    Raises:
        UnderdeterminedError: When the data cannot determine the parameters.
        FitError: When the model fails or the minimisation does not converge.
    """
    t_start = time.perf_counter()
    check_determined(data, fit_offset)
    notes = list(data.notes)
    for cond in data.conditions:
        if not cond.thrust_sigma_n > 0.0:
            raise UnderdeterminedError(
                f"condition omega = {cond.angular_frequency_rad_s:.4g} rad/s has a zero thrust "
                "uncertainty: the weights are undefined"
            )
    model = _Model(data, nominal, fit_xi_par, method, tolerance, fit_offset)

    def fun(x: np.ndarray) -> np.ndarray:
        r = model.residuals(x)
        if on_step is not None:
            on_step(model.evaluations)
        return r

    x0 = model.start(start)
    result = least_squares(fun, x0, method="trf", x_scale=1.0, diff_step=1e-6, xtol=1e-10,
                           ftol=1e-10, max_nfev=200)
    if not result.success and result.status <= 0:
        raise FitError(f"the fit did not converge: {result.message}")
    x = result.x
    jac = np.asarray(result.jac, dtype=float)
    r = np.asarray(result.fun, dtype=float)
    m, p = jac.shape
    dof = m - p
    if dof < 1:
        raise UnderdeterminedError(f"{m} data for {p} parameters: no degree of freedom left")
    chi2 = float(r @ r)
    jtj = jac.T @ jac
    try:
        cov = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        raise UnderdeterminedError(
            "the parameters are not determined (singular Jacobian)"
        ) from None
    s2 = chi2 / dof
    cov = cov * s2
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = cov / np.outer(sig, sig)
    names = ["ln_stiffness", "ln_xi_perp", *(["ln_xi_par"] if fit_xi_par else []),
             *(["offset"] if fit_offset else [])]
    for i, name in enumerate(names[: 3 if fit_xi_par else 2]):
        if not sig[i] < _MAX_RELATIVE_UNCERTAINTY:
            others = ", ".join(f"{names[j]} {corr[i, j]:+.4f}" for j in range(p) if j != i)
            raise UnderdeterminedError(
                f"{name[3:]} is not determined by the data (relative uncertainty "
                f"{sig[i]:.2g}; correlations: {others}): add conditions, shapes or frequencies"
            )
    a, perp, par, offset = model.unpack(x)
    sig_a = a * sig[0]
    sig_perp = perp * sig[1]
    if fit_xi_par:
        sig_par = par * sig[2]
    else:
        sig_par = par * sig[1]
        notes.append(f"xi_par kept at the nominal ratio xi_par / xi_perp = {model.ratio:.4f}")
    sig_offset = sig[-1] * model.offset_scale if fit_offset else 0.0
    if not fit_offset:
        notes.append("gauge offset fixed at 0 (not fitted)")
    notes.append(
        f"covariance scaled by the residual variance chi^2 / dof = {chi2:.1f} / {dof} = {s2:.2f}"
    )
    cond_fits = _condition_fits(data, model, x, offset)
    methods_used = sorted({name for name, _ in model.choices})
    return FitResult(
        stiffness=Estimate(a, sig_a),
        xi_perp=Estimate(perp, sig_perp),
        xi_par=Estimate(par, sig_par),
        offset=Estimate(offset, sig_offset),
        xi_par_fitted=fit_xi_par,
        conditions=tuple(cond_fits),
        method=", ".join(methods_used),
        chi2=chi2,
        dof=dof,
        correlation=corr,
        parameter_names=tuple(names),
        nominal=nominal,
        notes=tuple(notes),
        compute_time_s=time.perf_counter() - t_start,
        evaluations=model.evaluations,
    )
