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


def test_a_lifecycle_node_shut_down_to_finalized_ends_its_process_with_the_reason(capfd):
    from robochlam_nodes.nodes.actuator_node import ActuatorNode
    from robochlam_nodes.ros import supervise
    from robochlam_nodes.ros.lifecycle import FINALIZED_EXIT

    created: list[ActuatorNode] = []
    shut_down: list[str] = []

    def factory() -> ActuatorNode:
        created.append(ActuatorNode())  # no motor: it activates by itself
        return created[0]

    def on_spin() -> bool:
        node = created[0]
        if node.lifecycle_state == "active" and not shut_down:
            node.trigger_shutdown()  # as `ros2 lifecycle set actuator shutdown` does
            shut_down.append(node.lifecycle_state)
        return True

    # Bounded by pytest-timeout: before, the finalized node's process spun on for good.
    assert spin_nodes([factory], args=["robochlam"], on_spin=on_spin) == FINALIZED_EXIT
    assert shut_down == ["finalized"]
    err = capfd.readouterr().err
    assert "ERROR: actuator: lifecycle shutdown: the node is finalized" in err
    assert FINALIZED_EXIT == supervise.FINALIZED_EXIT
    assert supervise.describe_exit(FINALIZED_EXIT) == "exited 3 (lifecycle shutdown: finalized)"
