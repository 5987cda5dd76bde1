"""Every topic and service of the graph, written once: name, type and QoS.

Names are relative to the graph's namespace (``/robochlam`` by default, ``robochlam run
--namespace NS`` moves them) unless they start with ``/``. This module imports no rclpy, so the
offline tools (analyze, bags) read the same table; ``Topic.qos()`` and ``Topic.msg_type()``
import the ROS side on demand.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

#: The graph's default namespace.
DEFAULT_NAMESPACE = "/robochlam"


@dataclass(frozen=True, slots=True)
class Topic:
    """One topic of the graph.

    Attributes:
        name: Relative to the graph namespace, or absolute (leading ``/``).
        type_name: ``package/msg/Type``.
        qos_name: The profile's name in ``robochlam_nodes.ros.qos`` (SENSOR, STATE, LATCHED...).
    """

    name: str
    type_name: str
    qos_name: str

    def full_name(self, namespace: str = DEFAULT_NAMESPACE) -> str:
        """The absolute topic name under ``namespace``."""
        if self.name.startswith("/"):
            return self.name
        return f"{namespace.rstrip('/')}/{self.name}"

    def msg_type(self) -> Any:
        """The message class (imports the generated interface package)."""
        package, _, kind = self.type_name.split("/")
        return getattr(importlib.import_module(f"{package}.msg"), kind)

    def qos(self) -> Any:
        """The QoS profile (imports rclpy)."""
        from robochlam_nodes.ros import qos

        return getattr(qos, self.qos_name)


JOINT_STATES = Topic("actuator/joint_states", "sensor_msgs/msg/JointState", "STATE")
ACTUATION = Topic("actuator/actuation", "robochlam_msgs/msg/Actuation", "STATE")
GAUGE_READING = Topic("strain_gauge/reading", "robochlam_msgs/msg/StrainGauge", "SENSOR")
CORRECTED_TRIAL = Topic(
    "strain_gauge/corrected_trial", "robochlam_msgs/msg/CorrectedTrial", "STATE"
)
THRUST_MEASURED = Topic("thrust/measured", "geometry_msgs/msg/WrenchStamped", "SENSOR")
#: The samples of thrust/measured in batches (~50 Hz), for the graph's own consumers.
THRUST_BATCH = Topic("thrust/measured_batch", "robochlam_msgs/msg/ThrustBatch", "STATE")
IMAGE_RAW = Topic("camera/image_raw", "sensor_msgs/msg/Image", "SENSOR")
CAMERA_INFO = Topic("camera/camera_info", "sensor_msgs/msg/CameraInfo", "SENSOR")
TAIL_CALIBRATION = Topic(
    "camera/tail_calibration", "robochlam_msgs/msg/TailCalibration", "LATCHED"
)
SHAPE_MEASURED = Topic("tail/shape/measured", "robochlam_msgs/msg/TailShape", "STATE")
SHAPE_PREDICTED = Topic("tail/shape/predicted", "robochlam_msgs/msg/TailShape", "STATE")
THRUST_PREDICTED = Topic("thrust/predicted", "geometry_msgs/msg/WrenchStamped", "STATE")
PREDICTION = Topic("model/prediction", "robochlam_msgs/msg/ThrustPrediction", "STATE")
RESIDUALS = Topic("comparator/residuals", "robochlam_msgs/msg/Residuals", "STATE")
ESTIMATE = Topic("model/estimate", "robochlam_msgs/msg/ModelEstimate", "STATE")
IMAGE_COMPRESSED = Topic(
    "camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage", "SENSOR"
)
TAIL_MARKERS = Topic("tail/markers", "visualization_msgs/msg/Marker", "STATE")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "STATE")
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", "LATCHED")

#: Every topic, by its relative (or absolute) name.
TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        JOINT_STATES, ACTUATION, GAUGE_READING, CORRECTED_TRIAL, THRUST_MEASURED, THRUST_BATCH,
        IMAGE_RAW, CAMERA_INFO, TAIL_CALIBRATION, SHAPE_MEASURED, SHAPE_PREDICTED, THRUST_PREDICTED,
        PREDICTION, RESIDUALS, ESTIMATE, IMAGE_COMPRESSED, TAIL_MARKERS, DIAGNOSTICS,
        TF_STATIC,
    )
}
#: Topics a recorder leaves out unless named: their content is in another recorded topic (a
#: batch repeats thrust/measured's samples; a bag keeps the per-sample stream).
NOT_RECORDED: frozenset[str] = frozenset({THRUST_BATCH.name})

@dataclass(frozen=True, slots=True)
class Service:
    """One service of the graph: name (relative to the graph namespace) and type."""

    name: str
    type_name: str

    def full_name(self, namespace: str = DEFAULT_NAMESPACE) -> str:
        """The absolute service name under ``namespace``."""
        return f"{namespace.rstrip('/')}/{self.name}"


START = Service("actuator/start", "std_srvs/srv/Trigger")
STOP = Service("actuator/stop", "std_srvs/srv/Trigger")
EMERGENCY_STOP = Service("actuator/emergency_stop", "std_srvs/srv/Trigger")
SET_ACTUATION = Service("actuator/set_actuation", "robochlam_msgs/srv/SetActuation")
TARE = Service("strain_gauge/tare", "robochlam_msgs/srv/Tare")

#: Services, relative name -> type (``package/srv/Type``).
SERVICES: dict[str, str] = {
    s.name: s.type_name for s in (START, STOP, EMERGENCY_STOP, SET_ACTUATION, TARE)
}


def namespace_of(name: str) -> str:
    """A namespace in its canonical form (``rigA``, ``/rigA/`` -> ``/rigA``).

    Raises:
        ValueError: For an empty name or one that is not a valid ROS namespace.
    """
    ns = "/" + name.strip("/")
    parts = ns[1:].split("/")
    for part in parts:
        if not part or not (part[0].isalpha() or part[0] == "_") or not all(
            c.isalnum() or c == "_" for c in part
        ):
            raise ValueError(
                f"namespace must be /name[/name...] of letters, digits and _, got {name!r}"
            )
    return ns
