"""Child process of the cross-process message test: republishes every robochlam_msgs type.

For each type T it subscribes to /probe/T/in and publishes what it receives on /probe/T/out,
so the parent checks both directions of the wire. Stops on SIGINT with exit code 0.
"""

import signal
import sys

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from robochlam_msgs import msg as robochlam_msg

TYPES = ["Actuation", "StrainGauge", "TailShape", "ThrustPrediction", "Residuals", "CorrectedTrial"]
QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)


def main() -> int:
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node("echo_child")
    for name in TYPES:
        msg_type = getattr(robochlam_msg, name)
        pub = node.create_publisher(msg_type, f"/probe/{name}/out", QOS)
        node.create_subscription(msg_type, f"/probe/{name}/in", pub.publish, QOS)
    print("echo ready", flush=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
