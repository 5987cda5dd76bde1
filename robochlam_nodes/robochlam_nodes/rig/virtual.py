"""The virtual rig: a simulated tail, strain gauge and camera driven by the commanded angle.

The tail is integrated with the project's nonlinear model
(:class:`robochlam_nodes.ehd.nonlinear.NonlinearTail`, paper eqs. 5-6) in a *true* scene that
may differ from the model node's nominal one (by default 3 % stiffer), so residuals are not
trivially zero. Its resolution is finer than the model node's: 25 Chebyshev collocation nodes
(the stepping solver's own default, resolving calL <= 4 to about 1e-4 of the force) and steps of
at most 5 ms, i.e. several hundred steps per period where the periodic model uses tens.

Strain gauge: the cantilever turns thrust into bridge voltage,
``V(t) = offset + gain_v_per_n * thrust(t) + drift(t) + noise``, sampled at
``gauge_sample_rate_hz`` on the grid ``k / rate``; drift is a slow thermal drift
``drift_rate t + drift_curvature t^2``; noise is Gaussian, seeded per block of samples so that
the series does not depend on how the caller splits time.

Camera: frames of the current shape through :class:`~robochlam_nodes.rig.render.TailRenderer`
and the rig's own calibration (written with
:func:`robochlam_nodes.vision.calibration.save_calibration`).

Everything is a function of the seed and of the commands: no clock, no thread. A node advances
the rig from its timer with the actuator's angle (``advance(t, angle)``), publishes the gauge
block it returns, and calls ``render_frame(k)`` at the camera rate.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robochlam_nodes.ehd.nonlinear import NonlinearTail
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament, Scene
from robochlam_nodes.rig.render import RenderConfig, TailRenderer
from robochlam_nodes.rig.strain_gauge import GaugeCalibration
from robochlam_nodes.vision.calibration import TailCalibration, save_calibration

_NOISE_BLOCK = 1024


@dataclass(frozen=True, slots=True)
class VirtualRigConfig:
    """Parameters of the virtual rig (SI).

    Attributes:
        filament: The true tail.
        drag: The true drag coefficients.
        n_points: Chebyshev collocation nodes of the simulated tail (NonlinearTail's
            ``collocation_points``), in [8, 65].
        shape_points: Centreline samples (uniform in arc length) used for the frames, >= 2.
        max_step_s: Largest integration step [s], in (0, 0.1].
        gauge_sample_rate_hz: Strain-gauge sample rate [Hz], in (0, 100000].
        gauge_gain_v_per_n: Cantilever + amplifier sensitivity [V/N], finite, non-zero.
        gauge_offset_v: No-load bridge voltage at t = 0 [V], finite.
        gauge_noise_v: Sensor noise standard deviation [V], >= 0.
        drift_rate_v_per_s: Linear thermal drift [V/s], finite.
        drift_curvature_v_per_s2: Quadratic drift term [V/s^2], finite.
        frame_rate_hz: Camera frame rate [Hz], > 0.
        calibration: Camera calibration; None places the base at (150, 240) px, rest
            direction 0 deg and the tail over 480 px.
        render: Frame appearance.
        seed: Seed of all noise.
    """

    filament: Filament
    drag: Drag
    n_points: int = 25
    shape_points: int = 121
    max_step_s: float = 0.005
    gauge_sample_rate_hz: float = 1000.0
    gauge_gain_v_per_n: float = 2.0
    gauge_offset_v: float = 0.05
    gauge_noise_v: float = 1e-4
    drift_rate_v_per_s: float = 2e-6
    drift_curvature_v_per_s2: float = 0.0
    frame_rate_hz: float = 30.0
    calibration: TailCalibration | None = None
    render: RenderConfig = dataclasses.field(default_factory=RenderConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.filament, Filament) or not isinstance(self.drag, Drag):
            raise ValueError("filament must be a Filament and drag a Drag")
        if int(self.n_points) != self.n_points or not 8 <= self.n_points <= 65:
            raise ValueError(f"n_points must be an integer in [8, 65], got {self.n_points}")
        if int(self.shape_points) != self.shape_points or self.shape_points < 2:
            raise ValueError(f"shape_points must be an integer >= 2, got {self.shape_points}")
        ranges = (
            ("max_step_s", 1e-9, 0.1, "s"), ("gauge_sample_rate_hz", 1e-9, 1e5, "Hz"),
            ("gauge_noise_v", 0.0, 10.0, "V"), ("frame_rate_hz", 1e-9, 1000.0, "Hz"),
        )
        for name, low, high, unit in ranges:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}] {unit}, got {value}")
        for name in ("gauge_gain_v_per_n", "gauge_offset_v", "drift_rate_v_per_s",
                     "drift_curvature_v_per_s2"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if self.gauge_gain_v_per_n == 0.0:
            raise ValueError("gauge_gain_v_per_n must be non-zero V/N, got 0")
        if self.calibration is None:
            cal = TailCalibration(self.filament.length_m / 480.0, (150.0, 240.0), 0.0,
                                  self.filament.length_m)
            object.__setattr__(self, "calibration", cal)

    @classmethod
    def from_scene(cls, nominal: Scene, *, stiffness_factor: float = 1.03,
                   drag_factor: float = 1.0, **options: object) -> VirtualRigConfig:
        """A rig whose true tail differs from the nominal scene by the given factors.

        Args:
            nominal: The model node's scene (its actuation is not used).
            stiffness_factor: True stiffness / nominal stiffness (> 0).
            drag_factor: True drag coefficients / nominal ones (> 0).
            **options: Other fields of VirtualRigConfig.
        """
        if not (stiffness_factor > 0.0 and drag_factor > 0.0):
            raise ValueError(
                f"stiffness_factor and drag_factor must be > 0, got {stiffness_factor}, "
                f"{drag_factor}"
            )
        filament = Filament(nominal.filament.length_m,
                            nominal.filament.stiffness_n_m2 * stiffness_factor)
        drag = Drag(nominal.drag.xi_perp_pa_s * drag_factor, nominal.drag.xi_par_pa_s * drag_factor,
                    nominal.drag.allow_xi_par_ge_xi_perp)
        return cls(filament=filament, drag=drag, **options)  # type: ignore[arg-type]

    def true_scene(self, actuation: Actuation) -> Scene:
        """The rig's true scene under ``actuation`` (what the model should predict)."""
        return Scene(self.filament, self.drag, actuation)

    @property
    def gauge_calibration(self) -> GaugeCalibration:
        """The gauge calibration a perfect calibration of this rig finds."""
        return GaugeCalibration(1.0 / self.gauge_gain_v_per_n, self.gauge_offset_v)


@dataclass(frozen=True, slots=True)
class GaugeBlock:
    """Strain-gauge samples produced by one `VirtualRig.advance` (arrays of shape (n,)).

    Attributes:
        index: Sample numbers k (time k / rate).
        t_s: Sample times [s].
        voltage_v: Bridge voltages [V] (noise and drift included).
        thrust_n: The true thrust at those times [N] (for tests and diagnostics).
    """

    index: np.ndarray
    t_s: np.ndarray
    voltage_v: np.ndarray
    thrust_n: np.ndarray


class VirtualRig:
    """The simulated rig: tail, strain gauge and camera.

    Args:
        config: The rig parameters.
        t0_s: Start time [s] (the tail is straight and at rest along ``base_angle_rad``).
        base_angle_rad: Initial base angle [rad].
    """

    def __init__(self, config: VirtualRigConfig, t0_s: float = 0.0,
                 base_angle_rad: float = 0.0) -> None:
        self._cfg = config
        self._tail = NonlinearTail(config.filament, config.drag, n_points=config.shape_points,
                                   collocation_points=config.n_points)
        self._tail.reset(base_angle_rad)
        assert config.calibration is not None
        self._renderer = TailRenderer(config.calibration, config.render, config.seed)
        self._t = float(t0_s)
        self._t0 = float(t0_s)
        self._angle = float(base_angle_rad)
        self._thrust = 0.0
        self._next_sample = math.ceil(self._t * config.gauge_sample_rate_hz)
        self._noise_cache: tuple[int, np.ndarray] = (-1, np.zeros(0))

    @property
    def config(self) -> VirtualRigConfig:
        """The rig parameters."""
        return self._cfg

    @property
    def time_s(self) -> float:
        """Time the rig has been advanced to [s]."""
        return self._t

    @property
    def thrust_n(self) -> float:
        """True instantaneous thrust now [N] (along swimmer_body +x)."""
        return self._thrust

    @property
    def calibration(self) -> TailCalibration:
        """The camera calibration of the rig."""
        assert self._cfg.calibration is not None
        return self._cfg.calibration

    @property
    def renderer(self) -> TailRenderer:
        """The frame renderer."""
        return self._renderer

    def write_calibration(self, path: str | Path) -> None:
        """Write the tail calibration YAML of the rendered camera (docs/formats.md)."""
        save_calibration(self.calibration, path)

    def shape(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tail centreline now, uniform in arc length (``shape_points``): (s_m, x_m, y_m)."""
        return self._tail.shape()

    def _noise(self, index: np.ndarray) -> np.ndarray:
        out = np.empty(index.size)
        blocks = index // _NOISE_BLOCK
        for block in np.unique(blocks):
            if self._noise_cache[0] != block:
                rng = np.random.default_rng([self._cfg.seed, 3, int(block)])
                self._noise_cache = (int(block), rng.standard_normal(_NOISE_BLOCK))
            sel = blocks == block
            out[sel] = self._noise_cache[1][index[sel] % _NOISE_BLOCK]
        return out * self._cfg.gauge_noise_v

    def drift_v(self, t_s: np.ndarray | float) -> np.ndarray:
        """The injected thermal drift at time(s) t [V] (zero at the rig's start)."""
        dt = np.asarray(t_s, dtype=float) - self._t0
        return self._cfg.drift_rate_v_per_s * dt + self._cfg.drift_curvature_v_per_s2 * dt**2

    def advance(self, t_s: float, base_angle_rad: float) -> GaugeBlock:
        """Integrate to ``t_s`` with the base reaching ``base_angle_rad`` there.

        The base angle is interpolated linearly from the previous command; the tail takes equal
        steps of at most ``max_step_s``. Gauge samples due in (previous time, t_s] are returned.

        Raises:
            ValueError: If t_s goes backwards or the angle is not finite.
            robochlam_nodes.ehd.errors.ConvergenceError: If the tail integration fails.
        """
        t1 = float(t_s)
        angle1 = float(base_angle_rad)
        if not (math.isfinite(t1) and t1 >= self._t):
            raise ValueError(f"t_s must be finite and >= the rig time {self._t} s, got {t1}")
        if not math.isfinite(angle1):
            raise ValueError(f"base_angle_rad must be finite, got {angle1}")
        rate = self._cfg.gauge_sample_rate_hz
        last = math.floor(t1 * rate + 1e-9)
        index = np.arange(self._next_sample, last + 1, dtype=np.int64)
        sample_t = index / rate
        if t1 > self._t:
            n = max(1, math.ceil((t1 - self._t) / self._cfg.max_step_s - 1e-9))
            times = self._t + (t1 - self._t) * np.arange(n + 1) / n
            thrust = np.empty(n + 1)
            thrust[0] = self._thrust
            angle0 = self._angle
            for k in range(1, n + 1):
                self._tail.step(times[k] - times[k - 1], angle0 + (angle1 - angle0) * k / n)
                thrust[k] = self._tail.thrust_n
            sample_thrust = np.interp(sample_t, times, thrust)
            self._t, self._angle, self._thrust = t1, angle1, float(thrust[-1])
        else:
            sample_thrust = np.full(index.size, self._thrust)
        self._next_sample = last + 1
        cfg = self._cfg
        voltage = (cfg.gauge_offset_v + cfg.gauge_gain_v_per_n * sample_thrust
                   + self.drift_v(sample_t) + self._noise(index))
        return GaugeBlock(index, sample_t, voltage, sample_thrust)

    def skip_to(self, t_s: float, base_angle_rad: float) -> float:
        """Drop simulated time: jump to ``t_s`` without integrating (a simulation behind the clock).

        The tail restarts straight and at rest along ``base_angle_rad`` (its state after the
        dropped span is unknown); no gauge sample is produced for the span, so the ADC sequence
        shows it as a gap, and the drift and noise keep their timeline (they depend on the time
        and the sample number only).

        Returns:
            The length of the dropped span [s].

        Raises:
            ValueError: If t_s goes backwards or the angle is not finite.
        """
        t1, angle1 = float(t_s), float(base_angle_rad)
        if not (math.isfinite(t1) and t1 >= self._t):
            raise ValueError(f"t_s must be finite and >= the rig time {self._t} s, got {t1}")
        if not math.isfinite(angle1):
            raise ValueError(f"base_angle_rad must be finite, got {angle1}")
        span = t1 - self._t
        self._tail.reset(angle1)
        self._t, self._angle, self._thrust = t1, angle1, 0.0
        self._next_sample = max(self._next_sample,
                                math.ceil(t1 * self._cfg.gauge_sample_rate_hz - 1e-9))
        return span

    def render_frame(
        self,
        frame_index: int,
        *,
        noise: bool = True,
        centreline: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """A camera frame (mono8, H x W); noise depends on the index.

        Args:
            frame_index: Frame number (seeds the noise).
            noise: Add the camera noise.
            centreline: (x_m, y_m) of an earlier `shape`; None: the current shape.
        """
        x, y = self.shape()[1:] if centreline is None else centreline
        return self._renderer.render(x, y, frame_index, noise=noise)
