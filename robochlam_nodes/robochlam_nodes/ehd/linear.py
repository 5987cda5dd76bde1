r"""Linear (small-slope) elastohydrodynamics: the analytic periodic solution.

Model (Wiggins & Goldstein 1998; paper's hyperdiffusion equation): the lateral deflection
y(x, t) of the tail in ``tail_base`` obeys

    y_t = -(A / xi_perp) y_xxxx,   y(0) = 0,  y_x(0) = a0 sin(theta),  y_xx(L) = y_xxx(L) = 0,

with theta = omega t + phase the actuation phase. In periodic steady state
``y = Re[Y(x) e^{i theta}]``; with ``xi = x / l_w`` and ``Y = a0 l_w eta(xi)``,

    eta'''' = -i eta,   eta(0) = 0,  eta'(0) = -i,  eta''(calL) = eta'''(calL) = 0.

The four roots of k^4 = -i are +-kappa, +-i kappa with kappa = e^{-i pi/8}. We write

    eta = a e^{-kappa xi} + b e^{-i kappa xi} + c e^{kappa (xi - calL)} + d e^{i kappa (xi - calL)},

so that every basis function is bounded by 1 on [0, calL] (no overflow at large calL). The two
free-end conditions give, with E1 = e^{-kappa calL}, E2 = e^{-i kappa calL},

    d = (1 + i) a E1 - i b E2,    c = i a E1 + (1 - i) b E2,

and the base conditions leave a 2x2 system for (a, b), solved by Cramer's rule. Everything is
numpy broadcasting over any array of calL (no loop over scenes).

Mean thrust (paper eq. 7, with the (xi_perp - xi_par) / xi_perp factor of Lowe 2003):

    <F> = -A (xi_perp - xi_par) / xi_perp <y_x y_xxx - y_xx^2 / 2>_{x=0}
        = a0^2 l_w^2 (xi_perp - xi_par) omega calF(calL)                    (eq. 8)

    calF(calL) = |eta''(0)|^2 / 4 + Im eta'''(0) / 2,

a universal curve: maximum calF = 0.2420 at calL = 2.158 (the paper's "maximum near 2.1"),
tending for calL -> infinity to the semi-infinite-filament value (2 - sqrt 2) / 4 = 0.1464.

Instantaneous thrust (full second order). With r = (x, y), t = (1 - y_s^2/2, y_s),
n = (-y_s, 1) and the axial retraction x(s, t) = s - (1/2) int_0^s y_s^2 ds' that keeps the tail
inextensible at second order, the x-component of the drag ``f_d = -[xi_perp nn + xi_par tt] . r_t``
(eq. 1) is, to second order, ``f_x = (xi_perp - xi_par) y_s y_t - xi_par x_t``. The tail exerts
on the body the integrated drag, so the thrust (along swimmer_body +x = -x of tail_base) is

    T(t) = -(xi_perp - xi_par) int_0^L y_s y_t ds + xi_par int_0^L x_t ds
         = -A (xi_perp - xi_par) / xi_perp [y_x y_xxx - y_xx^2 / 2]_{x=0}
           - xi_par d/dt int_0^L (L - s) y_s^2 / 2 ds.

The first term alone is eq. 7 before averaging; the second (tangential drag of the retracting
tail) has zero period mean but changes the twice-per-period oscillation markedly. In complex
form, with beta2 = eta'(0) eta'''(0) - eta''(0)^2 / 2 and j = int_0^calL (calL - xi) eta'^2 dxi,

    T(theta) = omega a0^2 l_w^2 [ (xi_perp - xi_par) (calF - Re(beta2 e^{2 i theta}) / 2)
                                  - xi_par Re(i j e^{2 i theta}) / 2 ].

This module's :func:`instantaneous_thrust` returns this full force; tests check that its period
mean is eq. 7, that it equals the drag integrated numerically on the analytic shape, and that it
matches the nonlinear solver's instantaneous thrust at a0 = 0.01 (to 1e-4 of its peak, where
eq. 7 taken instantaneously misses by 25-75 %).
"""

from __future__ import annotations

import cmath
import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from robochlam_nodes.ehd.prediction import TWO_PI, Prediction
from robochlam_nodes.ehd.scene import Actuation, Scene

KAPPA = cmath.exp(-1j * math.pi / 8.0)
# Exponent rates of the four basis functions and whether each is anchored at the free end.
_RATES = (-KAPPA, -1j * KAPPA, KAPPA, 1j * KAPPA)
_ANCHORED_AT_END = (False, False, True, True)
_KAPPA2 = KAPPA**2
_KAPPA3 = KAPPA**3
SEMI_INFINITE_FORCE = (2.0 - math.sqrt(2.0)) / 4.0
"""calF of a semi-infinite filament, the large-calL plateau of the universal curve."""
MIN_DIMENSIONLESS_LENGTH = 0.1
"""Smallest calL accepted: below it the closed form loses digits to cancellation (calF is about
7 calL^6 / 720 there); at 0.1 its relative round-off is about 1e-10."""


def _check_lengths(dimensionless_length: ArrayLike) -> np.ndarray:
    ell = np.asarray(dimensionless_length, dtype=float)
    if not np.all(np.isfinite(ell)) or np.any(ell < MIN_DIMENSIONLESS_LENGTH):
        raise ValueError(
            f"dimensionless_length must be finite and >= {MIN_DIMENSIONLESS_LENGTH}, "
            f"got {ell if ell.ndim == 0 else ell[~(ell >= MIN_DIMENSIONLESS_LENGTH)][:3]}"
        )
    return ell


def coefficients(dimensionless_length: ArrayLike) -> np.ndarray:
    """Coefficients (a, b, c, d) of eta in the bounded exponential basis of the module docstring.

    Args:
        dimensionless_length: calL, any shape S, each >= MIN_DIMENSIONLESS_LENGTH.

    Returns:
        Complex array of shape (4,) + S.
    """
    ell = _check_lengths(dimensionless_length)
    e1 = np.exp(-KAPPA * ell)
    e2 = np.exp(-1j * KAPPA * ell)
    e11, e12, e22 = e1 * e1, e1 * e2, e2 * e2
    m11 = 1.0 + 1j * e11 + (1.0 + 1j) * e12
    m12 = 1.0 + (1.0 - 1j) * e12 - 1j * e22
    m21 = -1.0 + 1j * e11 + (1j - 1.0) * e12
    m22 = -1j + (1.0 - 1j) * e12 + e22
    rhs = -1j / KAPPA
    det = m11 * m22 - m12 * m21
    a = -m12 * rhs / det
    b = m11 * rhs / det
    c = 1j * a * e1 + (1.0 - 1j) * b * e2
    d = (1.0 + 1j) * a * e1 - 1j * b * e2
    return np.stack([a, b, c, d])


def _offsets(ell: np.ndarray) -> list[np.ndarray]:
    """Log-offsets beta_j so that basis j is exp(k_j xi + beta_j)."""
    return [
        -k * ell if anchored else np.zeros_like(ell, dtype=complex)
        for k, anchored in zip(_RATES, _ANCHORED_AT_END, strict=True)
    ]


def _base_derivatives(coef: np.ndarray, ell: np.ndarray) -> tuple[np.ndarray, ...]:
    """eta'(0), eta''(0), eta'''(0) (complex, shape of ell)."""
    betas = _offsets(ell)
    out = []
    for order in (1, 2, 3):
        total = np.zeros_like(ell, dtype=complex)
        for j in range(4):
            total = total + coef[j] * _RATES[j] ** order * np.exp(betas[j])
        out.append(total)
    return tuple(out)


def universal_force(dimensionless_length: ArrayLike) -> np.ndarray | float:
    """The universal mean-force curve calF(calL) of the linear theory (eqs. 7-8).

    Args:
        dimensionless_length: calL (scalar or array of any shape), each >= 0.1.

    Returns:
        calF with the input's shape (a float for a scalar input).
    """
    if np.ndim(dimensionless_length) == 0:
        return _universal_force_scalar(float(cast(float, dimensionless_length)))
    ell = _check_lengths(dimensionless_length)
    return _calf_from_exponentials(np.exp(-KAPPA * ell), np.exp(-1j * KAPPA * ell))


def _calf_from_exponentials(e1: Any, e2: Any) -> Any:
    """Mean force calF from E1 = exp(-kappa calL), E2 = exp(-i kappa calL) (arrays or scalars).

    Cramer's rule gives a = -m12 q, b = m11 q; eliminating c and d, the base derivatives are
    eta2(0) / kappa^2 = a u2 + b v2 and eta3(0) / kappa^3 = a u3 + b v3.
    """
    e11, e12, e22 = e1 * e1, e1 * e2, e2 * e2
    m11 = 1.0 + 1j * e11 + (1.0 + 1j) * e12
    m12 = 1.0 + (1.0 - 1j) * e12 - 1j * e22
    m21 = -1.0 + 1j * e11 + (1j - 1.0) * e12
    m22 = -1j + (1.0 - 1j) * e12 + e22
    q = (-1j / KAPPA) / (m11 * m22 - m12 * m21)
    u2 = 1.0 + 1j * e11 - (1.0 + 1j) * e12
    v2 = -1.0 + (1.0 - 1j) * e12 + 1j * e22
    u3 = -1.0 + 1j * e11 + (1.0 - 1j) * e12
    v3 = 1j + (1.0 - 1j) * e12 - e22
    eta2 = _KAPPA2 * q * (v2 * m11 - u2 * m12)
    eta3 = _KAPPA3 * q * (v3 * m11 - u3 * m12)
    return 0.25 * (eta2.real**2 + eta2.imag**2) + 0.5 * eta3.imag


def _universal_force_scalar(ell: float) -> float:
    """Scalar path of :func:`universal_force` with cmath (low latency for one scene)."""
    if not math.isfinite(ell) or ell < MIN_DIMENSIONLESS_LENGTH:
        raise ValueError(
            f"dimensionless_length must be finite and >= {MIN_DIMENSIONLESS_LENGTH}, got {ell}"
        )
    return float(_calf_from_exponentials(cmath.exp(-KAPPA * ell), cmath.exp(-1j * KAPPA * ell)))


def mean_thrust(scene: Scene) -> float:
    """Period-mean thrust <F> [N] of the linear theory (eq. 7), along swimmer_body +x.

    A base angle with odd harmonics adds each harmonic's eq.-7 thrust at its own frequency: the
    theory is linear in y and the period mean of a product of two different harmonics is zero.
    """
    return math.fsum(
        part.force_scale_n * float(universal_force(part.dimensionless_length))
        for _, part in harmonic_scenes(scene)
    )


def harmonic_scenes(scene: Scene) -> list[tuple[int, Scene]]:
    """(k, the sinusoidal scene of the k-th harmonic) for every sine term of the base angle.

    Harmonic k has amplitude h_k and angular frequency k omega (its own calL = calL k^(1/4)).
    """
    act = scene.actuation
    if act.is_sinusoidal:
        return [(1, scene)]
    return [
        (k, dataclasses.replace(
            scene, actuation=Actuation(h, k * act.angular_frequency_rad_s, act.phase_rad)))
        for k, h in act.harmonics()
    ]


def _pair_weighted(p: complex, beta: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """int_0^ell (ell - xi) exp(p xi + beta) dxi, written without overflow for either sign."""
    if p == 0:
        return 0.5 * ell * ell * np.exp(beta)
    if p.real <= 0.0:
        return (np.exp(p * ell + beta) - np.exp(beta) * (1.0 + p * ell)) / (p * p)
    return np.exp(p * ell + beta) * (1.0 - np.exp(-p * ell) * (1.0 + p * ell)) / (p * p)


def _slope_products(
    coef: np.ndarray, ell: np.ndarray, conjugate: bool
) -> list[tuple[complex, np.ndarray, np.ndarray]]:
    """Terms (p, beta, weight) of eta'^2 (or |eta'|^2) as sums of exp(p xi + beta)."""
    betas = _offsets(ell)
    terms = []
    for i in range(4):
        ui = coef[i] * _RATES[i]
        for j in range(4):
            uj = coef[j] * _RATES[j]
            if conjugate:
                p = _RATES[i] + _RATES[j].conjugate()
                terms.append((p, betas[i] + np.conj(betas[j]), ui * np.conj(uj)))
            else:
                p = _RATES[i] + _RATES[j]
                terms.append((p, betas[i] + betas[j], ui * uj))
    return terms


def retraction_integral(dimensionless_length: ArrayLike) -> np.ndarray:
    """Retraction-drag amplitude j = int_0^calL (calL - xi) eta'(xi)^2 dxi (complex)."""
    ell = _check_lengths(dimensionless_length)
    coef = coefficients(ell)
    total = np.zeros_like(ell, dtype=complex)
    for p, beta, w in _slope_products(coef, ell, conjugate=False):
        total = total + w * _pair_weighted(p, beta, ell)
    return total


def thrust_harmonics(scene: Scene) -> tuple[float, complex]:
    """Mean and second-harmonic amplitude of the full instantaneous thrust.

    Args:
        scene: The scene.

    Returns:
        (mean [N], H [N]) with thrust(theta) = mean + Re(H e^{2 i theta}).

    Raises:
        ValueError: For a base angle with harmonics (its thrust has more than two terms:
            :func:`instantaneous_thrust`).
    """
    if not scene.actuation.is_sinusoidal:
        raise ValueError("thrust_harmonics takes a sinusoidal base angle; this one has odd "
                         "harmonics (use instantaneous_thrust)")
    ell = np.asarray(scene.dimensionless_length)
    coef = coefficients(ell)
    d1, d2, d3 = _base_derivatives(coef, ell)
    beta2 = complex(d1 * d3 - 0.5 * d2 * d2)
    j = complex(retraction_integral(ell))
    calf = float(universal_force(float(ell)))
    a0 = scene.actuation.amplitude_rad
    unit = scene.actuation.angular_frequency_rad_s * a0 * a0 * scene.penetration_length_m**2
    dxi = scene.drag.difference_pa_s
    mean = unit * dxi * calf
    harmonic = unit * (-0.5 * dxi * beta2 - 0.5 * scene.drag.xi_par_pa_s * 1j * j)
    return mean, harmonic


def instantaneous_thrust(scene: Scene, phases_rad: ArrayLike) -> np.ndarray:
    """Full second-order instantaneous thrust [N] along swimmer_body +x (module docstring).

    Includes the zero-mean tangential-drag term of the axially retracting tail, so it is not
    eq. 7 evaluated instantaneously; its period mean is eq. 7.

    Args:
        scene: The scene.
        phases_rad: Actuation phases theta (base angle a0 sin theta), any shape.

    Returns:
        Thrust [N], the shape of ``phases_rad``.
    """
    theta = np.asarray(phases_rad, dtype=float)
    if not scene.actuation.is_sinusoidal:
        force, _, _, _ = _superposed(scene, theta.ravel(), 2)
        return force.reshape(theta.shape)
    mean, harmonic = thrust_harmonics(scene)
    return mean + (harmonic * np.exp(2j * theta)).real


_GAUSS_T, _GAUSS_W = np.polynomial.legendre.leggauss(8)


def _superposed(
    scene: Scene, phases_rad: np.ndarray, n_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Thrust (M,) [N] and shapes (s (N,), x (M, N), y (M, N)) [m] of a base angle with harmonics.

    The deflection is the sum of the harmonics' closed forms, y = Re sum_k Y_k(x) e^{i k theta};
    the thrust is the drag integral of the module docstring,
    T = -(xi_perp - xi_par) int y_s y_t ds - xi_par int (L - s) y_s y_st ds, and the retraction
    x = s - (1/2) int_0^s y_s^2, both by 8-point Gauss-Legendre quadrature on each of the N - 1
    intervals between the output points (the integrands are sums of bounded exponentials:
    quadrature error ~1e-15 relative; tests compare a sinusoid with the closed form).
    """
    length = scene.filament.length_m
    s = np.linspace(0.0, length, max(int(n_points), 2))
    half = 0.5 * np.diff(s)
    xq = ((s[:-1] + half)[:, None] + half[:, None] * _GAUSS_T[None, :]).ravel()
    wq = (half[:, None] * _GAUSS_W[None, :]).ravel()
    omega = scene.actuation.angular_frequency_rad_s
    parts = harmonic_scenes(scene)
    ks = np.array([k for k, _ in parts], dtype=float)
    at = np.concatenate([s, xq])
    amp = np.array([complex_amplitude(part, at) for _, part in parts])
    slope = np.array([_complex_slope(part, at) for _, part in parts])
    rot = np.exp(1j * np.outer(phases_rad, ks))  # (M, K)
    rate = rot * (1j * omega * ks)[None, :]
    n = s.size
    y = (rot @ amp[:, :n]).real
    y_s = (rot @ slope[:, n:]).real
    y_t = (rate @ amp[:, n:]).real
    y_st = (rate @ slope[:, n:]).real
    drag = scene.drag
    force = -drag.difference_pa_s * ((y_s * y_t) @ wq) - drag.xi_par_pa_s * (
        (y_s * y_st) @ (wq * (length - xq))
    )
    per_interval = (y_s * y_s * wq[None, :]).reshape(len(phases_rad), n - 1, -1).sum(axis=2)
    retraction = np.concatenate([np.zeros((len(phases_rad), 1)), np.cumsum(per_interval, axis=1)],
                                axis=1)
    return force, s, s[None, :] - 0.5 * retraction, y


def _complex_slope(scene: Scene, x_m: np.ndarray) -> np.ndarray:
    """dY/dx [1] of :func:`complex_amplitude` (the fundamental's), at ``x_m`` [m]."""
    lw = scene.penetration_length_m
    xi = np.minimum(np.asarray(x_m, dtype=float) / lw, scene.dimensionless_length)
    coef, rates, betas = _scene_basis(scene.dimensionless_length)
    return scene.actuation.amplitude_rad * (
        (coef * rates) @ np.exp(rates[:, None] * xi.reshape(1, -1) + betas[:, None])
    ).reshape(xi.shape)


def _scene_basis(ell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients (4,), rates k_j (4,), offsets beta_j (4,)) for one calL."""
    ell_arr = np.asarray(float(ell))
    coef = coefficients(ell_arr)
    betas = np.array([complex(b) for b in _offsets(ell_arr)])
    return coef, np.array(_RATES), betas


def _cumulative_products(
    u: np.ndarray, rates: np.ndarray, betas: np.ndarray, sigma: np.ndarray, conjugate: bool
) -> np.ndarray:
    """int_0^sigma eta'^2 (or |eta'|^2) dxi for eta' = sum_j u_j exp(k_j xi + beta_j).

    All 16 pair terms at once; each exponent has a non-positive real part on [0, calL].
    """
    if conjugate:
        p = (rates[:, None] + np.conj(rates)[None, :]).ravel()
        beta = (betas[:, None] + np.conj(betas)[None, :]).ravel()
        w = (u[:, None] * np.conj(u)[None, :]).ravel()
    else:
        p = (rates[:, None] + rates[None, :]).ravel()
        beta = (betas[:, None] + betas[None, :]).ravel()
        w = (u[:, None] * u[None, :]).ravel()
    zero = p == 0
    p_safe = np.where(zero, 1.0, p)
    at_sigma = np.exp(p[:, None] * sigma[None, :] + beta[:, None])
    start = np.exp(beta)[:, None]
    val = np.where(zero[:, None], sigma[None, :] * start, (at_sigma - start) / p_safe[:, None])
    return w @ val


def complex_amplitude(scene: Scene, x_m: ArrayLike) -> np.ndarray:
    """Complex deflection amplitude Y(x) [m], y(x, theta) = Re[Y(x) e^{i theta}].

    Of the fundamental only when the base angle has harmonics (:func:`harmonic_scenes`).
    """
    ell = scene.dimensionless_length
    lw = scene.penetration_length_m
    xi = np.asarray(x_m, dtype=float) / lw
    if np.any(xi < 0.0) or np.any(xi > ell * (1.0 + 1e-12)):
        raise ValueError(f"x_m must lie in [0, {scene.filament.length_m}] m")
    coef, rates, betas = _scene_basis(ell)
    eta = coef @ np.exp(rates[:, None] * xi.reshape(1, -1) + betas[:, None])
    eta = eta.reshape(xi.shape)
    return scene.actuation.amplitude_rad * lw * eta


def shapes(
    scene: Scene, phases_rad: ArrayLike, n_points: int = 101
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tail centreline in tail_base at given actuation phases, second-order accurate.

    y(s, theta) = Re[Y(s) e^{i theta}] and the inextensibility retraction
    x(s, theta) = s - (1/2) int_0^s y_s^2 ds' (so the arc length is s to second order).

    Args:
        scene: The scene.
        phases_rad: Actuation phases, shape (M,).
        n_points: Number N of arc-length samples from base to tip (>= 2).

    Returns:
        (s_m (N,), x_m (M, N), y_m (M, N)) [m].
    """
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    theta = np.atleast_1d(np.asarray(phases_rad, dtype=float))
    if not scene.actuation.is_sinusoidal:
        _, s, x, y = _superposed(scene, theta, n_points)
        return s, x, y
    length = scene.filament.length_m
    lw = scene.penetration_length_m
    a0 = scene.actuation.amplitude_rad
    s = np.linspace(0.0, length, n_points)
    big_y = complex_amplitude(scene, s)
    rot = np.exp(1j * theta)[:, None]
    y = (big_y[None, :] * rot).real
    sigma = np.minimum(s / lw, scene.dimensionless_length)
    coef, rates, betas = _scene_basis(scene.dimensionless_length)
    u = coef * rates
    c0 = _cumulative_products(u, rates, betas, sigma, conjugate=True)
    c2 = _cumulative_products(u, rates, betas, sigma, conjugate=False)
    squared_slope = 0.5 * (c0.real[None, :] + (c2[None, :] * rot * rot).real)
    x = s[None, :] - 0.5 * a0 * a0 * lw * squared_slope
    return s, x, y


def solve(
    scene: Scene,
    n_points: int = 101,
    n_phases: int = 64,
    on_step: Callable[[int, int], None] | None = None,
) -> Prediction:
    """The ``linear`` method: closed-form periodic steady state (no time stepping).

    Args:
        scene: The scene.
        n_points: Arc-length samples N of the returned shapes.
        n_phases: Phases M over one period (uniform from 0).
        on_step: Optional progress hook ``on_step(done, total)``; called once at the end.

    Returns:
        The prediction; ``error_estimate`` is the closed-form round-off (1e-12), the model
        error of the small-slope theory is assessed by :mod:`robochlam_nodes.ehd.methods`.
    """
    if n_phases < 1:
        raise ValueError(f"n_phases must be >= 1, got {n_phases}")
    start = time.perf_counter()
    phases = np.arange(n_phases) * (TWO_PI / n_phases)
    if scene.actuation.is_sinusoidal:
        mean, harmonic = thrust_harmonics(scene)
        force = mean + (harmonic * np.exp(2j * phases)).real
        s, x, y = shapes(scene, phases, n_points)
        message = "closed-form periodic solution of the small-slope equation"
        calf = float(universal_force(scene.dimensionless_length))
    else:
        mean = mean_thrust(scene)
        force, s, x, y = _superposed(scene, phases, n_points)
        ks = ", ".join(str(k) for k, _ in scene.actuation.harmonics()[1:])
        message = ("closed-form periodic solution of the small-slope equation, superposed over "
                   f"the base angle's harmonics (k = 1, {ks})")
        calf = scene.dimensionless_force(mean)
    if on_step is not None:
        on_step(1, 1)
    return Prediction(
        method="linear",
        mean_force_n=mean,
        dimensionless_length=scene.dimensionless_length,
        dimensionless_force=calf,
        compute_time_s=time.perf_counter() - start,
        error_estimate=1e-12,
        converged=True,
        message=message,
        phases_rad=phases,
        force_n=force,
        s_m=s,
        x_m=x,
        y_m=y,
    )
