"""Run nodes: several in one process with one executor, or one per process.

Every node module exposes its Node class; ``robochlam run`` and the tests compose them here.
"""

from __future__ import annotations

import contextlib
import ctypes
import inspect
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from robochlam_nodes.ros.dds import apply_dds_mode
from robochlam_nodes.ros.stop_signals import StopOnSignal, cancel_end_process, end_process_after

NodeFactory = Callable[[], Node]

#: Environment variable choosing the executor of ``spin_nodes``: ``events`` (the default, rclpy's
#: EventsExecutor) or ``single`` (the SingleThreadedExecutor).
EXECUTOR_ENV = "ROBOCHLAM_EXECUTOR"
EXECUTORS = ("events", "single")
#: Longest time [s] between two checks of the stop event and ``on_spin`` while spinning.
SPIN_SLICE_S = 0.2
#: Longest time [s] rclpy's part of one node's destruction may take at the stop (well inside
#: the 10 s after which ``robochlam run`` kills a node process).
TEARDOWN_BOUND_S = 5.0


def make_executor(kind: str | None = None, context: Context | None = None) -> Executor:
    """The executor ``spin_nodes`` spins the nodes in.

    ``events`` is rclpy's EventsExecutor (callbacks dispatched from C++: about a third of the CPU
    per message of the SingleThreadedExecutor, bench/results/executors.md); ``single`` is the
    SingleThreadedExecutor. Both run timers, subscriptions, services, clients, parameter and
    lifecycle services and guard conditions one callback at a time, so the nodes need no locks
    in either; only the SingleThreadedExecutor runs coroutine (``async def``) callbacks (the
    EventsExecutor sends the coroutine object as a service's response): ``spin_nodes`` uses it
    for nodes that have them (``needs_coroutines``).

    Args:
        kind: ``events`` or ``single``; None reads ``ROBOCHLAM_EXECUTOR`` (default ``events``).
        context: The context of the nodes (default: rclpy's default context).

    Raises:
        ValueError: An unknown kind.
    """
    kind = os.environ.get(EXECUTOR_ENV, "events") if kind is None else kind
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor(context=context)
    raise ValueError(f"{EXECUTOR_ENV}={kind!r}: expected one of {', '.join(EXECUTORS)}")


def needs_coroutines(node: Node) -> bool:
    """True when ``node`` has a coroutine callback, or a coroutine method that may become one.

    The class is inspected too, so a service created later (a lifecycle node's on_configure)
    with an ``async def`` callback counts from the start.
    """
    callbacks = [
        *(s.callback for s in node.services),
        *(s.callback for s in node.subscriptions),
        *(t.callback for t in node.timers),
        *(g.callback for g in node.guards),
    ]
    if any(inspect.iscoroutinefunction(c) for c in callbacks):
        return True
    return any(inspect.iscoroutinefunction(v) for _, v in inspect.getmembers(type(node)))


def executor_for(nodes: Sequence[Node], context: Context | None = None) -> Executor:
    """``make_executor()``, or the SingleThreadedExecutor when a node ``needs_coroutines``."""
    if any(needs_coroutines(node) for node in nodes):
        return make_executor("single", context)
    return make_executor(None, context)


def spin_nodes(
    factories: Sequence[NodeFactory],
    args: list[str] | None = None,
    *,
    dds: str | None = None,
    on_spin: Callable[[], bool] | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Create the nodes in one context and spin them in one executor until shut down.

    SIGINT and SIGTERM end the spin between two callbacks (our handlers, not rclpy's, so no
    callback runs on a context that is already shut down); the nodes are then destroyed in
    reverse order (rclpy's part bounded: :func:`rmw_teardown_bounded`), the context shut
    down, and 0 returned: a stop by signal is a clean exit. A
    node whose ``exit_request()`` returns ``(code, reason)`` (a finalized lifecycle node) ends
    the spin too: the reason is printed as an ``ERROR:`` line and ``code`` returned.

    Args:
        factories: Callables creating the nodes (after rclpy.init).
        args: ROS arguments (``--ros-args --params-file ...``).
        dds: DDS confinement mode (see ``robochlam_nodes.ros.dds``); None keeps the
            environment as it is (a child of ``robochlam run``, which prepared it).
        on_spin: Called after every executor iteration; returning False ends the spin.
        stop: An event that ends the spin when set (also by the signals, and by any thread);
            one already set (a signal during start-up) creates no node at all. It is set when
            the spin ends.
    """
    if dds is not None:
        apply_dds_mode(dds)
    stop = threading.Event() if stop is None else stop
    on_signal = StopOnSignal(stop)
    # Completed once the stop event is set, by a thread of its own: completing an rclpy Future
    # takes its lock, which the executor may hold on this thread when a signal lands.
    stopped = Future()
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if stop.is_set():
        for s, handler in previous.items():
            signal.signal(s, handler)
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    code = 0
    executor: Executor | None = None
    waker: threading.Thread | None = None
    try:
        for factory in factories:
            nodes.append(factory())
        executor = executor_for(nodes)
        for node in nodes:
            executor.add_node(node)
        waker = threading.Thread(target=_complete_when_set, args=(stop, stopped),
                                 name="stop-waker", daemon=True)
        waker.start()
        # Slices of spinning, not one spin_once per callback: each return to this loop costs
        # the EventsExecutor about as much as a callback (bench/results/graph.md).
        while rclpy.ok() and not stop.is_set():
            executor.spin_until_future_complete(stopped, timeout_sec=SPIN_SLICE_S)
            if on_spin is not None and not on_spin():
                break
            if (request := _exit_request(nodes)) is not None:
                code, reason = request
                print(f"ERROR: {reason}", file=sys.stderr, flush=True)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if waker is not None:
            on_signal.disarm()
            stop.set()
            waker.join(timeout=5.0)
        _tear_down(nodes, executor)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


def _tear_down(nodes: Sequence[Node], executor: Executor | None) -> None:
    """Destroy the nodes (newest first), then shut the executor and the context down.

    rclpy's part of each node's destruction is bounded (:func:`rmw_teardown_bounded`).
    """
    with rmw_teardown_bounded():
        for node in reversed(nodes):
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
    if executor is not None:
        executor.shutdown()
    rclpy.try_shutdown()


@contextlib.contextmanager
def rmw_teardown_bounded(bound_s: float | None = None) -> Iterator[None]:
    """Within the block, rclpy's ``Node.destroy_node`` ends the process if it hangs.

    rclpy's part of a node's destruction (after the node's own clean-up, which runs before its
    ``super().destroy_node()``) ends in ``rcl_node_fini``, which has hung for ever (once in about
    140 graph stops on a loaded 2-core machine, and in CI), holding the GIL: no Python thread
    can bound it. So
    each call arms a real-time timer whose SIGALRM keeps its default action: past ``bound_s``
    (default ``TEARDOWN_BOUND_S``) the kernel ends the process (exit status -SIGALRM, which
    ``robochlam run`` reports as such a hang, not as a failure); faulthandler prints every
    thread's stack one second before.
    """
    bound = TEARDOWN_BOUND_S if bound_s is None else bound_s
    original = Node.destroy_node

    def destroy_node(self: Node) -> None:
        end_process_after(bound)
        try:
            original(self)
        finally:
            cancel_end_process()

    previous = signal.getsignal(signal.SIGALRM)
    Node.destroy_node = destroy_node  # type: ignore[method-assign]
    try:
        yield
    finally:
        Node.destroy_node = original  # type: ignore[method-assign]
        if previous is not None:  # (None: a handler not installed from Python)
            signal.signal(signal.SIGALRM, previous)


def _exit_request(nodes: Sequence[Node]) -> tuple[int, str] | None:
    """The first node's request to end the process (``exit_request()``: a finalized node)."""
    for node in nodes:
        request = getattr(node, "exit_request", None)
        if request is not None and (result := request()) is not None:
            return result
    return None


def _complete_when_set(stop: threading.Event, stopped: Future) -> None:
    stop.wait()
    if not stopped.done():
        stopped.set_result(True)


@dataclass
class ChildProcess:
    """A node running in a process of its own."""

    name: str
    process: subprocess.Popen


def _die_with_parent() -> None:
    # Linux: the child gets SIGTERM if the parent dies without stopping it (no orphans).
    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, signal.SIGTERM)


def start_node_process(
    modules: Sequence[str], ros_args: Sequence[str], env: dict[str, str] | None = None
) -> subprocess.Popen:
    """Start ``python -m robochlam_nodes.ros.node_process MODULE... --ros-args ...``.

    Several modules are composed in that one process (one context, one executor). The child
    stays in the parent's process group (a terminal's Ctrl-C or a group kill reaches it too) and
    is signalled if the parent dies.
    """
    cmd = [sys.executable, "-m", "robochlam_nodes.ros.node_process", *modules,
           "--ros-args", *ros_args]
    return subprocess.Popen(
        cmd,
        env=env or os.environ.copy(),
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
    )


def start_node_processes(
    modules: Sequence[str], ros_args: Sequence[str], env: dict[str, str] | None = None
) -> list[ChildProcess]:
    """Start one :func:`start_node_process` for each node module."""
    return [ChildProcess(m, start_node_process([m], ros_args, env)) for m in modules]


def stop_processes(children: Sequence[ChildProcess], timeout_s: float = 10.0) -> list[int]:
    """SIGINT every child, wait (bounded), then kill what is left; returns the exit codes."""
    for child in children:
        if child.process.poll() is None:
            child.process.send_signal(signal.SIGINT)
    codes = []
    for child in children:
        try:
            codes.append(child.process.wait(timeout=timeout_s))
        except subprocess.TimeoutExpired:
            child.process.kill()
            codes.append(child.process.wait(timeout=timeout_s))
    return codes
