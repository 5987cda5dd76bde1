"""An independent generator of another lab's bag, written with rosbags directly (not the recorder).

Standard topics only: sensor_msgs/JointState (the base angle), geometry_msgs/WrenchStamped
(thrust with a known constant gauge offset, a linear drift and white noise) and sensor_msgs/Image
(the tail drawn with the project's renderer); rests of 1 s with the base still before, between
and after three conditions; the tail calibration in a file, not on a topic. The true period
mean of each condition is ``FORCE_N[k]``: the thrust is ``F_k + 0.5 F_k cos(2 omega t)`` over
whole cycles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

T0_S = 1_700_000_000.0
PERIODS_S = (0.8, 0.6, 0.4)
FORCE_N = (1.0e-3, 1.5e-3, 2.0e-3)
AMPLITUDE_RAD = 0.3
CONDITION_S = 4.0
REST_S = 1.0
OFFSET_N = 5e-5
DRIFT_N_PER_S = 1e-5
NOISE_N = 2e-4
GAUGE_HZ = 1000.0
JOINT_HZ = 200.0
CAMERA_HZ = 10.0
CALIBRATION = {"meters_per_pixel": 8e-4, "base_pixel": [30.0, 80.0], "rest_direction_deg": 0.0,
               "tail_length_m": 0.2}


@dataclass(frozen=True)
class Names:
    """Topic names, joint and sensor axis of a generated bag."""

    thrust: str = "/rig/thrust/measured"
    joints: str = "/rig/actuator/joint_states"
    image: str = "/rig/camera/image_raw"
    joint: str = "tail_base"
    axis: str = "x"


RENAMED = Names("/ft_sensor/wrench", "/arm/joint_states", "/cam/image", "oar", "-z")


def condition_starts() -> list[float]:
    """Start time [s] of each condition, relative to T0_S."""
    out, t = [], REST_S
    for _ in PERIODS_S:
        out.append(t)
        t += CONDITION_S + REST_S
    return out


def _angle(t: np.ndarray) -> np.ndarray:
    psi = np.zeros_like(t)
    for start, period in zip(condition_starts(), PERIODS_S, strict=True):
        sel = (t >= start) & (t < start + CONDITION_S)
        psi[sel] = AMPLITUDE_RAD * np.sin(2 * math.pi / period * (t[sel] - start))
    return psi


def _force(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    f = OFFSET_N + DRIFT_N_PER_S * t + rng.normal(0.0, NOISE_N, t.size)
    for start, period, mean in zip(condition_starts(), PERIODS_S, FORCE_N, strict=True):
        sel = (t >= start) & (t < start + CONDITION_S)
        f[sel] += mean * (1.0 + 0.5 * np.cos(4 * math.pi / period * (t[sel] - start)))
    return f


def _shape(t: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """A bending wave of the tail while actuated, straight at rest (tail_base, meters)."""
    s = np.linspace(0.0, length, 200)
    psi0 = float(_angle(np.array([t]))[0])
    y = np.sin(psi0) * s * (1.0 - 0.4 * s / length)
    return s * np.cos(0.3 * psi0), y


def write_any_lab_bag(path: Path, names: Names = Names(), seed: int = 19) -> Path:
    """Write the bag at ``path`` (a rosbag2 mcap directory) and its calibration file beside it."""
    from robochlam_nodes.rig.render import RenderConfig, TailRenderer
    from robochlam_nodes.vision.calibration import calibration_from_dict

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    rng = np.random.default_rng(seed)
    duration = len(PERIODS_S) * (CONDITION_S + REST_S) + REST_S
    renderer = TailRenderer(calibration_from_dict(dict(CALIBRATION)),
                            RenderConfig(width_px=320, height_px=160, body_length_px=0.0,
                                         body_width_px=0.0))

    def stamp(t: float):
        sec = math.floor(T0_S + t)
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](
                sec=int(sec), nanosec=round((T0_S + t - sec) * 1e9) % 1_000_000_000),
            frame_id="sensor")

    events: list[tuple[float, str, object]] = []
    tg = np.arange(0.0, duration, 1.0 / GAUGE_HZ)
    axis = {"x": 0, "y": 1, "z": 2}[names.axis.lstrip("-")]
    sign = -1.0 if names.axis.startswith("-") else 1.0
    for t, f in zip(tg, _force(tg, rng), strict=True):
        xyz = [0.0, 0.0, 0.0]
        xyz[axis] = sign * float(f)
        wrench = types["geometry_msgs/msg/Wrench"](
            force=types["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            torque=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
        events.append((float(t), "thrust", types["geometry_msgs/msg/WrenchStamped"](
            header=stamp(float(t)), wrench=wrench)))
    tj = np.arange(0.0, duration, 1.0 / JOINT_HZ)
    joint_names = ["shoulder", names.joint] if names.joint != "tail_base" else ["tail_base"]
    for t, psi in zip(tj, _angle(tj), strict=True):
        positions = [0.1, float(psi)] if len(joint_names) == 2 else [float(psi)]
        events.append((float(t), "joints", types["sensor_msgs/msg/JointState"](
            header=stamp(float(t)), name=joint_names, position=np.array(positions),
            velocity=np.zeros(0), effort=np.zeros(0))))
    for k, t in enumerate(np.arange(0.0, duration, 1.0 / CAMERA_HZ)):
        x, y = _shape(float(t), CALIBRATION["tail_length_m"])
        frame = renderer.render(x, y, k)
        events.append((float(t), "image", types["sensor_msgs/msg/Image"](
            header=stamp(float(t)), height=frame.shape[0], width=frame.shape[1],
            encoding="mono8", is_bigendian=0, step=frame.shape[1],
            data=frame.ravel())))
    events.sort(key=lambda e: e[0])
    kinds = {"thrust": (names.thrust, "geometry_msgs/msg/WrenchStamped"),
             "joints": (names.joints, "sensor_msgs/msg/JointState"),
             "image": (names.image, "sensor_msgs/msg/Image")}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {k: writer.add_connection(topic, msgtype, typestore=store)
                 for k, (topic, msgtype) in kinds.items()}
        for t, kind, msg in events:
            writer.write(conns[kind], int((T0_S + t) * 1e9),
                         store.serialize_cdr(msg, kinds[kind][1]))
    import yaml

    (path.parent / f"{path.name}_calibration.yaml").write_text(yaml.safe_dump(CALIBRATION))
    return path
