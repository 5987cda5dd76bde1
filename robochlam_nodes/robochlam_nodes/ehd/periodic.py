r"""Periodic orbits of the nonlinear tail solved directly (spectral in time and in arc length).

The nonlinear model is the one of :mod:`.nonlinear` (paper eqs. 5 and the corrected eq. 6,
the same boundary conditions, the same dimensionless units: lengths by L, tension by A / L^2,
time by ``xi_perp L^4 / A``, so that the actuation frequency is ``calL^4``). Instead of
stepping the transient until it dies out, the periodic steady state is the unknown.

Discretization
--------------
Arc length: Chebyshev collocation on ``n_points`` Gauss-Lobatto nodes, with exactly the
residual and the Jacobian of :class:`robochlam_nodes.ehd.nonlinear._Kernel` (boundary rows
included), i.e. the index-1 DAE ``M y' = F(y, t)``.

Time: Fourier collocation in the actuation phase theta. The base angle ``a0 sin theta`` is odd
under the half-period shift and eqs. 5-6 are invariant under ``(psi, tau) -> (-psi, tau)``, so
the periodic orbit has the half-wave symmetry ``psi(theta + pi) = -psi(theta)``,
``tau(theta + pi) = tau(theta)``: psi holds only odd harmonics, tension and thrust only even
ones. Only the half period is discretized, on ``n_phases`` samples ``theta_k = k pi / K``
(K = ``n_phases``, even), with the antiperiodic Fourier differentiation matrix (harmonics
1, 3, ..., K - 1 of psi are resolved). Since only psi has a time derivative (the tension rows
are algebraic), the tension needs no differentiation in time.

Equations: for every sample k, ``calL^4 M (D psi)_k - F(y_k, g_k) = 0``: K (2 n) unknowns.

Newton: the exact Jacobian ``calL^4 (D kron M) - blockdiag(dF/dy(y_k))`` is used with the
tension eliminated sample by sample (a Schur complement: K n angle unknowns, about a hundred
at the resolutions that reach 1e-4) and a dense LU; a step that
does not reduce the residual is halved (at most ``max_halvings`` times). The initial guess is
the linear (small-slope) periodic solution with the tension that satisfies eq. 6 on it, or a
neighbouring orbit (continuation in calL or a0: :func:`solve` with ``initial=``, and
:func:`dimensionless_force_curve` with a secant predictor along calL). If Newton fails from the
linear guess, the amplitude is continued from a0 / 4 upwards.

Convergence (measured, ``tests/unit/ehd/test_periodic.py`` and ``bench/results/model.md``):
geometric in both ``n_points`` and ``n_phases``; at the paper scenes n = 17 and K = 8 reach
about 1e-4 of the mean force at a0 = 0.814.

Outputs: the base-reaction thrust at every phase (its mean is the predicted mean force), the
drag-integral thrust (independent check, computed with ``psi_t = calL^4 D psi``) and the
centreline, for the full period (the second half by the symmetry). Nothing returned holds NaN:
non-finite values or a Newton iteration that does not converge raise
:class:`~robochlam_nodes.ehd.errors.ConvergenceError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.linalg

from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.nonlinear import _Kernel, _scales, state_scale
from robochlam_nodes.ehd.scene import Scene

TWO_PI = 2.0 * math.pi

DEFAULT_POINTS = 17
DEFAULT_PHASES = 8


def antiperiodic_derivative(n_phases: int) -> np.ndarray:
    """Spectral d/dtheta on ``n_phases`` samples of [0, pi) of a function with f(t+pi) = -f(t).

    Built from the periodic Fourier differentiation matrix on 2 K samples of [0, 2 pi)
    folded with the antisymmetry. K must be even (the Nyquist harmonic K is then even and
    absent from an antiperiodic function).

    Args:
        n_phases: K, even and >= 2.

    Returns:
        The (K, K) matrix.
    """
    k_half = int(n_phases)
    if k_half < 2 or k_half % 2:
        raise ValueError(f"n_phases must be an even integer >= 2, got {n_phases}")
    m = 2 * k_half
    h = TWO_PI / m
    idx = np.arange(m)
    diff = idx[:, None] - idx[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        full = 0.5 * (-1.0) ** diff / np.tan(diff * h / 2.0)
    full[diff == 0] = 0.0
    return full[:k_half, :k_half] - full[:k_half, k_half:]


@dataclass(frozen=True, slots=True)
class PeriodicOrbit:
    """A converged dimensionless orbit (the unknowns), for continuation.

    Attributes:
        state: (K, 2 n) array: psi at the n nodes then tau at the n nodes, per half-period
            sample theta_k = k pi / K.
        amplitude_rad: a0 of the orbit [rad].
        dimensionless_length: calL of the orbit.
        par_over_perp: xi_par / xi_perp of the orbit.
    """

    state: np.ndarray
    amplitude_rad: float
    dimensionless_length: float
    par_over_perp: float

    @property
    def n_points(self) -> int:
        """Chebyshev nodes."""
        return int(self.state.shape[1] // 2)

    @property
    def n_phases(self) -> int:
        """Half-period samples K."""
        return int(self.state.shape[0])


@dataclass(frozen=True, slots=True)
class PeriodicSolution:
    """Periodic steady state of the nonlinear tail over one full period.

    Attributes:
        phases_rad: Actuation phases 2 pi k / (2 K), k = 0..2K-1.
        thrust_base_n: Base-reaction thrust at those phases [N] (swimmer_body +x).
        thrust_drag_n: Drag-integral thrust at those phases [N].
        s_m: Collocation nodes [m] (base first).
        x_m: Centreline x in tail_base [m], shape (2K, n).
        y_m: Centreline y in tail_base [m], shape (2K, n).
        mean_force_n: Period mean of the base-reaction thrust [N].
        newton_iterations: Newton iterations used.
        update_norm: Scaled size of the last Newton update.
        orbit: The dimensionless orbit (initial guess for a neighbouring scene).
    """

    phases_rad: np.ndarray
    thrust_base_n: np.ndarray
    thrust_drag_n: np.ndarray
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    mean_force_n: float
    newton_iterations: int
    update_norm: float
    orbit: PeriodicOrbit


class _Problem:
    """Residual and Jacobian of the collocated periodic problem at one (n, K, q)."""

    _cache: ClassVar[dict[tuple[int, int, float], _Problem]] = {}

    def __init__(self, n_points: int, n_phases: int, par_over_perp: float) -> None:
        self.kernel = _Kernel(n_points, par_over_perp)
        self.n = n_points
        self.k = n_phases
        self.d = antiperiodic_derivative(n_phases)
        self.theta = math.pi * np.arange(n_phases) / n_phases
        mass = self.kernel.mass
        self.mass = mass
        # Time-derivative part of the angle block of the Jacobian (without the calL^4 factor).
        self.dt_psi = np.kron(self.d, np.diag(mass[:n_points]))

    @classmethod
    def get(cls, n_points: int, n_phases: int, par_over_perp: float) -> _Problem:
        key = (int(n_points), int(n_phases), float(par_over_perp))
        prob = cls._cache.get(key)
        if prob is None:
            if len(cls._cache) > 32:
                cls._cache.clear()
            prob = cls(*key)
            cls._cache[key] = prob
        return prob

    def residual(self, y: np.ndarray, omega: float, g: np.ndarray) -> np.ndarray:
        n = self.n
        r = -self.kernel.residual(y, g)
        r[:, :n] += omega * (self.d @ y[:, :n]) * self.mass[:n]
        return r

    def local_jacobians(self, y: np.ndarray) -> np.ndarray:
        """dF/dy at every sample, (K, 2n, 2n): ``_Kernel.jacobian`` batched over the samples."""
        n = self.n
        grid = self.kernel.grid
        d1, d2, d3, d4 = grid.d1, grid.d2, grid.d3, grid.d4
        psi = y[:, :n]
        tau = y[:, n:]
        p1, p2, p3 = psi @ d1.T, psi @ d2.T, psi @ d3.T
        t1 = tau @ d1.T
        rho, q, c = self.kernel.rho, self.kernel.q, self.kernel.c
        kk = y.shape[0]
        jac = np.empty((kk, 2 * n, 2 * n))
        col = (slice(None), slice(None), None)
        jac[:, :n, :n] = (
            -d4
            + (tau + rho * p1 * p1)[col] * d2
            + ((1.0 + rho) * t1 + 2.0 * rho * p1 * p2)[col] * d1
        )
        jac[:, :n, n:] = ((1.0 + rho) * p1)[col] * d1
        idx = np.arange(n)
        jac[:, idx, n + idx] += p2
        jac[:, n:, :n] = (
            (-2.0 * q * tau * p1 + c * p3)[col] * d1
            + (2.0 * p2)[col] * d2
            + (c * p1)[col] * d3
        )
        jac[:, n:, n:] = d2
        jac[:, n + idx, n + idx] -= q * p1 * p1
        # Boundary rows (see _Kernel.residual).
        jac[:, 0, :] = 0.0
        jac[:, 0, 0] = 1.0
        jac[:, 1, :n] = d3[0] - tau[:, :1] * d1[0]
        jac[:, 1, n:] = 0.0
        jac[:, 1, n] = -p1[:, 0]
        jac[:, n - 2, :] = 0.0
        jac[:, n - 2, :n] = d2[n - 1]
        jac[:, n - 1, :] = 0.0
        jac[:, n - 1, :n] = d1[n - 1]
        jac[:, n, :n] = p2[:, :1] * d1[0] + p1[:, :1] * d2[0]
        jac[:, n, n:] = d1[0]
        jac[:, 2 * n - 1, :] = 0.0
        jac[:, 2 * n - 1, 2 * n - 1] = 1.0
        return jac

    def newton_step(self, y: np.ndarray, omega: float, r: np.ndarray) -> np.ndarray:
        """Solve J dy = -r with the tension eliminated sample by sample (Schur complement).

        With the local Jacobian [[A, B], [C, E]] (psi, tau blocks) and J = omega (D kron M) -
        blockdiag(local), the tension update is ``E^-1 (r_tau - C dpsi)`` and the angles solve
        ``(omega D kron M_psi - A + B E^-1 C) dpsi = -r_psi + B E^-1 r_tau`` (K n unknowns).
        """
        n, kk = self.n, self.k
        jac = self.local_jacobians(y)
        a, b = jac[:, :n, :n], jac[:, :n, n:]
        c, e = jac[:, n:, :n], jac[:, n:, n:]
        r_psi, r_tau = r[:, :n], r[:, n:]
        rhs_e = np.concatenate([c, r_tau[:, :, None]], axis=2)
        sol = np.linalg.solve(e, rhs_e)  # E^-1 [C, r_tau]
        einv_c, einv_r = sol[:, :, :n], sol[:, :, n]
        schur = a - b @ einv_c
        big = omega * self.dt_psi
        for j in range(kk):
            sl = slice(j * n, (j + 1) * n)
            big[sl, sl] -= schur[j]
        rhs = -r_psi + np.einsum("kij,kj->ki", b, einv_r)
        lu = scipy.linalg.lu_factor(big, check_finite=False)
        dpsi = scipy.linalg.lu_solve(lu, rhs.ravel(), check_finite=False).reshape(kk, n)
        dtau = einv_r - np.einsum("kij,kj->ki", einv_c, dpsi)
        return np.hstack([dpsi, dtau])

    def scale(self, y: np.ndarray) -> np.ndarray:
        """Per-unknown scale of the states for the Newton norms (``nonlinear.state_scale``)."""
        return state_scale(y, self.n)

    def tension_for(self, psi: np.ndarray) -> np.ndarray:
        """Tension satisfying eq. 6 and its boundary conditions for given angles (K, n)."""
        grid = self.kernel.grid
        n = self.n
        out = np.empty_like(psi)
        for j in range(psi.shape[0]):
            p = psi[j]
            p1, p2, p3 = grid.d1 @ p, grid.d2 @ p, grid.d3 @ p
            mat = grid.d2 - np.diag(self.kernel.q * p1 * p1)
            rhs = -(p2 * p2 + self.kernel.c * p1 * p3)
            mat[0] = grid.d1[0]
            rhs[0] = -p1[0] * p2[0]
            mat[n - 1] = 0.0
            mat[n - 1, n - 1] = 1.0
            rhs[n - 1] = 0.0
            out[j] = np.linalg.solve(mat, rhs)
        return out


def _linear_guess(prob: _Problem, scene: Scene) -> np.ndarray:
    """Linear periodic solution at the samples (psi = Re[Y' e^{i theta}]) with its eq.-6 tension."""
    from robochlam_nodes.ehd import linear

    length = scene.filament.length_m
    s = prob.kernel.grid.s
    big_y = linear.complex_amplitude(scene, np.minimum(s * length, length)) / length
    slope = prob.kernel.grid.d1 @ big_y
    slope[0] = -1j * scene.actuation.amplitude_rad
    psi = (slope[None, :] * np.exp(1j * prob.theta)[:, None]).real
    return np.hstack([psi, prob.tension_for(psi)])


def _newton(
    prob: _Problem,
    y0: np.ndarray,
    omega: float,
    g: np.ndarray,
    tol: float,
    max_iter: int,
    max_halvings: int,
) -> tuple[np.ndarray, int, float]:
    """Damped Newton on the collocated orbit with base angles ``g`` at ``prob.theta``.

    Returns (state, iterations, last update norm).
    """
    y = y0.copy()
    floor = max(tol, 1e-15 * prob.n**5)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        r = prob.residual(y, omega, g)
        rnorm = float(np.linalg.norm(r))
        prev = math.inf
        norm = math.inf
        for it in range(1, max_iter + 1):
            try:
                dy = prob.newton_step(y, omega, r)
            except (ValueError, np.linalg.LinAlgError) as exc:
                raise ConvergenceError(f"singular periodic-orbit Jacobian: {exc}") from None
            if not np.all(np.isfinite(dy)):
                raise ConvergenceError("non-finite Newton update on the periodic orbit")
            step = 1.0
            for _ in range(max_halvings + 1):
                trial = y + step * dy
                r_trial = prob.residual(trial, omega, g)
                rn_trial = float(np.linalg.norm(r_trial))
                if rn_trial < rnorm or rn_trial == 0.0 or (step < 1.0 and rn_trial <= rnorm):
                    break
                # Near round-off the residual stalls: accept a full step that is small.
                if step == 1.0 and float(np.max(np.abs(dy) / prob.scale(y))) <= 1e3 * floor:
                    break
                step *= 0.5
            else:
                raise ConvergenceError(
                    "periodic-orbit Newton step does not reduce the residual "
                    f"(|R| = {rnorm:.2e}, after {max_halvings} halvings)"
                )
            y, r, rnorm = trial, r_trial, rn_trial
            norm = float(np.max(np.abs(step * dy) / prob.scale(y)))
            if step == 1.0:
                if norm <= floor:
                    return y, it, norm
                # Contraction-rate stop (Hairer & Wanner IV.8): the remaining error is about
                # theta / (1 - theta) times the last update once Newton contracts.
                theta = norm / prev if it > 1 and prev > 0.0 else 1.0
                if theta < 0.5 and theta / (1.0 - theta) * norm <= floor:
                    return y, it, norm
            prev = norm
    raise ConvergenceError(
        f"periodic-orbit Newton did not converge in {max_iter} iterations (update {norm:.2e})"
    )


def _check_resolution(n_points: int, n_phases: int) -> tuple[int, int]:
    if int(n_points) != n_points or not 8 <= n_points <= 65:
        raise ValueError(f"n_points must be an integer in [8, 65], got {n_points}")
    if int(n_phases) != n_phases or n_phases < 2 or n_phases % 2 or n_phases > 128:
        raise ValueError(f"n_phases must be an even integer in [2, 128], got {n_phases}")
    return int(n_points), int(n_phases)


def solve_orbit(
    scene: Scene,
    n_points: int = DEFAULT_POINTS,
    n_phases: int = DEFAULT_PHASES,
    *,
    initial: PeriodicOrbit | np.ndarray | None = None,
    tolerance: float = 1e-10,
    max_iterations: int = 25,
    max_halvings: int = 8,
) -> tuple[PeriodicOrbit, int, float]:
    """The dimensionless periodic orbit only (no output record): the fast path of curves.

    Args:
        scene: Filament, drag and actuation.
        n_points: Chebyshev nodes (8..65).
        n_phases: Half-period samples K (even, 2..128).
        initial: A neighbouring orbit (same resolution) or a (K, 2n) state as initial guess;
            None starts from the linear solution (continuation in a0 if that fails).
        tolerance: Scaled Newton update accepted as converged (raised to the round-off floor
            ``1e-15 n^5`` of the Chebyshev 4th derivative).
        max_iterations: Newton iterations per attempt.
        max_halvings: Step halvings of the damped Newton step.

    Returns:
        (orbit, Newton iterations, last update norm).

    Raises:
        ValueError: For out-of-range options or a guess of the wrong shape.
        ConvergenceError: If Newton does not converge.
    """
    n, k = _check_resolution(n_points, n_phases)
    drag, act = scene.drag, scene.actuation
    q = drag.xi_par_pa_s / drag.xi_perp_pa_s
    prob = _Problem.get(n, k, q)
    ell = scene.dimensionless_length
    omega = ell**4
    a0 = act.amplitude_rad
    g = act.base_angle(prob.theta)
    # The phase offset only relabels time: the orbit is solved in the actuation phase.
    if initial is not None:
        state = initial.state if isinstance(initial, PeriodicOrbit) else np.asarray(initial)
        if state.shape != (k, 2 * n):
            raise ValueError(f"initial state must have shape {(k, 2 * n)}, got {state.shape}")
        try:
            y, its, norm = _newton(prob, state, omega, g, tolerance, max_iterations, max_halvings)
            return PeriodicOrbit(y, a0, ell, q), its, norm
        except (ConvergenceError, FloatingPointError):
            pass  # fall back to the linear guess below
    try:
        y, its, norm = _newton(
            prob, _linear_guess(prob, scene), omega, g, tolerance, max_iterations, max_halvings
        )
        return PeriodicOrbit(y, a0, ell, q), its, norm
    except (ConvergenceError, FloatingPointError) as exc:
        first_error = exc
    # Continuation in the amplitude from a quarter of a0.
    total = 0
    y = _linear_guess(prob, scene.with_actuation(amplitude_rad=a0 / 4.0))
    prev_a = a0 / 4.0
    for frac in (0.25, 0.5, 0.75, 1.0):
        amp = a0 * frac
        try:
            y, its, norm = _newton(
                prob, y * (amp / prev_a), omega, g * frac, tolerance, max_iterations,
                max_halvings,
            )
        except (ConvergenceError, FloatingPointError):
            raise ConvergenceError(
                f"periodic orbit not found at a0 = {a0} rad, calL = {ell:.3g} "
                f"(from the linear guess: {first_error}; amplitude continuation failed at "
                f"a0 = {amp:.3g})"
            ) from None
        total += its
        prev_a = amp
    return PeriodicOrbit(y, a0, ell, q), total, norm


def solve(
    scene: Scene,
    n_points: int = DEFAULT_POINTS,
    n_phases: int = DEFAULT_PHASES,
    *,
    initial: PeriodicOrbit | np.ndarray | None = None,
    tolerance: float = 1e-10,
    max_iterations: int = 25,
    on_step: Callable[[int, int], None] | None = None,
) -> PeriodicSolution:
    """The periodic steady state of eqs. 5-6 for one scene, solved directly.

    Args:
        scene: Filament, drag and actuation (phase 0 = the base angle's rising zero).
        n_points: Chebyshev nodes along the tail (8..65).
        n_phases: Half-period Fourier samples K (even); the full period has 2K phases.
        initial: Optional neighbouring orbit (continuation) of the same resolution.
        tolerance: Newton convergence (scaled update).
        max_iterations: Newton iterations per attempt.
        on_step: Progress hook ``on_step(done, total)``, called once at the end (one solve).

    Returns:
        The periodic solution (full period, phase 0 first).

    Raises:
        ValueError: For out-of-range options.
        ConvergenceError: If no periodic orbit is found.
    """
    orbit, its, norm = solve_orbit(
        scene, n_points, n_phases, initial=initial, tolerance=tolerance,
        max_iterations=max_iterations,
    )
    prob = _Problem.get(orbit.n_points, orbit.n_phases, orbit.par_over_perp)
    kernel = prob.kernel
    n, k = orbit.n_points, orbit.n_phases
    y = orbit.state
    omega = orbit.dimensionless_length**4
    full = np.vstack([y, np.hstack([-y[:, :n], y[:, n:]])])
    psi_t = omega * (prob.d @ y[:, :n])
    psi_t_full = np.vstack([psi_t, -psi_t])
    base = np.array([kernel.thrust_base(full[j]) for j in range(2 * k)])
    drag_thrust = np.array([kernel.thrust_drag(full[j], psi_t_full[j]) for j in range(2 * k)])
    xs = np.empty((2 * k, n))
    ys = np.empty((2 * k, n))
    for j in range(2 * k):
        xs[j], ys[j] = kernel.shape(full[j])
    arrays = (base, drag_thrust, xs, ys)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ConvergenceError("periodic orbit produced non-finite values")
    time_scale, force_scale = _scales(scene.filament, scene.drag)
    del time_scale
    length = scene.filament.length_m
    if on_step is not None:
        on_step(1, 1)
    return PeriodicSolution(
        phases_rad=TWO_PI * np.arange(2 * k) / (2 * k),
        thrust_base_n=base * force_scale,
        thrust_drag_n=drag_thrust * force_scale,
        s_m=kernel.grid.s * length,
        x_m=xs * length,
        y_m=ys * length,
        mean_force_n=float(np.mean(base)) * force_scale,
        newton_iterations=its,
        update_norm=norm,
        orbit=orbit,
    )


def mean_dimensionless_force(orbit: PeriodicOrbit) -> float:
    """The dimensionless force calF of an orbit: the mean base-reaction thrust over the eq.-8 scale.

    In the dimensionless units the thrust scale is A / L^2 and calF's scale
    a0^2 l_w^2 (xi_perp - xi_par) omega equals a0^2 calL^2 (1 - q) A / L^2, so
    ``calF = <T~> / (a0^2 calL^2 (1 - q))``.
    """
    prob = _Problem.get(orbit.n_points, orbit.n_phases, orbit.par_over_perp)
    mean = float(np.mean([prob.kernel.thrust_base(row) for row in orbit.state]))
    return mean / (
        orbit.amplitude_rad**2 * orbit.dimensionless_length**2 * (1.0 - orbit.par_over_perp)
    )


def dimensionless_force_curve(
    scene: Scene,
    dimensionless_lengths: Sequence[float],
    n_points: int = DEFAULT_POINTS,
    n_phases: int = DEFAULT_PHASES,
    on_step: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """calF(calL) of the nonlinear model at the scene's a0 and drag ratio, by continuation.

    calF depends only on (a0, calL, xi_par / xi_perp): the scene's filament and drag only set
    that ratio. The points are solved in the given order, each from a secant prediction of the
    two previous orbits (the first from the linear solution), so a monotone grid costs about
    two Newton iterations per point.

    Args:
        scene: Supplies a0 and xi_par / xi_perp (omega is replaced per point).
        dimensionless_lengths: calL values (> 0), preferably monotone.
        n_points: Chebyshev nodes.
        n_phases: Half-period Fourier samples (even).
        on_step: Progress hook ``on_step(done, total)``.

    Returns:
        calF at every calL (same order).

    Raises:
        ConvergenceError: If a point has no periodic orbit even from the linear guess.
    """
    ells = [float(x) for x in dimensionless_lengths]
    out = np.empty(len(ells))
    history: list[tuple[float, np.ndarray]] = []
    a0 = scene.actuation.amplitude_rad
    for i, ell in enumerate(ells):
        guess: np.ndarray | None = None
        if len(history) >= 2:
            (l0, y0), (l1, y1) = history[-2], history[-1]
            guess = y1 + (y1 - y0) * ((ell - l1) / (l1 - l0)) if l1 != l0 else y1
        elif history:
            guess = history[-1][1]
        orbit, _, _ = solve_orbit(
            scene.at_dimensionless_length(ell, a0), n_points, n_phases, initial=guess
        )
        history = [*history[-1:], (ell, orbit.state)]
        out[i] = mean_dimensionless_force(orbit)
        if on_step is not None:
            on_step(i + 1, len(ells))
    return out
