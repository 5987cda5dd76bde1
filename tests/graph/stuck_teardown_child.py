"""A node module for ``node_process`` whose rclpy part of the destruction never ends.

The node's own clean-up runs first and says so on stderr; then ``super().destroy_node()``
spins for ever holding the GIL (between switch intervals), as rclpy's ``rcl_node_fini`` was seen
to hang: this module puts that hang in place of rclpy's ``Node.destroy_node``.
"""

import sys

from rclpy.node import Node


def _hanging_destroy_node(self: Node) -> None:
    while True:
        pass


Node.destroy_node = _hanging_destroy_node  # rmw's hang, played


class StuckTeardownNode(Node):
    """Publishes nothing; its clean-up closes its "outputs", then rclpy's part hangs."""

    def __init__(self, **kwargs) -> None:
        super().__init__("stuck_teardown", **kwargs)
        print("[stuck_teardown] up", file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        print("[stuck_teardown] outputs closed", file=sys.stderr, flush=True)
        super().destroy_node()


NODE = StuckTeardownNode
