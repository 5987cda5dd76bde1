"""QoS profiles used across the graph, in one place."""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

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
#: Latched configuration (camera tail calibration, /tf_static): late joiners get the last one.
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
