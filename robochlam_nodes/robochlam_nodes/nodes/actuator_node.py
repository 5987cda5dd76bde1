"""Actuator node: commands the tail's base angle psi(0, t) = a0 sin(omega t + phi).

Publishes actuator/joint_states (joint ``tail_base``: position = base angle [rad], velocity
[rad/s]) and actuator/actuation (robochlam_msgs/Actuation) at ``publish_rate_hz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rclpy.node import Node
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import Actuation
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.ros.compose import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import STATE

JOINT = "tail_base"


@dataclass(frozen=True, slots=True)
class ActuatorParams:
    """Parameters of the actuator node."""

    amplitude_rad: float = field(
        default=0.435, metadata=param("base-angle amplitude a0 [rad]", 0.0, 1.5)
    )
    angular_frequency_rad_s: float = field(
        default=1.31, metadata=param("angular frequency omega [rad/s]", 0.0, 20.0)
    )
    phase_rad: float = field(default=0.0, metadata=param("phase offset [rad]", -math.pi, math.pi))
    publish_rate_hz: float = field(
        default=100.0, metadata=param("rate of joint_states and actuation [Hz]", 1.0, 1000.0)
    )

    def __post_init__(self) -> None:
        for name in ("amplitude_rad", "angular_frequency_rad_s", "phase_rad", "publish_rate_hz"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")


class ActuatorNode(Node):
    """Publishes the commanded base angle of the tail."""

    def __init__(self, **kwargs) -> None:
        super().__init__("actuator", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, ActuatorParams, on_change=self._on_params)
        self._joint_pub = self.create_publisher(JointState, "actuator/joint_states", STATE)
        self._actuation_pub = self.create_publisher(Actuation, "actuator/actuation", STATE)
        self._t0 = self.get_clock().now()
        self._timer = self.create_timer(1.0 / self.params.value.publish_rate_hz, self._on_timer)

    def _on_params(self, params: ActuatorParams) -> None:
        self._timer.timer_period_ns = int(1e9 / params.publish_rate_hz)

    def _on_timer(self) -> None:
        p = self.params.value
        now = self.get_clock().now()
        t = (now - self._t0).nanoseconds * 1e-9
        phase = p.angular_frequency_rad_s * t + p.phase_rad
        angle = p.amplitude_rad * math.sin(phase)
        rate = p.amplitude_rad * p.angular_frequency_rad_s * math.cos(phase)
        stamp = now.to_msg()
        joint = JointState(name=[JOINT], position=[angle], velocity=[rate])
        joint.header.stamp = stamp
        self._joint_pub.publish(joint)
        msg = Actuation(
            amplitude=p.amplitude_rad,
            effective_amplitude=p.amplitude_rad,
            angular_frequency=p.angular_frequency_rad_s,
            phase=phase % (2 * math.pi),
            base_angle=angle,
            base_angular_rate=rate,
            state=Actuation.STATE_RUNNING,
            cycle=int(phase // (2 * math.pi)) if phase > 0 else 0,
        )
        msg.header.stamp = stamp
        msg.header.frame_id = JOINT
        self._actuation_pub.publish(msg)


#: The node class of this module (``robochlam run`` composes it).
NODE = ActuatorNode


def main(args: list[str] | None = None) -> int:
    """Run the actuator node alone."""
    return node_main(ActuatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
