"""spin_nodes ends its spin when its stop event is set, from any thread, and returns 0."""

import threading

from rclpy.node import Node

from robochlam_nodes.ros.compose import spin_nodes


def test_a_stop_event_set_by_another_thread_ends_the_spin_with_exit_0():
    stop = threading.Event()
    created: list[Node] = []

    def factory() -> Node:
        created.append(Node("spin_nodes_stop_probe"))
        threading.Timer(0.3, stop.set).start()
        return created[0]

    assert spin_nodes([factory], args=["robochlam"], stop=stop) == 0
    assert len(created) == 1
    # No thread of the spin outlives it.
    assert not [t for t in threading.enumerate() if t.name == "stop-waker"]


def test_a_stop_event_already_set_creates_no_node():
    stop = threading.Event()
    stop.set()
    created: list[Node] = []
    assert spin_nodes([lambda: created.append(Node("never")) or created[-1]], stop=stop) == 0
    assert created == []
