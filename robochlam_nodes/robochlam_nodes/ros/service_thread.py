"""A service whose callback may block, served from a thread of its own.

rclpy services answer when their callback returns. A callback that must wait for what the
node's other callbacks deliver (a tare waits for the gauge samples that the source's reader
thread, or the drain timer, hands over) either awaits a future, which only the
SingleThreadedExecutor runs and which costs that executor's wake per callback, or blocks a
thread that is not the node's executor's.
``BlockingService`` is the second: a small node of the same context, spun by its own executor on
a daemon thread, that holds just this service (its name resolves in the owner's namespace).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node


class BlockingService:
    """``callback(request, response)`` of service ``name`` runs on threads of its own.

    Requests are served concurrently (up to ``concurrent`` at once), so ``callback`` must be
    thread-safe; one that raises answers ``success=False`` with the error and the service
    keeps serving.

    Args:
        owner: The node the service belongs to (context, namespace).
        srv_type: The service type.
        name: Service name, relative to the owner's namespace.
        callback: Returns the response; it may block (use ``wait``, which ends at ``close``).
        concurrent: Requests served at once.
    """

    def __init__(
        self, owner: Node, srv_type: type, name: str, callback: Callable[[Any, Any], Any],
        *, concurrent: int = 4,
    ) -> None:
        self._closed = threading.Event()
        self._callback = callback
        self._logger = owner.get_logger()
        self.node = Node(
            f"{owner.get_name()}_{name.rsplit('/', 1)[-1]}_service",
            namespace=owner.get_namespace(),
            context=owner.context,
            start_parameter_services=False,
        )
        # Reentrant, on several threads: a request that cannot be served now (a second tare
        # while one waits for its window) is answered at once, not after the first.
        self.node.create_service(srv_type, name, self._serve,
                                 callback_group=ReentrantCallbackGroup())
        self._executor = MultiThreadedExecutor(num_threads=concurrent, context=owner.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=f"service {name}", daemon=True)
        self._thread.start()

    def _serve(self, request: Any, response: Any) -> Any:
        # A callback that raises would send no reply (the caller hangs) and end the spin
        # thread (no later request answered): it answers the failure instead.
        try:
            return self._callback(request, response)
        except Exception as error:  # every failure becomes the reply
            self._logger.error(f"{self.node.get_name()}: request failed: {error!r}")
            if hasattr(response, "success"):
                response.success = False
            if hasattr(response, "message"):
                response.message = f"internal error: {error}"
            return response

    def _spin(self) -> None:
        while not self._closed.is_set() and self.node.context.ok():
            self._executor.spin_once(timeout_sec=0.1)

    def wait(self, event: threading.Event, timeout_s: float) -> bool:
        """Wait (in the callback) for ``event``; False on the timeout or when closing."""
        end = time.monotonic() + timeout_s
        while not self._closed.is_set():
            left = end - time.monotonic()
            if left <= 0.0:
                return event.is_set()
            if event.wait(min(left, 0.1)):
                return True
        return False

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (a waiting callback returns), then destroy the node."""
        self._closed.set()
        self._thread.join(timeout_s)
        self._executor.remove_node(self.node)
        self._executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
