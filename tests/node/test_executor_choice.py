"""Which executor spin_nodes picks for a set of nodes."""

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from robochlam_nodes.nodes.virtual_rig_node import VirtualRigNode
from robochlam_nodes.ros.compose import NEEDS_FAIR_TIMERS, executor_for


class _Plain(Node):
    pass


class _FairTimers(Node):
    needs_fair_timers = True


def test_a_node_that_needs_fair_timers_gets_the_single_threaded_executor(ros, monkeypatch):
    monkeypatch.delenv("ROBOCHLAM_EXECUTOR", raising=False)
    plain = ros.add(_Plain("plain", context=ros.context))
    fair = ros.add(_FairTimers("fair", context=ros.context))
    alone = executor_for([plain], context=ros.context)
    together = executor_for([plain, fair], context=ros.context)
    try:
        assert not isinstance(alone, SingleThreadedExecutor)  # the EventsExecutor by default
        assert isinstance(together, SingleThreadedExecutor)
    finally:
        alone.shutdown()
        together.shutdown()
    # The virtual rig integrates the tail in its joint-state callback: its camera timer must
    # not starve behind it.
    assert getattr(VirtualRigNode, NEEDS_FAIR_TIMERS) is True
