r"""Weighted least squares for the bending stiffness A and the drag coefficients.

Parameters: ``ln A``, ``ln xi_perp`` (and ``ln xi_par`` with ``fit_xi_par``; otherwise
``xi_par = xi_perp * (xi_par / xi_perp)_nominal``) and a constant gauge offset c [N] (nuisance:
the measured thrust is ``<F>_model + c``), with the bag's rests a linear drift, and for
provisional thrust whose zero no pair of rests measures the zero nuisance z (prior N(0, 1)):
condition k's zero is shifted by ``z sigma_zero,k``, its zero's 1-sigma from the gauge's
readings (:attr:`~.data.ConditionData.zero_sigma_n`), fully correlated between the conditions.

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
parameters).

Weights and uncertainties: every datum is weighted by its own measured noise (the thrust's by
the condition's period-mean uncertainty, :mod:`.data`; a shape harmonic's by the scatter of
its frames about the harmonic fit), the model's own error added to both as a systematic (its
method's estimated resolution and, with the wire known, RFT's miss of the non-local drag:
:func:`_with_model_error`), so the covariance ``(J^T J)^-1`` from the Jacobian at the
optimum is the parameters' covariance as it stands; one standard deviation. It is scaled by
``chi^2 / dof`` only when asked (``scale_by_chi2``, ``robochlam fit --scale-by-chi2``), and the
result says by how much. The fit's goodness is ``chi^2 / dof`` with its p-value (chi^2
distribution, dof degrees of freedom): a p-value below ``POOR_FIT_P`` makes a poor fit, and the
result names the conditions that disagree (each condition's chi^2 against the chi^2 of its own
number of data, p < ``POOR_FIT_P``), with their pulls (residual / uncertainty) for the thrust and
the largest one of the shape harmonics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import least_squares

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.compare.means import chi2_survival
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.methods import choose, entry
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Drag, Filament, Scene
from robochlam_nodes.fit.data import ConditionData, FitData, check_determined, prediction_harmonics
from robochlam_nodes.fit.errors import FitError, UnderdeterminedError

DEFAULT_TOLERANCE = 1e-3
"""Relative model tolerance asked from ``auto`` for the fit (well below the data's scatter)."""

# Relative 1-sigma uncertainty of a fitted parameter above which the data are declared not to
# determine it (a ridge in the chi^2 landscape).
_MAX_RELATIVE_UNCERTAINTY = 0.5
#: p-value of chi^2 below which the fit (or one condition of it) is poor.
POOR_FIT_P = 1e-3
#: p-value below which a fit is marginal.
MARGINAL_FIT_P = 0.05


def fit_verdict(p_value: float) -> str:
    """"good" (p >= MARGINAL_FIT_P), "marginal" or "poor" (p < POOR_FIT_P)."""
    if p_value < POOR_FIT_P:
        return "poor"
    return "marginal" if p_value < MARGINAL_FIT_P else "good"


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
        shape_pulls: (H_measured - H_model) / sigma of the real and imaginary parts at each
            station, interleaved per station (empty without shapes).
        p_value: Probability of a chi^2 share at least this large from noise alone (chi^2 of
            this condition's number of data).
    """

    data: ConditionData
    prediction: Prediction
    method: str
    dimensionless_length: float
    thrust_residual_n: float
    shape_residual_rms_m: float | None
    chi2: float
    shape_pulls: tuple[float, ...] = ()
    p_value: float = 1.0

    @property
    def thrust_pull(self) -> float:
        """(measured - fitted) / sigma of the period-mean thrust."""
        return self.thrust_residual_n / self.data.thrust_sigma_n

    @property
    def data_count(self) -> int:
        """Data this condition contributes (its thrust and its shape harmonics' parts)."""
        return 1 + len(self.shape_pulls)

    def largest_shape_pull(self) -> tuple[float, float] | None:
        """(station [m], pull) of the shape datum with the largest |pull|, or None."""
        if not self.shape_pulls or self.data.shapes is None:
            return None
        k = int(np.argmax(np.abs(self.shape_pulls)))
        return float(self.data.shapes.s_m[k // 2]), float(self.shape_pulls[k])

    def describe(self) -> str:
        """One line: the condition, its chi^2 share and its pulls."""
        text = (f"omega {self.data.angular_frequency_rad_s:.4g} rad/s, a0 "
                f"{self.data.amplitude_rad:.4g} rad (t {self.data.t_start_s:.2f}-"
                f"{self.data.t_end_s:.2f} s): chi^2 {self.chi2:.1f} for {self.data_count} data "
                f"(p = {self.p_value:.2g}); thrust pull {self.thrust_pull:+.2f} "
                f"({self.thrust_residual_n:+.3g} N)")
        largest = self.largest_shape_pull()
        if largest is not None:
            rms = math.sqrt(float(np.mean(np.square(self.shape_pulls))))
            text += (f"; shape pulls rms {rms:.2f}, largest {largest[1]:+.1f} at s = "
                     f"{largest[0]:.3f} m")
        return text


@dataclass(frozen=True, slots=True)
class FitResult:
    """The fit.

    Attributes:
        stiffness: A [N m^2].
        xi_perp: xi_perp [Pa s].
        xi_par: xi_par [Pa s] (fixed ratio unless fitted: its uncertainty then follows xi_perp).
        offset: Gauge offset [N] (at ``reference_time_s`` when a drift is fitted).
        drift: Gauge drift [N/s], fitted to the bag's rests and thrust (None: not fitted).
        reference_time_s: Time the offset refers to [s].
        xi_par_fitted: Whether xi_par was a free parameter.
        conditions: Per-condition results.
        method: Model method(s) used.
        chi2: chi^2 at the optimum; ``dof`` its degrees of freedom.
        dof: Residuals minus parameters.
        correlation: Correlation matrix of the fitted parameters (names in ``parameter_names``).
        parameter_names: Names of the fitted parameters.
        p_value: Probability of a chi^2 at least this large with ``dof`` degrees of freedom.
        scaled_by_chi2: Whether the covariance was scaled by chi^2 / dof.
        uncertainty_inflation: Factor the uncertainties were multiplied by (sqrt(chi^2 / dof)
            when scaled, else 1).
        zero: The fitted shift of the gauge zero [N] under provisional thrust whose zero no
            pair of rests measures (the zero nuisance, at ``zero_t_s``, the condition with the
            largest zero uncertainty), or None.
        zero_prior_n: That zero's 1-sigma before the fit [N] (from the gauge's readings).
        zero_t_s: Mid-time of that condition [s].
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
    p_value: float = 1.0
    drift: Estimate | None = None
    reference_time_s: float = 0.0
    scaled_by_chi2: bool = False
    uncertainty_inflation: float = 1.0
    zero: Estimate | None = None
    zero_prior_n: float = 0.0
    zero_t_s: float = 0.0

    @property
    def zero_bases(self) -> list[str]:
        """Which zero the conditions' thrust rests on (distinct lines, in condition order)."""
        return list(dict.fromkeys(c.data.zero for c in self.conditions if c.data.zero))

    @property
    def verdict(self) -> str:
        """Goodness of fit: "good", "marginal" or "poor" (:func:`fit_verdict`)."""
        return fit_verdict(self.p_value)

    @property
    def stiffness_xi_perp_correlation(self) -> float:
        """Correlation coefficient of the fitted A and xi_perp (of their logarithms)."""
        return float(self.correlation[0, 1])

    def disagreeing(self) -> list[ConditionFit]:
        """The conditions whose own chi^2 is poor (p < POOR_FIT_P), worst first."""
        return sorted((c for c in self.conditions if c.p_value < POOR_FIT_P),
                      key=lambda c: c.p_value)

    def goodness_text(self) -> str:
        """One line: chi^2 / dof, its p-value and verdict, and what was done to the sigmas."""
        text = (f"chi^2 / dof = {self.chi2:.1f} / {self.dof} = {self.chi2 / max(self.dof, 1):.2f}"
                f", p = {self.p_value:.2g}: {self.verdict} fit; ")
        if self.scaled_by_chi2:
            return text + (f"uncertainties inflated by sqrt(chi^2 / dof) = "
                           f"{self.uncertainty_inflation:.3g} (--scale-by-chi2)")
        text += "uncertainties from the data's own noise, not scaled by chi^2"
        if self.verdict == "poor":
            text += (" (the data disagree with the model beyond their noise: the disagreeing "
                     "conditions are listed; --scale-by-chi2 inflates the uncertainties by "
                     f"sqrt(chi^2 / dof) = {math.sqrt(self.chi2 / max(self.dof, 1)):.3g})")
        return text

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
                "model_error_n": c.data.model_sigma_n,
                "zero": c.data.zero,
                "zero_uncertainty_n": c.data.zero_sigma_n,
                "fitted_mean_force_n": c.data.thrust_mean_n - c.thrust_residual_n,
                "shape_frames": 0 if c.data.shapes is None else c.data.shapes.frames,
                "thrust_source": c.data.thrust_source,
                "residuals": {
                    "thrust_n": c.thrust_residual_n,
                    "thrust_sigma": c.thrust_pull,
                    "shape_rms_m": c.shape_residual_rms_m,
                    "chi2": c.chi2,
                },
                "pulls": {
                    "thrust": c.thrust_pull,
                    "shape": list(c.shape_pulls),
                    "shape_rms": (math.sqrt(float(np.mean(np.square(c.shape_pulls))))
                                  if c.shape_pulls else None),
                    "largest_shape": (None if (lg := c.largest_shape_pull()) is None
                                      else {"s_m": lg[0], "pull": lg[1]}),
                },
                "chi2": c.chi2,
                "data": c.data_count,
                "p_value": c.p_value,
                "disagrees": c.p_value < POOR_FIT_P,
            })
        return {
            "parameters": {
                "stiffness_n_m2": self.stiffness.to_dict(),
                "xi_perp_pa_s": self.xi_perp.to_dict(),
                "xi_par_pa_s": {**self.xi_par.to_dict(), "fitted": self.xi_par_fitted},
                "gauge_offset_n": {**self.offset.to_dict(), "t_s": self.reference_time_s},
                "gauge_drift_n_per_s": None if self.drift is None else self.drift.to_dict(),
                "gauge_zero_n": None if self.zero is None else {
                    **self.zero.to_dict(), "prior_uncertainty_n": self.zero_prior_n,
                    "t_s": self.zero_t_s},
            },
            "zero": self.zero_bases,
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
            "goodness_of_fit": {
                "chi2": self.chi2,
                "dof": self.dof,
                "reduced_chi2": self.chi2 / max(self.dof, 1),
                "p_value": self.p_value,
                "verdict": self.verdict,
                "covariance_scaled_by_chi2": self.scaled_by_chi2,
                "uncertainty_inflation": self.uncertainty_inflation,
                "disagreeing_conditions": [c.describe() for c in self.disagreeing()],
                "summary": self.goodness_text(),
            },
            "correlation_stiffness_xi_perp": self.stiffness_xi_perp_correlation,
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
        # The drift needs two rests at least (with one, it is the offset's twin).
        self.fit_drift = fit_offset and len(data.rests) >= 2
        # Provisional thrust whose zero no pair of rests measures: the start zero's error and
        # the drift since it (zero_sigma_n, from the gauge's readings) are one nuisance
        # z ~ N(0, 1) shifting each condition's zero by z zero_sigma_n, fully correlated (the
        # drift since the zero grows alike in all of them); with a free offset, z is the part
        # of the zero that grows with time.
        self.fit_zero = not self.fit_drift and any(c.zero_sigma_n > 0.0 for c in data.conditions)
        self.data = data
        self.nominal = nominal
        self.fit_xi_par = fit_xi_par
        self.ratio = nominal.drag.xi_par_pa_s / nominal.drag.xi_perp_pa_s
        self.length = nominal.filament.length_m
        self.choices: list[tuple[str, dict[str, Any]]] = []
        for cond in data.conditions:
            scene = nominal.scene_under(cond.actuation())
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
        times = [0.5 * (c.t_start_s + c.t_end_s) for c in data.conditions]
        times += [r.t_s for r in data.rests]
        self.t_ref = 0.5 * (min(times) + max(times))
        self.time_scale = max(0.5 * (max(times) - min(times)), 1e-9)

    def unpack(self, x: np.ndarray) -> tuple[float, float, float, float]:
        a = math.exp(x[0])
        perp = math.exp(x[1])
        par = math.exp(x[2]) if self.fit_xi_par else perp * self.ratio
        k = 3 if self.fit_xi_par else 2
        offset = x[k] * self.offset_scale if self.fit_offset else 0.0
        return a, perp, par, offset

    def drift(self, x: np.ndarray) -> float:
        """The gauge's drift [N/s] (0 unless fitted)."""
        return float(x[-1]) * self.offset_scale / self.time_scale if self.fit_drift else 0.0

    def zero_at(self, x: np.ndarray, t_s: float) -> float:
        """The gauge's zero at ``t_s`` [N]: offset + drift (t - t_ref)."""
        return self.unpack(x)[3] + self.drift(x) * (t_s - self.t_ref)

    def zero_pull(self, x: np.ndarray) -> float:
        """The zero nuisance z (0 unless fitted; prior N(0, 1))."""
        return float(x[-1]) if self.fit_zero else 0.0

    def condition_zero(self, x: np.ndarray, cond: ConditionData) -> float:
        """The gauge's zero under a condition's thrust [N] (with the zero nuisance)."""
        return (self.zero_at(x, 0.5 * (cond.t_start_s + cond.t_end_s))
                + self.zero_pull(x) * cond.zero_sigma_n)

    def start(self, tail: TailDescription | None = None) -> np.ndarray:
        tail = self.nominal if tail is None else tail
        x = [math.log(tail.filament.stiffness_n_m2), math.log(tail.drag.xi_perp_pa_s)]
        if self.fit_xi_par:
            x.append(math.log(tail.drag.xi_par_pa_s))
        if self.fit_offset:
            x.append(0.0)
        if self.fit_drift:
            x.append(0.0)
        if self.fit_zero:
            x.append(0.0)
        return np.array(x)

    def predictions(self, x: np.ndarray) -> list[Prediction]:
        a, perp, par, _ = self.unpack(x)
        fil = Filament(self.length, a)
        drag = Drag(perp, par, allow_xi_par_ge_xi_perp=True)
        out = []
        for cond, (name, options) in zip(self.data.conditions, self.choices, strict=True):
            scene = Scene(fil, drag, cond.actuation())
            try:
                pred = entry(name)(scene, **options)
            except (ModelError, ValueError, FloatingPointError) as exc:
                raise FitError(f"model {name} failed at A = {a:.4g} N m^2, xi_perp = "
                               f"{perp:.4g} Pa s: {exc}") from None
            self.evaluations += 1
            out.append(pred)
        return out

    def residuals(self, x: np.ndarray, preds: list[Prediction] | None = None) -> np.ndarray:
        preds = self.predictions(x) if preds is None else preds
        parts = []
        for cond, pred in zip(self.data.conditions, preds, strict=True):
            zero = self.condition_zero(x, cond)
            parts.append(
                np.array([(pred.mean_force_n + zero - cond.thrust_mean_n) / cond.thrust_sigma_n])
            )
            if cond.shapes is not None:
                h = prediction_harmonics(pred, cond.shapes.s_m)
                d = h - cond.shapes.value_m
                parts.append(d.real / cond.shapes.sigma_re_m)
                parts.append(d.imag / cond.shapes.sigma_im_m)
        if self.fit_offset:
            parts.append(np.array([(self.zero_at(x, r.t_s) - r.mean_n) / r.sigma_n
                                   for r in self.data.rests]))
        if self.fit_zero:
            parts.append(np.array([self.zero_pull(x)]))
        return np.concatenate(parts)


def _condition_fits(data: FitData, model: _Model, x: np.ndarray) -> list[ConditionFit]:
    """Each condition's prediction at the fitted parameters, its pulls and chi^2 share."""
    out = []
    for cond, pred, (name, _) in zip(data.conditions, model.predictions(x), model.choices,
                                     strict=True):
        zero = model.condition_zero(x, cond)
        resid_f = cond.thrust_mean_n - (pred.mean_force_n + zero)
        c2 = (resid_f / cond.thrust_sigma_n) ** 2
        rms = None
        pulls: tuple[float, ...] = ()
        if cond.shapes is not None:
            d = cond.shapes.value_m - prediction_harmonics(pred, cond.shapes.s_m)
            rms = float(np.sqrt(np.mean(np.abs(d) ** 2)))
            pr, pi = d.real / cond.shapes.sigma_re_m, d.imag / cond.shapes.sigma_im_m
            pulls = tuple(float(v) for v in np.column_stack((pr, pi)).ravel())
            c2 += float(np.sum(pr**2 + pi**2))
        p_value = chi2_survival(c2, 1 + len(pulls))
        out.append(ConditionFit(cond, pred, name, pred.dimensionless_length, resid_f, rms, c2,
                                pulls, p_value))
    return out


def _method_errors(data: FitData, nominal: TailDescription, method: str, tolerance: float
                   ) -> list[tuple[float, bool]]:
    """Per condition: the method's estimated relative error and whether it is a local-drag one.

    ``auto``'s own estimate at the condition's nominal scene (:func:`choose`, the method's
    resolution at its chosen discretization); an explicit method that takes a tolerance is
    taken at that tolerance; one without an estimate counts 0.
    """
    out = []
    for cond in data.conditions:
        scene = nominal.scene_under(cond.actuation())
        if method == "auto":
            name, _, error = choose(scene, tolerance)
        else:
            name, error = method, tolerance if entry(method).takes_tolerance else 0.0
        out.append((float(error), entry(name).local_drag))
    return out


#: Tolerance of the periodic reference that measures the chosen periodic resolution's shape
#: error (its own estimate is ~1e-6: far below the resolutions a fit uses).
_REFERENCE_TOLERANCE = 1e-6


def _measured_shape_errors(data: FitData, nominal: TailDescription, method: str,
                           tolerance: float) -> list[np.ndarray | None]:
    """Per condition: |H_chosen - H_reference| at its stations [m], measured (None: not).

    For the periodic solver (``auto``'s usual choice), the chosen resolution's first harmonic
    of the shape against the same solver at ``_REFERENCE_TOLERANCE``, at the condition's nominal
    scene: the error the resolution makes, where the estimate of the mean force, taken for the
    shapes, bounds it 10-25x too wide (0.06-0.07 % against a measured 0.003-0.009 % of |H| at
    calL 1.9-3.1). Other methods keep the bound.
    """
    out: list[np.ndarray | None] = []
    for cond in data.conditions:
        if cond.shapes is None:
            out.append(None)
            continue
        scene = nominal.scene_under(cond.actuation())
        if method == "auto":
            name, options, _ = choose(scene, tolerance)
        else:
            name, options = method, ({"tolerance": tolerance} if entry(method).takes_tolerance
                                     else {})
        if name != "periodic":
            out.append(None)
            continue
        try:
            chosen = entry(name)(scene, **options)
            ref = entry(name)(scene, tolerance=_REFERENCE_TOLERANCE)
        except (ModelError, ValueError, FloatingPointError):
            out.append(None)
            continue
        s_m = cond.shapes.s_m
        h_ref = prediction_harmonics(ref, s_m)
        floor = max(ref.error_estimate, 0.0) * np.abs(h_ref)
        out.append(np.maximum(np.abs(prediction_harmonics(chosen, s_m) - h_ref), floor))
    return out


def _with_model_error(data: FitData, nominal: TailDescription, method: str, tolerance: float,
                      notes: list[str]) -> FitData:
    """The data with the model's own error added to their uncertainties, as a systematic.

    Two parts, in quadrature with the measured noise (each taken as independent between the
    data, which it is not quite: it varies smoothly with calL and along s):

    - the method's resolution (:func:`_method_errors`: its estimated relative error of the
      mean force, up to the requested tolerance), times the measured thrust and times the
      magnitude of each measured shape harmonic |H(s_k)| (its real and imaginary parts): at
      0.1 % thrust noise and with noise-free (virtual) shapes the model's resolution, not the
      noise, limits what the data say;
    - resistive-force theory's miss of the non-local hydrodynamics (up to ~10 % of the thrust
      near a wall): with the wire known (``nominal.wire``) the RFT-vs-SBT map's relative error
      at the condition's nominal scene (:func:`robochlam_nodes.ehd.sbt.rft_model_error`), times
      the measured thrust. Without the wire it is not counted, and a note says so.
    """
    errors = _method_errors(data, nominal, method, tolerance)
    rft: list[float] = [0.0] * len(errors)
    if any(local for _, local in errors):
        if nominal.wire is None:
            notes.append("RFT's own model error (up to ~10 % of the thrust) not counted: the "
                         "tail description gives no wire (give viscosity_pa_s and diameter_m)")
        else:
            from robochlam_nodes.ehd import sbt

            rft = [float(sbt.rft_model_error(
                nominal.scene(c.amplitude_rad, c.angular_frequency_rad_s), nominal.wire))
                if local else 0.0 for c, (_, local) in zip(data.conditions, errors, strict=True)]
            notes.append("RFT's own model error (RFT-vs-SBT map, the wire known) added to the "
                         "thrust uncertainties as a systematic: " + ", ".join(
                             f"{r:.1%} at omega {c.angular_frequency_rad_s:.4g}"
                             for c, r in zip(data.conditions, rft, strict=True) if r))
    conds = []
    measured = _measured_shape_errors(data, nominal, method, tolerance)
    for cond, (error, _), rel, dh in zip(data.conditions, errors, rft, measured, strict=True):
        model_sigma = math.hypot(error, rel) * abs(cond.thrust_mean_n)
        shapes = cond.shapes
        if shapes is not None and error > 0.0:
            h = error * np.abs(shapes.value_m) if dh is None else dh
            shapes = dataclasses.replace(shapes, sigma_re_m=np.hypot(shapes.sigma_re_m, h),
                                         sigma_im_m=np.hypot(shapes.sigma_im_m, h))
        conds.append(dataclasses.replace(
            cond, thrust_sigma_n=math.hypot(cond.thrust_sigma_n, model_sigma),
            model_sigma_n=model_sigma, shapes=shapes))
    if any(e for e, _ in errors):
        notes.append("the method's own resolution (its estimated relative error, "
                     f"{min(e for e, _ in errors):.2g} to {max(e for e, _ in errors):.2g}) added "
                     "to the thrust and shape-harmonic uncertainties as a systematic")
    if any(m is not None for m in measured):
        notes.append("the periodic resolution's shape error measured against the periodic "
                     f"solver at {_REFERENCE_TOLERANCE:g} (not bounded by the thrust's estimate)")
    return dataclasses.replace(data, conditions=tuple(conds))


def fit_data(
    data: FitData,
    nominal: TailDescription,
    fit_xi_par: bool = False,
    method: str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
    on_step: Callable[[int], None] | None = None,
    fit_offset: bool = True,
    start: TailDescription | None = None,
    scale_by_chi2: bool = False,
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
        scale_by_chi2: Scale the covariance by chi^2 / dof (module docstring); by default the
            data's own uncertainties stand.

    Returns:
        The fit.

    Raises:
        UnderdeterminedError: When the data cannot determine the parameters.
        FitError: When the model fails or the minimisation does not converge.
    """
    t_start = time.perf_counter()
    notes = list(data.notes)
    data = _weighted_data(data, nominal, method, tolerance, fit_offset, notes)
    model = _Model(data, nominal, fit_xi_par, method, tolerance, fit_offset)
    solution = _minimise(model, start, on_step)
    cov = _covariance(solution, scale_by_chi2)
    names = ("ln_stiffness", "ln_xi_perp", *(["ln_xi_par"] if fit_xi_par else []),
             *(["offset"] if fit_offset else []), *(["drift"] if model.fit_drift else []),
             *(["zero"] if model.fit_zero else []))
    _check_parameters_determined(cov, names, 3 if fit_xi_par else 2)
    params = _parameter_estimates(model, solution.x, cov, notes)
    cond_fits = _condition_fits(data, model, solution.x)
    result = FitResult(
        stiffness=params.stiffness,
        xi_perp=params.xi_perp,
        xi_par=params.xi_par,
        offset=params.offset,
        drift=params.drift,
        reference_time_s=model.t_ref,
        xi_par_fitted=fit_xi_par,
        conditions=tuple(cond_fits),
        method=", ".join(sorted({name for name, _ in model.choices})),
        chi2=solution.chi2,
        dof=solution.dof,
        correlation=cov.correlation,
        parameter_names=names,
        nominal=nominal,
        notes=tuple(notes),
        compute_time_s=time.perf_counter() - t_start,
        evaluations=model.evaluations,
        p_value=chi2_survival(solution.chi2, solution.dof),
        scaled_by_chi2=scale_by_chi2,
        uncertainty_inflation=math.sqrt(cov.scale),
        zero=params.zero,
        zero_prior_n=params.zero_prior_n,
        zero_t_s=params.zero_t_s,
    )
    notes.append(result.goodness_text())
    notes.extend(f"disagrees: {c.describe()}" for c in result.disagreeing())
    return dataclasses.replace(result, notes=tuple(notes))


class _Solution(NamedTuple):
    """The minimiser's optimum: log parameters, Jacobian there, chi^2 and its dof."""

    x: np.ndarray
    jac: np.ndarray
    chi2: float
    dof: int


class _Covariance(NamedTuple):
    """The fitted parameters' covariance (scaled by ``scale``), 1-sigmas and correlations."""

    matrix: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    scale: float


class _Parameters(NamedTuple):
    """The fitted parameters in SI units with their 1-sigma."""

    stiffness: Estimate
    xi_perp: Estimate
    xi_par: Estimate
    offset: Estimate
    drift: Estimate | None
    zero: Estimate | None
    zero_prior_n: float
    zero_t_s: float


def _weighted_data(data: FitData, nominal: TailDescription, method: str, tolerance: float,
                   fit_offset: bool, notes: list[str]) -> FitData:
    """The data checked for weights (nonzero sigmas), with the model's own error added."""
    check_determined(data, fit_offset)
    for cond in data.conditions:
        if not cond.thrust_sigma_n > 0.0:
            raise UnderdeterminedError(
                f"condition omega = {cond.angular_frequency_rad_s:.4g} rad/s has a zero thrust "
                "uncertainty: the weights are undefined"
            )
    return _with_model_error(data, nominal, method, tolerance, notes)


def _minimise(model: _Model, start: TailDescription | None,
              on_step: Callable[[int], None] | None) -> _Solution:
    """Least squares from ``start`` (default the nominal tail), reporting progress."""

    def fun(x: np.ndarray) -> np.ndarray:
        r = model.residuals(x)
        if on_step is not None:
            on_step(model.evaluations)
        return r

    result = least_squares(fun, model.start(start), method="trf", x_scale=1.0, diff_step=1e-6,
                           xtol=1e-10, ftol=1e-10, max_nfev=200)
    if not result.success and result.status <= 0:
        raise FitError(f"the fit did not converge: {result.message}")
    jac = np.asarray(result.jac, dtype=float)
    r = np.asarray(result.fun, dtype=float)
    m, p = jac.shape
    if m - p < 1:
        raise UnderdeterminedError(f"{m} data for {p} parameters: no degree of freedom left")
    return _Solution(result.x, jac, float(r @ r), m - p)


def _covariance(solution: _Solution, scale_by_chi2: bool) -> _Covariance:
    """(J^T J)^-1 at the optimum, scaled by chi^2 / dof only when asked."""
    try:
        cov = np.linalg.inv(solution.jac.T @ solution.jac)
    except np.linalg.LinAlgError:
        raise UnderdeterminedError(
            "the parameters are not determined (singular Jacobian)"
        ) from None
    scale = solution.chi2 / solution.dof if scale_by_chi2 else 1.0
    cov = cov * scale
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return _Covariance(cov, sig, cov / np.outer(sig, sig), scale)


def _check_parameters_determined(cov: _Covariance, names: tuple[str, ...], physical: int
                                 ) -> None:
    """Raise when a physical (log) parameter's relative 1-sigma exceeds the limit."""
    sig, corr = cov.sigma, cov.correlation
    for i, name in enumerate(names[:physical]):
        if not sig[i] < _MAX_RELATIVE_UNCERTAINTY:
            others = ", ".join(f"{names[j]} {corr[i, j]:+.4f}" for j in range(len(names))
                               if j != i)
            raise UnderdeterminedError(
                f"{name[3:]} is not determined by the data (relative uncertainty "
                f"{sig[i]:.2g}; correlations: {others}): add conditions, shapes or frequencies"
            )


def _parameter_estimates(model: _Model, x: np.ndarray, cov: _Covariance, notes: list[str]
                         ) -> _Parameters:
    """The SI parameters and their 1-sigma; notes on xi_par, the offset and the drift."""
    sig = cov.sigma
    a, perp, par, offset = model.unpack(x)
    if model.fit_xi_par:
        sig_par = par * sig[2]
    else:
        sig_par = par * sig[1]
        notes.append(f"xi_par kept at the nominal ratio xi_par / xi_perp = {model.ratio:.4f}")
    k_offset = 3 if model.fit_xi_par else 2
    sig_offset = sig[k_offset] * model.offset_scale if model.fit_offset else 0.0
    drift = None
    if model.fit_drift:
        drift = Estimate(model.drift(x), sig[-1] * model.offset_scale / model.time_scale)
        notes.append(f"gauge zero fitted to the thrust and {len(model.data.rests)} rests: offset "
                     f"{offset:.3g} +- {sig_offset:.2g} N at t = {model.t_ref:.2f} s, drift "
                     f"{drift.value:.3g} +- {drift.uncertainty:.2g} N/s")
    elif model.fit_offset and model.data.rests:
        notes.append("one rest only: the gauge's drift is not measured (a constant offset)")
    if not model.fit_offset:
        notes.append("gauge offset fixed at 0 (not fitted)")
    else:
        # Offsets and drifts of the fit refer to t_ref; a constant offset is time-independent.
        offset = model.zero_at(x, model.t_ref)
    zero, prior, t_zero = None, 0.0, 0.0
    if model.fit_zero:
        ref = max(model.data.conditions, key=lambda c: c.zero_sigma_n)
        prior, t_zero = ref.zero_sigma_n, 0.5 * (ref.t_start_s + ref.t_end_s)
        zero = Estimate(model.zero_pull(x) * prior, float(sig[-1]) * prior)
        notes.append(
            f"the gauge zero is not measured (no pair of rests): {ref.zero}; carried as one "
            f"nuisance common to the conditions: fitted shift {zero.value:+.3g} +- "
            f"{zero.uncertainty:.2g} N at t = {t_zero:.2f} s (prior +-{prior:.2g} N); A and "
            "xi_perp's uncertainties include it (a start and an end tare, or rests, measure it)")
    return _Parameters(Estimate(a, a * sig[0]), Estimate(perp, perp * sig[1]),
                       Estimate(par, sig_par), Estimate(offset, sig_offset), drift, zero, prior,
                       t_zero)
