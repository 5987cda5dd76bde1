"""Test harness: nodes in-process with a private Context, graphs as processes.

Every wait here is bounded by a deadline and polls a condition: no test sleeps and hopes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

from robochlam_nodes.ros.compose import make_executor, needs_coroutines

ROOT = Path(__file__).resolve().parents[1]


class Harness:
    """One private ROS context with an executor; nodes added here spin together."""

    def __init__(self, context: Context, executor: Executor) -> None:
        self.context = context
        self.executor = executor
        self.nodes: list[Node] = []

    def add(self, node: Node) -> Node:
        """Spin ``node`` with the others (it must have been created with this context).

        A node with coroutine callbacks moves every node to a SingleThreadedExecutor, as
        ``spin_nodes`` would have chosen for them.
        """
        if needs_coroutines(node) and not isinstance(self.executor, SingleThreadedExecutor):
            old, self.executor = self.executor, SingleThreadedExecutor(context=self.context)
            for other in self.nodes:
                old.remove_node(other)
                self.executor.add_node(other)
            old.shutdown()
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name: str = "probe", **kwargs: Any) -> Node:
        """A plain test node in this context."""
        return self.add(Node(name, context=self.context, **kwargs))

    def spin_until(
        self,
        condition: Callable[[], bool],
        timeout_s: float = 10.0,
        what: str = "condition",
        poll_s: float = 0.01,
    ) -> None:
        """Spin until ``condition()`` holds; TimeoutError after ``timeout_s``.

        ``condition`` is evaluated at most once per ``poll_s`` [s], not after every callback:
        with a 1 kHz stream subscribed, a condition that walks /proc or a list of stamps after
        each message starved this process, its shared-memory port overflowed and it stopped
        hearing publishers that appeared later (a restarted node).
        """
        deadline = time.monotonic() + timeout_s
        next_check = 0.0
        while True:
            now = time.monotonic()
            if now >= next_check:
                if condition():
                    return
                next_check = now + poll_s
            if now > deadline:
                raise TimeoutError(f"{what} did not hold within {timeout_s} s")
            self.executor.spin_once(timeout_sec=0.02)

    def call(
        self,
        client: Any,
        request: Any,
        timeout_s: float = 30.0,
        resend_s: float = 3.0,
        ready_timeout_s: float = 60.0,
    ) -> Any:
        """Call a service once it is ready; the reply, or TimeoutError after ``timeout_s``.

        The request is sent again every ``resend_s`` [s] until a reply comes (only for requests
        that may be repeated: a start, a get): ``service_is_ready`` means this client's request
        writer is matched, not that the server's reply writer has matched this client's reader
        yet, and a reply sent before that match is lost without a trace.
        """
        self.spin_until(client.service_is_ready, timeout_s=ready_timeout_s,
                        what=f"service {client.srv_name}")
        deadline = time.monotonic() + timeout_s
        while True:
            future = client.call_async(request)
            try:
                self.spin_until(future.done, timeout_s=min(resend_s, deadline - time.monotonic()),
                                what=f"reply of {client.srv_name}")
                return future.result()
            except TimeoutError:
                client.remove_pending_request(future)
                if time.monotonic() >= deadline:
                    raise TimeoutError(
                        f"no reply of {client.srv_name} within {timeout_s} s") from None

    def spin_for(self, duration_s: float) -> None:
        """Spin for a fixed time (to check that something does NOT happen)."""
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def collect(self, msg_type: type, topic: str, qos: Any = 10, raw: bool = False) -> list:
        """Subscribe on a fresh node; returns the list messages are appended to."""
        received: list = []
        node = self.node(f"collector_{len(self.nodes)}")
        node.create_subscription(msg_type, topic, received.append, qos, raw=raw)
        return received

    def wait_for_subscribers(self, publisher: Any, count: int = 1, timeout_s: float = 10.0) -> None:
        """Spin until ``publisher`` is matched with ``count`` subscriptions."""
        self.spin_until(
            lambda: publisher.get_subscription_count() >= count,
            timeout_s,
            f"{count} subscriber(s) on {publisher.topic_name}",
        )

    def wait_for_publishers(
        self, subscription: Any, count: int = 1, timeout_s: float = 10.0
    ) -> None:
        """Spin until ``subscription`` is matched with ``count`` publishers."""
        self.spin_until(
            lambda: subscription.get_publisher_count() >= count,
            timeout_s,
            f"{count} publisher(s) on {subscription.topic_name}",
        )


@contextmanager
def ros_harness() -> Iterator[Harness]:
    """A private Context and the nodes' executor (``make_executor``), torn down in reverse order.

    ``ROBOCHLAM_EXECUTOR=single`` runs the node tests on the SingleThreadedExecutor instead.
    """
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    harness = Harness(context, make_executor(context=context))
    try:
        yield harness
    finally:
        for node in reversed(harness.nodes):
            harness.executor.remove_node(node)
            node.destroy_node()
        harness.executor.shutdown()
        rclpy.try_shutdown(context=context)


@dataclass
class GraphProcess:
    """A process of the graph under test, in its own process group, output to a log file."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    _log: Any = field(repr=False, default=None)

    def output(self) -> str:
        """All the process wrote so far (stdout and stderr)."""
        return self.log_path.read_text(errors="replace")

    def running(self) -> bool:
        """True while the process has not exited."""
        return self.popen.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 20.0) -> int:
        """Send ``sig``, wait (bounded) and return the exit code; kills the group on timeout."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            code = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait(timeout=timeout_s)
            raise AssertionError(
                f"{self.name} did not stop within {timeout_s} s of signal {sig}:\n{self.output()}"
            ) from None
        finally:
            if self._log is not None:
                self._log.close()
        return code

    def kill_group(self) -> None:
        """Last resort at teardown: kill the whole process group."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(timeout=10)
        if self._log is not None:
            self._log.close()


class ProcessPool:
    """Starts graph processes for one test and guarantees they are gone afterwards."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.processes: list[GraphProcess] = []

    def start(
        self,
        name: str,
        argv: Sequence[str],
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
    ) -> GraphProcess:
        """Start ``argv`` with this session's environment (domain id, DDS profile)."""
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "w")  # closed by stop() or kill_group()
        popen = subprocess.Popen(
            list(argv),
            env=os.environ.copy() if env is None else env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            cwd=ROOT if cwd is None else cwd,
        )
        proc = GraphProcess(name, popen, log_path, log)
        self.processes.append(proc)
        return proc

    def python(
        self, name: str, *args: str, env: dict[str, str] | None = None, cwd: Path | None = None
    ) -> GraphProcess:
        """Start ``python args...`` with this interpreter."""
        return self.start(name, [sys.executable, *args], env=env, cwd=cwd)

    def close(self) -> None:
        """Kill whatever a test left running."""
        for proc in self.processes:
            proc.kill_group()


def environment_without_robochlam() -> dict[str, str]:
    """This session's environment with the robochlam workspace removed from every path."""
    env = os.environ.copy()
    for key in ("AMENT_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "CMAKE_PREFIX_PATH"):
        kept = [p for p in env.get(key, "").split(os.pathsep) if p and "ros_ws" not in p]
        env[key] = os.pathsep.join(kept)
    return env


def wait_for_output(proc: GraphProcess, text: str, timeout_s: float = 30.0) -> None:
    """Poll a process's log until ``text`` appears; fails if it exits or the deadline passes."""
    deadline = time.monotonic() + timeout_s
    while text not in proc.output():
        if not proc.running():
            raise AssertionError(f"{proc.name} exited before printing {text!r}:\n{proc.output()}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"{proc.name} did not print {text!r} within {timeout_s} s")
        time.sleep(0.05)


def descendants(pid: int) -> list[int]:
    """``pid`` and all its descendant process ids (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def cmdline(pid: int) -> str:
    """The command line of a process ("" once it is gone)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except FileNotFoundError:
        return ""


def udp_sockets(pids: Sequence[int]) -> list[tuple[int, str, int]]:
    """(pid, local address, port) of every UDP socket the processes hold (IPv4 and IPv6)."""
    inode_pid: dict[str, int] = {}
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        try:
            for fd in fd_dir.iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inode_pid[target[8:-1]] = pid
        except OSError:
            continue
    found = []
    for table, v6 in (("/proc/net/udp", False), ("/proc/net/udp6", True)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            local, inode = parts[1], parts[9]
            if inode in inode_pid:
                hex_ip, hex_port = local.split(":")
                found.append((inode_pid[inode], _decode_ip(hex_ip, v6), int(hex_port, 16)))
    return found


def _decode_ip(hex_ip: str, v6: bool) -> str:
    raw = bytes.fromhex(hex_ip)
    if not v6:
        return ".".join(str(b) for b in raw[::-1])
    words = [raw[i : i + 4][::-1] for i in range(0, 16, 4)]
    import ipaddress

    return str(ipaddress.IPv6Address(b"".join(words)))


def multicast_groups_by_interface() -> dict[str, set[str]]:
    """IPv4 multicast memberships per interface, from /proc/net/igmp."""
    groups: dict[str, set[str]] = {}
    current = ""
    for line in Path("/proc/net/igmp").read_text().splitlines()[1:]:
        if not line.startswith((" ", "\t")):
            current = line.split()[1].rstrip(":")
        else:
            hex_group = line.split()[0]
            groups.setdefault(current, set()).add(_decode_ip(hex_group, False))
    return groups


def sockets_off_loopback(pids: Sequence[int]) -> list[str]:
    """The UDP sockets of ``pids`` that could reach past this machine, as ``pid P: ADDR:PORT``.

    A socket bound to 127.0.0.1 stays on loopback; so does one bound to a multicast group joined
    on ``lo``: it receives only what is sent to that group on the interfaces it joined.
    """
    lo_groups = multicast_groups_by_interface().get("lo", set())
    off = []
    for pid, address, port in udp_sockets(pids):
        multicast = 224 <= int(address.split(".")[0]) <= 239 if "." in address else False
        if not (address == "127.0.0.1" or (multicast and address in lo_groups)):
            off.append(f"pid {pid}: {address}:{port}")
    return off


def alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie (from /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
