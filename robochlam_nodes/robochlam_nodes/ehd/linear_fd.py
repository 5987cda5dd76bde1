r"""Linear (small-slope) elastohydrodynamics stepped in time: finite differences.

Same equation as :mod:`robochlam_nodes.ehd.linear`, y_t = -(A / xi_perp) y_xxxx on [0, L], with
y(0) = 0, y_x(0) = g(t) = a0 sin(omega t + phase), y_xx(L) = y_xxx(L) = 0.

Space: N nodes x_i = i h, h = L / (N - 1); the unknowns are y_1 .. y_{N-1} (y_0 = 0). The
fourth difference (y_{i-2} - 4 y_{i-1} + 6 y_i - 4 y_{i+1} + y_{i+2}) / h^4 uses ghost nodes
from the boundary conditions written with central differences (all second order):

* y_x(0) = g:  y_{-1} = y_1 - 2 h g,
* y_xx(L) = 0: y_N = 2 y_{N-1} - y_{N-2},
* y_xxx(L) = 0: y_{N+1} = 2 y_N - 2 y_{N-2} + y_{N-3},

so that y_xxxx = D y + b g with a constant matrix D and vector b; the semi-discrete system is
y' = -K (D y + b g), K = A / xi_perp.

Time (dt, t_n = n dt):

* ``crank-nicolson``: (I + dt K D / 2) y^{n+1} = (I - dt K D / 2) y^n - dt K b (g^{n+1} + g^n) / 2,
  second order, A-stable;
* ``bdf2``: (3/2 I + dt K D) y^{n+1} = 2 y^n - y^{n-1} / 2 - dt K b g^{n+1}, second order,
  L-stable (stiff modes are damped);
* ``explicit-euler``: y^{n+1} = y^n - dt K (D y^n + b g^n), first order, only a reference that
  shows the stability limit dt < 2 / (K lambda_max(D)) ~ h^4 xi_perp / (8 A).

From rest means y = 0 for all t <= 0 (for bdf2 also y^{-1} = 0). The periodic steady state of
the discrete scheme is found without stepping through the transient: each scheme is a linear map
z_{n+1} = S z_n + forcing on its state z, so the state after one period is Phi z_0 + c with
Phi = S^K; the periodic orbit solves (I - Phi) z_0 = c (one linear solve), after which one
period is stepped to record shapes and thrust.

Thrust (along swimmer_body +x, N) at each recorded time is the integrated second-order drag,
T = -(xi_perp - xi_par) int y_s y_t ds - xi_par int (L - s) y_s y_st ds, with y_t from the
semi-discrete rate and trapezoidal quadrature (see :mod:`robochlam_nodes.ehd.linear` for the
derivation); its period mean is eq. 7.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from robochlam_nodes.checks import require_positive
from robochlam_nodes.ehd import linear
from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.prediction import TWO_PI, Prediction
from robochlam_nodes.ehd.scene import Scene

SCHEMES = ("crank-nicolson", "bdf2", "explicit-euler")
MIN_POINTS = 8
# A state this many tail lengths away from the base means the (explicit) scheme has diverged.
_DIVERGENCE_FACTOR = 1e3


def _check_points(n_points: int) -> int:
    if int(n_points) != n_points or n_points < MIN_POINTS:
        raise ValueError(f"n_points must be an integer >= {MIN_POINTS}, got {n_points}")
    return int(n_points)


def _check_scheme(scheme: str) -> str:
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
    return scheme


def operator(n_points: int, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete fourth derivative with the boundary conditions: y_xxxx ~ D y + b g.

    Args:
        n_points: Number of nodes N including both ends (>= 8).
        length_m: Tail length L [m].

    Returns:
        (D, b): D of shape (N-1, N-1) [1/m^4] acting on y_1 .. y_{N-1}, b of shape (N-1,)
        [1/m^3] multiplying the base slope g.
    """
    n = _check_points(n_points)
    h = length_m / (n - 1)
    m = n - 1
    # Work on the extended vector e = (y_-1, y_0, ..., y_{N+1}) expressed through (y_1.., g).
    ext = np.zeros((n + 3, m + 1))  # last column: coefficient of g
    for i in range(1, n):
        ext[i + 1, i - 1] = 1.0
    ext[0, 0] = 1.0  # y_-1 = y_1 - 2 h g
    ext[0, m] = -2.0 * h
    # y_0 = 0 (row 1 stays zero)
    ext[n + 1] = 2.0 * ext[n] - ext[n - 1]  # y_N
    ext[n + 2] = 2.0 * ext[n + 1] - 2.0 * ext[n - 1] + ext[n - 2]  # y_{N+1}
    stencil = np.array([1.0, -4.0, 6.0, -4.0, 1.0]) / h**4
    full = np.zeros((m, m + 1))
    for row, i in enumerate(range(1, n)):
        full[row] = stencil @ ext[i - 1 : i + 4]
    return full[:, :m], full[:, m]


def explicit_stability_limit(scene: Scene, n_points: int) -> float:
    """Largest stable forward-Euler step [s]: 2 / (K max Re lambda(D)), about h^4 xi_perp / (8 A).

    Args:
        scene: The scene (A, xi_perp, L).
        n_points: Number of nodes N.

    Returns:
        dt_max [s].
    """
    d, _ = operator(n_points, scene.filament.length_m)
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    lam = np.linalg.eigvals(d)
    return 2.0 / (k * float(np.max(lam.real)))


@dataclass(frozen=True, slots=True)
class _Stepper:
    """z_{n+1} = S z_n + u g_{n+1} + v g_n; y = z[:m]."""

    s: np.ndarray
    u: np.ndarray
    v: np.ndarray
    m: int


def _stepper(scene: Scene, n_points: int, dt_s: float, scheme: str) -> _Stepper:
    d, b = operator(n_points, scene.filament.length_m)
    m = d.shape[0]
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    eye = np.eye(m)
    if scheme == "explicit-euler":
        return _Stepper(eye - dt_s * k * d, np.zeros(m), -dt_s * k * b, m)
    if scheme == "crank-nicolson":
        lu = scipy.linalg.lu_factor(eye + 0.5 * dt_s * k * d)
        s = scipy.linalg.lu_solve(lu, eye - 0.5 * dt_s * k * d)
        u = scipy.linalg.lu_solve(lu, -0.5 * dt_s * k * b)
        return _Stepper(s, u, u, m)
    lu = scipy.linalg.lu_factor(1.5 * eye + dt_s * k * d)
    p_inv = scipy.linalg.lu_solve(lu, eye)
    s = np.block([[2.0 * p_inv, -0.5 * p_inv], [eye, np.zeros((m, m))]])
    u = np.concatenate([-dt_s * k * (p_inv @ b), np.zeros(m)])
    return _Stepper(s, u, np.zeros(2 * m), m)


def amplification_radius(scene: Scene, n_points: int, dt_s: float, scheme: str) -> float:
    """Spectral radius of the one-step map (> 1 means unstable).

    Args:
        scene: The scene.
        n_points: Number of nodes N.
        dt_s: Time step [s].
        scheme: One of :data:`SCHEMES`.

    Returns:
        max |eigenvalue| of S.
    """
    st = _stepper(scene, _check_points(n_points), _check_dt(dt_s), _check_scheme(scheme))
    return float(np.max(np.abs(np.linalg.eigvals(st.s))))


def _check_dt(dt_s: float) -> float:
    return require_positive("dt_s", dt_s, "s")


def _base_slope(scene: Scene, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """g(t) = a0 sin(omega t + phase) and its time derivative."""
    act = scene.actuation
    theta = act.angular_frequency_rad_s * t_s + act.phase_rad
    return (
        act.amplitude_rad * np.sin(theta),
        act.amplitude_rad * act.angular_frequency_rad_s * np.cos(theta),
    )


def thrust_and_shape(
    scene: Scene, y_interior: np.ndarray, g: np.ndarray, g_dot: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Thrust and centreline from nodal deflections (second-order drag integral).

    Args:
        scene: The scene.
        y_interior: y_1 .. y_{N-1} [m], shape (T, N-1).
        g: Base slope at those times, shape (T,).
        g_dot: Its time derivative [1/s], shape (T,).

    Returns:
        (thrust_n (T,), s_m (N,), x_m (T, N), y_m (T, N)).
    """
    normal, retraction, s, x, y = _drag_integrals(scene, y_interior, g, g_dot)
    thrust = -scene.drag.difference_pa_s * normal - scene.drag.xi_par_pa_s * retraction
    return thrust, s, x, y


def _drag_integrals(
    scene: Scene, y_interior: np.ndarray, g: np.ndarray, g_dot: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(int y_s y_t ds, int (L - s) y_s y_st ds, s, x, y); thrust = -dxi I1 - xi_par I2."""
    n = y_interior.shape[1] + 1
    length = scene.filament.length_m
    h = length / (n - 1)
    d, b = operator(n, length)
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    rate = -k * (y_interior @ d.T + g[:, None] * b[None, :])
    zeros = np.zeros((y_interior.shape[0], 1))
    y = np.hstack([zeros, y_interior])
    y_t = np.hstack([zeros, rate])
    s = np.linspace(0.0, length, n)

    def slope(f: np.ndarray, base: np.ndarray) -> np.ndarray:
        out = np.empty_like(f)
        out[:, 0] = base
        out[:, 1:-1] = (f[:, 2:] - f[:, :-2]) / (2.0 * h)
        out[:, -1] = (f[:, -1] - f[:, -2]) / h
        return out

    y_s = slope(y, g)
    y_st = slope(y_t, g_dot)
    w = np.full(n, h)
    w[0] = w[-1] = 0.5 * h
    normal = (y_s * y_t) @ w
    retraction = (y_s * y_st) @ (w * (length - s))
    sq = y_s * y_s
    shortening = np.concatenate(
        [zeros, np.cumsum(0.5 * h * (sq[:, 1:] + sq[:, :-1]), axis=1)], axis=1
    )
    x = s[None, :] - 0.5 * shortening
    return normal, retraction, s, x, y


@dataclass(frozen=True, slots=True)
class History:
    """A time history from rest.

    Attributes:
        t_s: Times [s], shape (T,), starting at 0.
        phases_rad: Actuation phase omega t + phase at those times (not wrapped), shape (T,).
        s_m: Node positions [m], shape (N,).
        x_m: tail_base x [m], shape (T, N).
        y_m: tail_base y [m], shape (T, N).
        thrust_n: Instantaneous thrust [N], shape (T,).
    """

    t_s: np.ndarray
    phases_rad: np.ndarray
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    thrust_n: np.ndarray


def _run(
    scene: Scene,
    st: _Stepper,
    z0: np.ndarray,
    dt_s: float,
    n_steps: int,
    record: bool,
    on_step: Callable[[int, int], None] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Step n_steps from state z0 at t = 0; returns (final z, recorded y (n_steps+1, m))."""
    t = np.arange(n_steps + 1) * dt_s
    g, _ = _base_slope(scene, t)
    bound = _DIVERGENCE_FACTOR * scene.filament.length_m
    ys = np.empty((n_steps + 1 if record else 0, st.m))
    z = z0.copy()
    if record:
        ys[0] = z[: st.m]
    every = max(1, n_steps // 100)
    # Divergence shows up as inf/NaN or a huge state; it is detected below, not trapped as FPE.
    with np.errstate(over="ignore", invalid="ignore"):
        for n in range(n_steps):
            z = st.s @ z + st.u * g[n + 1] + st.v * g[n]
            if n % every == 0 or n == n_steps - 1:
                peak = float(np.max(np.abs(z[: st.m])))
                if not peak <= bound:
                    raise ConvergenceError(
                        f"linear-fd diverged at step {n + 1} of {n_steps} (|y| > {bound} m); "
                        f"dt = {dt_s} s is beyond the stability limit of this scheme"
                    )
                if on_step is not None:
                    on_step(n + 1, n_steps)
            if record:
                ys[n + 1] = z[: st.m]
    return z, ys


def simulate(
    scene: Scene,
    n_points: int,
    dt_s: float,
    n_steps: int,
    scheme: str = "crank-nicolson",
    on_step: Callable[[int, int], None] | None = None,
) -> History:
    """Step the tail from rest (y = 0 for t <= 0), recording every step.

    Args:
        scene: The scene; the base slope is a0 sin(omega t + phase).
        n_points: Number of nodes N (>= 8).
        dt_s: Time step [s].
        n_steps: Number of steps (>= 1).
        scheme: One of :data:`SCHEMES`.
        on_step: Optional progress hook ``on_step(done, total)``.

    Returns:
        The history.

    Raises:
        ConvergenceError: If the state diverges (explicit beyond its stability limit).
    """
    n = _check_points(n_points)
    dt = _check_dt(dt_s)
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps}")
    st = _stepper(scene, n, dt, _check_scheme(scheme))
    _, ys = _run(scene, st, np.zeros(st.s.shape[0]), dt, int(n_steps), True, on_step)
    t = np.arange(n_steps + 1) * dt
    g, g_dot = _base_slope(scene, t)
    thrust, s, x, y = thrust_and_shape(scene, ys, g, g_dot)
    act = scene.actuation
    return History(t, act.angular_frequency_rad_s * t + act.phase_rad, s, x, y, thrust)


def _finish(
    scene: Scene,
    method: str,
    ys: np.ndarray,
    phases: np.ndarray,
    n_phases: int,
    start: float,
    message: str,
) -> Prediction:
    """Build a Prediction from one recorded period starting at phase 0."""
    act = scene.actuation
    g = act.amplitude_rad * np.sin(phases)
    g_dot = act.amplitude_rad * act.angular_frequency_rad_s * np.cos(phases)
    normal, retraction, s, x, y = _drag_integrals(scene, ys, g, g_dot)
    thrust = -scene.drag.difference_pa_s * normal - scene.drag.xi_par_pa_s * retraction
    if not (np.all(np.isfinite(thrust)) and np.all(np.isfinite(y))):
        raise ConvergenceError(f"{method} produced non-finite values")
    mean = float(np.mean(thrust))
    k = phases.size
    stride = k // n_phases if (n_phases < k and k % n_phases == 0) else 1
    if scene.force_scale_n != 0.0:
        calf = scene.dimensionless_force(mean)
    else:
        # Isotropic drag: no thrust, but calF (per unit drag difference) is still defined.
        unit = act.amplitude_rad**2 * scene.penetration_length_m**2 * act.angular_frequency_rad_s
        calf = -float(np.mean(normal)) / unit
    calf_exact = float(linear.universal_force(scene.dimensionless_length))
    return Prediction(
        method=method,
        mean_force_n=mean,
        dimensionless_length=scene.dimensionless_length,
        dimensionless_force=calf,
        compute_time_s=time.perf_counter() - start,
        error_estimate=abs(calf - calf_exact) / calf_exact,
        converged=True,
        message=message,
        phases_rad=phases[::stride],
        force_n=thrust[::stride],
        s_m=s,
        x_m=x[::stride],
        y_m=y[::stride],
    )


def solve(
    scene: Scene,
    n_points: int = 100,
    steps_per_period: int = 256,
    scheme: str = "crank-nicolson",
    n_phases: int = 64,
    on_step: Callable[[int, int], None] | None = None,
) -> Prediction:
    """The ``linear-fd`` method: periodic steady state of the time-stepped scheme.

    The discrete periodic orbit is obtained by one linear solve (module docstring), so no
    transient has to be stepped through; then one period is stepped and recorded. The phases
    of the result start at 0 (base angle a0 sin(phase)).

    Args:
        scene: The scene (its phase offset does not matter for the steady state).
        n_points: Number of nodes N (>= 8).
        steps_per_period: Time steps per period K (>= 4); dt = 2 pi / (omega K).
        scheme: ``crank-nicolson`` or ``bdf2`` (``explicit-euler`` is accepted but only stable
            for dt below :func:`explicit_stability_limit`).
        n_phases: Phases M kept in the result when K is a multiple of M (else all K).
        on_step: Optional progress hook ``on_step(done, total)``.

    Returns:
        The prediction. ``error_estimate`` is the relative difference of calF from the
        closed-form solution of the same equation (the discretization error, measured). At
        small calL the mean force is a small residue (calF ~ calL^6) of a large oscillation,
        so this relative error grows quickly there (about 1e8 at calL = 0.1, N = 100).

    Raises:
        ConvergenceError: If the stepping diverges or yields non-finite values.
    """
    start = time.perf_counter()
    n = _check_points(n_points)
    if int(steps_per_period) != steps_per_period or steps_per_period < 4:
        raise ValueError(f"steps_per_period must be an integer >= 4, got {steps_per_period}")
    k = int(steps_per_period)
    omega = scene.actuation.angular_frequency_rad_s
    dt = TWO_PI / (omega * k)
    steady = scene.with_actuation(phase_rad=0.0)
    if _check_scheme(scheme) == "explicit-euler":
        limit = explicit_stability_limit(steady, n)
        if dt >= limit:
            raise ConvergenceError(
                f"explicit-euler is unstable at dt = {dt} s (limit {limit} s for N = {n}); "
                "use crank-nicolson or bdf2"
            )
    st = _stepper(steady, n, dt, scheme)
    size = st.s.shape[0]
    # c: state after one period from rest; Phi: homogeneous one-period map.
    c, _ = _run(steady, st, np.zeros(size), dt, k, False, None)
    phi = np.linalg.matrix_power(st.s, k)
    try:
        z0 = np.linalg.solve(np.eye(size) - phi, c)
    except np.linalg.LinAlgError as exc:
        raise ConvergenceError(f"linear-fd periodic orbit solve failed: {exc}") from None
    _, ys = _run(steady, st, z0, dt, k - 1, True, on_step)
    phases = np.arange(k) * (TWO_PI / k)
    return _finish(
        steady,
        "linear-fd",
        ys,
        phases,
        n_phases,
        start,
        f"{scheme}, N = {n}, {k} steps per period, periodic orbit by one-period shooting",
    )


def semidiscrete_periodic(
    scene: Scene, n_points: int, n_phases: int = 64
) -> Prediction:
    """Periodic solution of the space-discretized system, exact in time (frequency domain).

    Solves (i omega I + K D) Yhat = -K b ghat with ghat = -i a0, so it isolates the spatial
    error of :func:`solve` (used to measure the orders in space and time separately).

    Args:
        scene: The scene.
        n_points: Number of nodes N.
        n_phases: Phases M over one period.

    Returns:
        A prediction with method ``linear-fd``.
    """
    start = time.perf_counter()
    n = _check_points(n_points)
    d, b = operator(n, scene.filament.length_m)
    k = scene.filament.stiffness_n_m2 / scene.drag.xi_perp_pa_s
    omega = scene.actuation.angular_frequency_rad_s
    a0 = scene.actuation.amplitude_rad
    y_hat = np.linalg.solve(1j * omega * np.eye(d.shape[0]) + k * d, -k * b * (-1j * a0))
    phases = np.arange(n_phases) * (TWO_PI / n_phases)
    ys = (y_hat[None, :] * np.exp(1j * phases)[:, None]).real
    steady = scene.with_actuation(phase_rad=0.0)
    return _finish(
        steady, "linear-fd", ys, phases, n_phases, start, f"semi-discrete, N = {n}, exact in time"
    )
