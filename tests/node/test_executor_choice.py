"""Which executor spin_nodes picks for a set of nodes."""

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from robochlam_nodes.ros.compose import executor_for


class _Plain(Node):
    pass


class _Coroutines(Node):
    async def _on_request(self, request, response):  # a service callback that awaits
        return response


def test_a_node_with_coroutine_callbacks_gets_the_single_threaded_executor(ros, monkeypatch):
    monkeypatch.delenv("ROBOCHLAM_EXECUTOR", raising=False)
    plain = ros.add(_Plain("plain", context=ros.context))
    awaiting = ros.add(_Coroutines("awaiting", context=ros.context))
    alone = executor_for([plain], context=ros.context)
    together = executor_for([plain, awaiting], context=ros.context)
    try:
        assert not isinstance(alone, SingleThreadedExecutor)  # the EventsExecutor by default
        assert isinstance(together, SingleThreadedExecutor)
    finally:
        alone.shutdown()
        together.shutdown()
