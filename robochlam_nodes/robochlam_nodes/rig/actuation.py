"""Base-angle actuation: psi0(t) = a(t) sin(phase(t)), with ramps and Scotch-yoke kinematics.

The generator is a pure function of the explicit times it is given (no clock inside): a node calls
``sample(t)`` from its timer. The phase is the integral of the angular frequency, so changing
the frequency never makes the phase jump; amplitude and frequency changes follow a raised-cosine
ramp ``h(u) = (1 - cos(pi u)) / 2`` (zero slope at both ends). The tail starts from rest and the
paper sees a steady state after about two periods, hence the default ramp of two periods.

The Scotch yoke turns a crank of radius r (angle theta, constant motor speed) into a follower
displacement ``r sin(theta)``; a lever whose slot slides on the follower's pin, pivoted at a
distance l from the follower's line of travel, turns by ``psi = atan(r sin(theta) / l)``. That is
only approximately sinusoidal: it holds odd harmonics 1, 3, 5, ... (``psi(theta)`` is odd and
symmetric about theta = pi/2), the third one ``eps**3 / 12 - eps**5 / 16 + ...`` with
``eps = r / l = tan(a0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from robochlam_nodes.checks import require_finite
from robochlam_nodes.ehd.scene import Actuation
from robochlam_nodes.rig.errors import ActuationLimitError

TWO_PI = 2.0 * math.pi


class ActuationState(IntEnum):
    """Actuator state; the values are the robochlam_msgs/Actuation STATE_* constants."""

    IDLE = 0
    RAMPING = 1
    RUNNING = 2
    STOPPING = 3


@dataclass(frozen=True, slots=True)
class ActuationLimits:
    """Hard limits of the actuator; requests beyond them are rejected with the limit's name.

    Attributes:
        max_amplitude_rad: Largest base-angle amplitude a0 [rad], in (0, pi/2).
        max_angular_frequency_rad_s: Largest omega [rad/s], > 0.
        max_base_rate_rad_s: Largest peak base angular rate a0 omega [rad/s], > 0.
        max_ramp_time_s: Longest ramp [s], > 0.
    """

    max_amplitude_rad: float = 1.0
    max_angular_frequency_rad_s: float = 6.0
    max_base_rate_rad_s: float = 5.0
    max_ramp_time_s: float = 120.0

    def __post_init__(self) -> None:
        a = require_finite("max_amplitude_rad", self.max_amplitude_rad, "rad")
        if not 0.0 < a < math.pi / 2:
            raise ValueError(f"max_amplitude_rad must be in (0, pi/2) rad, got {a}")
        for name, unit in (
            ("max_angular_frequency_rad_s", "rad/s"),
            ("max_base_rate_rad_s", "rad/s"),
            ("max_ramp_time_s", "s"),
        ):
            value = require_finite(name, getattr(self, name), unit)
            if value <= 0.0:
                raise ValueError(f"{name} must be > 0 {unit}, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "max_amplitude_rad", a)

    def check(self, config: ActuationConfig) -> None:
        """Raise if ``config`` exceeds a limit.

        Raises:
            ActuationLimitError: Naming the violated limit, its value and the request.
        """
        if config.amplitude_rad > self.max_amplitude_rad:
            raise ActuationLimitError(
                f"amplitude_rad {config.amplitude_rad:.6g} rad exceeds the limit "
                f"max_amplitude_rad = {self.max_amplitude_rad:.6g} rad"
            )
        if config.angular_frequency_rad_s > self.max_angular_frequency_rad_s:
            raise ActuationLimitError(
                f"angular_frequency_rad_s {config.angular_frequency_rad_s:.6g} rad/s exceeds the "
                f"limit max_angular_frequency_rad_s = {self.max_angular_frequency_rad_s:.6g} rad/s"
            )
        rate = config.amplitude_rad * config.angular_frequency_rad_s
        if rate > self.max_base_rate_rad_s:
            raise ActuationLimitError(
                f"peak base rate amplitude_rad * angular_frequency_rad_s = {rate:.6g} rad/s "
                f"exceeds the limit max_base_rate_rad_s = {self.max_base_rate_rad_s:.6g} rad/s"
            )
        if config.ramp_duration_s > self.max_ramp_time_s:
            raise ActuationLimitError(
                f"ramp_time_s {config.ramp_duration_s:.6g} s exceeds the limit "
                f"max_ramp_time_s = {self.max_ramp_time_s:.6g} s"
            )


@dataclass(frozen=True, slots=True)
class ActuationConfig:
    """Target actuation psi0(t) = amplitude sin(omega t + phase).

    Attributes:
        amplitude_rad: a0 [rad], in [0, pi/2).
        angular_frequency_rad_s: omega [rad/s], > 0.
        phase_rad: Phase offset at start [rad], finite.
        ramp_time_s: Ramp duration [s], >= 0; None means two periods, 2 * 2 pi / omega (the
            paper's settling time from rest).
    """

    amplitude_rad: float
    angular_frequency_rad_s: float
    phase_rad: float = 0.0
    ramp_time_s: float | None = None

    def __post_init__(self) -> None:
        a = require_finite("amplitude_rad", self.amplitude_rad, "rad")
        if not 0.0 <= a < math.pi / 2:
            raise ValueError(f"amplitude_rad must be in [0, pi/2) rad, got {a}")
        w = require_finite("angular_frequency_rad_s", self.angular_frequency_rad_s, "rad/s")
        if w <= 0.0:
            raise ValueError(f"angular_frequency_rad_s must be > 0 rad/s, got {w}")
        phase = require_finite("phase_rad", self.phase_rad, "rad")
        ramp = 2.0 * TWO_PI / w if self.ramp_time_s is None else self.ramp_time_s
        ramp = require_finite("ramp_time_s", ramp, "s")
        if ramp < 0.0:
            raise ValueError(f"ramp_time_s must be >= 0 s, got {ramp}")
        object.__setattr__(self, "amplitude_rad", a)
        object.__setattr__(self, "angular_frequency_rad_s", w)
        object.__setattr__(self, "phase_rad", phase)
        object.__setattr__(self, "ramp_time_s", ramp)

    @property
    def period_s(self) -> float:
        """Actuation period 2 pi / omega [s]."""
        return TWO_PI / self.angular_frequency_rad_s

    @property
    def ramp_duration_s(self) -> float:
        """The ramp duration [s] (``ramp_time_s`` with the two-period default resolved)."""
        if self.ramp_time_s is None:
            return 2.0 * self.period_s
        return float(self.ramp_time_s)


@dataclass(frozen=True, slots=True)
class ActuationSample:
    """The actuation at one instant (the fields of robochlam_msgs/Actuation).

    Attributes:
        t_s: Time [s] (the caller's clock).
        base_angle_rad: psi0(t) applied [rad], tail_base about z.
        base_rate_rad_s: d psi0 / dt [rad/s].
        phase_rad: Actuation phase, wrapped to [0, 2 pi) [rad].
        amplitude_rad: Target amplitude a0 [rad].
        effective_amplitude_rad: Amplitude applied now, ramp included [rad].
        angular_frequency_rad_s: Angular frequency applied now [rad/s].
        state: Actuator state.
        cycle: Whole periods completed since the last start.
        harmonic_amplitudes_rad: |psi_k| of the base angle at k omega, k = 1..n [rad].
    """

    t_s: float
    base_angle_rad: float
    base_rate_rad_s: float
    phase_rad: float
    amplitude_rad: float
    effective_amplitude_rad: float
    angular_frequency_rad_s: float
    state: ActuationState
    cycle: int
    harmonic_amplitudes_rad: tuple[float, ...]


def _ramp(u: float) -> float:
    return 0.5 * (1.0 - math.cos(math.pi * u))


def _ramp_slope(u: float) -> float:
    return 0.5 * math.pi * math.sin(math.pi * u)


def _ramp_integral(u: float) -> float:
    return 0.5 * (u - math.sin(math.pi * u) / math.pi)


@dataclass(frozen=True, slots=True)
class _Segment:
    """Actuation from t0_s on: amplitude and omega ramp from *_0 to *_1 over ramp_s."""

    t0_s: float
    phase0: float  # unwrapped, rad
    omega0: float
    omega1: float
    amp0: float
    amp1: float
    ramp_s: float
    stopping: bool


class ActuationGenerator:
    """The commanded base angle as a function of the caller's time.

    ``start``, ``stop`` and ``set`` take effect at the time passed; ``sample(t)`` evaluates the
    actuation analytically at any time not earlier than the last command.

    Args:
        config: Initial target actuation (checked against ``limits``).
        limits: Actuator limits.
        exact_yoke: When True, the base angle follows the exact Scotch-yoke + lever law
            ``atan(tan(a) sin(phase))`` (a constant-speed crank, lever geometry realising the
            amplitude a) instead of ``a sin(phase)``.
        n_harmonics: Number of harmonic amplitudes reported in each sample.
    """

    def __init__(
        self,
        config: ActuationConfig,
        limits: ActuationLimits | None = None,
        *,
        exact_yoke: bool = False,
        n_harmonics: int = 5,
    ) -> None:
        self._limits = limits if limits is not None else ActuationLimits()
        self._limits.check(config)
        if n_harmonics < 1:
            raise ValueError(f"n_harmonics must be >= 1, got {n_harmonics}")
        self._config = config
        self._exact_yoke = exact_yoke
        self._n_harmonics = int(n_harmonics)
        self._seg = _Segment(0.0, config.phase_rad, config.angular_frequency_rad_s,
                             config.angular_frequency_rad_s, 0.0, 0.0, 0.0, stopping=True)
        self._start_phase = config.phase_rad
        self._harmonics_cache: tuple[float, tuple[float, ...]] = (-1.0, ())

    @property
    def config(self) -> ActuationConfig:
        """The current target actuation."""
        return self._config

    @property
    def limits(self) -> ActuationLimits:
        """The actuator limits."""
        return self._limits

    @property
    def n_harmonics(self) -> int:
        """Number of harmonic amplitudes in each sample."""
        return self._n_harmonics

    def _check_time(self, t_s: float) -> float:
        t = require_finite("t_s", t_s, "s")
        if t < self._seg.t0_s:
            raise ValueError(
                f"t_s must not precede the last command at {self._seg.t0_s} s, got {t}"
            )
        return t

    def _evaluate(self, t: float) -> tuple[float, float, float, float]:
        """(unwrapped phase, omega, amplitude, d amplitude / dt) at time t."""
        seg = self._seg
        tau = t - seg.t0_s
        d_omega = seg.omega1 - seg.omega0
        d_amp = seg.amp1 - seg.amp0
        if seg.ramp_s > 0.0 and tau < seg.ramp_s:
            u = tau / seg.ramp_s
            phase = seg.phase0 + seg.omega0 * tau + d_omega * seg.ramp_s * _ramp_integral(u)
            omega = seg.omega0 + d_omega * _ramp(u)
            amp = seg.amp0 + d_amp * _ramp(u)
            amp_rate = d_amp * _ramp_slope(u) / seg.ramp_s
            return phase, omega, amp, amp_rate
        phase = seg.phase0 + seg.omega0 * seg.ramp_s + 0.5 * d_omega * seg.ramp_s
        if seg.stopping:
            # The crank halts once the amplitude reaches zero: the phase freezes there.
            return phase, seg.omega1, seg.amp1, 0.0
        return phase + seg.omega1 * (tau - seg.ramp_s), seg.omega1, seg.amp1, 0.0

    def state_at(self, t_s: float) -> ActuationState:
        """The actuator state at ``t_s``."""
        return self._state(self._check_time(t_s))

    def _state(self, t: float) -> ActuationState:
        """The actuator state at a checked time ``t``."""
        seg = self._seg
        in_ramp = seg.ramp_s > 0.0 and t - seg.t0_s < seg.ramp_s and seg.amp0 != seg.amp1
        if seg.stopping:
            return ActuationState.STOPPING if in_ramp else ActuationState.IDLE
        return ActuationState.RAMPING if in_ramp else ActuationState.RUNNING

    def _begin(self, t: float, amp1: float, omega1: float, ramp_s: float, stopping: bool) -> None:
        phase, omega, amp, _ = self._evaluate(t)
        self._seg = _Segment(t, phase, omega, omega1, amp, amp1, ramp_s, stopping)

    def start(self, t_s: float) -> None:
        """Start (from rest) or resume (while stopping) at ``t_s``; no effect while running.

        From IDLE the phase restarts at the configured phase offset and the cycle count at 0;
        the amplitude ramps up from zero over the configured ramp time.
        """
        t = self._check_time(t_s)
        state = self.state_at(t)
        cfg = self._config
        if state == ActuationState.IDLE:
            self._seg = _Segment(t, cfg.phase_rad, cfg.angular_frequency_rad_s,
                                 cfg.angular_frequency_rad_s, 0.0, 0.0, 0.0, stopping=False)
            self._start_phase = cfg.phase_rad
        if state in (ActuationState.IDLE, ActuationState.STOPPING):
            self._begin(t, cfg.amplitude_rad, cfg.angular_frequency_rad_s, cfg.ramp_duration_s,
                        False)

    def stop(self, t_s: float, ramp_time_s: float | None = None) -> None:
        """Ramp the amplitude down to zero from ``t_s``, then go IDLE (the phase freezes).

        Args:
            t_s: Time of the command [s].
            ramp_time_s: Ramp-down duration [s]; None uses the configured ramp time.
        """
        t = self._check_time(t_s)
        if self.state_at(t) in (ActuationState.IDLE, ActuationState.STOPPING):
            return
        ramp = self._config.ramp_duration_s if ramp_time_s is None else float(ramp_time_s)
        if not (math.isfinite(ramp) and 0.0 <= ramp <= self._limits.max_ramp_time_s):
            raise ValueError(
                f"ramp_time_s must be in [0, {self._limits.max_ramp_time_s}] s, got {ramp}"
            )
        _, omega, _, _ = self._evaluate(t)
        self._begin(t, 0.0, omega, ramp, True)

    def set(
        self,
        amplitude_rad: float,
        angular_frequency_rad_s: float,
        ramp_time_s: float | None,
        t_s: float,
    ) -> ActuationConfig:
        """Change the target actuation at ``t_s``, smoothly if running.

        The phase stays continuous (it integrates omega); amplitude and omega ramp from their
        current values to the targets over ``ramp_time_s``. While idle or stopping only the
        target changes (it applies at the next start).

        Args:
            amplitude_rad: Target a0 [rad].
            angular_frequency_rad_s: Target omega [rad/s].
            ramp_time_s: Ramp duration [s]; None keeps two periods of the new frequency.
            t_s: Time of the command [s].

        Returns:
            The new configuration.

        Raises:
            ValueError: For an invalid value (names the field).
            ActuationLimitError: For a value beyond a limit (names the limit); the previous
                configuration stays.
        """
        t = self._check_time(t_s)
        config = ActuationConfig(amplitude_rad, angular_frequency_rad_s,
                                 self._config.phase_rad, ramp_time_s)
        self._limits.check(config)
        self._config = config
        if self.state_at(t) in (ActuationState.RAMPING, ActuationState.RUNNING):
            self._begin(t, config.amplitude_rad, config.angular_frequency_rad_s,
                        config.ramp_duration_s, False)
        return config

    def _harmonics(self, amplitude: float) -> tuple[float, ...]:
        if not self._exact_yoke:
            return (amplitude,) + (0.0,) * (self._n_harmonics - 1)
        if self._harmonics_cache[0] != amplitude:
            values = yoke_harmonics(amplitude, self._n_harmonics) if amplitude > 0.0 else (
                np.zeros(self._n_harmonics))
            self._harmonics_cache = (amplitude, tuple(float(v) for v in values))
        return self._harmonics_cache[1]

    def sample(self, t_s: float) -> ActuationSample:
        """The actuation at ``t_s`` (not earlier than the last command).

        Returns:
            The sample; the base angle is ``a(t) sin(phase(t))`` (or the exact yoke law), and
            its rate includes the amplitude ramp.
        """
        t = self._check_time(t_s)
        phase, omega, amp, amp_rate = self._evaluate(t)
        state = self._state(t)
        s, c = math.sin(phase), math.cos(phase)
        moving = state != ActuationState.IDLE
        if self._exact_yoke:
            eps = math.tan(amp)
            eps_rate = amp_rate * (1.0 + eps * eps)
            angle = math.atan(eps * s)
            rate = (eps_rate * s + eps * c * omega) / (1.0 + (eps * s) ** 2) if moving else 0.0
        else:
            angle = amp * s
            rate = amp_rate * s + amp * omega * c if moving else 0.0
        cycles = max(0, math.floor((phase - self._start_phase) / TWO_PI + 1e-12))
        return ActuationSample(
            t_s=t,
            base_angle_rad=angle,
            base_rate_rad_s=rate,
            phase_rad=phase % TWO_PI,
            amplitude_rad=self._config.amplitude_rad,
            effective_amplitude_rad=amp,
            angular_frequency_rad_s=omega if moving else 0.0,
            state=state,
            cycle=int(cycles),
            harmonic_amplitudes_rad=self._harmonics(amp),
        )


@dataclass(frozen=True, slots=True)
class ScotchYokeLever:
    """A Scotch yoke (crank radius r) driving a slotted lever pivoted at distance l.

    The follower moves by ``r sin(theta)``; the lever angle is ``psi = atan(r sin(theta) / l)``.

    Attributes:
        crank_radius_m: Crank radius r [m], > 0.
        lever_length_m: Distance l from the lever pivot to the follower's line of travel [m], > 0.
    """

    crank_radius_m: float
    lever_length_m: float

    def __post_init__(self) -> None:
        for name in ("crank_radius_m", "lever_length_m"):
            value = require_finite(name, getattr(self, name), "m")
            if value <= 0.0:
                raise ValueError(f"{name} must be > 0 m, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def for_amplitude(cls, amplitude_rad: float, lever_length_m: float) -> ScotchYokeLever:
        """The mechanism whose lever swings by ``amplitude_rad`` (r = l tan a0)."""
        return cls(crank_radius_for_amplitude(amplitude_rad, lever_length_m), lever_length_m)

    @property
    def amplitude_rad(self) -> float:
        """Peak lever angle atan(r / l) [rad]."""
        return math.atan2(self.crank_radius_m, self.lever_length_m)

    def angle(self, crank_angle_rad: np.ndarray | float) -> np.ndarray:
        """Lever (base) angle psi = atan(r sin(theta) / l) [rad] for crank angles theta [rad]."""
        theta = np.asarray(crank_angle_rad, dtype=float)
        return np.arctan2(self.crank_radius_m * np.sin(theta), self.lever_length_m)

    def rate(
        self, crank_angle_rad: np.ndarray | float, crank_rate_rad_s: np.ndarray | float
    ) -> np.ndarray:
        """Lever rate d psi / dt = r l cos(theta) theta' / (l^2 + r^2 sin^2 theta) [rad/s]."""
        theta = np.asarray(crank_angle_rad, dtype=float)
        r, ell = self.crank_radius_m, self.lever_length_m
        return r * ell * np.cos(theta) * np.asarray(crank_rate_rad_s, dtype=float) / (
            ell**2 + (r * np.sin(theta)) ** 2
        )

    def harmonics(self, n_harmonics: int = 5) -> np.ndarray:
        """Amplitudes |psi_k| [rad] of the lever angle at k times the crank rate, k = 1..n."""
        return yoke_harmonics(self.amplitude_rad, n_harmonics)


def crank_radius_for_amplitude(amplitude_rad: float, lever_length_m: float) -> float:
    """Crank radius r = l tan(a0) [m] that swings the lever by a0.

    Args:
        amplitude_rad: Target lever amplitude a0 [rad], in (0, pi/2).
        lever_length_m: Lever pivot to follower distance l [m], > 0.
    """
    a = require_finite("amplitude_rad", amplitude_rad, "rad")
    if not 0.0 < a < math.pi / 2:
        raise ValueError(f"amplitude_rad must be in (0, pi/2) rad, got {a}")
    ell = require_finite("lever_length_m", lever_length_m, "m")
    if ell <= 0.0:
        raise ValueError(f"lever_length_m must be > 0 m, got {ell}")
    return ell * math.tan(a)


def yoke_harmonics(amplitude_rad: float, n_harmonics: int = 5) -> np.ndarray:
    """Harmonic amplitudes of psi(theta) = atan(tan(a0) sin(theta)) over one crank turn.

    From the series of :meth:`robochlam_nodes.ehd.scene.Actuation.scotch_yoke` (odd k: 2 q^k / k,
    q = tan(a0 / 2); even k: 0), the one place the yoke's Fourier series is written.

    Args:
        amplitude_rad: Lever amplitude a0 [rad], in (0, pi/2).
        n_harmonics: Number of harmonics k = 1..n returned, >= 1.

    Returns:
        Array (n_harmonics,) of |psi_k| [rad]; the even harmonics are 0.
    """
    a = require_finite("amplitude_rad", amplitude_rad, "rad")
    if not 0.0 < a < math.pi / 2:
        raise ValueError(f"amplitude_rad must be in (0, pi/2) rad, got {a}")
    if n_harmonics < 1:
        raise ValueError(f"need n_harmonics >= 1, got {n_harmonics}")
    series = Actuation.scotch_yoke(a, 1.0, n_odd=(n_harmonics + 1) // 2).harmonics()
    out = np.zeros(n_harmonics)
    for k, h in series:
        out[k - 1] = h
    return out

