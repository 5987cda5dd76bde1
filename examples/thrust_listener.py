"""Follow robochlam's thrust with standard messages only (no robochlam_msgs needed).

Run beside the graph:  python examples/thrust_listener.py [--count N]
"""

import argparse

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data


def main() -> None:
    """Print every thrust message until Ctrl-C (or --count messages)."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--count", type=int, default=0, help="stop after N messages (0: never)")
    args = parser.parse_args()

    rclpy.init()
    node = Node("thrust_listener")
    received = 0

    def on_thrust(msg: WrenchStamped) -> None:
        nonlocal received
        received += 1
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        print(f"{t:.3f} s  thrust {msg.wrench.force.x * 1e3:+.4f} mN  ({msg.header.frame_id})",
              flush=True)

    # Sensor-data QoS (best effort) matches both the live stream and its reliable variant.
    node.create_subscription(WrenchStamped, "/robochlam/thrust/measured", on_thrust,
                             qos_profile_sensor_data)
    try:
        while rclpy.ok() and (args.count == 0 or received < args.count):
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
