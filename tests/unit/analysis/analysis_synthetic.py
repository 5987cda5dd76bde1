"""Synthetic bags from a known model, written with the project's own recorder (no ROS)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, qos_profile
from robochlam_nodes.ehd.methods import predict
from robochlam_nodes.ehd.prediction import Prediction
from robochlam_nodes.ehd.scene import Scene

NS = "/robochlam"
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Segment:
    omega: float
    amplitude: float
    periods: float


def write_bag(
    path: Path,
    scene: Scene,
    segments: list[Segment],
    rng: np.random.Generator,
    method: str = "linear",
    with_actuation: bool = True,
    with_joint_states: bool = True,
    with_shapes: bool = False,
    with_predicted: bool = False,
    with_model: bool = False,
    force_rate_hz: float = 200.0,
    actuation_rate_hz: float = 50.0,
    shape_rate_hz: float = 10.0,
    noise_n: float = 2e-5,
    idle_s: float = 1.0,
    t0_s: float = 100.0,
    storage: str = "mcap",
) -> dict[tuple[float, float], Prediction]:
    """Write a bag of thrust = model thrust at the actuation phase + seeded noise.

    Each segment runs at full amplitude from its start (phase 0), with idle gaps between
    segments. Returns the prediction used per (omega, amplitude).
    """
    preds: dict[tuple[float, float], Prediction] = {}
    topics = {
        "act": (f"{NS}/actuator/actuation", "robochlam_msgs/msg/Actuation"),
        "js": (f"{NS}/actuator/joint_states", "sensor_msgs/msg/JointState"),
        "meas": (f"{NS}/thrust/measured", "geometry_msgs/msg/WrenchStamped"),
        "pred": (f"{NS}/thrust/predicted", "geometry_msgs/msg/WrenchStamped"),
        "shape": (f"{NS}/tail/shape/measured", "robochlam_msgs/msg/TailShape"),
        "model": (f"{NS}/model/prediction", "robochlam_msgs/msg/ThrustPrediction"),
    }
    enabled = {"meas"}
    if with_actuation:
        enabled.add("act")
    if with_joint_states:
        enabled.add("js")
    if with_predicted:
        enabled.add("pred")
    if with_shapes:
        enabled.add("shape")
    if with_model:
        enabled.add("model")
    events: list[tuple[float, str, bytes]] = []
    t = t0_s
    for seg in segments:
        sc = scene.with_actuation(amplitude_rad=seg.amplitude, angular_frequency_rad_s=seg.omega)
        pred = predict(sc, method=method)
        preds[(seg.omega, seg.amplitude)] = pred
        duration = seg.periods * TWO_PI / seg.omega
        ta = t + np.arange(0.0, duration, 1.0 / actuation_rate_hz)
        for tt in ta:
            ph = (seg.omega * (tt - t)) % TWO_PI
            if "act" in enabled:
                msg = make(
                    "robochlam_msgs/msg/Actuation", header=header(tt, "tail_base"),
                    amplitude=seg.amplitude, effective_amplitude=seg.amplitude,
                    angular_frequency=seg.omega, phase=ph,
                    base_angle=seg.amplitude * math.sin(ph),
                    base_angular_rate=seg.amplitude * seg.omega * math.cos(ph), state=2,
                )
                events.append((tt, "act", serialize(msg)))
            if "js" in enabled:
                msg = make(
                    "sensor_msgs/msg/JointState", header=header(tt, ""), name=["tail_base"],
                    position=np.array([seg.amplitude * math.sin(ph)]),
                    velocity=np.array([seg.amplitude * seg.omega * math.cos(ph)]),
                    effort=np.zeros(0),
                )
                events.append((tt, "js", serialize(msg)))
            if "pred" in enabled:
                f = pred.force_at(ph)
                events.append((tt, "pred", _wrench(tt, f)))
            if "model" in enabled:
                msg = make(
                    "robochlam_msgs/msg/ThrustPrediction", header=header(tt, "swimmer_body"),
                    method=pred.method, instantaneous_force=pred.force_at(ph),
                    mean_force=pred.mean_force_n, dimensionless_length=pred.dimensionless_length,
                    dimensionless_force=pred.dimensionless_force, amplitude=seg.amplitude,
                    angular_frequency=seg.omega, phase=ph, converged=True,
                )
                events.append((tt, "model", serialize(msg)))
        tf = t + np.arange(0.0, duration, 1.0 / force_rate_hz)
        phases = (seg.omega * (tf - t)) % TWO_PI
        forces = np.interp(phases, pred.phases_rad, pred.force_n, period=TWO_PI)
        forces = forces + rng.normal(0.0, noise_n, size=forces.size)
        events.extend((tt, "meas", _wrench(tt, f)) for tt, f in zip(tf, forces, strict=True))
        if "shape" in enabled:
            for tt in t + np.arange(0.0, duration, 1.0 / shape_rate_hz):
                ph = (seg.omega * (tt - t)) % TWO_PI
                s, x, y = pred.shape_at(ph)
                y = y + rng.normal(0.0, 2e-4, size=y.size)
                msg = make(
                    "robochlam_msgs/msg/TailShape", header=header(tt, "tail_base"),
                    source="camera", length=scene.filament.length_m, valid=True, confidence=1.0,
                    s=s, x=x, y=y,
                )
                events.append((tt, "shape", serialize(msg)))
        t += duration + idle_s
    events.sort(key=lambda e: e[0])
    with BagRecorder(path, storage=storage) as bag:
        for key in sorted(enabled):
            bag.add_topic(*topics[key], [qos_profile()])
        for tt, key, raw in events:
            bag.write(topics[key][0], round(tt * 1e9), raw)
    return preds


def _wrench(t_s: float, force_x: float) -> bytes:
    store_force = make("geometry_msgs/msg/Vector3", x=float(force_x))
    wrench = make("geometry_msgs/msg/Wrench", force=store_force)
    return serialize(
        make("geometry_msgs/msg/WrenchStamped", header=header(t_s, "swimmer_body"), wrench=wrench)
    )
