"""The in-process virtual backend: the virtual rig on a simulated clock, no DDS.

The rig's pieces are the ones the live graph runs, composed in one loop instead of over topics:
:class:`~robochlam_nodes.rig.actuation.ActuationGenerator` (the actuator node's generator) drives
:class:`~robochlam_nodes.rig.virtual.VirtualRig` (the virtual rig node's tail, nonlinear model,
eqs. 5-6, true tail 3 % stiffer than the nominal one by default) whose bridge voltages go
through :class:`~robochlam_nodes.rig.strain_gauge.StrainGaugeConverter` with
:class:`~robochlam_nodes.rig.strain_gauge.NoLoadAccumulator` tares and the paper's linear drift
correction (the strain-gauge node's science). Time advances as fast as the computation allows.

Resolution (chosen for speed): ``steps_per_period`` = 64 commands (= Radau IIA tail steps) per
actuation period, at most ``max_command_step_s`` = 0.1 s apart, 21 Chebyshev collocation nodes;
the gauge samples at 200 Hz. Measured without noise and drift on the paper's tail at calL =
1.73 / 2.20 / 3.11, the mean thrust is within 0.05-0.11 % of the periodic nonlinear model of the
same (true) tail; 25 nodes and 100 steps per period change it by < 0.05 %.

Recording (one BagRecorder, standard topic names under /robochlam): actuator/actuation and
actuator/joint_states at every command; strain_gauge/reading and thrust/measured (provisional,
start zero, as the live graph publishes them) decimated to ``record_rate_hz``;
strain_gauge/corrected_trial (every sample, drift-corrected) once per point;
tail/shape/measured (the simulated centreline, source "virtual_rig") ``shapes_per_period``
times per period while the point is averaged. Camera frames are not recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder
from robochlam_nodes.checks import require_above_zero
from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationSample,
    ActuationState,
)
from robochlam_nodes.rig.strain_gauge import (
    CorrectedTrial,
    NoLoadAccumulator,
    NoLoadReading,
    StrainGaugeConverter,
)
from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig
from robochlam_nodes.ros import topics as graph_topics
from robochlam_nodes.sweep.errors import BackendError
from robochlam_nodes.sweep.protocol import SampleSink, trial_window_mean

#: The bag's topics (full name, type), taken from the graph's table.
TOPICS = {
    key: (topic.full_name(), topic.type_name)
    for key, topic in (
        ("actuation", graph_topics.ACTUATION),
        ("joint_states", graph_topics.JOINT_STATES),
        ("reading", graph_topics.GAUGE_READING),
        ("measured", graph_topics.THRUST_MEASURED),
        ("corrected_trial", graph_topics.CORRECTED_TRIAL),
        ("shape", graph_topics.SHAPE_MEASURED),
    )
}
JOINT = "tail_base"
SWIMMER_BODY = "swimmer_body"


@dataclass(frozen=True, slots=True)
class VirtualBackendConfig:
    """The virtual rig of a sweep and its simulated resolution.

    Attributes:
        stiffness_factor: True / nominal bending stiffness, > 0.
        drag_factor: True / nominal drag coefficients, > 0.
        collocation_points: Chebyshev nodes of the simulated tail, in [8, 65].
        steps_per_period: Tail steps (and commands) per actuation period, >= 16.
        max_command_step_s: Longest step [s], in (0, 0.1].
        idle_step_s: Step while the actuator is idle (tares, rest) [s], in (0, 0.1].
        gauge_sample_rate_hz: Strain-gauge sample rate [Hz], in [10, 5000].
        record_rate_hz: Rate at which the live gauge topics are recorded [Hz], in (0, rate].
        shapes_per_period: Tail shapes recorded per period while averaging, >= 0.
        shape_points: Centreline samples of a recorded shape, >= 2.
        gauge_noise_v: Sensor noise [V], >= 0.
        drift_rate_v_per_s: Linear thermal drift [V/s], finite.
        gauge_gain_v_per_n: Cantilever gain [V/N], finite, non-zero.
        seed: Seed of the sensor noise.
    """

    stiffness_factor: float = 1.03
    drag_factor: float = 1.0
    collocation_points: int = 21
    steps_per_period: int = 64
    max_command_step_s: float = 0.1
    idle_step_s: float = 0.1
    gauge_sample_rate_hz: float = 200.0
    record_rate_hz: float = 50.0
    shapes_per_period: int = 16
    shape_points: int = 41
    gauge_noise_v: float = 1e-4
    drift_rate_v_per_s: float = 2e-6
    gauge_gain_v_per_n: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("stiffness_factor", "drag_factor"):
            require_above_zero(name, float(getattr(self, name)))
        for name, low, high in (("collocation_points", 8, 65), ("steps_per_period", 16, 100000),
                                ("shapes_per_period", 0, 1000), ("shape_points", 2, 10000)):
            count = getattr(self, name)
            if isinstance(count, bool) or int(count) != count or not low <= count <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {count}")
        for name in ("max_command_step_s", "idle_step_s"):
            step = float(getattr(self, name))
            if not (math.isfinite(step) and 0.0 < step <= 0.1):
                raise ValueError(f"{name} must be in (0, 0.1] s, got {step}")
        rate = float(self.gauge_sample_rate_hz)
        if not (math.isfinite(rate) and 10.0 <= rate <= 5000.0):
            raise ValueError(f"gauge_sample_rate_hz must be in [10, 5000] Hz, got {rate}")
        rec = float(self.record_rate_hz)
        if not (math.isfinite(rec) and 0.0 < rec <= rate):
            raise ValueError(f"record_rate_hz must be in (0, gauge_sample_rate_hz = {rate}] Hz, "
                             f"got {rec}")
        if not (math.isfinite(self.gauge_noise_v) and self.gauge_noise_v >= 0.0):
            raise ValueError(f"gauge_noise_v must be >= 0 V, got {self.gauge_noise_v}")
        if not math.isfinite(self.drift_rate_v_per_s):
            raise ValueError(f"drift_rate_v_per_s must be finite, got {self.drift_rate_v_per_s}")
        if not (math.isfinite(self.gauge_gain_v_per_n) and self.gauge_gain_v_per_n != 0.0):
            raise ValueError(f"gauge_gain_v_per_n must be finite and non-zero V/N, got "
                             f"{self.gauge_gain_v_per_n}")

    def rig_config(self, tail: TailDescription) -> VirtualRigConfig:
        """The VirtualRig configuration for a nominal tail."""
        return VirtualRigConfig.from_scene(
            tail.scene(0.435, 1.0),
            stiffness_factor=self.stiffness_factor,
            drag_factor=self.drag_factor,
            n_points=self.collocation_points,
            shape_points=self.shape_points,
            max_step_s=self.max_command_step_s,
            gauge_sample_rate_hz=self.gauge_sample_rate_hz,
            gauge_gain_v_per_n=self.gauge_gain_v_per_n,
            gauge_noise_v=self.gauge_noise_v,
            drift_rate_v_per_s=self.drift_rate_v_per_s,
            seed=self.seed,
        )


class VirtualSweepBackend:
    """A :class:`~robochlam_nodes.sweep.protocol.SweepBackend` on the simulated virtual rig.

    Args:
        tail: The nominal tail (the rig's true tail differs by the config's factors).
        config: Rig and resolution.
        t0_s: Start of the simulated clock [s] (a resumed sweep continues its clock).
        recorder: Open bag recorder to write to, or None (no recording).
    """

    def __init__(self, tail: TailDescription, config: VirtualBackendConfig | None = None,
                 t0_s: float = 0.0, recorder: BagRecorder | None = None) -> None:
        self.config = config if config is not None else VirtualBackendConfig()
        self.rig_config = self.config.rig_config(tail)
        self.rig = VirtualRig(self.rig_config, t0_s=t0_s)
        self.converter = StrainGaugeConverter(self.rig_config.gauge_calibration)
        self._t = float(t0_s)
        self._generator = ActuationGenerator(ActuationConfig(0.0, 1.0, ramp_time_s=0.0))
        self._accumulator: NoLoadAccumulator | None = None
        self._trial: CorrectedTrial | None = None
        self._recorder = recorder
        self._decimation = max(1, round(self.config.gauge_sample_rate_hz
                                        / self.config.record_rate_hz))
        self._next_shape_t = math.inf
        if recorder is not None:
            for topic, msgtype in TOPICS.values():
                recorder.add_topic(topic, msgtype)

    # -- SweepBackend ------------------------------------------------------------------------

    def now_s(self) -> float:
        """The simulated time [s]."""
        return self._t

    def tare(self, duration_s: float, end_of_trial: bool) -> NoLoadReading:
        """A no-load reading over ``duration_s`` of simulated time (actuator idle)."""
        if self._generator.state_at(self._t) != ActuationState.IDLE:
            raise BackendError("a tare needs the actuator idle; stop it first")
        self._accumulator = NoLoadAccumulator(self._t, duration_s)
        self.run_until(self._t + duration_s + 1.0 / self.config.gauge_sample_rate_hz)
        reading = self._accumulator.result()
        self._accumulator = None
        if end_of_trial:
            self._trial = self.converter.end_trial(reading)
            self._record_trial(self._trial)
        else:
            self.converter.begin_trial(reading)
            self._trial = None
        return reading

    def harmonic_amplitudes(self) -> tuple[float, ...]:
        """The simulated actuator's harmonic amplitudes now [rad] (its generator's law)."""
        return tuple(self._generator.sample(self._t).harmonic_amplitudes_rad)

    def start(self, amplitude_rad: float, angular_frequency_rad_s: float,
              ramp_time_s: float) -> float:
        """Start from rest now; RUNNING after ``ramp_time_s``."""
        self._generator = ActuationGenerator(
            ActuationConfig(amplitude_rad, angular_frequency_rad_s, ramp_time_s=ramp_time_s)
        )
        self._generator.start(self._t)
        return self._t + ramp_time_s

    def stop(self, ramp_time_s: float) -> float:
        """Ramp down now; IDLE after ``ramp_time_s``."""
        self._generator.stop(self._t, ramp_time_s)
        self._next_shape_t = math.inf
        return self._t + ramp_time_s

    def corrected_trial(self) -> CorrectedTrial:
        """The trial closed by the last end tare."""
        if self._trial is None:
            raise BackendError("no trial has been closed by an end tare yet")
        return self._trial

    def trial_mean(self, t_from_s: float, t_to_s: float, cycles: int
                   ) -> tuple[float, float, int]:
        """Drift-corrected mean thrust over a window of the last trial (see the protocol)."""
        return trial_window_mean(self.corrected_trial(), t_from_s, t_to_s, cycles)

    def run_until(self, t_s: float, on_samples: SampleSink | None = None,
                  record_shapes: bool = False) -> None:
        """Step the actuator, the tail and the gauge to ``t_s`` (simulated)."""
        cfg = self.config
        while self._t < t_s - 1e-12:
            state = self._generator.state_at(self._t)
            omega = self._generator.config.angular_frequency_rad_s
            if state == ActuationState.IDLE:
                dt = cfg.idle_step_s
            else:
                dt = min(2.0 * math.pi / omega / cfg.steps_per_period, cfg.max_command_step_s)
            t_next = min(self._t + dt, t_s)
            sample = self._generator.sample(t_next)
            block = self.rig.advance(t_next, sample.base_angle_rad)
            self._t = t_next
            self._record_actuation(sample)
            if block.index.size:
                forces = self._convert(block.index, block.t_s, block.voltage_v)
                if on_samples is not None:
                    on_samples(block.t_s, forces)
            if record_shapes and cfg.shapes_per_period > 0:
                if self._next_shape_t == math.inf:
                    self._next_shape_t = t_next
                if t_next >= self._next_shape_t - 1e-12:
                    self._record_shape(t_next)
                    self._next_shape_t += 2.0 * math.pi / omega / cfg.shapes_per_period

    # -- internals ---------------------------------------------------------------------------

    def _convert(self, index: np.ndarray, t_s: np.ndarray, voltage_v: np.ndarray) -> np.ndarray:
        forces = np.empty(t_s.size)
        for k in range(t_s.size):
            t, v = float(t_s[k]), float(voltage_v[k])
            if self._accumulator is not None:
                self._accumulator.add(t, v)
            reading = self.converter.process(t, v)
            forces[k] = reading.force_n
            if self._recorder is not None and int(index[k]) % self._decimation == 0:
                self._write("reading", t, make(
                    TOPICS["reading"][1], header=header(t, SWIMMER_BODY), voltage=v,
                    zero_voltage=reading.zero_voltage_v, drift=reading.drift_v,
                    force=reading.force_n, uncertainty=reading.uncertainty_n,
                    provisional=reading.provisional, trial=reading.trial,
                ))
                msg = make(TOPICS["measured"][1], header=header(t, SWIMMER_BODY))
                msg.wrench.force.x = reading.force_n
                self._write("measured", t, msg)
        return forces

    def _write(self, role: str, t_s: float, msg: object) -> None:
        assert self._recorder is not None
        self._recorder.write(TOPICS[role][0], round(t_s * 1e9), serialize(msg))

    def _record_actuation(self, s: ActuationSample) -> None:
        if self._recorder is None:
            return
        self._write("actuation", s.t_s, make(
            TOPICS["actuation"][1], header=header(s.t_s, JOINT), amplitude=s.amplitude_rad,
            effective_amplitude=s.effective_amplitude_rad,
            angular_frequency=s.angular_frequency_rad_s, phase=s.phase_rad,
            base_angle=s.base_angle_rad, base_angular_rate=s.base_rate_rad_s,
            state=int(s.state), cycle=s.cycle,
            harmonic_amplitudes=np.asarray(s.harmonic_amplitudes_rad, dtype=float),
        ))
        self._write("joint_states", s.t_s, make(
            TOPICS["joint_states"][1], header=header(s.t_s), name=[JOINT],
            position=np.array([s.base_angle_rad]), velocity=np.array([s.base_rate_rad_s]),
        ))

    def _record_shape(self, t_s: float) -> None:
        if self._recorder is None:
            return
        s, x, y = self.rig.shape()
        self._write("shape", t_s, make(
            TOPICS["shape"][1], header=header(t_s, JOINT), source="virtual_rig",
            length=float(self.rig_config.filament.length_m), valid=True, confidence=1.0,
            s=np.asarray(s, dtype=float), x=np.asarray(x, dtype=float),
            y=np.asarray(y, dtype=float),
        ))

    def _record_trial(self, trial: CorrectedTrial) -> None:
        if self._recorder is None:
            return
        self._write("corrected_trial", trial.end.t_s, make(
            TOPICS["corrected_trial"][1], header=header(trial.end.t_s, SWIMMER_BODY),
            trial=trial.trial, start_time=trial.start.t_s, start_zero_voltage=trial.start.zero_v,
            end_time=trial.end.t_s, end_zero_voltage=trial.end.zero_v,
            noise_voltage=0.5 * (trial.start.noise_v + trial.end.noise_v),
            gain_n_per_v=float(trial.gain_n_per_v), t=np.asarray(trial.t_s, dtype=float),
            force=np.asarray(trial.force_n, dtype=float),
            uncertainty=np.asarray(trial.uncertainty_n, dtype=float),
        ))
