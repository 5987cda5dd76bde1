"""A bag of the virtual rig's science (VirtualRig stepped directly), for fit checks and benchmarks.

The rig's true tail and fluid differ from the nominal scene by the given factors
(:meth:`robochlam_nodes.rig.virtual.VirtualRigConfig.from_scene`); the gauge voltage becomes
thrust/measured through a tare that is off by ``tare_error_n`` (a constant offset), and the true
shape becomes tail/shape/measured with tracker-like lateral noise. Actuation messages mark every
condition RUNNING from phase 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.writer import BagRecorder, qos_profile
from robochlam_nodes.ehd.scene import Scene
from robochlam_nodes.rig.virtual import VirtualRig, VirtualRigConfig
from robochlam_nodes.ros import topics as graph_topics

#: The bag's topics (full name, type), taken from the graph's table.
TOPICS = {
    key: (topic.full_name(), topic.type_name)
    for key, topic in (
        ("act", graph_topics.ACTUATION),
        ("meas", graph_topics.THRUST_MEASURED),
        ("shape", graph_topics.SHAPE_MEASURED),
    )
}


def wrench(t_s: float, force_x: float) -> bytes:
    """A serialized geometry_msgs/WrenchStamped (swimmer_body) with force.x [N]."""
    force = make("geometry_msgs/msg/Vector3", x=float(force_x))
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(t_s, "swimmer_body"),
                          wrench=make("geometry_msgs/msg/Wrench", force=force)))


def shape_msg(t_s: float, s: np.ndarray, x: np.ndarray, y: np.ndarray, length: float) -> bytes:
    """A serialized robochlam_msgs/TailShape (tail_base, valid, from the camera)."""
    return serialize(make("robochlam_msgs/msg/TailShape", header=header(t_s, "tail_base"),
                          source="camera", length=length, valid=True, confidence=1.0,
                          s=s, x=x, y=y))


def write_rig_bag(
    path: Path,
    nominal: Scene,
    conditions: Sequence[tuple[float, float]],
    periods: float,
    rng: np.random.Generator,
    stiffness_factor: float = 1.03,
    drag_factor: float = 0.95,
    tare_error_n: float = 2e-5,
    shape_noise_m: float = 2e-4,
    command_rate_hz: float = 100.0,
    shape_rate_hz: float = 15.0,
) -> VirtualRigConfig:
    """Run the rig through (a0 [rad], omega [rad/s]) conditions and write the bag.

    Args:
        path: Bag directory to create.
        nominal: The nominal scene; the truth is it times the factors.
        conditions: (amplitude_rad, angular_frequency_rad_s) run one after the other.
        periods: Periods per condition.
        rng: Noise of the shapes.
        stiffness_factor: True A / nominal A.
        drag_factor: True xi / nominal xi (viscosity ratio).
        tare_error_n: Constant gauge offset left by the tare [N].
        shape_noise_m: Lateral noise of each shape sample [m].
        command_rate_hz: Rate of the base-angle commands and actuation messages [Hz].
        shape_rate_hz: Rate of the shape messages [Hz].

    Returns:
        The rig configuration (its filament and drag are the truth).
    """
    cfg = VirtualRigConfig.from_scene(
        nominal, stiffness_factor=stiffness_factor, drag_factor=drag_factor, n_points=17,
        shape_points=41, gauge_sample_rate_hz=200.0, gauge_noise_v=1e-4,
        drift_rate_v_per_s=0.0, seed=7,
    )
    t = 1.0  # stamps must not be 0 (a zero header stamp means 'use the bag time')
    rig = VirtualRig(cfg, t0_s=t)
    gain, offset = cfg.gauge_gain_v_per_n, cfg.gauge_offset_v
    length = cfg.filament.length_m
    events: list[tuple[float, str, bytes]] = []
    for a0, omega in conditions:
        duration = periods * 2.0 * math.pi / omega
        t_cond = t
        n_cmd = round(duration * command_rate_hz)
        next_shape = t_cond
        for k in range(1, n_cmd + 1):
            tt = t_cond + k / command_rate_hz
            ph = (omega * (tt - t_cond)) % (2.0 * math.pi)
            block = rig.advance(tt, a0 * math.sin(ph))
            for ts, volt in zip(block.t_s, block.voltage_v, strict=True):
                events.append((float(ts), "meas", wrench(float(ts),
                                                         (volt - offset) / gain + tare_error_n)))
            events.append((tt, "act", serialize(make(
                "robochlam_msgs/msg/Actuation", header=header(tt, "tail_base"),
                amplitude=a0, effective_amplitude=a0, angular_frequency=omega, phase=ph,
                base_angle=a0 * math.sin(ph), base_angular_rate=a0 * omega * math.cos(ph),
                state=2))))
            if tt >= next_shape:
                s, x, y = rig.shape()
                y = y + rng.normal(0.0, shape_noise_m, y.size)
                events.append((tt, "shape", shape_msg(tt, s, x, y, length)))
                next_shape += 1.0 / shape_rate_hz
        t = t_cond + n_cmd / command_rate_hz
    events.sort(key=lambda e: e[0])
    with BagRecorder(path) as bag:
        for key in sorted(TOPICS):
            bag.add_topic(*TOPICS[key], [qos_profile()])
        for tt, key, raw in events:
            bag.write(TOPICS[key][0], round(tt * 1e9), raw)
    return cfg
