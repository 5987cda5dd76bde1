"""QoS profiles used across the graph, in one place, and the publishers that apply them."""

import copy
import re
from enum import Enum
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions

#: High-rate sensor streams (strain gauge, camera): best effort, shallow.
SENSOR = qos_profile_sensor_data
#: Subscribing to a high-rate best-effort stream: deep enough to hold a second of a 1 kHz stream
#: between two spins of a busy executor (the publisher's depth does not protect a reader).
SENSOR_DEEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: A reliable variant for recording sensor streams without loss. The history keeps 10 s of a
#: 1 kHz stream: a subscriber starved of CPU for seconds (a loaded machine) still gets every
#: sample once it runs again (1000 lost about 3 % of the samples under two CPU hogs for 30 s).
SENSOR_RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: State and command topics (actuation, predictions, residuals).
STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Watching a state stream for gaps (the monitor): 10 s of a 100 Hz stream, so a watcher
#: short of CPU for seconds, or a source's burst after a stall, overwrites nothing it judges
#: (STATE's 50 hold 1.7 s of 30 Hz shapes).
STATE_WATCH = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Latched configuration (camera tail calibration, /tf_static): late joiners get the last one.
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def _policy_values(policy: type[Enum]) -> str:
    return ", ".join(m.name.lower() for m in policy if m.name != "UNKNOWN")


_POLICIES: dict[str, type[Enum]] = {"history": HistoryPolicy, "reliability": ReliabilityPolicy}


def _check_overridden(qos: QoSProfile) -> SetParametersResult:
    """Refuse what rclpy lets through to a failed rmw call: a negative depth, UNKNOWN."""
    if qos.depth < 0:
        return SetParametersResult(successful=False, reason=f"depth must be >= 0, got {qos.depth}")
    for name, policy in _POLICIES.items():
        if getattr(qos, name).name == "UNKNOWN":
            return SetParametersResult(
                successful=False, reason=f"{name} must be one of {_policy_values(policy)}"
            )
    return SetParametersResult(successful=True)


#: The QoS policies every publisher lets the user override, rclpy's defaults: history, depth,
#: reliability (``qos_overrides.<topic>.publisher.<policy>``, read once, at creation).
OVERRIDES = QoSOverridingOptions.with_default_policies(callback=_check_overridden)


def create_publisher(node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> Publisher:
    """``node.create_publisher`` with the standard ROS 2 QoS override parameters.

    ``--ros-args -p qos_overrides./robochlam/thrust/measured.publisher.reliability:=reliable``
    (the topic as resolved: namespace and remaps applied) replaces the policy given here;
    history, depth and reliability can be overridden (``OVERRIDES``). The publisher may then
    publish messages or serialized bytes alike. ``qos`` is copied first: rclpy writes the
    overrides into the profile it is handed, and the profiles of this module are shared by every
    node of the process.

    Raises:
        ValueError: An override that names no policy value, or a negative depth; one line
            naming the parameter and the values it takes.
    """
    profile = copy.copy(qos)
    try:
        return node.create_publisher(msg_type, topic, profile, qos_overriding_options=OVERRIDES)
    except RuntimeError as error:
        match = re.fullmatch(r"Unexpected QoS override for policy `(\w+)`: `(.*)`", str(error))
        if match is None:
            raise
        name, value = match.groups()
        raise ValueError(
            f"{_parameters(node, topic)}.{name}: {value!r} is not one of "
            f"{_policy_values(_POLICIES[name])}"
        ) from None
    except InvalidQosOverridesError as error:
        reason = str(error).rpartition("are not valid: ")[2]
        raise ValueError(f"{_parameters(node, topic)}: {reason}") from None


def _parameters(node: Node, topic: str) -> str:
    return f"qos_overrides.{node.resolve_topic_name(topic)}.publisher"
