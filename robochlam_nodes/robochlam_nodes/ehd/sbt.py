r"""Non-local hydrodynamics of the elastic tail: regularized Stokeslets with a plane wall.

This is the rung above resistive-force theory (RFT, paper eq. 1): the force per unit length
the tail exerts on the fluid at one point moves the fluid everywhere, and a plane wall at
distance h (the tank) adds its image flow. RFT is the local, leading-order-in-1/ln(L/a) limit of
this model; comparing the two measures RFT's own model error (``bench/rft_vs_sbt.py``).

Formulation and why
-------------------
The centreline carries a line of regularized Stokeslets (Cortez, SIAM J. Sci. Comput. 23, 1204,
2001; Cortez, Fauci & Medovikov, Phys. Fluids 17, 031504, 2005) with the blob
``phi_eps = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2))``, whose velocity is::

    8 pi mu u(x) = [ (r^2 + 2 eps^2) I + r r ] / (r^2 + eps^2)^(3/2) . f,     r = x - X.

Integrated along a straight filament with uniform force density, this kernel gives at the
filament ``8 pi mu u = [ln(4 l1 l2 / eps^2) + 2] f_n + 2 ln(4 l1 l2 / eps^2) f_t`` (l1, l2 the
distances to the two ends), and the slender-body theory of Keller & Rubinow (J. Fluid Mech. 75,
705, 1976) and Johnson (J. Fluid Mech. 99, 411, 1980) for a cylinder of radius a gives
``[ln(4 l1 l2 / a^2) + 1] f_n + [2 ln(4 l1 l2 / a^2) - 2] f_t``. Both components agree exactly
for **eps = a sqrt(e)** (the choice of Cortez & Nicholas, Commun. Appl. Math. Comput. Sci. 7, 33,
2012, for this blob), so the model is slender-body theory to all orders in 1/ln(L/a) (error
O((a/L)^2 ln) and O(a kappa)), not only to the leading one RFT keeps. Compared with the
singular Keller-Rubinow/Johnson integral operator, the regularized kernel

* is bounded: no finite-part integral, and none of the spurious high-wavenumber modes of the
  singular operator that need extra regularization in time stepping (Tornberg & Shelley,
  J. Comput. Phys. 196, 8, 2004);
* treats the free end and the clamped base without special cases: ``ln(4 l1 l2 / a^2)`` of the
  slender-body operator diverges at the ends of a blunt cylinder, the regularized integral
  (``asinh(l / eps)``) stays finite, the end force concentrates over a length of order a as it
  does on a real blunt end;
* costs the same: a dense (2Q x 2Q) mobility matrix per step (Q = N plus the graded end
  elements, below), O(Q^2) kernel values.

Quadrature. The centreline is the discrete rod of the elastic problem: N straight segments of
length ds = L / N, each with a constant force density. The free-space kernel is integrated over
every segment in closed form (the integrals of ``R^-1``, ``R^-3``, ``u R^-3``, ``u^2 R^-3`` with
``R^2 = u^2 + c^2``, written without cancellation), so ds need not resolve eps (the paper's wire:
L / eps = 490 with N = 32 segments). The ends need more: within a few eps of a free end the
force density of the regularized line rises steeply (the end force of a blunt cylinder), and a
uniform piecewise-constant density misses that layer by O(ds), which made the mean force
converge at first order (N = 32/64/128 at calL 1.73: 0.98915/0.99292/0.99474 of an independent
regularized-Stokeslet chain, observed order 1.05; a static straight rod converged at order
0.3-0.6). The first and last segments are therefore split into elements graded geometrically
down to :data:`END_FINEST_PER_EPS` eps = eps / 16 at the two ends (the same edges for every N,
so refining N does not re-resolve the end); the elements move rigidly with their segment. The
mean force then converges at order 1.83-1.92 (calL 0.8-4, N 16-128, ``bench/sbt_resolution.py``).
The end force keeps growing slowly with a finer end layer (the first-kind integral equation has
no limit there: +0.07 % per halving of the finest element at calL 1.73); at eps / 16 the
extrapolated mean force is within 0.05 % of the independent chain at calL 1.73, and finer than
eps / 64 the mobility matrix loses its condition (rcond ~ 1e-19).

Wall. The tail moves in a plane parallel to a no-slip plane wall at height h. The image system is
Blake's (Proc. Camb. Phil. Soc. 70, 303, 1971): a Stokeslet, a Stokes doublet and a source dipole
at the mirror point. For forces parallel to the wall, evaluated at the height h of the tail, it
reduces to (rho the in-plane separation, R^2 = rho^2 + 4 h^2)::

    8 pi mu u_img = -[ I / R + rho rho / R^3 + 2 h^2 I / R^3 - 6 h^2 rho rho / R^5 ] . f

(at rho = 0: Faxen's -9 / 16 h wall correction of a sphere moving parallel to a wall). The images
are at least 2h from every target, so the regularized image system of Ainley, Durkin, Embid,
Boindala & Cortez (J. Comput. Phys. 227, 4600, 2008) differs from the singular one by
O((eps / 2h)^2), 2e-5 for the paper's wire at h = 4.5 cm: the singular images are used,
integrated with two-point Gauss quadrature per segment (error O((ds / 2h)^4)). Checks
(``tests/unit/ehd/test_sbt.py``): a long rod parallel to the wall has the drag
``4 pi mu / ln(2 h / a)`` (normal) and ``2 pi mu / ln(2 h / a)`` (axial) per unit length of Katz,
Blake & Paveri-Fontana (J. Fluid Mech. 72, 529, 1975) in the limit a << h << L, which is exact
for this kernel. The out-of-plane velocity that the wall induces by axial forces is left out (the
tail is taken to stay in its plane, as in RFT).

Elastic tail. The same mechanics as :mod:`.nonlinear` (bending moment ``A psi_s``, inextensible,
clamped base angle ``psi(0, t) = a0 sin(omega t)``, force- and moment-free end), discretized as
a discrete Kirchhoff rod: segment angles psi_j, joints X_k; the base clamp is a ghost segment with
angle ``2 g - psi_0``, so the moment at the base joint is ``2 A (psi_0 - g) / ds``. Inextensibility
and the fixed base are built into the kinematics (the joint velocities are sums of
``ds psi_t n``), so the tension is the Lagrange multiplier that never needs to be solved for:
the moment balance of the part of the tail beyond every joint k,

    A (psi_k - psi_{k-1}) / ds = -sum_{j >= k} ds (c_j - X_k) x f_j,     f = M^{-1} U(psi_t),

(M the mobility, U the segment-midpoint velocities, c_j the midpoints) is an ODE
``G(psi) psi_t = -A (B psi - b g(t))`` with the (N x N) hydrodynamic matrix ``G = T M^{-1} K``.
It is stiff (like the fourth derivative of eq. 5) and is integrated by linearly implicit BDF of
order 4 (default; 1-4 available): the geometry (G) is extrapolated from the previous steps, the
elastic term is implicit, so every step is one dense solve. The motion is a viscous relaxation
of the bending energy (G is the dissipation matrix of the rates): its eigenvalues lie near the
negative real axis, inside the stability region of BDF4 (A(73 deg)-stable). The order is
the scheme's (measured in the tests); with 64 steps per period the time error of the mean
force is about 1e-4, far below the space error, which is why order 4 and not 2. The thrust is
the total force the tail exerts on the fluid along tail_base x, ``sum_j ds f_j . e_x`` (the same
as -F_x(0) of :mod:`.nonlinear`); the tension, if wanted, is ``F . t`` of the internal force
``F(s) = -(sum of ds f_j beyond s)``. Replacing M^-1 by the local RFT resistance
(``hydrodynamics="rft"``) gives the RFT model of eqs. 5-6 on the same rod: a test checks that it
reproduces :mod:`.nonlinear`, which validates the discrete mechanics independently of the
hydrodynamics.

Accuracy and cost. Order :data:`SPACE_ORDER` in ds (measured; the discrete rod alone is second
order, measured with ``hydrodynamics="rft"``), fourth in the time step (measured in the tests);
a prediction extrapolates in ds (Richardson with the measured order), estimates its error from
the runs at half the segments and refines N until that estimate meets the tolerance (module
:func:`predict`). ``auto`` weighs it with the level, error and cost that the measured table
(``bench/sbt_resolution.py``, :func:`plan`) expects for the scene.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from robochlam_nodes.checks import require_positive
from robochlam_nodes.ehd.errors import ConvergenceError, ModelError
from robochlam_nodes.ehd.periodicity import PeriodicState
from robochlam_nodes.ehd.prediction import TWO_PI, Prediction
from robochlam_nodes.ehd.scene import (
    PAPER_DIAMETER_M,
    PAPER_VISCOSITY_PA_S,
    PAPER_WALL_DISTANCE_M,
    Actuation,
    Drag,
    Scene,
)

ProgressHook = Callable[[int, int], None]

#: Blob size per wire radius that makes the regularized line match slender-body theory.
EPS_PER_RADIUS = math.sqrt(math.e)
#: Length of the finest hydrodynamic element at the two ends of the tail, per eps (_Rod).
END_FINEST_PER_EPS = 1.0 / 16.0
#: Default resolution of a prediction (segments, BDF steps per period, BDF order).
DEFAULT_SEGMENTS = 32
#: Observed order of the space error of the mean force (bench/sbt.py: 1.83-1.92 at
#: calL 0.8-4, N = 16-128); the smallest of the band, so the extrapolation is not overdone.
SPACE_ORDER = 1.85
#: Adaptive resolution: the first level (with N / 2 as its check) and the largest one.
FIRST_ADAPTIVE_SEGMENTS = 16
MAX_SEGMENTS = 128
#: Largest number of BDF steps per period of the adaptive resolution.
MAX_STEPS = 512
DEFAULT_STEPS = 64
DEFAULT_ORDER = 4
# BDF coefficients (psi_t = sum_i alpha_i psi^{n+1-i} / dt) and the extrapolation of the
# geometry from the q latest states to the new one (exact for polynomials of degree q - 1).
_BDF = {
    1: (1.0, -1.0),
    2: (1.5, -2.0, 0.5),
    3: (11.0 / 6.0, -3.0, 1.5, -1.0 / 3.0),
    4: (25.0 / 12.0, -4.0, 3.0, -4.0 / 3.0, 0.25),
}
_EXTRAPOLATION = {1: (1.0,), 2: (2.0, -1.0), 3: (3.0, -3.0, 1.0), 4: (4.0, -6.0, 4.0, -1.0)}
_GAUSS2 = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))


@dataclass(frozen=True, slots=True)
class Wire:
    """What the non-local hydrodynamics needs beyond RFT's coefficients.

    Attributes:
        viscosity_pa_s: Fluid viscosity mu [Pa s], > 0.
        diameter_m: Wire diameter 2a [m], > 0.
        wall_distance_m: Height h [m] of the tail's plane above a no-slip plane wall parallel to
            it, > a; None for unbounded fluid.
    """

    viscosity_pa_s: float
    diameter_m: float
    wall_distance_m: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "viscosity_pa_s", require_positive("viscosity_pa_s", self.viscosity_pa_s, "Pa s")
        )
        object.__setattr__(
            self, "diameter_m", require_positive("diameter_m", self.diameter_m, "m")
        )
        if self.wall_distance_m is not None:
            h = require_positive("wall_distance_m", self.wall_distance_m, "m")
            if h <= self.radius_m:
                raise ValueError(
                    f"wall_distance_m must be > the wire radius {self.radius_m} m, got {h}"
                )
            object.__setattr__(self, "wall_distance_m", h)

    @property
    def radius_m(self) -> float:
        """Wire radius a [m]."""
        return self.diameter_m / 2.0


def paper_wire() -> Wire:
    """The paper's wire and tank: mu = 3.18 Pa s, D = 0.5 mm, wall at h = 4.5 cm."""
    return Wire(PAPER_VISCOSITY_PA_S, PAPER_DIAMETER_M, PAPER_WALL_DISTANCE_M)


# --------------------------------------------------------------------------------------------
# Mobility kernels (array functions; planar geometry, forces and velocities in the plane).
# --------------------------------------------------------------------------------------------


def segment_mobility(
    targets: np.ndarray,
    starts: np.ndarray,
    tangents: np.ndarray,
    lengths: np.ndarray,
    eps: np.ndarray,
    viscosity_pa_s: float,
    wall_distance_m: float | None = None,
) -> np.ndarray:
    """Mobility of straight segments with constant force density, as a (2P, 2Q) matrix.

    ``u[2p:2p+2] = sum_q M[2p:2p+2, 2q:2q+2] @ f_q``: velocity [m/s] at target p from the force
    per unit length f_q [N/m] that segment q exerts on the fluid. Free-space regularized Stokeslet
    integrated exactly over each segment, plus (``wall_distance_m``) the wall's image system at
    two Gauss points per segment (module docstring).

    Args:
        targets: (P, 2) points in the plane [m].
        starts: (Q, 2) segment start points [m].
        tangents: (Q, 2) unit segment directions.
        lengths: (Q,) segment lengths [m].
        eps: (Q,) regularization lengths [m] (a sqrt(e) for a wire of radius a).
        viscosity_pa_s: mu [Pa s].
        wall_distance_m: Height of the plane above the wall [m], or None.

    Returns:
        The (2P, 2Q) matrix.
    """
    x = np.asarray(targets, dtype=float)
    x0 = np.asarray(starts, dtype=float)
    e = np.asarray(tangents, dtype=float)
    ell = np.broadcast_to(np.asarray(lengths, dtype=float), (x0.shape[0],))
    ep2 = np.broadcast_to(np.asarray(eps, dtype=float), (x0.shape[0],)) ** 2
    d = x[:, None, :] - x0[None, :, :]
    b = np.einsum("pqk,qk->pq", d, e)
    p = d - b[..., None] * e[None, :, :]
    c2 = np.einsum("pqk,pqk->pq", p, p) + ep2[None, :]
    u0 = -b
    u1 = ell[None, :] - b
    r0 = np.sqrt(u0 * u0 + c2)
    r1 = np.sqrt(u1 * u1 + c2)
    after = u0 >= 0.0  # the whole segment lies behind the target's foot point
    before = u1 <= 0.0
    beside = ~(after | before)
    with np.errstate(divide="ignore", invalid="ignore"):
        i1 = np.where(
            after,
            np.log((u1 + r1) / np.where(after, u0 + r0, 1.0)),
            np.where(
                before,
                np.log((r0 - u0) / np.where(before, r1 - u1, 1.0)),
                np.log((u1 + r1) * (r0 - u0) / c2),
            ),
        )
        same = ell[None, :] * (u0 + u1) / (r0 * r1)
        i3 = np.where(beside, (u1 / r1 - u0 / r0) / c2, same / (u1 * r0 + u0 * r1))
    j3 = same / (r0 + r1)
    k3 = i1 - c2 * i3
    scalar = i1 + ep2[None, :] * i3
    px, py = p[..., 0], p[..., 1]
    ex, ey = e[None, :, 0], e[None, :, 1]
    mxx = scalar + i3 * px * px - 2.0 * j3 * px * ex + k3 * ex * ex
    mxy = i3 * px * py - j3 * (px * ey + ex * py) + k3 * ex * ey
    myy = scalar + i3 * py * py - 2.0 * j3 * py * ey + k3 * ey * ey
    if wall_distance_m is not None:
        ixx, ixy, iyy = _image_mobility(x, x0, e, ell, float(wall_distance_m))
        mxx, mxy, myy = mxx + ixx, mxy + ixy, myy + iyy
    n_t, n_s = x.shape[0], x0.shape[0]
    mob = np.empty((2 * n_t, 2 * n_s))
    scale = 1.0 / (8.0 * math.pi * viscosity_pa_s)
    mob[0::2, 0::2] = mxx * scale
    mob[0::2, 1::2] = mxy * scale
    mob[1::2, 0::2] = mxy * scale
    mob[1::2, 1::2] = myy * scale
    return mob


def _image_mobility(
    x: np.ndarray, x0: np.ndarray, e: np.ndarray, ell: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blake's image kernel (times 8 pi mu) integrated over the segments: xx, xy, yy (P, Q)."""
    shape = (x.shape[0], x0.shape[0])
    ixx, ixy, iyy = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    w = 0.5 * ell[None, :]
    for g in _GAUSS2:
        y = x0 + g * ell[:, None] * e
        rx = x[:, None, 0] - y[None, :, 0]
        ry = x[:, None, 1] - y[None, :, 1]
        r2 = rx * rx + ry * ry + 4.0 * h * h
        r = np.sqrt(r2)
        r3 = r * r2
        iso = w * (1.0 / r + 2.0 * h * h / r3)
        aniso = w * (1.0 / r3 - 6.0 * h * h / (r3 * r2))
        ixx -= iso + aniso * rx * rx
        ixy -= aniso * rx * ry
        iyy -= iso + aniso * ry * ry
    return ixx, ixy, iyy


# --------------------------------------------------------------------------------------------
# The discrete rod.
# --------------------------------------------------------------------------------------------


def _end_edges(ds: float, finest: float) -> list[float]:
    """Element edges within an end segment, as distances from the end [m] (0 and ds included).

    Pieces of finest, finest, 2 finest, 4 finest, ... from the end (edges at finest * 2^k), then
    the rest of the segment; the edges near the end do not depend on ds, so refining N does not
    change how the end layer is resolved. A last piece shorter than half the one before it is
    merged into it.
    """
    edges = [0.0]
    d = finest
    while d < ds:
        edges.append(d)
        d *= 2.0
    if len(edges) > 2 and ds - edges[-1] < 0.5 * (edges[-1] - edges[-2]):
        edges.pop()
    edges.append(ds)
    return edges


class _Rod:
    """Geometry and operators of the discrete rod (N segments of length ds, base at origin).

    The hydrodynamic elements (each with a constant force density) are the segments, except that
    with ``end_finest_m`` the first and the last segment are split into pieces graded down to
    that length at the two ends of the tail (:func:`_end_edges`): the force density of the
    regularized line rises within a few eps of a free end, and a uniform piecewise-constant
    representation misses that layer by O(ds) (measured: order 1.0 in N instead of 2). The
    elements move rigidly with their segment (velocity linear along it), so the elastic unknowns
    stay the N segment angles.
    """

    def __init__(
        self,
        n_segments: int,
        length_m: float,
        stiffness_n_m2: float,
        end_finest_m: float | None = None,
    ) -> None:
        n = int(n_segments)
        self.n = n
        self.ds = length_m / n
        self.stiffness = stiffness_n_m2
        ds = self.ds
        # Elastic operator: moment at joint k is A (B psi - b g)_k.
        bmat = (np.eye(n) - np.eye(n, k=-1)) / ds
        bmat[0, 0] = 2.0 / ds
        self.bmat = stiffness_n_m2 * bmat
        self.bvec = np.zeros(n)
        self.bvec[0] = 2.0 * stiffness_n_m2 / ds
        # Hydrodynamic elements: owner segment and [start, end) offsets along it [m].
        owner: list[int] = []
        lo: list[float] = []
        hi: list[float] = []
        ends = [0.0, ds] if end_finest_m is None else _end_edges(ds, end_finest_m)
        for j in range(n):
            if end_finest_m is not None and j == 0:
                cuts = ends
            elif end_finest_m is not None and j == n - 1:
                cuts = [ds - d for d in reversed(ends)]
            else:
                cuts = [0.0, ds]
            if n == 1:
                cuts = [0.0, ds]
            for a, b in itertools.pairwise(cuts):
                owner.append(j)
                lo.append(a)
                hi.append(b)
        self.owner = np.asarray(owner)
        self.offset = np.asarray(lo)
        self.lengths = np.asarray(hi) - self.offset
        self.q = self.owner.size
        centre = self.offset + 0.5 * self.lengths  # element midpoint along its segment
        # Velocity of element q from the rates: ds psi_t n of every segment before its owner,
        # plus its offset along the owner times the owner's rate.
        seg = np.arange(n)
        self._kin_weights = ds * (seg[None, :] < self.owner[:, None]) + centre[:, None] * (
            seg[None, :] == self.owner[:, None]
        )  # [q, i]
        self._centre = centre
        self._beyond = (self.owner[None, :] >= seg[:, None]) * self.lengths[None, :]  # [k, q]

    def geometry(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tangents, normals, joints (N+1, 2), element midpoints (Q, 2)) of the shape psi."""
        t = np.column_stack([np.cos(psi), np.sin(psi)])
        nrm = np.column_stack([-t[:, 1], t[:, 0]])
        joints = np.vstack([np.zeros((1, 2)), np.cumsum(self.ds * t, axis=0)])
        mids = joints[self.owner] + self._centre[:, None] * t[self.owner]
        return t, nrm, joints, mids

    def elements(self, t: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(starts (Q, 2), tangents (Q, 2)) of the hydrodynamic elements."""
        te = t[self.owner]
        return joints[self.owner] + self.offset[:, None] * te, te

    def kinematics(self, nrm: np.ndarray) -> np.ndarray:
        """K (2Q, N): element-midpoint velocities from the angular rates psi_t."""
        k = self._kin_weights[:, None, :] * nrm.T[None, :, :]  # (q, comp, i)
        return k.reshape(2 * self.q, self.n)

    def torque(self, joints: np.ndarray, mids: np.ndarray) -> np.ndarray:
        """T (N, 2Q): torque about every joint k of the element forces beyond it (per f)."""
        arm = mids[None, :, :] - joints[:-1, None, :]  # (k, q, 2)
        t = np.empty((self.n, self.q, 2))
        t[..., 0] = -arm[..., 1]
        t[..., 1] = arm[..., 0]
        t *= self._beyond[..., None]
        return t.reshape(self.n, 2 * self.q)

    def thrust(self, force: np.ndarray) -> float:
        """Total force along tail_base x [N] of the element force densities (2Q,)."""
        return float(np.dot(self.lengths, force[0::2]))


@dataclass(frozen=True, slots=True)
class _Hydro:
    """Resistance of the rod: non-local (``sbt``) or local (``rft``)."""

    kind: str
    viscosity_pa_s: float
    eps_m: float
    wall_distance_m: float | None
    xi_perp_pa_s: float
    xi_par_pa_s: float

    def resistance_times(
        self, rod: _Rod, t: np.ndarray, joints: np.ndarray, mids: np.ndarray, rhs: np.ndarray
    ) -> np.ndarray:
        """Force densities f = R rhs: (2Q, k) that produce the element-midpoint velocities."""
        starts, te = rod.elements(t, joints)
        if self.kind == "rft":
            u = rhs.reshape(rod.q, 2, -1)
            tu = np.einsum("jc,jck->jk", te, u)
            f = self.xi_par_pa_s * te[:, :, None] * tu[:, None, :] + self.xi_perp_pa_s * (
                u - te[:, :, None] * tu[:, None, :]
            )
            return f.reshape(2 * rod.q, -1)
        mob = segment_mobility(
            mids,
            starts,
            te,
            rod.lengths,
            np.full(rod.q, self.eps_m),
            self.viscosity_pa_s,
            self.wall_distance_m,
        )
        return np.asarray(scipy.linalg.solve(mob, rhs, assume_a="gen", check_finite=False))


@dataclass(frozen=True, slots=True)
class PeriodicSolution:
    """Last period of a periodic run of the discrete rod.

    Attributes:
        phases_rad: Phases 2 pi k / S of the samples.
        thrust_n: Instantaneous thrust along swimmer_body +x [N] at those phases.
        s_m: Arc length of the joints [m] (N + 1).
        x_m: Joint x in tail_base [m], (S, N + 1).
        y_m: Joint y in tail_base [m], (S, N + 1).
        mean_force_n: Period-mean thrust [N].
        periods: Periods integrated.
        periodic_change: Relative change of the mean over the last period.
    """

    phases_rad: np.ndarray
    thrust_n: np.ndarray
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    mean_force_n: float
    periods: int
    periodic_change: float


def _linear_history(scene: Scene, rod: _Rod, dt: float, order: int) -> list[np.ndarray]:
    """Segment angles of the small-slope periodic motion at t = 0, -dt, ... (newest first)."""
    from robochlam_nodes.ehd import linear

    joints = np.linspace(0.0, scene.filament.length_m, rod.n + 1)
    big_y = linear.complex_amplitude(scene, joints)
    omega = scene.actuation.angular_frequency_rad_s
    out = []
    for k in range(order):
        y = (big_y * np.exp(-1j * omega * dt * k)).real
        out.append(np.arctan2(np.diff(y), np.diff(joints)))
    return out


def _hydro(scene: Scene, wire: Wire, hydrodynamics: str) -> _Hydro:
    if hydrodynamics not in ("sbt", "rft"):
        raise ValueError(f"hydrodynamics must be 'sbt' or 'rft', got {hydrodynamics!r}")
    length = scene.filament.length_m
    if hydrodynamics == "sbt" and length / wire.radius_m < 10.0:
        raise ModelError(
            f"the tail is not slender: L / a = {length / wire.radius_m:.3g} < 10"
        )
    return _Hydro(
        kind=hydrodynamics,
        viscosity_pa_s=wire.viscosity_pa_s,
        eps_m=EPS_PER_RADIUS * wire.radius_m,
        wall_distance_m=wire.wall_distance_m,
        xi_perp_pa_s=scene.drag.xi_perp_pa_s,
        xi_par_pa_s=scene.drag.xi_par_pa_s,
    )


def solve_periodic(
    scene: Scene,
    wire: Wire | None = None,
    n_segments: int = DEFAULT_SEGMENTS,
    steps_per_period: int = DEFAULT_STEPS,
    *,
    hydrodynamics: str = "sbt",
    periodic_tolerance: float = 1e-4,
    min_periods: int = 3,
    max_periods: int = 80,
    order: int = DEFAULT_ORDER,
    initial: str = "linear",
    on_step: ProgressHook | None = None,
) -> PeriodicSolution:
    """Step the tail to periodic steady state, from the linear RFT motion or from rest.

    Args:
        scene: Filament and actuation (its drag coefficients are used only with
            ``hydrodynamics="rft"``; the phase offset only relabels time).
        wire: Viscosity, radius and wall (default :func:`paper_wire`).
        n_segments: Segments N of the discrete rod (>= 4).
        steps_per_period: BDF steps per actuation period (>= 8).
        hydrodynamics: "sbt" (regularized Stokeslets and wall images) or "rft" (local drag of
            paper eq. 1 with the scene's coefficients).
        periodic_tolerance: Relative period-to-period change of the mean thrust accepted.
        min_periods: Periods integrated at least.
        max_periods: Periods after which ConvergenceError is raised.
        order: Order of the linearly implicit BDF scheme (1 to 4).
        initial: "linear" (start on the small-slope RFT periodic motion, :mod:`.linear`, at
            the last ``order`` steps before phase 0: the transient is then only the
            difference of the two models) or "rest" (straight tail at rest, as the rig starts).
        on_step: Progress hook ``on_step(done, planned)`` after every step.

    Returns:
        The last period.

    Raises:
        ValueError: Out-of-range options.
        ModelError: A tail that is not slender (L / a < 10).
        ConvergenceError: Non-finite values, or not periodic within ``max_periods``.
    """
    if int(n_segments) != n_segments or n_segments < 4:
        raise ValueError(f"n_segments must be an integer >= 4, got {n_segments}")
    if int(steps_per_period) != steps_per_period or steps_per_period < 8:
        raise ValueError(f"steps_per_period must be an integer >= 8, got {steps_per_period}")
    if int(min_periods) != min_periods or min_periods < 2:
        raise ValueError(f"min_periods must be an integer >= 2, got {min_periods}")
    if max_periods <= min_periods:
        raise ValueError(f"max_periods must be > min_periods = {min_periods}, got {max_periods}")
    if not periodic_tolerance > 0.0:
        raise ValueError(f"periodic_tolerance must be > 0, got {periodic_tolerance}")
    if order not in _BDF:
        raise ValueError(f"order must be 1, 2, 3 or 4, got {order}")
    if initial not in ("linear", "rest"):
        raise ValueError(f"initial must be 'linear' or 'rest', got {initial!r}")
    wire = paper_wire() if wire is None else wire
    hyd = _hydro(scene, wire, hydrodynamics)
    # The matrices are small (2N <= a few hundred): a threaded BLAS only adds contention
    # (measured: 11x the CPU time on a loaded 2-core machine).
    with threadpool_limits(limits=1, user_api="blas"):
        return _integrate(scene, hyd, int(n_segments), int(steps_per_period), order, initial,
                          periodic_tolerance, min_periods, max_periods, on_step)


def _integrate(
    scene: Scene,
    hyd: _Hydro,
    n_segments: int,
    steps_per_period: int,
    order: int,
    initial: str,
    periodic_tolerance: float,
    min_periods: int,
    max_periods: int,
    on_step: ProgressHook | None,
) -> PeriodicSolution:
    """The time loop of :func:`solve_periodic` (arguments already checked)."""
    fil, act = scene.filament, scene.actuation
    finest = hyd.eps_m * END_FINEST_PER_EPS if hyd.kind == "sbt" else None
    rod = _Rod(n_segments, fil.length_m, fil.stiffness_n_m2, finest)
    steps = steps_per_period
    omega = act.angular_frequency_rad_s
    a0 = act.amplitude_rad
    dt = TWO_PI / omega / steps
    n = rod.n
    # psi at the latest steps, newest first
    history = _linear_history(scene, rod, dt, order) if initial == "linear" else [np.zeros(n)]
    thrust = np.empty(steps)
    shapes = np.empty((steps, n))
    periodic = PeriodicState("SBT run", periodic_tolerance, min_periods, max_periods)
    period = 0
    while True:
        period += 1
        for k in range(steps):
            step_index = (period - 1) * steps + k + 1
            g = a0 * math.sin(omega * dt * step_index)
            q = min(len(history), order)  # start-up: orders 1, 2, ... up to ``order``
            alpha = _BDF[q]
            guess = np.zeros(n)
            for c, past_psi in zip(_EXTRAPOLATION[q], history, strict=False):
                guess = guess + c * past_psi
            t, nrm, joints, mids = rod.geometry(guess)
            kin = rod.kinematics(nrm)
            fk = hyd.resistance_times(rod, t, joints, mids, kin)  # f per unit psi_t
            gmat = rod.torque(joints, mids) @ fk
            past = np.zeros(n)
            for c, past_psi in zip(alpha[1:], history, strict=False):
                past = past + c * past_psi
            lhs = alpha[0] * gmat / dt + rod.bmat
            rhs = rod.bvec * g - gmat @ past / dt
            new = scipy.linalg.solve(lhs, rhs, check_finite=False)
            rate = (alpha[0] * new + past) / dt
            force = fk @ rate
            if not (np.all(np.isfinite(new)) and np.all(np.isfinite(force))):
                raise ConvergenceError(f"non-finite state at step {step_index}")
            history = [new, *history[: order - 1]]
            thrust[k] = rod.thrust(force)
            shapes[k] = new
            if on_step is not None:
                on_step(step_index, max(period + 1, min_periods) * steps)
        mean = float(np.mean(thrust))
        if periodic.reached(period, mean):
            break
    roll = np.roll(np.arange(steps), 1)  # sample k is phase 2 pi (k + 1) / S
    thrust = thrust[roll]
    shapes = shapes[roll]
    xs = np.empty((steps, n + 1))
    ys = np.empty((steps, n + 1))
    for k in range(steps):
        joints = rod.geometry(shapes[k])[2]
        xs[k], ys[k] = joints[:, 0], joints[:, 1]
    return PeriodicSolution(
        phases_rad=TWO_PI * np.arange(steps) / steps,
        thrust_n=thrust,
        s_m=np.linspace(0.0, fil.length_m, n + 1),
        x_m=xs,
        y_m=ys,
        mean_force_n=mean,
        periods=period,
        periodic_change=periodic.change,
    )


def _richardson(fine: float, coarse: float) -> tuple[float, float]:
    """(extrapolated mean force, error estimate of ``fine`` [N]) from runs at N and N / 2."""
    gain = 2.0**SPACE_ORDER - 1.0
    return fine + (fine - coarse) / gain, abs(fine - coarse) / gain


def predict(
    scene: Scene,
    on_step: ProgressHook | None = None,
    wire: Wire | None = None,
    n_segments: int | None = None,
    steps_per_period: int = DEFAULT_STEPS,
    error_check: bool = True,
    n_phases: int | None = None,
    tolerance: float | None = None,
    max_segments: int = MAX_SEGMENTS,
    **solver_options: object,
) -> Prediction:
    """METHODS['sbt']: periodic steady state with non-local hydrodynamics and the wall.

    The space error is second order in ds in principle and measured at order
    :data:`SPACE_ORDER` (1.83-1.92 at calL 0.8-4, N = 16-128, ``bench/sbt.py``); the mean
    force returned is the Richardson extrapolation with that order from N and N / 2,
    ``F_N + (F_N - F_N/2) / (2^p - 1)``, and the space error estimate is
    ``|F_N - F_N/2| / (2^p - 1)`` (that of the unextrapolated F_N, so it bounds the extrapolated
    value too). When three levels are available and their differences do not shrink by
    2^(p +- 0.5) (not yet in the asymptotic range), the estimate is the last difference itself.
    The time error is ``|F_S - F_S/2| / (2^order - 1)`` at the coarsest level; the
    period-to-period changes are added.

    Without ``n_segments`` the resolution is adaptive: first the steps per period are doubled
    (up to :data:`MAX_STEPS`) while the time error exceeds a third of ``tolerance`` (default
    1 %), then N = 16, 32, ... (each with the one before as N / 2) until the estimate is within
    the tolerance or N reaches ``max_segments``; the estimate then says how far it got. With
    ``n_segments`` the runs are N and N / 2 only (``error_check``; without it, one run, and the
    estimate is the period-to-period change only).

    It is the error against the converged regularized-Stokeslet model with the tail's ends
    resolved to :data:`END_FINEST_PER_EPS` eps (:class:`_Rod`; that model is slender-body theory
    to O((a / L)^2 ln(L / a)), and to O((eps / 2h)^2) for the wall), not against RFT. ``calL``
    and ``calF`` use the scene's RFT coefficients for the scales, as every other method does, so
    the numbers compare directly.

    Args:
        scene: The scene (filament, actuation; its drag sets calL and the calF scale).
        on_step: Progress hook (every run reports; a time budget raises through it).
        wire: Viscosity, diameter and wall (default :func:`paper_wire`).
        n_segments: Segments of the rod (even, >= 8 with ``error_check``); None: adaptive.
        steps_per_period: BDF steps per period (even, >= 16 with ``error_check``).
        error_check: Run the half-resolution checks.
        n_phases: Accepted for symmetry with the other methods (the phases are the steps).
        tolerance: Relative error the adaptive resolution aims at (default 0.01).
        max_segments: Largest N of the adaptive resolution.
        **solver_options: Passed to :func:`solve_periodic`.

    Returns:
        The Prediction (method "sbt").
    """
    del n_phases
    start = time.perf_counter()
    wire = paper_wire() if wire is None else wire
    tol = 0.01 if tolerance is None else float(tolerance)
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tolerance must be > 0, got {tol}")

    def run(n: int, steps: int) -> PeriodicSolution:
        return solve_periodic(scene, wire, n, steps, on_step=on_step,
                              **solver_options)  # type: ignore[arg-type]

    if n_segments is not None and not error_check:
        sol = run(n_segments, steps_per_period)
        mean, error = sol.mean_force_n, sol.periodic_change
        note = "no resolution check"
        levels = [n_segments]
    else:
        first = FIRST_ADAPTIVE_SEGMENTS if n_segments is None else int(n_segments)
        if first % 2 or steps_per_period % 2 or first < 8 or steps_per_period < 16:
            raise ValueError(
                "the resolution check needs even n_segments >= 8 and steps_per_period >= 16, "
                f"got {first}, {steps_per_period}"
            )
        order = int(solver_options.get("order", DEFAULT_ORDER))  # type: ignore[call-overload]
        resolved = _resolve(run, first, steps_per_period, tol, order,
                            adaptive=n_segments is None, max_segments=int(max_segments))
        sol, mean, error, note = resolved.solution, resolved.mean, resolved.error, resolved.note
        levels, steps_per_period = resolved.levels, resolved.steps_per_period
    wall = (
        "unbounded fluid"
        if wire.wall_distance_m is None
        else f"wall at h = {wire.wall_distance_m:g} m"
    )
    return Prediction(
        method="sbt",
        mean_force_n=mean,
        dimensionless_length=scene.dimensionless_length,
        dimensionless_force=scene.dimensionless_force(mean),
        compute_time_s=time.perf_counter() - start,
        error_estimate=error,
        converged=True,
        message=(
            f"regularized Stokeslets, a = {wire.radius_m:g} m, {wall}; N = {levels[-1]}, "
            f"{steps_per_period} steps per period; periodic after {sol.periods} periods; {note}"
        ),
        phases_rad=sol.phases_rad,
        force_n=sol.thrust_n,
        s_m=sol.s_m,
        x_m=sol.x_m,
        y_m=sol.y_m,
    )


class _Resolved(NamedTuple):
    """The finest run of a resolution check and what it measured."""

    solution: PeriodicSolution
    mean: float
    error: float
    note: str
    levels: list[int]
    steps_per_period: int


def _resolve(
    run: Callable[[int, int], PeriodicSolution],
    first: int,
    steps_per_period: int,
    tol: float,
    order: int,
    adaptive: bool,
    max_segments: int,
) -> _Resolved:
    """Runs at N and N / 2 (and, ``adaptive``, finer steps and N until within ``tol``).

    The mean force is Richardson-extrapolated with :data:`SPACE_ORDER`; the error estimate adds
    the space, time and period-to-period errors (:func:`predict` says how each is measured).
    """
    last = max(max_segments, first) if adaptive else first
    coarse = run(first // 2, steps_per_period)
    slow = run(first // 2, steps_per_period // 2)

    def time_error() -> float:
        ref = max(abs(coarse.mean_force_n), 1e-300)
        return abs(coarse.mean_force_n - slow.mean_force_n) / (2**order - 1) / ref

    timing = time_error()
    # Refining N does not reduce the time error: the adaptive resolution doubles the steps
    # first while the time error takes more than a third of the tolerance.
    while adaptive and timing > tol / 3.0 and 2 * steps_per_period <= MAX_STEPS:
        steps_per_period *= 2
        slow, coarse = coarse, run(first // 2, steps_per_period)
        timing = time_error()
    levels = [first // 2]
    forces = [coarse.mean_force_n]
    changes = [coarse.periodic_change]
    n = first
    while True:
        sol = run(n, steps_per_period)
        levels.append(n)
        forces.append(sol.mean_force_n)
        changes.append(sol.periodic_change)
        mean, space = _richardson(forces[-1], forces[-2])
        if len(forces) >= 3:
            d_prev, d_last = forces[-2] - forces[-3], forces[-1] - forces[-2]
            ratio = d_prev / d_last if d_last != 0.0 else math.inf
            if not 2.0 ** (SPACE_ORDER - 0.5) <= ratio <= 2.0 ** (SPACE_ORDER + 0.5):
                space = abs(d_last)
        space /= max(abs(mean), 1e-300)
        error = space + timing + changes[-1] + changes[-2]
        if error <= tol or 2 * n > last:
            break
        n *= 2
    note = (
        f"mean force Richardson-extrapolated (order {SPACE_ORDER:g}) from N = "
        f"{levels[-2]} (space error {space:.1e} before extrapolation, time error "
        f"{timing:.1e}); N = {', '.join(str(v) for v in levels)} run"
    )
    if adaptive:
        reached = "within" if error <= tol else "NOT within (max_segments reached)"
        note += f", adaptive: {reached} tolerance {tol:g}"
    return _Resolved(sol, mean, error, note, levels, steps_per_period)


# --------------------------------------------------------------------------------------------
# Resolution and cost of the adaptive prediction: the measured table (bench/sbt_resolution.py).
# --------------------------------------------------------------------------------------------

RESOLUTION_FILE = Path(__file__).resolve().parent / "data" / "sbt_resolution.json"
"""The committed resolution/cost table of ``sbt`` (``bench/sbt_resolution.py`` writes it)."""
#: Levels measured per table point: N / 2 of the first adaptive level, then doublings.
RESOLUTION_LEVELS = (8, 16, 32, 64)


def element_count(n_segments: int, wire: Wire) -> int:
    """Hydrodynamic elements Q of a rod of N segments (the matrices are 2Q x 2Q)."""
    from robochlam_nodes.ehd.scene import PAPER_LENGTH_M

    finest = EPS_PER_RADIUS * wire.radius_m * END_FINEST_PER_EPS
    return _Rod(n_segments, PAPER_LENGTH_M, 1.0, finest).q


def measure_resolution(
    dimensionless_lengths: Sequence[float],
    length_over_wall: Sequence[float],
    amplitude_rad: float = 0.435,
    slenderness: float = 800.0,
    on_step: ProgressHook | None = None,
) -> dict[str, Any]:
    """Measure the space error, its order and the cost of ``sbt`` on a (calL, L/h) grid.

    At every point (:func:`map_scene`, the paper's tail) the mean force at N =
    :data:`RESOLUTION_LEVELS` (and at N = 8 with half the steps, the time check) with the CPU time
    and periods of every run. Derived: ``space16`` = ``|F_16 - F_8| / (2^p - 1) / |F|`` (the
    space estimate of the first adaptive level), ``timing`` (the time estimate) and the observed
    orders ``log2(d_k / d_k+1)`` of the successive differences.

    Returns:
        A JSON-ready dict (grids, per-point tables of shape (len(calL), len(L/h)), runs).
    """
    lengths = [float(v) for v in dimensionless_lengths]
    walls = [float(v) for v in length_over_wall]
    space16 = np.empty((len(lengths), len(walls)))
    timing = np.empty_like(space16)
    orders: list[list[list[float]]] = []
    runs: list[dict[str, Any]] = []
    total = len(lengths) * len(walls)
    done = 0
    for i, ell in enumerate(lengths):
        orders.append([])
        for j, lh in enumerate(walls):
            scene, wire = map_scene(slenderness, lh, ell, amplitude_rad)
            forces = []
            for n in RESOLUTION_LEVELS:
                c0 = time.process_time()
                sol = solve_periodic(scene, wire, n, DEFAULT_STEPS)
                runs.append({"calL": ell, "length_over_wall": lh, "n_segments": n,
                             "elements": element_count(n, wire), "steps": DEFAULT_STEPS,
                             "periods": sol.periods, "cpu_s": time.process_time() - c0})
                forces.append(sol.mean_force_n)
            c0 = time.process_time()
            slow = solve_periodic(scene, wire, RESOLUTION_LEVELS[0], DEFAULT_STEPS // 2)
            runs.append({"calL": ell, "length_over_wall": lh,
                         "n_segments": RESOLUTION_LEVELS[0],
                         "elements": element_count(RESOLUTION_LEVELS[0], wire),
                         "steps": DEFAULT_STEPS // 2, "periods": slow.periods,
                         "cpu_s": time.process_time() - c0})
            f = np.asarray(forces)
            d = np.diff(f)
            mean, space = _richardson(f[1], f[0])
            space16[i, j] = space / abs(mean)
            timing[i, j] = abs(f[0] - slow.mean_force_n) / (2**DEFAULT_ORDER - 1) / abs(f[0])
            with np.errstate(divide="ignore", invalid="ignore"):
                orders[i].append([float(v) for v in np.log2(np.abs(d[:-1] / d[1:]))])
            done += 1
            if on_step is not None:
                on_step(done, total)
    return {
        "dimensionless_lengths": lengths,
        "length_over_wall": walls,
        "amplitude_rad": amplitude_rad,
        "slenderness": slenderness,
        "levels": list(RESOLUTION_LEVELS),
        "space_order": SPACE_ORDER,
        "end_finest_per_eps": END_FINEST_PER_EPS,
        "space16": space16.tolist(),
        "timing": timing.tolist(),
        "observed_orders": orders,
        "runs": runs,
        "cost_model": fit_cost_model(runs),
    }


def fit_cost_model(runs: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Least-squares fit of a run's CPU time: ``periods * steps * (c1 Q + c2 Q^2)`` [s].

    The per-step work is the (2Q x 2Q) mobility (O(Q^2) kernel values) and its dense solve; at
    the sizes used (Q <= 150) the solve's O(Q^3) is not yet dominant (the fit says how well).
    """
    work = np.array([[r["periods"] * r["steps"] * r["elements"],
                      r["periods"] * r["steps"] * r["elements"] ** 2] for r in runs], dtype=float)
    cpu = np.array([r["cpu_s"] for r in runs], dtype=float)
    # Relative least squares (divide by the measured time) so that cheap runs count as much.
    coef, *_ = np.linalg.lstsq(work / cpu[:, None], np.ones_like(cpu), rcond=None)
    model = work @ coef
    return {"c1_s": float(coef[0]), "c2_s": float(coef[1]),
            "median_ratio": float(np.median(cpu / model)),
            "max_ratio": float(np.max(cpu / model)), "min_ratio": float(np.min(cpu / model))}


@dataclass(frozen=True, slots=True)
class Plan:
    """What the adaptive prediction is expected to do for one scene (from the measured table).

    Attributes:
        n_segments: The level N it is expected to stop at.
        error: Its expected error estimate there (relative).
        cost_s: Its expected CPU time [s] (all levels and the time check, cost model).
        outside: Empty inside the measured region; else why the table does not cover the scene
            (the values are then those of the nearest edge, not a measurement).
    """

    n_segments: int
    error: float
    cost_s: float
    outside: str = ""


class ResolutionTable:
    """The measured resolution/cost table of :func:`measure_resolution` and its look-ups.

    A look-up takes the largest value over the grid points around the query (calL, L/h);
    outside the calL range or the L/h range it says so (:attr:`Plan.outside`).
    """

    def __init__(self, data: dict[str, Any]) -> None:
        try:
            self._ells = np.asarray(data["dimensionless_lengths"], dtype=float)
            self._walls = np.asarray(data["length_over_wall"], dtype=float)
            self._space = np.asarray(data["space16"], dtype=float)
            self._timing = np.asarray(data["timing"], dtype=float)
            cm = data["cost_model"]
            self._c1, self._c2 = float(cm["c1_s"]), float(cm["c2_s"])
            periods = np.zeros_like(self._space)
            for run in data["runs"]:
                i = int(np.argmin(np.abs(self._ells - float(run["calL"]))))
                j = int(np.argmin(np.abs(self._walls - float(run["length_over_wall"]))))
                periods[i, j] = max(periods[i, j], float(run["periods"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"malformed sbt resolution table: {exc}") from None
        shape = (self._ells.size, self._walls.size)
        if self._space.shape != shape or self._timing.shape != shape:
            raise ModelError("malformed sbt resolution table: shapes do not match the grids")
        self._periods = periods

    @classmethod
    def load(cls, path: Path = RESOLUTION_FILE) -> ResolutionTable:
        """Read the committed JSON table."""
        from robochlam_nodes.ehd.accuracy import read_table

        return cls(read_table(path, "the sbt resolution table"))

    def run_cost(self, n_segments: int, steps: int, periods: float, wire: Wire) -> float:
        """Cost model of one run [s]: periods x steps x (c1 Q + c2 Q^2)."""
        q = element_count(n_segments, wire)
        return periods * steps * (self._c1 * q + self._c2 * q * q)

    def plan(self, scene: Scene, wire: Wire, tolerance: float) -> Plan:
        """The level the adaptive prediction stops at, its expected error and cost."""
        ell = scene.dimensionless_length
        h = wire.wall_distance_m
        lh = 0.0 if h is None else scene.filament.length_m / h
        i0, i1, out_l = _bracket(self._ells, ell)
        j0, j1, out_h = _bracket(self._walls, lh)
        if h is None:
            j0 = j1 = 0
        cells = (slice(i0, i1 + 1), slice(j0, j1 + 1))
        space = float(self._space[cells].max())
        timing = float(self._timing[cells].max())
        periods = float(self._periods[cells].max())
        outside = []
        if out_l:
            outside.append(
                f"calL {ell:.3g} outside the measured {self._ells[0]:g}-{self._ells[-1]:g}"
            )
        if out_h:
            outside.append(f"L/h {lh:.3g} outside the measured {self._walls[-1]:g}")
        n = FIRST_ADAPTIVE_SEGMENTS
        half = RESOLUTION_LEVELS[0]
        steps = DEFAULT_STEPS
        cost = self.run_cost(half, steps, periods, wire) + self.run_cost(
            half, steps // 2, periods, wire
        )
        while timing > tolerance / 3.0 and 2 * steps <= MAX_STEPS:  # as predict() does
            steps *= 2
            timing /= 2.0**DEFAULT_ORDER
            cost += self.run_cost(half, steps, periods, wire)
        while True:
            cost += self.run_cost(n, steps, periods, wire)
            error = space * (FIRST_ADAPTIVE_SEGMENTS / n) ** SPACE_ORDER + timing
            if error <= tolerance or 2 * n > MAX_SEGMENTS:
                break
            n *= 2
        return Plan(n, error, cost, "; ".join(outside))


_RESOLUTION: ResolutionTable | None = None


def plan(scene: Scene, wire: Wire, tolerance: float) -> Plan:
    """Expected level, error and cost of the adaptive :func:`predict` (committed table).

    Raises:
        ModelError: If the committed table is missing or malformed.
    """
    global _RESOLUTION
    if _RESOLUTION is None:
        _RESOLUTION = ResolutionTable.load()
    return _RESOLUTION.plan(scene, wire, tolerance)


# --------------------------------------------------------------------------------------------
# RFT's own model error: the measured RFT-vs-SBT map (built by bench/rft_vs_sbt.py).
# --------------------------------------------------------------------------------------------

MAP_FILE = Path(__file__).resolve().parent / "data" / "rft_vs_sbt.json"
"""The committed RFT-vs-SBT map (``bench/rft_vs_sbt.py`` writes it)."""
#: Tolerance of the adaptive SBT runs of the map (its SBT values are the reference there).
MAP_SBT_TOLERANCE = 0.005
#: Safety factor on look-ups outside the map's range (edge values are used).
_OUTSIDE_FACTOR = 2.0


def rft_drag_for(wire: Wire, length_m: float) -> Drag:
    """The RFT coefficients the project uses for a wire: near-wall formula, or Cox's in free space.

    Args:
        wire: Viscosity, diameter and wall.
        length_m: Tail length L [m].

    Returns:
        :meth:`Drag.near_wall` with a wall, :meth:`Drag.free_space` without.
    """
    if wire.wall_distance_m is None:
        return Drag.free_space(wire.viscosity_pa_s, wire.diameter_m, length_m)
    return Drag.near_wall(wire.viscosity_pa_s, wire.diameter_m, wire.wall_distance_m)


def map_scene(
    slenderness: float,
    length_over_wall: float,
    dimensionless_length: float,
    amplitude_rad: float,
    base: Scene | None = None,
    viscosity_pa_s: float = PAPER_VISCOSITY_PA_S,
) -> tuple[Scene, Wire]:
    """The scene and wire of one map point: the paper's tail (L, A) with a = L / (L/a).

    Args:
        slenderness: L / a.
        length_over_wall: L / h (0 for no wall).
        dimensionless_length: calL (with the RFT coefficients of :func:`rft_drag_for`).
        amplitude_rad: a0 [rad].
        base: Filament to use (default: the paper's).
        viscosity_pa_s: mu [Pa s].

    Returns:
        (scene with the RFT drag of :func:`rft_drag_for` and omega giving calL, wire).
    """
    from robochlam_nodes.ehd.scene import paper_scene

    base = paper_scene() if base is None else base
    fil = base.filament
    radius = fil.length_m / float(slenderness)
    h = None if length_over_wall == 0.0 else fil.length_m / float(length_over_wall)
    wire = Wire(viscosity_pa_s, 2.0 * radius, h)
    drag = rft_drag_for(wire, fil.length_m)
    omega = dimensionless_length**4 * fil.stiffness_n_m2 / (drag.xi_perp_pa_s * fil.length_m**4)
    scene = Scene(fil, drag, Actuation(amplitude_rad, omega))
    return scene, wire


def _map_point(point: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(SBT mean force [N], its error estimate, converged nonlinear RFT mean force [N])."""
    from robochlam_nodes.ehd import accuracy, nonlinear

    la, lh, ell, a0 = point
    scene, wire = map_scene(la, lh, ell, a0)
    pred = predict(scene, wire=wire, tolerance=MAP_SBT_TOLERANCE)
    n_ref, s_ref = accuracy.reference_resolution(ell)
    rft = nonlinear.solve_periodic(
        scene, n_ref, s_ref, periodic_tolerance=1e-6, max_periods=200
    ).mean_force_n
    return pred.mean_force_n, pred.error_estimate, rft


def measure_rft_errors(
    slenderness: Sequence[float],
    length_over_wall: Sequence[float],
    dimensionless_lengths: Sequence[float],
    amplitudes_rad: Sequence[float],
    on_step: ProgressHook | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Measure RFT's model error against SBT on a grid (the map of :func:`rft_model_error`).

    At every point (L/a, L/h, calL, a0) of :func:`map_scene`: the SBT mean force
    (:func:`predict`, adaptive to :data:`MAP_SBT_TOLERANCE`, Richardson-extrapolated) and the
    converged nonlinear RFT mean force (:func:`robochlam_nodes.ehd.nonlinear.solve_periodic` at
    the reference resolution of :func:`robochlam_nodes.ehd.accuracy.reference_resolution`) with
    the RFT coefficients of :func:`rft_drag_for`.

    Args:
        slenderness: L / a values.
        length_over_wall: L / h values (0 first: no wall).
        dimensionless_lengths: calL values.
        amplitudes_rad: a0 values [rad].
        on_step: Progress hook ``on_step(done, total)``.
        workers: Processes to spread the points over (1: in this process).

    Returns:
        A JSON-ready dict: the grids, ``relative_error`` |RFT - SBT| / |SBT|, ``signed_error``
        (RFT - SBT) / SBT, ``sbt_error_estimate`` and both mean forces [N], each of shape
        (len(L/a), len(L/h), len(calL), len(a0)).
    """
    grids = [[float(v) for v in g] for g in (
        slenderness, length_over_wall, dimensionless_lengths, amplitudes_rad
    )]
    shape = tuple(len(g) for g in grids)
    signed = np.empty(shape)
    sbt_err = np.empty(shape)
    f_sbt = np.empty(shape)
    f_rft = np.empty(shape)
    indices = list(np.ndindex(*shape))
    points = [tuple(grids[k][i] for k, i in enumerate(idx)) for idx in indices]
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=int(workers)) as pool:
            results = []
            for done, res in enumerate(pool.map(_map_point, points), start=1):
                results.append(res)
                if on_step is not None:
                    on_step(done, len(points))
    else:
        results = []
        for done, point in enumerate(points, start=1):
            results.append(_map_point(point))  # type: ignore[arg-type]
            if on_step is not None:
                on_step(done, len(points))
    for idx, (sbt_mean, sbt_estimate, rft) in zip(indices, results, strict=True):
        f_sbt[idx], f_rft[idx], sbt_err[idx] = sbt_mean, rft, sbt_estimate
        signed[idx] = (rft - sbt_mean) / sbt_mean
    return {
        "slenderness": grids[0],
        "length_over_wall": grids[1],
        "dimensionless_lengths": grids[2],
        "amplitudes_rad": grids[3],
        "relative_error": np.abs(signed).tolist(),
        "signed_error": signed.tolist(),
        "sbt_error_estimate": sbt_err.tolist(),
        "sbt_mean_force_n": f_sbt.tolist(),
        "rft_mean_force_n": f_rft.tolist(),
        "sbt_resolution": {"adaptive_tolerance": MAP_SBT_TOLERANCE,
                           "steps_per_period": DEFAULT_STEPS, "order": DEFAULT_ORDER,
                           "space_order": SPACE_ORDER, "end_finest_per_eps": END_FINEST_PER_EPS},
        "rft_coefficients": (
            "near wall: xi_perp = 4 pi mu / ln(2h/a), xi_par = xi_perp / 2; no wall (L/h = 0): "
            "Cox 1970"
        ),
    }


def _bracket(grid: np.ndarray, value: float) -> tuple[int, int, bool]:
    """Indices of the grid points around ``value`` (the edge one outside), and outside?"""
    if value <= grid[0]:
        return 0, 0, bool(value < grid[0])
    if value >= grid[-1]:
        return grid.size - 1, grid.size - 1, bool(value > grid[-1])
    j = int(np.searchsorted(grid, value, side="left"))
    return (j, j, False) if grid[j] == value else (j - 1, j, False)


class RftErrorMap:
    """The measured RFT-vs-SBT tables and their conservative look-ups.

    A look-up takes the largest value over the (up to 16) grid points around the query in
    (L/a, L/h, calL, a0); outside the grid the edge values are used, times 2. Without a wall
    L/h = 0 (the first column of the map).
    """

    def __init__(self, data: dict[str, Any]) -> None:
        try:
            self._grids = [
                np.asarray(data[k], dtype=float)
                for k in ("slenderness", "length_over_wall", "dimensionless_lengths",
                          "amplitudes_rad")
            ]
            self._error = np.asarray(data["relative_error"], dtype=float)
            self._sbt = np.asarray(data["sbt_error_estimate"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"malformed RFT-vs-SBT map: {exc}") from None
        shape = tuple(g.size for g in self._grids)
        if self._error.shape != shape or self._sbt.shape != shape:
            raise ModelError("malformed RFT-vs-SBT map: table shapes do not match their grids")
        walls = self._grids[1]
        if walls.size < 2 or walls[0] != 0.0 or np.any(np.diff(walls) <= 0.0):
            raise ModelError("malformed RFT-vs-SBT map: L/h must start at 0 (no wall), increasing")
        for table in (self._error, self._sbt):
            if not (np.all(np.isfinite(table)) and np.all(table >= 0.0)):
                raise ModelError("malformed RFT-vs-SBT map: tables must hold finite values >= 0")

    @classmethod
    def load(cls, path: Path = MAP_FILE) -> RftErrorMap:
        """Read the committed JSON map."""
        from robochlam_nodes.ehd.accuracy import read_table

        return cls(read_table(path, "the RFT-vs-SBT map"))

    def _lookup(self, table: np.ndarray, scene: Scene, wire: Wire) -> float:
        length = scene.filament.length_m
        h = wire.wall_distance_m
        query = (
            length / wire.radius_m,
            0.0 if h is None else length / h,
            scene.dimensionless_length,
            scene.actuation.amplitude_rad,
        )
        slices = []
        outside = False
        for axis, (grid, value) in enumerate(zip(self._grids, query, strict=True)):
            offset = 0
            if axis == 1:  # L/h: column 0 is the unbounded fluid, the others have a wall
                if h is None:
                    slices.append(slice(0, 1))
                    continue
                grid, offset = grid[1:], 1
            i0, i1, out = _bracket(grid, value)
            outside = outside or out
            slices.append(slice(i0 + offset, i1 + offset + 1))
        value = float(table[tuple(slices)].max())
        return value * (_OUTSIDE_FACTOR if outside else 1.0)

    def outside(self, scene: Scene, wire: Wire) -> str:
        """Why the scene lies outside the measured (L/a, L/h, calL, a0) region; '' inside."""
        h = wire.wall_distance_m
        length = scene.filament.length_m
        query = {
            "L/a": (length / wire.radius_m, self._grids[0]),
            "calL": (scene.dimensionless_length, self._grids[2]),
            "a0": (scene.actuation.amplitude_rad, self._grids[3]),
        }
        if h is not None:
            query["L/h"] = (length / h, self._grids[1][1:])
        reasons = []
        for name, (value, grid) in query.items():
            # Below the smallest a0 the motion is only more linear: its error is that of a0_min.
            low = -math.inf if name == "a0" else grid[0]
            if not low <= value <= grid[-1]:
                reasons.append(
                    f"{name} {value:.3g} outside the measured {grid[0]:g}-{grid[-1]:g} of the "
                    "RFT-vs-SBT map"
                )
        return "; ".join(reasons)

    def rft_error(self, scene: Scene, wire: Wire) -> float:
        """Relative error of RFT's mean force against SBT (conservative look-up).

        SBT's own error estimate at the same points is added: the map's SBT values are
        references only to within it.
        """
        return self._lookup(self._error + self._sbt, scene, wire)


_RFT_MAP: RftErrorMap | None = None


def _rft_map() -> RftErrorMap:
    global _RFT_MAP
    if _RFT_MAP is None:
        _RFT_MAP = RftErrorMap.load()
    return _RFT_MAP


def rft_outside(scene: Scene, wire: Wire) -> str:
    """Why RFT's model error of the scene is not measured by the map ('' when it is)."""
    return _rft_map().outside(scene, wire)


def rft_model_error(scene: Scene, wire: Wire) -> float:
    """RFT's own model error: relative error of its mean force against SBT, from the map.

    Measured with the RFT coefficients of :func:`rft_drag_for` (the near-wall formula or Cox's);
    a scene whose coefficients differ from those (for instance the paper's quoted 6.82 / 3.47 Pa s
    against the formula's 6.79 / 3.39) is looked up at its own calL, a0, L/a and L/h.

    Args:
        scene: The scene (calL, a0, L).
        wire: Viscosity, diameter and wall.

    Returns:
        The relative error (>= 0).

    Raises:
        ModelError: If the committed map is missing or malformed.
    """
    return _rft_map().rft_error(scene, wire)
