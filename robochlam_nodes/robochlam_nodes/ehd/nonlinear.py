r"""Nonlinear elastohydrodynamics of the angle-actuated tail (paper eqs. 5-6, corrected eq. 6).

Model and derivation
--------------------
The centreline ``r(s, t)`` (arc length s in [0, L], ``tail_base`` frame) is inextensible, with
tangent ``t = (cos psi, sin psi)`` and normal ``n = (-sin psi, cos psi)``, so that
``t_s = psi_s n`` and ``n_s = -psi_s t``. The bending moment is ``A psi_s``; moment balance
``(A psi_s)_s + (t x F)_z = 0`` fixes the normal part of the internal force
``F = tau t - A psi_ss n`` (the force the part beyond s exerts on the part before s, tau the
tension). The elastic force per unit length is its derivative (paper eq. 3)::

    f_e = F_s = (tau_s + A psi_s psi_ss) t - (A psi_sss - tau psi_s) n.

Without inertia the drag (eq. 1) balances it, ``[xi_perp n n + xi_par t t] . r_t = f_e``, so the
normal and tangential velocities are::

    u = r_t . n = -(A psi_sss - tau psi_s) / xi_perp,
    w = r_t . t = (tau_s + A psi_s psi_ss) / xi_par.

Differentiating ``r_t = u n + w t`` in s gives ``(r_t)_s = (u_s + w psi_s) n + (w_s - u psi_s) t``,
and ``(r_t)_s = t_t = psi_t n``. The normal part is the shape equation (eq. 5)::

    psi_t = -(A psi_ssss - tau psi_ss - tau_s psi_s) / xi_perp
            + (A psi_s^2 psi_ss + tau_s psi_s) / xi_par,

and the tangential part is inextensibility, ``t . (r_t)_s = w_s - u psi_s = 0``. Multiplying it
by xi_par::

    tau_ss + A psi_ss^2 + A psi_s psi_sss = -(xi_par / xi_perp) (A psi_s psi_sss - tau psi_s^2),
    tau_ss - (xi_par / xi_perp) tau psi_s^2 = -A (1 + xi_par / xi_perp) psi_s psi_sss - A psi_ss^2.

This is eq. 6 with the coefficient ``(1 + xi_par / xi_perp)`` on ``psi_s psi_sss``; the paper
prints ``(xi_perp - xi_par) / xi_perp`` there (an erratum: with it, the small-amplitude thrust
comes out about three times too large; a test shows it).

Boundary conditions. Free end s = L: no force and no moment, ``F = 0`` and ``A psi_s = 0``, i.e.
``psi_s = psi_ss = tau = 0``. Base s = 0 held in position with a driven angle:
``psi = psi_0(t)`` (for the paper ``a0 sin(omega t + phase)``), ``u = 0``
(``A psi_sss = tau psi_s``) and ``w = 0`` (``tau_s = -A psi_s psi_ss``).

Forces. Integrating ``F_s + f_d = 0`` over the tail with ``F(L) = 0`` gives
``F(0) = integral of f_d``: the force the tail exerts on the body is the total drag. The thrust
(along ``swimmer_body`` +x = -x of ``tail_base``) is therefore, in two independent forms::

    thrust = -F_x(0) = -[tau cos psi + A psi_ss sin psi]_(s=0)            (base reaction)
    thrust = -integral_0^L f_d . e_x ds,  f_d = -[xi_perp n n + xi_par t t] . r_t   (drag)

where the drag form uses the kinematic velocity ``r_t(s) = integral_0^s psi_t n ds'`` (base
fixed) of the computed motion. This is the full instantaneous force, including the zero-mean
tangential-drag term of the tail's axial retraction; only its period mean is eq. 7.

Numerics
--------
Lengths are scaled by L, tension by A / L^2 and time by ``xi_perp L^4 / A`` (so one period is
``2 pi / calL^4``). Space: Chebyshev collocation on ``n_points`` Gauss-Lobatto nodes; the shape
equation holds at the interior nodes 2..n-3, the four psi boundary conditions replace the rows of
nodes 0, 1, n-2, n-1; the tension equation holds at nodes 1..n-2 with its two boundary conditions
in rows 0 and n-1. The result is an index-1 differential-algebraic system ``M y' = F(y, t)``
(M the identity on the interior psi rows, zero elsewhere), integrated with the 3-stage Radau IIA
method (order 5, L-stable, stiffly accurate) and a simplified Newton iteration whose linear
algebra is split, by the eigen-decomposition of the Radau matrix, into one real and one complex
system (Hairer & Wanner, Solving ODEs II, sec. IV.8). As in their Radau5 code, the Jacobian and
the two LU factorizations are kept from step to step while the step size stays the same and the
iteration contracts fast (``_Radau``); if it stalls, full Newton on the coupled stages (one
Jacobian per stage) is tried. Measured convergence of the mean force: geometric in n
(spectral; 9 -> 17 nodes gain 4 decades at calL = 2.2) and of order about 3.4 in the step (the
classical order 5 is reduced to the stage order 3 on this stiff system), see
``tests/unit/ehd/test_nonlinear.py`` and ``bench/results/accuracy_map.md``.

Failure handling. Inextensibility is exact in the angle form (the centreline is the integral of
``(cos psi, sin psi)``), so divergence shows as a non-converging or diverging Newton iteration,
non-finite values or a floating-point error. A failed step is retried as two half steps,
recursively up to ``max_halvings`` times; then
:class:`~robochlam_nodes.ehd.errors.ConvergenceError` is raised and the state is left as it was.
Nothing returned ever holds NaN.

Round-off. The Chebyshev 4th-derivative matrix amplifies round-off like n^8; the Newton
tolerance is raised to ``1e-15 n^5`` accordingly, and about 33 nodes are the useful maximum (at
small calL, where the thrust is a small residue of large internal forces, about 25).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.polynomial import chebyshev as cheb

from robochlam_nodes.checks import require_positive
from robochlam_nodes.ehd.errors import ConvergenceError
from robochlam_nodes.ehd.periodicity import PeriodicState
from robochlam_nodes.ehd.scene import Drag, Filament, Scene
from robochlam_nodes.ehd.spectral import barycentric_matrix

TWO_PI = 2.0 * math.pi

# Radau IIA, 3 stages (Hairer & Wanner II, Table 5.6).
_SQ6 = math.sqrt(6.0)
_RADAU_C = np.array([(4.0 - _SQ6) / 10.0, (4.0 + _SQ6) / 10.0, 1.0])
_RADAU_A = np.array(
    [
        [(88.0 - 7.0 * _SQ6) / 360.0, (296.0 - 169.0 * _SQ6) / 1800.0, (-2.0 + 3.0 * _SQ6) / 225.0],
        [(296.0 + 169.0 * _SQ6) / 1800.0, (88.0 + 7.0 * _SQ6) / 360.0, (-2.0 - 3.0 * _SQ6) / 225.0],
        [(16.0 - _SQ6) / 36.0, (16.0 + _SQ6) / 36.0, 1.0 / 9.0],
    ]
)
_RADAU_W = np.linalg.inv(_RADAU_A)


def _radau_transform() -> tuple[np.ndarray, np.ndarray, float, complex]:
    """T, T^-1, the real eigenvalue and the complex coefficient of the split W = A^-1."""
    vals, vecs = np.linalg.eig(_RADAU_W)
    i_real = int(np.argmin(np.abs(vals.imag)))
    i_cplx = int(np.argmax(vals.imag))
    t = np.column_stack([vecs[:, i_real].real, vecs[:, i_cplx].real, vecs[:, i_cplx].imag])
    t_inv = np.linalg.inv(t)
    lam = t_inv @ _RADAU_W @ t
    # lam = [[gamma, 0, 0], [0, a, b], [0, c, a]] with c = -b; the 2x2 block acts as mu = a + i c.
    return t, t_inv, float(lam[0, 0]), complex(lam[1, 1], lam[2, 1])


_RADAU_T, _RADAU_TINV, _RADAU_GAMMA, _RADAU_MU = _radau_transform()


def _extrapolation_matrix() -> np.ndarray:
    """Weights of (y_n, Y1, Y2, Y3) giving the collocation polynomial at 1 + c_j (next stages)."""
    nodes = np.concatenate([[0.0], _RADAU_C])
    out = np.empty((3, 4))
    for j, x in enumerate(1.0 + _RADAU_C):
        for k in range(4):
            others = np.delete(nodes, k)
            out[j, k] = np.prod((x - others) / (nodes[k] - others))
    return out


_RADAU_EXTRAP = _extrapolation_matrix()
# Its rows sum to one: the new stages are y_n + _RADAU_EXTRAP_Z @ (Y - y_n).
_RADAU_EXTRAP_Z = np.ascontiguousarray(_RADAU_EXTRAP[:, 1:])
_EXTRAP_NODES = np.concatenate([[0.0], _RADAU_C])
_EXTRAP_DENOM = np.array([np.prod(x - np.delete(_EXTRAP_NODES, k))
                          for k, x in enumerate(_EXTRAP_NODES)])
#: Step-size ratios (new / last) for which the last step's collocation polynomial predicts the
#: next stages; outside them Newton starts from zero.
_PREDICT_RATIOS = (0.5, 2.0)


def _extrapolation_z(ratio: float) -> np.ndarray:
    """``_RADAU_EXTRAP_Z`` for a next step ``ratio`` times as long as the last one.

    The weights of the last step's stage increments ``Y - y_n`` giving its collocation
    polynomial at ``1 + ratio c_j`` (in units of the last step): the Lagrange basis of the nodes
    (0, c_1, c_2, 1), none of which is hit (every point is beyond 1).
    """
    if abs(ratio - 1.0) <= 1e-12:
        return _RADAU_EXTRAP_Z
    diff = (1.0 + ratio * _RADAU_C)[:, None] - _EXTRAP_NODES[None, :]
    weights = np.prod(diff, axis=1)[:, None] / (diff * _EXTRAP_DENOM[None, :])
    return weights[:, 1:]
_C1, _C2 = float(_RADAU_C[0]), float(_RADAU_C[1])


_DGETRF, _DGETRS = scipy.linalg.lapack.get_lapack_funcs(("getrf", "getrs"), dtype=np.float64)
_ZGETRF, _ZGETRS = scipy.linalg.lapack.get_lapack_funcs(("getrf", "getrs"), dtype=np.complex128)


def _factor(mat: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """LU factors of a square matrix (LAPACK getrf, without scipy's per-call checks)."""
    getrf, getrs = (_ZGETRF, _ZGETRS) if np.iscomplexobj(mat) else (_DGETRF, _DGETRS)
    lu, piv, info = getrf(mat)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular Newton matrix (getrf info {info})")
    return lu, piv, getrs is _ZGETRS


def _solve(factors: tuple[np.ndarray, np.ndarray, bool], rhs: np.ndarray) -> np.ndarray:
    lu, piv, complex_ = factors
    x, info = (_ZGETRS if complex_ else _DGETRS)(lu, piv, rhs)
    if info != 0:
        raise np.linalg.LinAlgError(f"getrs failed (info {info})")
    return x


class _StepFailure(Exception):
    """One implicit step did not converge (internal; turned into a retry or ConvergenceError)."""


@dataclass(frozen=True, slots=True)
class _Grid:
    """Chebyshev collocation on s in [0, 1] (index 0 is the base, index n-1 the free end)."""

    s: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray
    d4: np.ndarray
    dall: np.ndarray
    integral: np.ndarray
    weights: np.ndarray

    @classmethod
    def build(cls, n_points: int) -> _Grid:
        n = n_points - 1
        x = np.cos(np.pi * np.arange(n + 1) / n)
        c = np.hstack([2.0, np.ones(n - 1), 2.0]) * (-1.0) ** np.arange(n + 1)
        dx = x[:, None] - x[None, :]
        d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
        d = d - np.diag(d.sum(axis=1))
        d1 = -2.0 * d  # s = (1 - x) / 2
        d2 = d1 @ d1
        d3 = d2 @ d1
        d4 = d3 @ d1
        s = (1.0 - x) / 2.0
        # Cumulative integral from s = 0 of the interpolant: through Chebyshev coefficients.
        # Column k of ``ck`` is the antiderivative of T_k; chebint and chebval work column by
        # column with the same operations as one unit vector at a time (bit-identical, and
        # 0.2 ms instead of 5-10 ms at n = 17-33).
        vander = cheb.chebvander(x, n)
        coef_of_values = np.linalg.inv(vander)
        ck = cheb.chebint(np.eye(n + 1), axis=0)
        anti = (cheb.chebval(1.0, ck) - cheb.chebval(x, ck).T) / 2.0
        integral = anti @ coef_of_values
        grid = cls(
            s=s,
            d1=d1,
            d2=d2,
            d3=d3,
            d4=d4,
            dall=np.vstack([d1, d2, d3, d4]),
            integral=integral,
            weights=integral[-1].copy(),
        )
        for name in cls.__dataclass_fields__:
            getattr(grid, name).flags.writeable = False
        return grid

    @classmethod
    def get(cls, n_points: int) -> _Grid:
        """The grid of ``n_points`` nodes, built once per process (its arrays are read-only)."""
        return _grid(int(n_points))


@functools.lru_cache(maxsize=64)
def _grid(n_points: int) -> _Grid:
    return _Grid.build(n_points)


class _Kernel:
    """Residual F(y, g) and Jacobian dF/dy of the dimensionless collocation system."""

    def __init__(self, n_points: int, par_over_perp: float, printed_eq6: bool = False) -> None:
        if n_points < 8:
            raise ValueError(f"n_points must be >= 8, got {n_points}")
        self.n = n_points
        self.grid = _Grid.get(n_points)
        self.q = par_over_perp  # xi_par / xi_perp
        self.rho = 1.0 / par_over_perp  # xi_perp / xi_par
        # Coefficient of psi_s psi_sss in eq. 6: derived (1 + q), or the printed (1 - q).
        self.c = (1.0 - par_over_perp) if printed_eq6 else (1.0 + par_over_perp)
        mass = np.zeros(2 * n_points)
        mass[2 : n_points - 2] = 1.0
        self.mass = mass

    def residual(self, y: np.ndarray, g: np.ndarray) -> np.ndarray:
        """F for stacked states ``y`` (k, 2n) with base angles ``g`` (k,)."""
        n = self.n
        grid = self.grid
        psi = y[:, :n]
        tau = y[:, n:]
        p = psi @ grid.dall.T
        p1, p2, p3, p4 = p[:, :n], p[:, n : 2 * n], p[:, 2 * n : 3 * n], p[:, 3 * n :]
        t1 = tau @ grid.d1.T
        t2 = tau @ grid.d2.T
        out = np.empty_like(y)
        fpsi = out[:, :n]
        ftau = out[:, n:]
        fpsi[:] = -(p4 - tau * p2 - t1 * p1) + self.rho * (p1 * p1 * p2 + t1 * p1)
        fpsi[:, 0] = psi[:, 0] - g
        fpsi[:, 1] = p3[:, 0] - tau[:, 0] * p1[:, 0]
        fpsi[:, n - 2] = p2[:, n - 1]
        fpsi[:, n - 1] = p1[:, n - 1]
        ftau[:] = t2 - self.q * tau * p1 * p1 + p2 * p2 + self.c * p1 * p3
        ftau[:, 0] = t1[:, 0] + p1[:, 0] * p2[:, 0]
        ftau[:, n - 1] = tau[:, n - 1]
        return out

    def jacobian(self, y: np.ndarray) -> np.ndarray:
        """dF/dy (2n, 2n) at one state ``y`` (2n,)."""
        n = self.n
        grid = self.grid
        d1, d2, d3, d4 = grid.d1, grid.d2, grid.d3, grid.d4
        psi = y[:n]
        tau = y[n:]
        p1, p2, p3 = d1 @ psi, d2 @ psi, d3 @ psi
        t1 = d1 @ tau
        rho, q, c = self.rho, self.q, self.c
        jac = np.empty((2 * n, 2 * n))
        col = np.newaxis
        jac[:n, :n] = (
            -d4
            + tau[:, col] * d2
            + ((1.0 + rho) * t1 + 2.0 * rho * p1 * p2)[:, col] * d1
            + (rho * p1 * p1)[:, col] * d2
        )
        jac[:n, n:] = np.diag(p2) + ((1.0 + rho) * p1)[:, col] * d1
        jac[n:, :n] = (
            (-2.0 * q * tau * p1 + c * p3)[:, col] * d1
            + (2.0 * p2)[:, col] * d2
            + (c * p1)[:, col] * d3
        )
        jac[n:, n:] = d2 - np.diag(q * p1 * p1)
        # Boundary rows (see residual()).
        jac[0, :] = 0.0
        jac[0, 0] = 1.0
        jac[1, :n] = d3[0] - tau[0] * d1[0]
        jac[1, n:] = 0.0
        jac[1, n] = -p1[0]
        jac[n - 2, :] = 0.0
        jac[n - 2, :n] = d2[n - 1]
        jac[n - 1, :] = 0.0
        jac[n - 1, :n] = d1[n - 1]
        jac[n, :n] = p2[0] * d1[0] + p1[0] * d2[0]
        jac[n, n:] = d1[0]
        jac[2 * n - 1, :] = 0.0
        jac[2 * n - 1, 2 * n - 1] = 1.0
        return jac

    def thrust_base(self, y: np.ndarray) -> float:
        """Dimensionless base-reaction thrust -[tau cos psi + psi_ss sin psi] at s = 0."""
        n = self.n
        psi0 = y[0]
        p2 = float(self.grid.d2[0] @ y[:n])
        return -(float(y[n]) * math.cos(psi0) + p2 * math.sin(psi0))

    def thrust_drag(self, y: np.ndarray, psi_t: np.ndarray) -> float:
        """Dimensionless thrust from integrating the drag of the kinematic velocity r_t."""
        n = self.n
        psi = y[:n]
        sn, cs = np.sin(psi), np.cos(psi)
        integral = self.grid.integral
        rt_x = integral @ (-sn * psi_t)
        rt_y = integral @ (cs * psi_t)
        u = -sn * rt_x + cs * rt_y
        w = cs * rt_x + sn * rt_y
        # thrust = -integral f_d . e_x, f_d / xi_perp = -(u n + q w t).
        return float(self.grid.weights @ (u * (-sn) + self.q * w * cs))

    def shape(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dimensionless centreline (x, y) at the nodes, base at the origin."""
        psi = y[: self.n]
        return self.grid.integral @ np.cos(psi), self.grid.integral @ np.sin(psi)


def state_scale(y: np.ndarray, n: int) -> np.ndarray:
    """Per-unknown scale of states ``y`` (rows of n angles psi, then n tensions) for Newton norms.

    The angles against the largest ``|psi|``; the tension, second order in the amplitude,
    against the largest ``|tau|`` or ``psi^2`` when it is small.
    """
    sp = max(float(np.max(np.abs(y[:, :n]))), 1e-300)
    st = max(float(np.max(np.abs(y[:, n:]))), sp * sp, 1e-300)
    out = np.empty(2 * n)
    out[:n] = sp
    out[n:] = st
    return out


class _Radau:
    """Radau IIA stepper for ``M y' = F(y, t)`` with the base angle ``g(t)`` as a boundary value.

    Everything is dimensionless (time in units of ``xi_perp L^4 / A``, module docstring). The
    simplified Newton iteration solves with the LU factors of the real matrix
    ``gamma/h M - J`` and the complex ``mu/h M - J`` (``gamma`` and ``mu`` the real and the
    complex eigenvalue of the inverse Radau matrix, J = dF/dy at one state: the predicted
    end-of-step state of the step that made them, or the current iterate of a refresh). As in
    Hairer & Wanner's Radau5, J and both factors are kept for the next step while h changes
    by at most ``REUSE_H_CHANGE`` (relative) and every contraction rate ``theta = |update k| /
    |update k-1|`` the accepted step measured with them was at most ``reuse_theta``. They are
    made afresh: at the start of a step whose h differs more or that follows a slower step, a
    failed attempt, a step with full Newton or :meth:`forget`; within a step whose iteration
    contracts slower than 0.3 (once per attempt, about the current iterate); and a step that
    fails with kept factors is retried with fresh ones before it counts as failed. Kept or
    fresh, every accepted step meets the same Newton tolerance.

    Counters since construction: ``newton_iterations`` (simplified and full), ``retries``
    (step halvings) and ``factorizations`` (Jacobians of the simplified iteration, each with
    its real and complex LU).
    """

    #: Largest contraction rate after which a step's Newton factors are kept. Measured on the
    #: virtual rig's tail (25 nodes, 20 ms steps; a factorization costs about 1.8 iterations):
    #: 0.1 keeps them for about 4 steps of 5 (0.23 factorizations and 3.0 instead of 2.3
    #: iterations per step, 18 % less time per step than fresh factors); 0.03 keeps fewer
    #: (0.37 per step, 2.7 iterations) and 0.2 hardly more (0.17) at a larger departure from
    #: the fresh-factor solution. On the coarse steps of a periodic run (17 nodes, 24 steps per
    #: period) keeping roughly breaks even: 0.6 factorizations, 4.9 instead of 4.1 iterations.
    REUSE_THETA = 0.1
    #: Largest relative change of h for which kept factors (made for the old h) may start a
    #: step. A matrix for a step 5 % off converges at a rate of about 0.05 on the slow modes,
    #: which the ``reuse_theta`` check then judges like any other staleness; steps that follow
    #: a timer (the virtual rig's, 20 ms within a millisecond or two) keep their factors.
    REUSE_H_CHANGE = 0.1

    def __init__(
        self,
        kernel: _Kernel,
        newton_tol: float = 1e-8,
        max_newton: int = 12,
        max_halvings: int = 6,
        reuse_theta: float | None = None,
    ) -> None:
        self.kernel = kernel
        self.newton_tol = newton_tol
        self.max_newton = max_newton
        self.max_halvings = max_halvings
        self.reuse_theta = self.REUSE_THETA if reuse_theta is None else float(reuse_theta)
        # (h, y at the step start, stage increments Y - y (3, 2n)) of the last accepted step.
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self.newton_iterations = 0
        self.retries = 0
        self.factorizations = 0
        # Newton factors (h, real LU, pivots, complex LU, pivots) and the contraction rate the
        # last step measured with them (inf: not to be reused).
        self._lu: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._theta = math.inf
        n = kernel.n
        self._n = n
        self._mass_rows = np.flatnonzero(kernel.mass)
        # Round-off of the Chebyshev 4th derivative sets a floor that grows quickly with n.
        self._tol = max(newton_tol, 1e-15 * n**5)

    def forget(self) -> None:
        """Drop the stage history used to predict the next Newton start and the Newton factors."""
        self._prev = None
        self._lu = None
        self._theta = math.inf

    def _reusable(self, h: float) -> bool:
        """Whether the kept Newton factors may start a step of size h."""
        lu = self._lu
        return (lu is not None and abs(lu[0] - h) <= self.REUSE_H_CHANGE * h
                and self._theta <= self.reuse_theta)

    def _refactor(self, y: np.ndarray, h: float) -> None:
        """Jacobian at y and the LU factors of ``gamma/h M - J`` and ``mu/h M - J``."""
        jac = self.kernel.jacobian(y)
        rows = self._mass_rows
        self.factorizations += 1
        mat = np.negative(jac)
        cmat = mat.astype(np.complex128)
        mat[rows, rows] += _RADAU_GAMMA / h
        cmat[rows, rows] += _RADAU_MU / h
        lu_r, piv_r, info_r = _DGETRF(mat, overwrite_a=1)
        lu_c, piv_c, info_c = _ZGETRF(cmat, overwrite_a=1)
        if info_r != 0 or info_c != 0:
            self._lu = None
            raise np.linalg.LinAlgError(f"singular Newton matrix (getrf info {info_r}, {info_c})")
        self._lu = (h, lu_r, piv_r, lu_c, piv_c)
        self._theta = math.inf  # until a step has measured it

    def _attempt(
        self, y0: np.ndarray, t0: float, h: float, g: Callable[[float], float], mode: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """One try of the step: ``mode`` "kept" or "fresh" (simplified Newton) or "full"."""
        g_stages = (g(t0 + _C1 * h), g(t0 + _C2 * h), g(t0 + h))
        if not all(math.isfinite(v) for v in g_stages):
            raise _StepFailure("non-finite base angle")
        gs = np.array(g_stages, dtype=np.float64)
        prev = self._prev
        ratio = 0.0 if prev is None else h / prev[0]
        if prev is not None and _PREDICT_RATIOS[0] <= ratio <= _PREDICT_RATIOS[1]:
            # Collocation polynomial of the last step at the new stage times (a caller's steps
            # vary: the virtual rig's follow the commands' timer jitter).
            z = _extrapolation_z(ratio) @ prev[2] + (prev[1] - y0)
            predicted = True
        else:
            z = np.zeros((3, y0.size))
            predicted = False
        # From a zero start the tension reacts one iteration late (it is quadratic in psi), so
        # convergence is judged from the third iterate on; from a prediction, the second.
        first = 1 if predicted else 2
        if mode == "full":
            z = self._newton_full(y0, z, h, gs, first)
            y1 = y0 + z[2]
            if not np.all(np.isfinite(y1)):
                raise _StepFailure("non-finite state")
        else:
            if mode == "fresh":
                self._refactor(y0 + z[2], h)
            z = self._newton_simplified(y0, z, h, gs, first)  # finite stages
            y1 = y0 + z[2]
        dydt = (_RADAU_W[2] / h) @ z
        self._prev = (h, y0.copy(), z)
        return y1, dydt

    def _newton_simplified(
        self, y0: np.ndarray, z: np.ndarray, h: float, gs: np.ndarray, first: int
    ) -> np.ndarray:
        """Simplified Newton with the current factors, split into a real and a complex solve.

        Records the slowest contraction rate measured with the factors it ends with (0 when
        they were refreshed and the next update already met the tolerance).
        """
        assert self._lu is not None
        kernel = self.kernel
        mass = kernel.mass
        n = self._n
        m = y0.size
        tol = self._tol
        _, lu_r, piv_r, lu_c, piv_c = self._lu
        w_over_h = _RADAU_W / h
        refreshes = 0
        prev_norm = math.inf
        slowest = 0.0
        stages = np.empty((3, m))  # the transformed update: real, complex real, complex imag
        rhs_c = np.empty(m, dtype=np.complex128)
        # Row 0: the stage values y0 + z; row 1: the update dz (one abs and one max for both).
        work = np.empty((2, 3, m))
        size = np.empty((2, 3, m))
        ys, dz = work[0], work[1]
        np.add(y0, z, out=ys)
        for it in range(self.max_newton):
            self.newton_iterations += 1
            res = kernel.residual(ys, gs) - (w_over_h @ z) * mass
            rt = _RADAU_TINV @ res
            rhs_c.real = rt[1]
            rhs_c.imag = rt[2]
            stages[0], info_r = _DGETRS(lu_r, piv_r, rt[0])
            v23, info_c = _ZGETRS(lu_c, piv_c, rhs_c)
            if info_r != 0 or info_c != 0:
                raise np.linalg.LinAlgError(f"getrs failed (info {info_r}, {info_c})")
            stages[1] = v23.real
            stages[2] = v23.imag
            np.matmul(_RADAU_T, stages, out=dz)
            z = z + dz
            np.add(y0, z, out=ys)
            # Max of |dz| / scale: psi against the largest |psi|; tension, second order in the
            # amplitude, against the largest |tau| or psi^2 when it is small.
            (y_psi, y_tau), (d_psi, d_tau) = (
                np.abs(work, out=size).reshape(2, 3, 2, n).max(axis=(1, 3)).tolist()
            )
            sp = max(y_psi, 1e-300)
            norm = max(d_psi / sp, d_tau / max(y_tau, sp * sp, 1e-300))
            if not math.isfinite(norm + y_psi + y_tau):
                raise _StepFailure("non-finite Newton update")
            if it >= first and norm <= tol:
                self._theta = slowest
                return z
            if it >= first and math.isfinite(prev_norm):
                theta = norm / prev_norm
                slowest = max(slowest, theta)
                if theta > 0.3 and refreshes < 1:
                    # Slow contraction: re-linearize about the current end-of-step iterate.
                    self._refactor(ys[2], h)
                    _, lu_r, piv_r, lu_c, piv_c = self._lu
                    refreshes += 1
                    prev_norm = math.inf
                    slowest = 0.0
                    continue
                if theta >= 0.9:
                    raise _StepFailure(f"simplified Newton iteration stalls (rate {theta:.2f})")
                if theta / (1.0 - theta) * norm <= tol:
                    self._theta = slowest
                    return z
            prev_norm = norm
        raise _StepFailure(f"Newton iteration did not converge in {self.max_newton} steps")

    def _newton_full(
        self, y0: np.ndarray, z: np.ndarray, h: float, gs: np.ndarray, first: int
    ) -> np.ndarray:
        """Full Newton on the coupled 3-stage system (one Jacobian per stage)."""
        kernel = self.kernel
        m = y0.size
        mass = kernel.mass
        w_over_h = _RADAU_W / h
        base = np.kron(w_over_h, np.diag(mass))
        prev_norm = math.inf
        for it in range(self.max_newton):
            self.newton_iterations += 1
            ys = y0 + z
            res = (w_over_h @ z) * mass - kernel.residual(ys, gs)
            big = base.copy()
            for i in range(3):
                big[i * m : (i + 1) * m, i * m : (i + 1) * m] -= kernel.jacobian(ys[i])
            dz = _solve(_factor(big), -res.ravel()).reshape(3, m)
            if not np.all(np.isfinite(dz)):
                raise _StepFailure("non-finite Newton update")
            z = z + dz
            norm = float(np.max(np.abs(dz) / state_scale(y0 + z, self._n)))
            if it >= first and norm <= self._tol:
                return z
            # Quadratic convergence: a non-decreasing update after the start-up is divergence.
            if it > first and norm >= prev_norm:
                raise _StepFailure(f"Newton iteration diverges (update {norm:.2e})")
            prev_norm = norm
        raise _StepFailure(f"Newton iteration did not converge in {self.max_newton} steps")

    def advance(
        self, y0: np.ndarray, t0: float, h: float, g: Callable[[float], float], depth: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step of size h; returns (y(t0 + h), y'(t0 + h)).

        Simplified Newton with the kept factors (when they qualify), then with fresh ones, then
        full Newton, then two half steps (recursively).
        """
        err: Exception | None = None
        modes = ("kept", "fresh", "full") if self._reusable(h) else ("fresh", "full")
        for mode in modes:
            try:
                with np.errstate(over="raise", invalid="raise", divide="raise"):
                    return self._attempt(y0, t0, h, g, mode)
            except (_StepFailure, FloatingPointError, np.linalg.LinAlgError, ValueError) as exc:
                err = exc
                self._theta = math.inf  # factors of a failed attempt are not kept
        self._prev = None
        if depth >= self.max_halvings:
            raise ConvergenceError(
                f"nonlinear step failed after {depth} halvings of the time step: {err}"
            ) from None
        self.retries += 1
        half = 0.5 * h
        ym, _ = self.advance(y0, t0, half, g, depth + 1)
        return self.advance(ym, t0 + half, half, g, depth + 1)


def _linear_start(kernel: _Kernel, scene: Scene) -> np.ndarray:
    """Dimensionless state on the linear periodic solution at phase 0 (tension from eq. 6)."""
    from robochlam_nodes.ehd import linear

    n = kernel.n
    grid = kernel.grid
    length = scene.filament.length_m
    big_y = linear.complex_amplitude(scene, np.minimum(grid.s * length, length)) / length
    psi = (grid.d1 @ big_y).real
    psi[0] = 0.0
    p1, p2, p3 = grid.d1 @ psi, grid.d2 @ psi, grid.d3 @ psi
    mat = grid.d2 - np.diag(kernel.q * p1 * p1)
    rhs = -(p2 * p2 + kernel.c * p1 * p3)
    mat[0] = grid.d1[0]
    rhs[0] = -p1[0] * p2[0]
    mat[n - 1] = 0.0
    mat[n - 1, n - 1] = 1.0
    rhs[n - 1] = 0.0
    tau = np.linalg.solve(mat, rhs)
    return np.concatenate([psi, tau])


def _scales(filament: Filament, drag: Drag) -> tuple[float, float]:
    """(time scale xi_perp L^4 / A [s], force scale A / L^2 [N]) of the dimensionless system."""
    length = filament.length_m
    a = filament.stiffness_n_m2
    return drag.xi_perp_pa_s * length**4 / a, a / length**2


class NonlinearTail:
    """Step-by-step nonlinear tail for an arbitrary base-angle history (the virtual rig).

    The base is fixed at the origin of ``tail_base``; its angle is prescribed at the end of
    every step and interpolated within the step by the quadratic through the last three samples
    (before the first step the tail is at rest, as after :meth:`reset`). Eqs. 5 and the corrected
    eq. 6 (module docstring), Chebyshev collocation in s, Radau IIA in time (L-stable: steps
    of 0.01 s at calL up to 4 and beyond are stable; accuracy is then about 1e-3 of the
    thrust). Steps of nearly equal ``dt_s`` (within 10 %) are the cheapest: the Newton
    factorizations are then kept from step to step while the iteration contracts fast, and the
    last step predicts the next one's Newton start (a ``dt_s`` that changes more, or
    :meth:`reset`, makes the factors afresh).

    Args:
        filament: The tail (length, bending stiffness).
        drag: Resistive-force coefficients.
        n_points: Samples of the centreline returned by :meth:`shape`, uniform in arc length
            from base to tip (>= 2).
        collocation_points: Chebyshev nodes of the solver (8..65). The default 25 resolves
            calL <= 4 to about 1e-4 of the mean force (measured, see :mod:`.accuracy`); more
            nodes cost more and gain little (the round-off of the 4th derivative grows
            like n^8).
        max_halvings: Step halvings tried when a step fails before ConvergenceError.
    """

    def __init__(
        self,
        filament: Filament,
        drag: Drag,
        n_points: int = 65,
        collocation_points: int = 25,
        max_halvings: int = 6,
    ) -> None:
        if not isinstance(filament, Filament):
            raise ValueError(f"filament must be a Filament, got {filament!r}")
        if not isinstance(drag, Drag):
            raise ValueError(f"drag must be a Drag, got {drag!r}")
        if int(n_points) != n_points or n_points < 2:
            raise ValueError(f"n_points must be an integer >= 2, got {n_points}")
        if int(collocation_points) != collocation_points or not 8 <= collocation_points <= 65:
            raise ValueError(
                f"collocation_points must be an integer in [8, 65], got {collocation_points}"
            )
        if int(max_halvings) != max_halvings or max_halvings < 0:
            raise ValueError(f"max_halvings must be an integer >= 0, got {max_halvings}")
        self._filament = filament
        self._drag = drag
        self._kernel = _Kernel(int(collocation_points), drag.xi_par_pa_s / drag.xi_perp_pa_s)
        self._stepper = _Radau(self._kernel, max_halvings=int(max_halvings))
        self._time_scale_s, self._force_scale_n = _scales(filament, drag)
        s_out = np.linspace(0.0, 1.0, int(n_points))
        self._s_out = s_out * filament.length_m
        self._interp = barycentric_matrix(self._kernel.grid.s, s_out)
        self._y = np.zeros(2 * self._kernel.n)
        self._t = 0.0
        self._angle = 0.0
        self._thrust = 0.0
        self.reset(0.0)

    def reset(self, base_angle_rad: float = 0.0) -> None:
        """Straight tail at rest along ``base_angle_rad`` [rad], time zero, zero thrust."""
        angle = float(base_angle_rad)
        if not math.isfinite(angle):
            raise ValueError(f"base_angle_rad must be finite, got {angle}")
        n = self._kernel.n
        self._y = np.zeros(2 * n)
        self._y[:n] = angle
        self._t = 0.0
        self._angle = angle
        self._prev_sample: tuple[float, float] | None = None  # (step, angle) before the last
        self._thrust = 0.0
        self._stepper.forget()

    def step(self, dt_s: float, base_angle_rad: float) -> None:
        """Advance by ``dt_s`` [s]; the base angle reaches ``base_angle_rad`` [rad] at its end.

        Raises:
            ValueError: If dt_s is not finite and > 0 or the angle is not finite.
            ConvergenceError: If the step fails even after the retries with smaller steps; the
                state is then left unchanged.
        """
        dt = require_positive("dt_s", dt_s, "s")
        angle = float(base_angle_rad)
        if not math.isfinite(angle):
            raise ValueError(f"base_angle_rad must be finite, got {angle}")
        h = dt / self._time_scale_s
        t0 = self._t / self._time_scale_s
        ga = self._angle
        # Quadratic through the previous, current and new samples: a piecewise-linear base
        # angle has a kinked rate, which costs first-order accuracy in the mean thrust.
        hm, gm = (h, ga) if self._prev_sample is None else self._prev_sample
        tm = -hm

        def base(t: float) -> float:
            x = t - t0
            return (
                gm * x * (x - h) / (tm * (tm - h))
                + ga * (x - tm) * (x - h) / (tm * h)
                + angle * (x - tm) * x / ((h - tm) * h)
            )

        y1, _ = self._stepper.advance(self._y, t0, h, base)
        self._y = y1
        self._t += dt
        self._prev_sample = (h, ga)
        self._angle = angle
        self._thrust = self._kernel.thrust_base(y1) * self._force_scale_n

    @property
    def time_s(self) -> float:
        """Time since the last reset [s]."""
        return self._t

    @property
    def thrust_n(self) -> float:
        """Instantaneous thrust [N] (base reaction, along swimmer_body +x)."""
        return self._thrust

    @property
    def base_angle_rad(self) -> float:
        """Current base angle [rad]."""
        return self._angle

    @property
    def retries(self) -> int:
        """Step halvings needed so far (a failed attempt retried as two half steps)."""
        return self._stepper.retries

    def shape(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centreline (s_m, x_m, y_m) [m] in ``tail_base``, ``n_points`` samples from the base."""
        length = self._filament.length_m
        x, y = self._kernel.shape(self._y)
        return self._s_out.copy(), self._interp @ x * length, self._interp @ y * length


@dataclass(frozen=True, slots=True)
class PeriodicSolution:
    """Raw periodic steady state of one nonlinear run (one period, uniform in phase).

    Attributes:
        phases_rad: Phases 2 pi k / S, k = 0..S-1.
        thrust_base_n: Base-reaction thrust at those phases [N].
        thrust_drag_n: Drag-integral thrust at those phases [N].
        s_m: Collocation nodes [m].
        x_m: Centreline x [m], shape (S, n).
        y_m: Centreline y [m], shape (S, n).
        mean_force_n: Period mean of the base-reaction thrust [N].
        periods: Periods integrated (transient included).
        periodic_change: Relative change of the mean force over the last period.
        newton_iterations: Total Newton iterations.
        retries: Step halvings that were needed.
        factorizations: Jacobians of the simplified Newton iteration made, each with its two LU
            factorizations (kept from step to step while they serve, see ``_Radau``).
    """

    phases_rad: np.ndarray
    thrust_base_n: np.ndarray
    thrust_drag_n: np.ndarray
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    mean_force_n: float
    periods: int
    periodic_change: float
    newton_iterations: int
    retries: int
    factorizations: int


def _check_periodic_options(
    n_points: int,
    steps_per_period: int,
    min_periods: int,
    max_periods: int,
    periodic_tolerance: float,
) -> None:
    """ValueError naming the first out-of-range option of :func:`solve_periodic`."""
    if int(steps_per_period) != steps_per_period or steps_per_period < 4:
        raise ValueError(f"steps_per_period must be an integer >= 4, got {steps_per_period}")
    if int(min_periods) != min_periods or min_periods < 1:
        raise ValueError(f"min_periods must be an integer >= 1, got {min_periods}")
    if max_periods < min_periods + 1:
        raise ValueError(f"max_periods must be > min_periods = {min_periods}, got {max_periods}")
    if not periodic_tolerance > 0.0:
        raise ValueError(f"periodic_tolerance must be > 0, got {periodic_tolerance}")
    if int(n_points) != n_points or not 8 <= n_points <= 129:
        raise ValueError(f"n_points must be an integer in [8, 129], got {n_points}")


def solve_periodic(
    scene: Scene,
    n_points: int = 21,
    steps_per_period: int = 24,
    *,
    min_periods: int = 2,
    max_periods: int = 60,
    periodic_tolerance: float = 1e-5,
    max_halvings: int = 6,
    initial: str = "linear",
    on_step: Callable[[int, int], None] | None = None,
    _printed_eq6: bool = False,
) -> PeriodicSolution:
    """Integrate eqs. 5-6 from a straight tail at rest until the motion is periodic.

    The base angle follows the actuation's ``a0 sin(phase)`` and its odd harmonics
    (:meth:`Actuation.base_angle`); the run starts at phase 0, either with the tail
    straight and at rest (``initial="rest"``, as the rig does) or on the linear periodic
    solution (``initial="linear"``, with the tension that satisfies eq. 6 for it: the transient
    is then only the nonlinear correction), integrates whole periods until the period-mean
    thrust changes by less than ``periodic_tolerance`` (relative) from one period to the next
    (after at least ``min_periods``), and returns the last period.

    Args:
        scene: Filament, drag and actuation (the phase offset only relabels time).
        n_points: Chebyshev nodes along the tail (>= 8).
        steps_per_period: Radau IIA steps per actuation period (>= 4).
        min_periods: Periods integrated at least before the periodicity test.
        max_periods: Periods after which a still-changing mean raises ConvergenceError.
        periodic_tolerance: Relative period-to-period change of the mean force accepted.
        max_halvings: Step halvings tried before a step is declared failed.
        initial: "rest" or "linear" (see above).
        on_step: Progress hook ``on_step(steps_done, steps_planned)`` after every step.

    Returns:
        The last period of the periodic steady state.

    Raises:
        ValueError: For out-of-range options.
        ConvergenceError: If a step fails after all retries or periodicity is not reached.
    """
    _check_periodic_options(n_points, steps_per_period, min_periods, max_periods,
                            periodic_tolerance)
    filament, drag, act = scene.filament, scene.drag, scene.actuation
    kernel = _Kernel(int(n_points), drag.xi_par_pa_s / drag.xi_perp_pa_s, _printed_eq6)
    stepper = _Radau(kernel, max_halvings=max_halvings)
    time_scale, force_scale = _scales(filament, drag)
    omega = act.angular_frequency_rad_s * time_scale  # = calL^4
    steps = int(steps_per_period)
    h = TWO_PI / omega / steps

    terms = act.harmonics()

    def base(t: float) -> float:
        return math.fsum(h * math.sin(k * omega * t) for k, h in terms)

    if initial == "rest":
        y = np.zeros(2 * kernel.n)
    elif initial == "linear":
        y = _linear_start(kernel, scene)
    else:
        raise ValueError(f"initial must be 'rest' or 'linear', got {initial!r}")
    t = 0.0
    periodic = PeriodicState("nonlinear run", periodic_tolerance, min_periods, max_periods)
    period = 0
    states = np.empty((steps, 2 * kernel.n))
    rates = np.empty((steps, 2 * kernel.n))
    thrust = np.empty(steps)
    while True:
        period += 1
        for k in range(steps):
            y, dydt = stepper.advance(y, t, h, base)
            t = (period - 1) * steps * h + (k + 1) * h
            states[k] = y
            rates[k] = dydt
            thrust[k] = kernel.thrust_base(y)
            if on_step is not None:
                on_step((period - 1) * steps + k + 1, max(period + 1, min_periods) * steps)
        mean = float(np.mean(thrust))
        if periodic.reached(period, mean):
            break
    # Sample k holds phase 2 pi (k + 1) / S; put phase 0 (the period's end) first.
    order = np.roll(np.arange(steps), 1)
    states = states[order]
    rates = rates[order]
    thrust = thrust[order]
    n = kernel.n
    drag_thrust = np.array(
        [kernel.thrust_drag(states[k], rates[k, :n]) for k in range(steps)]
    )
    xs = np.empty((steps, n))
    ys = np.empty((steps, n))
    for k in range(steps):
        xs[k], ys[k] = kernel.shape(states[k])
    length = filament.length_m
    return PeriodicSolution(
        phases_rad=TWO_PI * np.arange(steps) / steps,
        thrust_base_n=thrust * force_scale,
        thrust_drag_n=drag_thrust * force_scale,
        s_m=kernel.grid.s * length,
        x_m=xs * length,
        y_m=ys * length,
        mean_force_n=mean * force_scale,
        periods=period,
        periodic_change=periodic.change,
        newton_iterations=stepper.newton_iterations,
        retries=stepper.retries,
        factorizations=stepper.factorizations,
    )

