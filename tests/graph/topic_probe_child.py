"""Child process: counts the messages of one topic for a while, then prints ``received N``.

Usage: python topic_probe_child.py TOPIC SECONDS (geometry_msgs/WrenchStamped, best effort).
"""

import sys
import time

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data


def main() -> int:
    topic, seconds = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("topic_probe")
    got = []
    node.create_subscription(WrenchStamped, topic, got.append, qos_profile_sensor_data)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f"received {len(got)}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
