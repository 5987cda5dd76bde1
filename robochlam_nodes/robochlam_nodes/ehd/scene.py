"""Scene records: filament, drag coefficients, actuation, and the paper scene.

All quantities are SI. The frames are those of docs/formats.md: ``tail_base`` has its origin at the
tail's base and x along the undeflected tail.

Dimensionless groups (as in the paper; its eq. 8 for calF):

* penetration length ``l_w = (A / (omega xi_perp))**(1/4)`` [m],
* dimensionless length ``calL = L / l_w = L (omega xi_perp / A)**(1/4)``,
* force scale ``a0**2 l_w**2 (xi_perp - xi_par) omega`` [N], so that ``calF = <F> / scale``.

Anisotropy: resistive-force theory of a slender filament gives ``xi_par < xi_perp`` (about
``xi_perp / 2``). A :class:`Drag` with ``xi_par >= xi_perp`` is not rejected outright, because
corrected coefficients for unusual geometries may do that, but the caller must state it with
``Drag(..., allow_xi_par_ge_xi_perp=True)``; without the flag it is a ``ValueError``. With
``xi_par == xi_perp`` the thrust vanishes and ``calF`` is undefined
(:meth:`Scene.dimensionless_force` raises :class:`~robochlam_nodes.ehd.errors.ModelError`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robochlam_nodes.checks import require_finite, require_positive
from robochlam_nodes.ehd.errors import ModelError

# Cox (1970) slender-body constants for a straight cylinder, as quoted by Brennen & Winet (1977):
# xi_perp = 4 pi mu / (ln(L/a) + 0.193), xi_par = 2 pi mu / (ln(L/a) - 0.807).
_COX_PERP = 0.193
_COX_PAR = -0.807
# Smallest slenderness L/a accepted by the free-space formula (slender-body theory needs L >> a).
_MIN_SLENDERNESS = 10.0


@dataclass(frozen=True, slots=True)
class Filament:
    """An inextensible elastic filament (the tail).

    Attributes:
        length_m: Tail length L [m], finite and > 0.
        stiffness_n_m2: Bending stiffness A = E I [N m^2], finite and > 0.
    """

    length_m: float
    stiffness_n_m2: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", require_positive("length_m", self.length_m, "m"))
        object.__setattr__(
            self,
            "stiffness_n_m2",
            require_positive("stiffness_n_m2", self.stiffness_n_m2, "N m^2"),
        )

    @classmethod
    def from_youngs_modulus(
        cls, length_m: float, youngs_modulus_pa: float, diameter_m: float
    ) -> Filament:
        """Build a filament of circular cross-section: A = E pi d^4 / 64.

        Args:
            length_m: Tail length [m].
            youngs_modulus_pa: Young's modulus E [Pa] (steel: about 2e11).
            diameter_m: Wire diameter d [m].

        Returns:
            The filament; a 0.5 mm steel wire gives A = 6.1e-4 N m^2 as in the paper.
        """
        e = require_positive("youngs_modulus_pa", youngs_modulus_pa, "Pa")
        d = require_positive("diameter_m", diameter_m, "m")
        return cls(length_m=length_m, stiffness_n_m2=e * math.pi * d**4 / 64.0)


@dataclass(frozen=True, slots=True)
class Drag:
    """Resistive-force-theory drag coefficients per unit length (paper eq. 1).

    The drag force per unit length is ``f_d = -[xi_perp n n + xi_par t t] . r_t``.

    Attributes:
        xi_perp_pa_s: Normal drag coefficient [Pa s = N s / m^2], finite and > 0.
        xi_par_pa_s: Tangential drag coefficient [Pa s], finite, > 0 and < xi_perp_pa_s
            unless ``allow_xi_par_ge_xi_perp`` is set.
        allow_xi_par_ge_xi_perp: States deliberately that ``xi_par >= xi_perp`` is meant
            (no thrust or reversed thrust); False rejects such coefficients.
    """

    xi_perp_pa_s: float
    xi_par_pa_s: float
    allow_xi_par_ge_xi_perp: bool = False

    def __post_init__(self) -> None:
        perp = require_positive("xi_perp_pa_s", self.xi_perp_pa_s, "Pa s")
        par = require_positive("xi_par_pa_s", self.xi_par_pa_s, "Pa s")
        if par >= perp and not self.allow_xi_par_ge_xi_perp:
            raise ValueError(
                f"xi_par_pa_s must be < xi_perp_pa_s = {perp} Pa s for a slender filament, got "
                f"{par}; pass allow_xi_par_ge_xi_perp=True to state that this is intended"
            )
        object.__setattr__(self, "xi_perp_pa_s", perp)
        object.__setattr__(self, "xi_par_pa_s", par)

    @property
    def difference_pa_s(self) -> float:
        """Drag difference xi_perp - xi_par [Pa s] (sets the thrust, paper eqs. 7-8)."""
        return self.xi_perp_pa_s - self.xi_par_pa_s

    @classmethod
    def free_space(cls, viscosity_pa_s: float, diameter_m: float, length_m: float) -> Drag:
        """Free-space slender-cylinder coefficients of Cox (1970).

        ``xi_perp = 4 pi mu / (ln(L/a) + 0.193)``, ``xi_par = 2 pi mu / (ln(L/a) - 0.807)``
        with a = diameter / 2 the wire radius (R. G. Cox, J. Fluid Mech. 44, 791, 1970; as quoted
        by Brennen & Winet, Ann. Rev. Fluid Mech. 9, 339, 1977).

        Args:
            viscosity_pa_s: Fluid viscosity mu [Pa s].
            diameter_m: Wire diameter [m].
            length_m: Tail length L [m]; L / a must be >= 10 (slender body).

        Returns:
            The drag coefficients; for the paper's wire (0.5 mm, 0.20 m, 3.18 Pa s) their
            difference is 2.41 Pa s, about 40 % below the wall-corrected 3.35 Pa s.
        """
        mu = require_positive("viscosity_pa_s", viscosity_pa_s, "Pa s")
        a = require_positive("diameter_m", diameter_m, "m") / 2.0
        length = require_positive("length_m", length_m, "m")
        if length / a < _MIN_SLENDERNESS:
            raise ValueError(
                f"length_m / (diameter_m / 2) must be >= {_MIN_SLENDERNESS} for slender-body "
                f"drag, got {length / a}"
            )
        log = math.log(length / a)
        return cls(
            xi_perp_pa_s=4.0 * math.pi * mu / (log + _COX_PERP),
            xi_par_pa_s=2.0 * math.pi * mu / (log + _COX_PAR),
        )

    @classmethod
    def near_wall(cls, viscosity_pa_s: float, diameter_m: float, wall_distance_m: float) -> Drag:
        """Coefficients for motion parallel to a plane wall at distance h (a << h << L).

        ``xi_perp = 4 pi mu / ln(2 h / a)``, ``xi_par = xi_perp / 2``, a = diameter / 2: the
        h << L limit of De Mestre & Russel (J. Eng. Math. 9, 81, 1975), the form used by Katz,
        Blake & Paveri-Fontana (J. Fluid Mech. 72, 529, 1975). With the paper's wire (0.5 mm,
        3.18 Pa s) and h = 4.5 cm it gives xi_perp = 6.79 Pa s, xi_par = 3.39 Pa s
        (difference 3.39 Pa s vs the paper's 3.35) and calL = 1.73 / 2.20 / 3.11.

        Validity: a << h << L. At h comparable to L (h = 20 cm for a 20 cm tail, L/h = 1) or
        h within ten radii it is used outside that range; the RFT-vs-SBT map
        (``bench/rft_vs_sbt.py``, columns L/h = 1 to 40) measures what that costs against the
        non-local rung, and ``auto`` given the wire counts it.

        Args:
            viscosity_pa_s: Fluid viscosity mu [Pa s].
            diameter_m: Wire diameter [m].
            wall_distance_m: Distance h from the filament axis to the wall [m], > a.

        Returns:
            The wall-corrected drag coefficients.
        """
        mu = require_positive("viscosity_pa_s", viscosity_pa_s, "Pa s")
        a = require_positive("diameter_m", diameter_m, "m") / 2.0
        h = require_positive("wall_distance_m", wall_distance_m, "m")
        if h <= a:
            raise ValueError(
                f"wall_distance_m must be > the wire radius {a} m, got {h}"
            )
        xi_perp = 4.0 * math.pi * mu / math.log(2.0 * h / a)
        return cls(xi_perp_pa_s=xi_perp, xi_par_pa_s=xi_perp / 2.0)


@dataclass(frozen=True, slots=True)
class Actuation:
    """Angular actuation of the base: psi(0, t) = a0 sin(theta) + sum_j h_j sin((2j + 3) theta).

    theta = omega t + phase is the actuation phase. A pure sinusoid (the paper's actuation) has
    no ``odd_harmonics_rad``; a mechanism that is not one (the Scotch yoke and lever of the
    serial drive, :meth:`scotch_yoke`) adds its odd harmonics 3, 5, ... in sine phase. A base
    angle with the half-period antisymmetry psi(theta + pi) = -psi(theta) has only odd ones.

    Attributes:
        amplitude_rad: a0, the fundamental's amplitude [rad], finite, in (0, pi]; the scales of
            the paper (force scale, calF) use it.
        angular_frequency_rad_s: omega [rad/s], finite and > 0.
        phase_rad: Phase offset [rad], finite.
        odd_harmonics_rad: h_j, amplitudes of sin(3 theta), sin(5 theta), ... [rad], finite,
            each |h_j| < a0; empty for a sinusoid.
    """

    amplitude_rad: float
    angular_frequency_rad_s: float
    phase_rad: float = 0.0
    odd_harmonics_rad: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        a0 = require_positive("amplitude_rad", self.amplitude_rad, "rad")
        if a0 > math.pi:
            raise ValueError(f"amplitude_rad must be in (0, pi] rad, got {a0}")
        object.__setattr__(self, "amplitude_rad", a0)
        object.__setattr__(
            self,
            "angular_frequency_rad_s",
            require_positive("angular_frequency_rad_s", self.angular_frequency_rad_s, "rad/s"),
        )
        object.__setattr__(self, "phase_rad", require_finite("phase_rad", self.phase_rad, "rad"))
        harmonics = tuple(
            require_finite(f"odd_harmonics_rad[{j}]", h, "rad")
            for j, h in enumerate(self.odd_harmonics_rad)
        )
        for j, h in enumerate(harmonics):
            if abs(h) >= a0:
                raise ValueError(
                    f"odd_harmonics_rad[{j}] (sin {2 * j + 3} theta) must be smaller than the "
                    f"fundamental {a0} rad, got {h}"
                )
        while harmonics and harmonics[-1] == 0.0:
            harmonics = harmonics[:-1]
        object.__setattr__(self, "odd_harmonics_rad", harmonics)

    @classmethod
    def scotch_yoke(
        cls, peak_rad: float, angular_frequency_rad_s: float, phase_rad: float = 0.0,
        n_odd: int | None = None,
    ) -> Actuation:
        """The lever of a Scotch yoke, psi = atan(tan(a) sin theta), as its Fourier series.

        atan(tan(a) sin theta) = 2 sum_{n>=0} q^(2n+1) / (2n+1) sin((2n+1) theta) with
        q = tan(a / 2), so the fundamental is 2 tan(a / 2) (larger than the peak a). The series
        is truncated after ``n_odd`` terms, by default where the next term is below 1e-10 rad
        (7 terms at a = 0.435 rad: 2e-11 rad from the exact law).

        Args:
            peak_rad: Peak lever angle a [rad], in (0, pi/2).
            angular_frequency_rad_s: Crank rate omega [rad/s].
            phase_rad: Phase offset [rad].
            n_odd: Odd harmonics kept, fundamental included (>= 1); None: to 1e-10 rad.
        """
        a = require_positive("peak_rad", peak_rad, "rad")
        if not a < math.pi / 2:
            raise ValueError(f"peak_rad must be in (0, pi/2) rad, got {a}")
        if n_odd is not None and n_odd < 1:
            raise ValueError(f"n_odd must be >= 1, got {n_odd}")
        q = math.tan(0.5 * a)
        terms = [2.0 * q]
        while len(terms) < (n_odd if n_odd is not None else 200):
            n = len(terms)
            term = 2.0 * q ** (2 * n + 1) / (2 * n + 1)
            if n_odd is None and term < 1e-10:
                break
            terms.append(term)
        return cls(terms[0], angular_frequency_rad_s, phase_rad, tuple(terms[1:]))

    @classmethod
    def reported(
        cls,
        amplitude_rad: float,
        angular_frequency_rad_s: float,
        harmonic_amplitudes_rad: Sequence[float] = (),
        effective_amplitude_rad: float | None = None,
        floor: float = 1e-6,
    ) -> Actuation:
        """The actuation an actuator reports (robochlam_msgs/Actuation), at its target amplitude.

        Args:
            amplitude_rad: Target amplitude a [rad] (the yoke's peak).
            angular_frequency_rad_s: omega [rad/s].
            harmonic_amplitudes_rad: |psi_k| at k omega, k = 1..n [rad], in sine phase (the
                actuator's law: a sinusoid or the Scotch yoke), at ``effective_amplitude_rad``;
                empty: a sinusoid.
            effective_amplitude_rad: The amplitude the harmonics were taken at (None: the
                target); the waveform is scaled to the target.
            floor: Odd harmonics below this fraction of the fundamental are left out.
        """
        h = [float(v) for v in harmonic_amplitudes_rad]
        if not h or not all(math.isfinite(v) and v >= 0.0 for v in h) or h[0] <= 0.0:
            return cls(amplitude_rad, angular_frequency_rad_s)
        effective = amplitude_rad if effective_amplitude_rad is None else effective_amplitude_rad
        scale = float(amplitude_rad) / require_positive("effective_amplitude_rad", effective, "rad")
        odd = [v * scale for v in h[2::2]]
        while odd and odd[-1] < floor * h[0] * scale:
            odd.pop()
        return cls(h[0] * scale, angular_frequency_rad_s, 0.0, tuple(odd))

    @property
    def is_sinusoidal(self) -> bool:
        """True when the base angle is a0 sin(theta) alone."""
        return not self.odd_harmonics_rad

    def harmonics(self) -> tuple[tuple[int, float], ...]:
        """(k, amplitude [rad]) of every sine term of the base angle, the fundamental first."""
        terms = [(1, self.amplitude_rad)]
        terms += [(2 * j + 3, h) for j, h in enumerate(self.odd_harmonics_rad) if h != 0.0]
        return tuple(terms)

    def base_angle(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """psi(0) [rad] at actuation phases ``theta_rad`` (omega t + phase)."""
        theta = np.asarray(theta_rad, dtype=float)
        return sum((h * np.sin(k * theta) for k, h in self.harmonics()), np.zeros_like(theta))

    @property
    def period_s(self) -> float:
        """Actuation period 2 pi / omega [s]."""
        return 2.0 * math.pi / self.angular_frequency_rad_s


@dataclass(frozen=True, slots=True)
class Scene:
    """One filament in one fluid under one actuation (everything the model needs)."""

    filament: Filament
    drag: Drag
    actuation: Actuation

    def __post_init__(self) -> None:
        for name, kind in (("filament", Filament), ("drag", Drag), ("actuation", Actuation)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    @property
    def penetration_length_m(self) -> float:
        """Elastohydrodynamic penetration length l_w = (A / (omega xi_perp))**(1/4) [m]."""
        return (
            self.filament.stiffness_n_m2
            / (self.actuation.angular_frequency_rad_s * self.drag.xi_perp_pa_s)
        ) ** 0.25

    @property
    def dimensionless_length(self) -> float:
        """Dimensionless length calL = L / l_w = L (omega xi_perp / A)**(1/4) (as in the paper)."""
        return self.filament.length_m / self.penetration_length_m

    @property
    def force_scale_n(self) -> float:
        """Force scale a0^2 l_w^2 (xi_perp - xi_par) omega [N] of paper eq. 8."""
        return (
            self.actuation.amplitude_rad**2
            * self.penetration_length_m**2
            * self.drag.difference_pa_s
            * self.actuation.angular_frequency_rad_s
        )

    def dimensionless_force(self, mean_force_n: float) -> float:
        """Mean force made dimensionless, calF = <F> / (a0^2 l_w^2 (xi_perp - xi_par) omega), eq. 8.

        Args:
            mean_force_n: Period-mean thrust [N].

        Returns:
            The dimensionless mean force.

        Raises:
            ModelError: If xi_perp == xi_par (the scale vanishes and calF is undefined).
        """
        scale = self.force_scale_n
        if scale == 0.0:
            raise ModelError("calF is undefined for isotropic drag (xi_perp == xi_par)")
        return float(mean_force_n) / scale

    def with_actuation(
        self,
        amplitude_rad: float | None = None,
        angular_frequency_rad_s: float | None = None,
        phase_rad: float | None = None,
    ) -> Scene:
        """A copy with some actuation fields replaced (None keeps the current value).

        A new amplitude scales the odd harmonics with it (the base angle keeps its waveform).
        """
        changes: dict[str, Any] = {}
        if amplitude_rad is not None:
            changes["amplitude_rad"] = amplitude_rad
            ratio = float(amplitude_rad) / self.actuation.amplitude_rad
            changes["odd_harmonics_rad"] = tuple(
                h * ratio for h in self.actuation.odd_harmonics_rad)
        if angular_frequency_rad_s is not None:
            changes["angular_frequency_rad_s"] = angular_frequency_rad_s
        if phase_rad is not None:
            changes["phase_rad"] = phase_rad
        return dataclasses.replace(self, actuation=dataclasses.replace(self.actuation, **changes))

    def at_dimensionless_length(
        self, dimensionless_length: float, amplitude_rad: float | None = None
    ) -> Scene:
        """A copy driven at the omega that gives calL, omega = calL^4 A / (xi_perp L^4) [rad/s].

        Args:
            dimensionless_length: calL (> 0).
            amplitude_rad: a0 [rad]; None keeps the current one.
        """
        omega = omega_for_dimensionless_length(dimensionless_length, self.filament, self.drag)
        return self.with_actuation(amplitude_rad=amplitude_rad, angular_frequency_rad_s=omega)


def omega_for_dimensionless_length(
    dimensionless_length: float, filament: Filament, drag: Drag
) -> float:
    """Angular frequency giving a target calL = L (omega xi_perp / A)^(1/4) [rad/s].

    omega = A calL^4 / (xi_perp L^4) (paper, the definition after eq. 6).
    """
    cal_l = require_finite("dimensionless_length", dimensionless_length, "")
    if cal_l <= 0.0:
        raise ValueError(f"dimensionless_length must be > 0, got {cal_l}")
    return filament.stiffness_n_m2 * cal_l**4 / (drag.xi_perp_pa_s * filament.length_m**4)


# Paper scene (Yu, Lauga & Hosoi 2006, Fig. 3): xi_perp = 6.82 Pa s reproduces the quoted
# calL = 1.73 / 2.20 / 3.11 at omega = 0.50 / 1.31 / 5.24 rad/s to two decimals; xi_par is then
# chosen so that xi_perp - xi_par = 3.35 Pa s exactly (xi_par / xi_perp = 0.509). The strict
# near-wall ratio xi_par = xi_perp / 2 with the quoted 3.35 would need xi_perp = 6.70, which gives
# calL = 1.72 / 2.19 / 3.10 instead.
PAPER_LENGTH_M = 0.20
PAPER_STIFFNESS_N_M2 = 6.1e-4
PAPER_XI_PERP_PA_S = 6.82
PAPER_XI_PAR_PA_S = PAPER_XI_PERP_PA_S - 3.35
PAPER_VISCOSITY_PA_S = 3.18
PAPER_DIAMETER_M = 0.5e-3
PAPER_WALL_DISTANCE_M = 0.045


def paper_scene(angular_frequency_rad_s: float = 1.31, amplitude_rad: float = 0.435) -> Scene:
    """The paper's 20 cm, 0.5 mm tail (Fig. 3): L = 0.20 m, A = 6.1e-4 N m^2.

    Drag: xi_perp = 6.82 Pa s, xi_par = 3.47 Pa s (difference 3.35 Pa s as quoted), which gives
    calL = 1.73, 2.20, 3.11 at omega = 0.50, 1.31, 5.24 rad/s.

    Args:
        angular_frequency_rad_s: omega [rad/s].
        amplitude_rad: a0 [rad] (the paper also uses 0.814).

    Returns:
        The scene.
    """
    return Scene(
        filament=Filament(PAPER_LENGTH_M, PAPER_STIFFNESS_N_M2),
        drag=Drag(PAPER_XI_PERP_PA_S, PAPER_XI_PAR_PA_S),
        actuation=Actuation(amplitude_rad, angular_frequency_rad_s),
    )
